"""Compare training runs by wall-clock time to given returns (e.g. the two critics).

Reads each run's ``progress.csv``, smooths a column (``--column``, default the mean return) over
10 iterations and reports when each threshold is first reached (wall seconds and env steps), its
mean over the last 100 iterations, plus per-iteration collect/update times; optionally plots it
against wall time or env steps (``--x``) and writes the runs' rows to one CSV (``--csv``,
``--csv-columns``). NaN cells (iterations where no episode ended) are left out of the means.
``--after-iteration N`` keeps only the iterations after N, e.g. the arms of runs forked
(``--fork-from``) at iteration N. Prints one JSON object.

    perceptive-biped train teacher --preset flat --run-dir runs/critic_asymmetric --config.critic asymmetric \\
        --config.env.num-threads 1 --config.torch-threads 1 --max-minutes 25 &
    perceptive-biped train teacher --preset flat --run-dir runs/critic_recurrent --config.critic recurrent \\
        --config.env.num-threads 1 --config.torch-threads 1 --max-minutes 25 &
    wait; python benchmarks/compare_runs.py runs/critic_asymmetric runs/critic_recurrent --plot critic_choice.png

    python benchmarks/compare_runs.py runs/ab_control runs/ab_kl02 --after-iteration 2240 \\
        --column terrain_difficulty --thresholds 0.6 0.65 --x env_steps --plot kl_ab.png \\
        --csv arms.csv --csv-columns terrain_difficulty Episode/fall_fraction learning_rate
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np

from perceptive_biped.training.curves import column_values, moving_mean


def read_rows(run_dir: Path, after_iteration: int = 0) -> list[dict]:
    """The rows of ``run_dir``'s ``progress.csv`` after iteration ``after_iteration``."""
    with open(Path(run_dir) / "progress.csv", newline="") as handle:
        return [r for r in csv.DictReader(handle) if int(r["iteration"]) > after_iteration]


def summarise(run_dir: Path, thresholds: list[float], window: int = 10, column: str = "mean_return", after_iteration: int = 0) -> dict:
    """Time to each threshold of the smoothed ``column`` and the run's totals, over the iterations
    after ``after_iteration``. NaN cells (no episode ended) are left out of the means, not read as 0."""
    rows = read_rows(run_dir, after_iteration)
    if len(rows) < window:
        raise SystemExit(f"{run_dir}: {len(rows)} iterations after {after_iteration}, need at least {window}")
    if column not in rows[0]:
        raise SystemExit(f"{run_dir}: no column {column!r} in progress.csv; columns: {sorted(rows[0])}")
    values = column_values(rows, column)
    wall = column_values(rows, "wall_s")
    steps = column_values(rows, "env_steps")
    smooth = moving_mean(values, window)
    first = {}
    for threshold in thresholds:
        hit = np.flatnonzero(smooth >= threshold)
        first[str(threshold)] = None if not len(hit) else {"wall_s": round(float(wall[window - 1 + hit[0]]), 1), "env_steps": int(steps[window - 1 + hit[0]])}
    last_100 = values[-100:]
    return {
        "iterations": len(rows),
        "env_steps": int(steps[-1]),
        "wall_s": round(float(wall[-1]), 1),
        "column": column,
        "final_smoothed": _finite_or_none(smooth[-1]),
        "mean_last_100": _finite_or_none(np.nanmean(last_100)) if np.isfinite(last_100).any() else None,
        "collect_s_per_iteration": round(float(np.mean(column_values(rows, "collect_s"))), 2),
        "update_s_per_iteration": round(float(np.mean(column_values(rows, "learn_s"))), 2),
        "first_reached": first,
        "_curve": {"wall_s": wall[window - 1 :], "env_steps": steps[window - 1 :], "smooth": smooth},
    }


def _finite_or_none(value: float) -> float | None:
    """``value`` to 4 significant digits, or None (JSON null) where it is NaN."""
    return float(f"{value:.4g}") if np.isfinite(value) else None


def write_csv(path: Path, runs: list[Path], columns: list[str], after_iteration: int = 0) -> None:
    """One CSV of every run's iterations after ``after_iteration``: ``arm`` (the run directory's
    name), ``iteration``, ``env_steps``, ``wall_s`` (s) and ``columns``; a column a run lacks is empty."""
    fields = ["arm", "iteration", "env_steps", "wall_s", *[c for c in columns if c not in ("iteration", "env_steps", "wall_s")]]
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=fields)
        writer.writeheader()
        for run in runs:
            for row in read_rows(run, after_iteration):
                writer.writerow({**{field: row.get(field, "") for field in fields}, "arm": Path(run).name})


def main() -> None:
    """Parse options, summarise every run, print JSON (and plot)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--thresholds", type=float, nargs="+", default=[10, 12, 14, 15, 16, 17, 18, 20])
    parser.add_argument("--plot", type=Path, default=None)
    parser.add_argument("--column", default="mean_return", help="progress.csv column to compare")
    parser.add_argument("--after-iteration", type=int, default=0, help="ignore iterations up to this one")
    parser.add_argument("--x", choices=("wall_s", "env_steps"), default="wall_s", help="plot axis")
    parser.add_argument("--csv", type=Path, default=None, help="also write the runs' iterations (after --after-iteration) to this CSV")
    parser.add_argument("--csv-columns", nargs="+", default=None, help="progress.csv columns for --csv (default: --column)")
    args = parser.parse_args()
    summaries = {str(run): summarise(run, args.thresholds, column=args.column, after_iteration=args.after_iteration) for run in args.runs}
    if args.plot is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 4))
        for name, summary in summaries.items():
            curve = summary["_curve"]
            x = curve["wall_s"] / 60 if args.x == "wall_s" else curve["env_steps"] / 1e6
            ax.plot(x, curve["smooth"], label=Path(name).name)
        xlabel = "wall time [min]" if args.x == "wall_s" else "env steps [M]"
        ax.set(xlabel=xlabel, ylabel=f"{args.column} (10-iteration average)")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.plot, dpi=110)
    if args.csv is not None:
        write_csv(args.csv, args.runs, args.csv_columns or [args.column], args.after_iteration)
    for summary in summaries.values():
        del summary["_curve"]
    print(json.dumps(summaries))


if __name__ == "__main__":
    main()
