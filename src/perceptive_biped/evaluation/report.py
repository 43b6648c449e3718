"""``report.md``: our figures and tables next to the paper's reported results."""

from __future__ import annotations

from pathlib import Path

from perceptive_biped.evaluation.experiments import dynamics_of

PAPER_RESULTS = {
    "terrain": "Near-perfect success on every terrain but stairs for the exteroceptive policy; the baseline is near 100 % on hills and flat and worse on quantized hills, edges and squares, and worst on stairs. The exteroceptive policy is faster everywhere but on stairs.",
    "step": "The exteroceptive policy reliably steps up to 30 cm; the baseline starts to fail at 20 cm.",
    "trench": "The proprioceptive baseline outperformed the exteroceptive policy, which stepped into the trench (it never saw gaps in training).",
    "stair_descent": "The exteroceptive policy descends 10-step stairs (35 cm run) up to 16 cm rises at near 100 %; the baseline starts failing at 12 cm.",
    "command": "Both policies follow x commands accurately with a delay; y speed stays below the command; yaw rate is followed accurately.",
    "denoise": "The student's reconstruction follows the clean heights through noise (qualitative figure).",
}


PAPER_TARGETS = (
    ("terrain experiment, lowest success but stairs", "≥ 0.95"),
    ("stairs success", "below the others"),
    ("30 cm step success", "≥ 0.90 (baseline fails from 20 cm)"),
    ("16 cm stair descent success", "≥ 0.95 (baseline fails from 12 cm)"),
)
"""The paper's headline figures (success as the paper defines it) for its exteroceptive policy."""


def _policies(results: dict[str, dict]) -> list[str]:
    """Policy names in ``results``, in the order they first appear."""
    return list(dict.fromkeys(row["policy"] for result in results.values() for row in result.get("results", [])))


def _rows_by(result: dict | None, policy: str) -> dict:
    return {row["condition"]: row for row in (result or {}).get("results", []) if row["policy"] == policy}


def _largest(rows: dict, threshold: float) -> str:
    """Largest obstacle size [m] up to which every smaller size has success ≥ threshold."""
    largest = None
    for size in sorted(rows):
        if rows[size]["success_rate"] < threshold:
            break
        largest = size
    return "none" if largest is None else f"{largest:.2f} m"


def _success_cell(rows: dict, condition) -> str:
    """Success (and pass, where there is one) of ``condition``, or a dash when it was not run."""
    row = rows.get(condition)
    if row is None:
        return "–"
    return f"{row['success_rate']:.2f}" + (f" (pass {row['pass_rate']:.2f})" if row.get("pass_rate") is not None else "")


def headline_table(results: dict[str, dict]) -> list[str]:
    """Markdown table of the paper's headline figures next to every evaluated policy's values."""
    policies = _policies(results)
    if not policies:
        return []
    cells: dict[str, list[str]] = {}
    for policy in policies:
        terrain, step, stair = (_rows_by(results.get(name), policy) for name in ("terrain", "step", "stair_descent"))
        others = [row for name, row in terrain.items() if name != "stairs"]
        lowest = min(others, key=lambda row: row["success_rate"]) if others else None
        cells[policy] = [
            "–" if lowest is None else f"{lowest['success_rate']:.2f} ({lowest['condition']})",
            _success_cell(terrain, "stairs"),
            _success_cell(step, 0.3),
            _success_cell(stair, 0.16),
            _largest(step, 0.9) if step else "–",
            _largest(stair, 0.95) if stair else "–",
        ]
    labels = [label for label, _ in PAPER_TARGETS] + ["largest step with every smaller one ≥ 0.90", "largest stair rise with every smaller one ≥ 0.95"]
    targets = [target for _, target in PAPER_TARGETS] + ["0.30 m", "0.16 m"]
    lines = ["## Headline figures against the paper", ""]
    lines.append("| figure | paper | " + " | ".join(policies) + " |")
    lines.append("|---|---|" + "---|" * len(policies))
    for i, label in enumerate(labels):
        lines.append(f"| {label} | {targets[i]} | " + " | ".join(cells[p][i] for p in policies) + " |")
    return lines + [""]


def _condition_label(condition) -> str:
    """``hills`` stays ``hills``; an obstacle size in metres becomes ``15 cm``."""
    return f"{100 * condition:.0f} cm" if isinstance(condition, float) else str(condition)


def success_matrix(results: dict[str, dict]) -> list[str]:
    """Markdown table with one row per experiment condition and one column per policy: success in
    percent, with pass in parentheses where the condition has an obstacle to pass (command and
    denoise have no success rows and are left out)."""
    policies = _policies(results)
    rows = []
    for name, result in results.items():
        if name in ("command", "denoise"):
            continue
        by_policy = {policy: _rows_by(result, policy) for policy in policies}
        for condition in dict.fromkeys(row["condition"] for row in result.get("results", [])):
            cells = []
            for policy in policies:
                row = by_policy[policy].get(condition)
                if row is None:
                    cells.append("–")
                    continue
                passed = f" ({100 * row['pass_rate']:.0f})" if row.get("pass_rate") is not None else ""
                cells.append(f"{100 * row['success_rate']:.0f}{passed}")
            rows.append(f"| {name} | {_condition_label(condition)} | " + " | ".join(cells) + " |")
    if not rows:
        return []
    header = ["## Success % (pass %) by condition", "", "| experiment | condition | " + " | ".join(policies) + " |", "|---|---|" + "---|" * len(policies)]
    return header + rows + [""]


COMPARED_EXPERIMENTS = ("terrain", "step", "stair_descent", "trench")
"""Experiments in which issue 7 asks the student to be at least as good as the blind baseline."""


def comparison_pairs(results: dict[str, dict]) -> list[tuple[str, str]]:
    """(student, baseline) policy-name pairs present in ``results``: ``student`` with ``baseline``,
    and a tagged ``student <tag>`` with ``baseline <tag>``."""
    policies = _policies(results)
    pairs = [(p, "baseline" + p.removeprefix("student")) for p in policies if p.startswith("student")]
    return [(student, baseline) for student, baseline in pairs if baseline in policies]


def comparison_table(results: dict[str, dict], policy: str, against: str) -> list[str]:
    """Markdown section comparing the success of ``policy`` with ``against`` in every condition of
    the terrain, step, stair-descent and trench experiments.

    Each row gives both success rates, their difference and that difference in standard errors,
    z = (a − b) / √(SEₐ² + SE_b²) (blank when both SEs are 0); a summary line per experiment counts
    the conditions where ``policy`` is ahead, level and behind, and names those where it is behind
    by more than 2 SE.
    """
    lines = [f"## {policy} against {against}", ""]
    table = ["| experiment | condition | " + f"{policy} | {against} | difference | z |", "|---|---|---|---|---|---|"]
    summary = []
    for name in COMPARED_EXPERIMENTS:
        mine, theirs = _rows_by(results.get(name), policy), _rows_by(results.get(name), against)
        shared = [c for c in mine if c in theirs]
        if not shared:
            continue
        ahead = level = 0
        clearly_behind = []
        for condition in shared:
            a, b = mine[condition], theirs[condition]
            difference = a["success_rate"] - b["success_rate"]
            spread = (a["success_sem"] ** 2 + b["success_sem"] ** 2) ** 0.5
            z = difference / spread if spread > 0 else None
            ahead, level = ahead + (difference > 0), level + (difference == 0)
            if z is not None and z < -2:
                clearly_behind.append(_condition_label(condition))
            table.append(
                f"| {name} | {_condition_label(condition)} | {a['success_rate']:.2f} | {b['success_rate']:.2f} | {difference:+.2f} | " + ("" if z is None else f"{z:+.1f}") + " |"
            )
        behind = f"; behind by more than 2 SE on {', '.join(clearly_behind)}" if clearly_behind else ""
        behind_count = len(shared) - ahead - level
        summary.append(f"* {name}: {policy} ahead of {against} in {ahead}, level in {level}, behind in {behind_count} of {len(shared)} conditions{behind}.")
    if not summary:
        return []
    return lines + summary + [""] + table + [""]


def _fmt(value, sem=None) -> str:
    if value is None:
        return "–"
    text = f"{value:.2f}"
    return f"{text} ± {sem:.2f}" if sem is not None else text


def write_report(results: dict[str, dict], out_dir: Path) -> Path:
    """Assemble ``out_dir/report.md`` from experiment results (as written by ``write_outputs``)."""
    lines = ["# Evaluation report", ""]
    dynamics = sorted({dynamics_of(result) for result in results.values()})
    if dynamics == ["nominal"]:
        protocol = "on the nominal robot (no domain randomisation, the reference code's benchmark protocol: a deterministic teacher or baseline has nothing but floating-point rounding to vary its episodes on one obstacle, only a student's height noise differs)"
    elif dynamics == ["randomized"]:
        protocol = "each with its own domain randomisation"
    elif dynamics == ["reference"]:
        protocol = "each with its own domain randomisation, friction drawn per geom as the reference code trained (a foot–terrain contact gets the larger of two draws)"
    else:
        protocol = "with the dynamics given per experiment below"
    lines.append(f"Success = no fall in the 300-step episode (the paper's metric); pass = success and the pelvis ended beyond the obstacle's far edge. Values are means ± standard errors over exactly N episodes per condition, {protocol}; students see nominal noise.")
    lines.append("")
    lines += headline_table(results)
    lines += success_matrix(results)
    for policy, against in comparison_pairs(results):
        lines += comparison_table(results, policy, against)
    for name, result in results.items():
        lines += [f"## {name}", "", f"*Paper:* {PAPER_RESULTS.get(name, '')}", ""]
        lines.append(f"Episodes per condition: {result['episodes']}; {dynamics_of(result)} dynamics; wall time {result['wall_s']} s.")
        lines.append("")
        for figure in (f"{name}.png",):
            if (Path(out_dir) / figure).exists():
                lines += [f"![{name}]({figure})", ""]
        rows = result["results"]
        if rows and name != "command":
            lines.append("| policy | condition | success | pass | speed [m/s] | mean abs torque [N·m] |")
            lines.append("|---|---|---|---|---|---|")
            for r in rows:
                lines.append(
                    f"| {r['policy']} | {r['condition']} | {_fmt(r['success_rate'], r['success_sem'])} | {_fmt(r['pass_rate'], r['pass_sem'])} | "
                    f"{_fmt(r['mean_speed'], r['speed_sem'])} | {_fmt(r['mean_abs_torque'], r['torque_sem'])} |"
                )
            lines.append("")
        if name == "denoise" and result.get("denoise"):
            lines.append("| policy | " + " | ".join(f"RMS error, {m} [m]" for m in next(iter(result["denoise"].values()))["error_per_mode_m"]) + " |")
            lines.append("|---|" + "---|" * len(next(iter(result["denoise"].values()))["error_per_mode_m"]))
            for policy, data in result["denoise"].items():
                lines.append(f"| {policy} | " + " | ".join(f"{v:.3f}" for v in data["error_per_mode_m"].values()) + " |")
            lines.append("")
    path = Path(out_dir) / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
