"""Collate ``height_ablation.py`` outputs into one CSV row per checkpoint, with the sum of its pass rates.

    python benchmarks/collate_checks.py docs/measurements/release_candidates/checks/teacher_*.json \\
        --out docs/measurements/release_candidates/teacher_checks.csv

Each input is the JSON that ``benchmarks/height_ablation.py --mode real`` prints for one
checkpoint. A row holds, per obstacle condition (``stair_descent_16cm``, ``step_30cm``, ...), the
pass and success rates (fractions of episodes), and ``pass_sum``, the sum of the pass rates: the
rule that picked the release candidates. Rows keep the input order; all inputs must share the same
conditions, otherwise their sums would not be comparable. Writes the CSV to ``--out`` (or stdout)
and prints the checkpoint with the highest ``pass_sum`` on stderr.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path


def condition_name(result: dict) -> str:
    """``{"obstacle": "step", "size_m": 0.3}`` → ``step_30cm`` (size rounded to whole cm)."""
    return f"{result['obstacle']}_{round(result['size_m'] * 100)}cm"


def check_row(check: dict) -> dict:
    """One CSV row (checkpoint, ``<condition>_pass``, ``<condition>_success``..., ``pass_sum``) of a check JSON."""
    real = [r for r in check["results"] if r.get("ablation", "real") == "real"]
    if not real:
        raise ValueError(f"check of {check.get('policy')!r} has no 'real' ablation rows; run height_ablation.py with --mode real")
    row: dict = {"checkpoint": check["policy"]}
    for result in real:
        name = condition_name(result)
        row[f"{name}_pass"] = result["pass_rate"]
        row[f"{name}_success"] = result["success_rate"]
    row["pass_sum"] = round(sum(r["pass_rate"] for r in real), 6)
    return row


def collate(checks: list[dict]) -> list[dict]:
    """Rows of ``checks`` in order; raises ValueError when their conditions differ."""
    rows = [check_row(c) for c in checks]
    columns = [list(r) for r in rows]
    for row, cols in zip(rows, columns):
        if cols != columns[0]:
            raise ValueError(f"check of {row['checkpoint']!r} has columns {cols[1:-1]}, the first has {columns[0][1:-1]}")
    return rows


def main() -> None:
    """Parse the arguments, collate the checks and write the CSV."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("checks", nargs="+", type=Path, help="height_ablation.py JSON outputs")
    parser.add_argument("--out", type=Path, help="CSV path (default: stdout)")
    args = parser.parse_args()
    rows = collate([json.loads(p.read_text()) for p in args.checks])
    handle = open(args.out, "w", newline="") if args.out else sys.stdout
    try:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    finally:
        if args.out:
            handle.close()
    best = max(rows, key=lambda r: r["pass_sum"])
    print(f"highest pass_sum: {best['checkpoint']} ({best['pass_sum']:.2f})", file=sys.stderr)


if __name__ == "__main__":
    main()
