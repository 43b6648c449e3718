"""Does a perceptive policy use its heights? The same episodes with the height samples ablated.

* ``real``: the policy's own observations.
* ``median``: each foot's 318 samples replaced by their median: the height of the ground under
  the foot relative to the pelvis stays, the shape of the terrain around it goes.
* ``flat``: every sample set to ``FLAT_HEIGHT_M`` (flat ground under a pelvis at standing height).

A policy that ignores its heights scores the same in all three; the gap between ``real`` and
``median`` is what the terrain shape is worth to it. A student is ablated on its noisy heights.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from tensordict import TensorDict

from perceptive_biped.env.config import DomainRandomizationConfig
from perceptive_biped.evaluation import experiments
from perceptive_biped.evaluation.episodes import run_episodes
from perceptive_biped.evaluation.policies import EvalPolicy
from perceptive_biped.evaluation.terrain_sweep import success_by_factor
from perceptive_biped.policies.models import HEIGHT_GROUPS, HEIGHT_OFFSET_M
from perceptive_biped.terrain.benchmark import stair_descent_terrain, step_terrain, trench_terrain

ABLATIONS = ("real", "median", "flat")
FLAT_HEIGHT_M = -HEIGHT_OFFSET_M
"""Height sample on flat ground below a pelvis at its standing height [m]."""
OBSTACLES = {"step": step_terrain, "stair_descent": stair_descent_terrain, "trench": trench_terrain}
DEFAULT_CONDITIONS = (("step", 0.15), ("step", 0.20), ("stair_descent", 0.12), ("trench", 0.30))


def check_ablation(mode: str) -> None:
    """Raise a clear ValueError unless ``mode`` is one of ``ABLATIONS``."""
    if mode not in ABLATIONS:
        raise ValueError(f"unknown height ablation {mode!r}; allowed: {ABLATIONS}")


def ablate_heights(heights: torch.Tensor, mode: str) -> torch.Tensor:
    """Heights (N, 2·points) [m] with the ablation ``mode`` applied (module docstring)."""
    check_ablation(mode)
    if mode == "real":
        return heights
    if mode == "flat":
        return torch.full_like(heights, FLAT_HEIGHT_M)
    feet = heights.reshape(heights.shape[0], 2, -1)  # median
    return feet.median(-1, keepdim=True).values.expand_as(feet).reshape(heights.shape)


class HeightAblatedPolicy(EvalPolicy):
    """An :class:`EvalPolicy` whose height group is ablated before it acts."""

    def __init__(self, policy: EvalPolicy, mode: str):
        groups = [g for g in policy.groups if g in HEIGHT_GROUPS]
        check_ablation(mode)
        if not groups and mode != "real":
            raise ValueError(f"policy {policy.name!r} ({policy.kind}) sees no heights; only the 'real' mode applies to it")
        super().__init__(f"{policy.name}:{mode}", policy.kind, policy.groups, policy.model)
        self.mode, self.height_group = mode, (groups[0] if groups else None)

    def act(self, obs: TensorDict) -> torch.Tensor:
        """Actions (N, 10) for the observations with ablated heights."""
        if self.mode == "real":
            return super().act(obs)
        ablated = {key: obs[key] for key in obs.keys()}
        ablated[self.height_group] = ablate_heights(obs[self.height_group], self.mode)
        return super().act(TensorDict(ablated, batch_size=obs.batch_size))


def heading_change_summary(heading_change_rad: np.ndarray) -> dict[str, float]:
    """Median of |yaw change| over the episodes and the mean signed change [deg] (positive: a
    left turn): commands live in the heading frame, so a policy may turn off its start heading."""
    degrees = np.degrees(np.asarray(heading_change_rad, dtype=float))
    return {"median_abs_heading_change_deg": float(np.median(np.abs(degrees))), "mean_heading_change_deg": float(degrees.mean())}


def height_ablation(
    policy: EvalPolicy,
    conditions: tuple[tuple[str, float], ...] = DEFAULT_CONDITIONS,
    modes: tuple[str, ...] = ABLATIONS,
    episodes: int = 50,
    seed: int = 0,
    threads: int = 1,
    sim_hz: float = 2000.0,
    pelvis_mass_scale: tuple[float, float] | None = None,
) -> dict:
    """Pass and success rates per (obstacle, size [m]) and ablation mode, as the paper's benchmarks
    run them (randomised episodes, at ``sim_hz`` [Hz] physics: the paper's 2 kHz unless a
    sensitivity check asks otherwise); returns a JSON-able dict. Each row's ``pass_by_factor`` is
    the pass rate in each tercile of every randomisation factor (:func:`success_by_factor`).
    ``pelvis_mass_scale`` draws the pelvis mass factor from that range instead, every other draw
    unchanged (:class:`~perceptive_biped.env.config.DomainRandomizationConfig`): runs with the
    same seed and different ranges are the same episodes but for the pelvis mass."""
    for name, _ in conditions:
        if name not in OBSTACLES:
            raise ValueError(f"unknown obstacle {name!r}; allowed: {tuple(OBSTACLES)}")
    if episodes < 2:
        raise ValueError(f"episodes must be >= 2 (standard errors need two), got {episodes}")
    ablated = [HeightAblatedPolicy(policy, mode) for mode in modes]
    ranges = None if pelvis_mass_scale is None else DomainRandomizationConfig(pelvis_mass_scale=tuple(pelvis_mass_scale))
    start = time.perf_counter()
    env = experiments._env_for(policy, episodes, seed, sim=experiments.SimChoice("mujoco", "cpu", threads, sim_hz, randomization=ranges))
    field = env.config.model.height_field
    rows = []
    for variant in ablated:
        for name, size in conditions:
            obstacle = OBSTACLES[name](size, field)
            results = run_episodes(variant, env, obstacle.heights, obstacle.far_edge_x_m)
            row = {"ablation": variant.mode, "obstacle": name, "size_m": size, **results.summary(), **heading_change_summary(results.heading_change_rad)}
            # which robots fail to pass: light pelvises turn on descents (docs/measurements/heading_drift/)
            row["pass_by_factor"] = success_by_factor(results.passed, results.randomization_factors, bins=min(3, episodes), rate_key="pass_rate")
            rows.append(row)
    return {
        "policy": policy.name,
        "kind": policy.kind,
        "pd_target_margin_rad": policy.pd_target_margin_rad,
        "episodes": episodes,
        "seed": seed,
        "sim_hz": sim_hz,
        "pelvis_mass_scale": None if pelvis_mass_scale is None else list(pelvis_mass_scale),
        "wall_s": round(time.perf_counter() - start, 1),
        "results": rows,
    }


def as_table(result: dict) -> str:
    """Pass rates [%] as a text table: one row per condition, one column per ablation."""
    modes = list(dict.fromkeys(row["ablation"] for row in result["results"]))
    conditions = list(dict.fromkeys((row["obstacle"], row["size_m"]) for row in result["results"]))
    rate = {(row["ablation"], row["obstacle"], row["size_m"]): row["pass_rate"] for row in result["results"]}
    lines = [" | ".join(["condition".ljust(20), *[m.rjust(7) for m in modes]])]
    for name, size in conditions:
        lines.append(" | ".join([f"{name} {size:.2f} m".ljust(20), *[f"{100 * rate[(m, name, size)]:6.1f}%" for m in modes]]))
    return "\n".join(lines)
