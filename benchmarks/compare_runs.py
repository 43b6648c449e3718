"""Compare training runs by wall-clock time to given returns (e.g. the two critics).

Reads each run's ``progress.csv``, smooths the mean return over 10 iterations and reports when
each threshold is first reached (wall seconds and env steps), plus per-iteration collect/update
times; optionally plots return against wall time. Prints one JSON object.

    perceptive-biped train teacher --preset flat --run-dir runs/critic_asymmetric --config.critic asymmetric \\
        --config.env.num-threads 1 --config.torch-threads 1 --max-minutes 25 &
    perceptive-biped train teacher --preset flat --run-dir runs/critic_recurrent --config.critic recurrent \\
        --config.env.num-threads 1 --config.torch-threads 1 --max-minutes 25 &
    wait; python benchmarks/compare_runs.py runs/critic_asymmetric runs/critic_recurrent --plot critic_choice.png
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np


def summarise(run_dir: Path, thresholds: list[float], window: int = 10) -> dict:
    """Time to each return threshold and the run's totals."""
    with open(Path(run_dir) / "progress.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    returns = np.nan_to_num(np.array([float(r["mean_return"]) for r in rows]))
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
        "final_return_smoothed": round(float(smooth[-1]), 2),
        "collect_s_per_iteration": round(float(np.mean([float(r["collect_s"]) for r in rows])), 2),
        "update_s_per_iteration": round(float(np.mean([float(r["learn_s"]) for r in rows])), 2),
        "first_reached": first,
        "_curve": (wall[window - 1 :], smooth),
    }


def main() -> None:
    """Parse options, summarise every run, print JSON (and plot)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--thresholds", type=float, nargs="+", default=[10, 12, 14, 15, 16, 17, 18, 20])
    parser.add_argument("--plot", type=Path, default=None)
    args = parser.parse_args()
    summaries = {str(run): summarise(run, args.thresholds) for run in args.runs}
    if args.plot is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 4))
        for name, summary in summaries.items():
            wall, smooth = summary["_curve"]
            ax.plot(wall / 60, smooth, label=Path(name).name)
        ax.set(xlabel="wall time [min]", ylabel="mean return (10-iteration average)")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.plot, dpi=110)
    for summary in summaries.values():
        del summary["_curve"]
    print(json.dumps(summaries))


if __name__ == "__main__":
    main()
