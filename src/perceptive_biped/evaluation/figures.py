"""Figures for the experiments (PNG and SVG), following the paper's figure captions."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, out_dir: Path, stem: str) -> list[Path]:
    paths = [out_dir / f"{stem}.png", out_dir / f"{stem}.svg"]
    for path in paths:
        fig.savefig(path, dpi=120, bbox_inches="tight")
    _plt().close(fig)
    return paths


def _legend_outside(ax, entries: int) -> None:
    # right of the last panel: with many policies (a progress report) a legend inside hides data
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8 if entries > 4 else None)


def _by_policy(rows: list[dict]) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for row in rows:
        out.setdefault(row["policy"], []).append(row)
    return out


STAGE_COLOUR_MAPS = ("Blues", "Oranges", "Greens", "Reds", "Purples", "Greys")


def policy_colours(policies: list[str]) -> dict[str, object]:
    """A matplotlib colour per policy name. Names that share their first word are stages of one
    policy (``report --tag``: "student 2.44M", "student 4.65M"); they share a hue, later stages
    darker. Without such stages, the default colour cycle in order."""
    families: dict[str, list[str]] = {}
    for policy in policies:
        families.setdefault(policy.split(" ")[0], []).append(policy)
    if all(len(members) == 1 for members in families.values()):
        return {policy: f"C{k}" for k, policy in enumerate(policies)}
    plt = _plt()
    colours = {}
    for k, members in enumerate(families.values()):
        cmap = plt.get_cmap(STAGE_COLOUR_MAPS[k % len(STAGE_COLOUR_MAPS)])
        for stage, policy in enumerate(members):
            colours[policy] = cmap(0.45 + 0.5 * stage / max(1, len(members) - 1))
    return colours


def plot_experiment(result: dict, out_dir: Path) -> list[Path]:
    """Figures of one experiment's result; returns the written paths."""
    name, rows = result["experiment"], result["results"]
    plt = _plt()
    if name == "denoise":
        return _plot_denoise(result, out_dir) if result.get("denoise") else []
    if not rows:
        return []
    groups = _by_policy(rows)
    colours = policy_colours(list(groups))
    if name == "terrain":
        conditions = list(dict.fromkeys(r["condition"] for r in rows))
        fig, axes = plt.subplots(1, 3, figsize=(15, 4))
        width = 0.8 / len(groups)
        for k, (policy, policy_rows) in enumerate(groups.items()):
            lookup = {r["condition"]: r for r in policy_rows}
            x = np.arange(len(conditions)) + k * width
            for ax, (key, sem, label) in zip(axes, (("success_rate", "success_sem", "success rate"), ("mean_speed", "speed_sem", "forward speed [m/s]"), ("mean_abs_torque", "torque_sem", "mean |torque| [N·m]"))):
                ax.bar(x, [lookup[c][key] for c in conditions], width, yerr=[lookup[c][sem] for c in conditions], label=policy, capsize=2, color=colours[policy])
                ax.set_ylabel(label)
        for ax in axes:
            # anchored at the label's end, so long names (quantized hills) do not run into the next
            ax.set_xticks(np.arange(len(conditions)) + 0.4 - width / 2, [c.replace("_", " ") for c in conditions], rotation=30, ha="right", rotation_mode="anchor")
        _legend_outside(axes[-1], len(groups))
        fig.suptitle("Success rate, speed and torque over the training terrains at full difficulty (error bars: SEM)")
        return _save(fig, out_dir, "terrain")
    if name in ("step", "trench", "stair_descent"):
        label = {"step": "step height [m]", "trench": "trench width [m]", "stair_descent": "stair rise [m]"}[name]
        fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
        for policy, policy_rows in groups.items():
            x = [r["condition"] for r in policy_rows]
            axes[0].errorbar(x, [r["success_rate"] for r in policy_rows], yerr=[r["success_sem"] for r in policy_rows], marker="o", capsize=2, label=policy, color=colours[policy])
            axes[1].errorbar(x, [r["pass_rate"] for r in policy_rows], yerr=[r["pass_sem"] for r in policy_rows], marker="o", capsize=2, label=policy, color=colours[policy])
        axes[0].set(title="success (no fall, the paper's metric)", xlabel=label, ylabel="rate", ylim=(-0.05, 1.05))
        axes[1].set(title="pass (no fall and beyond the far edge)", xlabel=label)
        _legend_outside(axes[-1], len(groups))
        return _save(fig, out_dir, name)
    if name == "command":
        fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
        for policy, policy_rows in groups.items():
            for ax, row in zip(axes, policy_rows):
                t = np.asarray(row["time_s"])
                mean = np.asarray(row["actual_mean"], dtype=float)  # None (no episode alive) → NaN
                std = np.asarray(row["actual_std"], dtype=float)
                ax.plot(t, mean, label=f"{policy} actual", color=colours[policy])
                ax.fill_between(t, mean - std, mean + std, alpha=0.2, color=colours[policy])
        for ax, row in zip(axes, next(iter(groups.values()))):
            ax.plot(row["time_s"], row["commanded"], "k--", label="commanded")
            ax.set_ylabel({"v_x": "v_x [m/s]", "v_y": "v_y [m/s]", "omega_z": "ω_z [rad/s]"}[row["condition"]])
        axes[0].legend(fontsize=8)
        axes[-1].set_xlabel("time [s]")
        fig.suptitle("Commanded and actual velocities over the squares terrain (mean ± std over episodes)")
        return _save(fig, out_dir, "command")
    return []


def _plot_denoise(result: dict, out_dir: Path) -> list[Path]:
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(13, 4), gridspec_kw={"width_ratios": [3, 1]})
    students = list(result["denoise"])
    colours = policy_colours(students)
    width = 0.8 / len(students)
    for k, (policy, data) in enumerate(result["denoise"].items()):
        trace = data["trace_left_foot_forward_point"]
        t = np.arange(len(trace["clean"])) / 40.0
        axes[0].plot(t, trace["noisy"], ".", ms=3, alpha=0.5, color=colours[policy], label=f"{policy} noisy input")
        axes[0].plot(t, trace["reconstruction"], color=colours[policy], label=f"{policy} reconstruction")
        axes[0].plot(t, trace["clean"], "k", lw=1, linestyle=("-", "--", ":", "-.")[k % 4], label=f"{policy} clean")
        modes = list(data["error_per_mode_m"])
        x = np.arange(len(modes)) + (k - (len(students) - 1) / 2) * width
        axes[1].bar(x, [data["error_per_mode_m"][m] for m in modes], width, color=colours[policy], label=policy)
    axes[1].set_xticks(np.arange(len(modes)), modes)
    if len(students) > 1:
        axes[1].legend(fontsize=8)
    axes[0].set(xlabel="time [s]", ylabel="height − pelvis height [m]", title="one left-foot sample during a stair descent (12 cm)")
    axes[0].legend(fontsize=8)
    axes[1].set(ylabel="RMS reconstruction error [m]", title="per noise mode")
    return _save(fig, out_dir, "denoise")
