"""Compare training runs by wall-clock time to given returns (e.g. the two critics).

Reads each run's ``progress.csv``, smooths a column (``--column``, default the mean return) over
10 iterations and reports when each threshold is first reached (wall seconds and env steps), its
mean over the last 100 iterations, plus per-iteration collect/update times; optionally plots it
against wall time or env steps (``--x``). ``--after-iteration N`` keeps only the iterations after
N, e.g. the arms of runs forked (``--fork-from``) at iteration N. Prints one JSON object.

    perceptive-biped train teacher --preset flat --run-dir runs/critic_asymmetric --config.critic asymmetric \\
        --config.env.num-threads 1 --config.torch-threads 1 --max-minutes 25 &
    perceptive-biped train teacher --preset flat --run-dir runs/critic_recurrent --config.critic recurrent \\
        --config.env.num-threads 1 --config.torch-threads 1 --max-minutes 25 &
    wait; python benchmarks/compare_runs.py runs/critic_asymmetric runs/critic_recurrent --plot critic_choice.png

    python benchmarks/compare_runs.py runs/ab_control runs/ab_kl02 --after-iteration 2240 \
        --column terrain_difficulty --thresholds 0.6 0.65 --x env_steps --plot kl_ab.png
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np


def summarise(run_dir: Path, thresholds: list[float], window: int = 10, column: str = "mean_return", after_iteration: int = 0) -> dict:
    """Time to each threshold of the smoothed ``column`` and the run's totals, over the iterations
    after ``after_iteration``."""
    with open(Path(run_dir) / "progress.csv", newline="") as handle:
        rows = [r for r in csv.DictReader(handle) if int(r["iteration"]) > after_iteration]
    if len(rows) < window:
        raise SystemExit(f"{run_dir}: {len(rows)} iterations after {after_iteration}, need at least {window}")
    if column not in rows[0]:
        raise SystemExit(f"{run_dir}: no column {column!r} in progress.csv; columns: {sorted(rows[0])}")
    returns = np.nan_to_num(np.array([float(r[column]) for r in rows]))
    wall = np.array([float(r["wall_s"]) for r in rows])
    steps = np.array([float(r["env_steps"]) for r in rows])
    smooth = np.convolve(returns, np.ones(window) / window, mode="valid")
    first = {}
    for threshold in thresholds:
        hit = np.flatnonzero(smooth >= threshold)
        first[str(threshold)] = None if not len(hit) else {"wall_s": round(float(wall[window - 1 + hit[0]]), 1), "env_steps": int(steps[window - 1 + hit[0]])}
    return {
        "iterations": len(rows),
        "env_steps": int(steps[-1]),
        "wall_s": round(float(wall[-1]), 1),
        "column": column,
        "final_smoothed": float(f"{smooth[-1]:.4g}"),
        "mean_last_100": float(f"{returns[-100:].mean():.4g}"),
        "collect_s_per_iteration": round(float(np.mean([float(r["collect_s"]) for r in rows])), 2),
        "update_s_per_iteration": round(float(np.mean([float(r["learn_s"]) for r in rows])), 2),
        "first_reached": first,
        "_curve": {"wall_s": wall[window - 1 :], "env_steps": steps[window - 1 :], "smooth": smooth},
    }


def main() -> None:
    """Parse options, summarise every run, print JSON (and plot)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--thresholds", type=float, nargs="+", default=[10, 12, 14, 15, 16, 17, 18, 20])
    parser.add_argument("--plot", type=Path, default=None)
    parser.add_argument("--column", default="mean_return", help="progress.csv column to compare")
    parser.add_argument("--after-iteration", type=int, default=0, help="ignore iterations up to this one")
    parser.add_argument("--x", choices=("wall_s", "env_steps"), default="wall_s", help="plot axis")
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
    for summary in summaries.values():
        del summary["_curve"]
    print(json.dumps(summaries))


if __name__ == "__main__":
    main()
