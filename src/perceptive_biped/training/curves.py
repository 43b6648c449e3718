"""Training curves from a run's ``progress.csv`` (PNG)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

PANELS = (
    ("mean_return", "mean episode return"),
    ("mean_episode_length", "mean episode length [steps]"),
    ("Episode_Reward/lin_vel", "velocity reward per step"),
    ("Episode/fall_fraction", "fraction of episodes ending in a fall"),
    ("terrain_difficulty", "terrain difficulty"),
    ("action_std", "action std"),
)
OPTIONAL_PANELS = (("loss_symmetry", "mirror loss [action²]"),)
"""Panels drawn only for runs that log the column with finite values (the mirror loss is logged
only when ``PPOConfig.mirror_loss_coef > 0``)."""


def column_values(rows: list[dict], column: str) -> np.ndarray:
    """``column`` of ``progress.csv`` ``rows`` as floats, in the column's units; empty cells (rows
    logged before a later version added the column) are NaN."""
    return np.array([float(r.get(column) or "nan") for r in rows])


def per_terrain_series(rows: list[dict], prefix: str) -> dict[str, np.ndarray]:
    """The columns of ``rows`` named ``prefix<name>`` (e.g. ``Terrain/fall_fraction_``: by terrain
    type, ``Command/fall_fraction_``: by command kind) as float arrays by name, empty cells (rows
    logged before the column existed) as NaN."""
    names = [key[len(prefix) :] for key in (rows[0] if rows else {}) if key.startswith(prefix)]
    return {name: column_values(rows, prefix + name) for name in names}


def moving_mean(values: np.ndarray, window: int = 10) -> np.ndarray:
    """Moving mean over ``window`` rows of the finite values, in the values' units (len − window + 1
    values; NaN where a window holds none). NaN cells are skipped rather than read as 0: an
    iteration where no episode ended (on a terrain type) logs NaN, not "no falls"."""
    finite = np.isfinite(values)
    kernel = np.ones(window)
    total = np.convolve(np.where(finite, values, 0.0), kernel, mode="valid")
    count = np.convolve(finite.astype(float), kernel, mode="valid")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / count, np.nan)


def curve_panels(rows: list[dict]) -> list[tuple[str, str]]:
    """The (column, title) panels :func:`plot_curves` draws for ``progress.csv`` ``rows``: the
    standard ones, then each optional one whose column holds a finite value."""
    optional = [(key, label) for key, label in OPTIONAL_PANELS if np.isfinite(column_values(rows, key)).any()]
    return list(PANELS) + optional


def plot_curves(run_dir: Path, out: Path | None = None, title: str | None = None) -> Path:
    """Plot the standard training curves of ``run_dir`` against env steps; returns the PNG path.
    ``title`` names the run in the figure (default: the directory name)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(run_dir) / "progress.csv"
    if not path.is_file():
        raise FileNotFoundError(f"no progress.csv in {run_dir}")
    with open(path) as handle:
        rows = list(csv.DictReader(handle))
    if not rows:
        raise ValueError(f"{path} has no rows yet")
    steps = np.array([float(r["env_steps"]) for r in rows]) / 1e6
    breakdowns = [
        (label, series)
        for label, series in (
            ("fall fraction by command (10-it. mean)", per_terrain_series(rows, "Command/fall_fraction_")),
            ("fall fraction by terrain (10-it. mean)", per_terrain_series(rows, "Terrain/fall_fraction_")),
            ("curriculum level by terrain", per_terrain_series(rows, "level_")),
        )
        if series and any(np.isfinite(values).any() for values in series.values())
    ]
    line_panels = curve_panels(rows)
    columns = max(3, -(-(len(line_panels) + len(breakdowns)) // 2))
    fig, axes = plt.subplots(2, columns, figsize=(4 + 4.7 * (columns - 1), 7), sharex=True)
    panels = list(axes.ravel())
    for ax, (key, label) in zip(panels, line_panels):
        values = column_values(rows, key)
        ax.plot(steps, values, lw=0.8, alpha=0.5)
        if len(values) >= 10:
            ax.plot(steps[9:], moving_mean(values), lw=1.5)
        ax.set(title=label)
    for ax, (label, series) in zip(panels[len(line_panels) :], breakdowns):
        for name, values in series.items():
            if len(values) >= 10:
                ax.plot(steps[9:], moving_mean(values), lw=1.2, label=name)
        ax.set(title=label)
        if ax.lines:
            ax.legend(fontsize=7)
    for ax in panels[len(line_panels) + len(breakdowns) :]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("env steps [M]")
    wall_h = float(rows[-1]["wall_s"]) / 3600
    fig.suptitle(f"{title or Path(run_dir).name}: {steps[-1]:.2f} M env steps, {wall_h:.2f} h")
    fig.tight_layout()
    out = Path(out) if out is not None else Path(run_dir) / "training_curves.png"
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_student_curves(progress_csv: Path, out: Path, title: str | None = None) -> Path:
    """Plot a distillation run's losses (action, reconstruction MSE) and return ``out``: train and
    test per epoch for the dataset method, the losses on the student's own rollouts per env step
    for DAgger."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(progress_csv) as handle:
        rows = list(csv.DictReader(handle))
    if not rows:
        raise ValueError(f"{progress_csv} has no rows yet")
    x_column = "epoch" if "epoch" in rows[0] else "env_steps"
    xs = [int(float(r[x_column])) for r in rows]
    x_axis, x_label = (xs, "epoch") if x_column == "epoch" else ([x / 1e6 for x in xs], "env steps [M]")
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, term in zip(axes, ("action", "reconstruction")):
        for key, label in ((f"train_{term}", "train"), (f"test_{term}", "test"), (term, "student rollouts")):
            if key in rows[0]:
                ax.plot(x_axis, [float(r[key]) for r in rows], label=label)
        ax.set(title=f"{term} MSE", xlabel=x_label, yscale="log")
        ax.legend()
    extent = f"{xs[-1]} epochs" if x_column == "epoch" else f"{xs[-1]:,} env steps"
    fig.suptitle(f"{title or Path(progress_csv).parent.name}: {extent}, {float(rows[-1]['wall_s']) / 3600:.2f} h")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return Path(out)
