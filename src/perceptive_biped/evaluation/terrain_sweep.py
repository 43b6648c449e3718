"""How success on a training terrain falls with its difficulty, and how the episodes end.

The terrain experiment evaluates every training terrain at full difficulty (c = 1) only. This
sweep runs one terrain at several curriculum difficulties c ∈ (0, 1] on the same seeded layouts
(episode i uses ``default_rng([seed, i])`` at every c, so the rows differ only in scale) and
classifies each fall by the pelvis's attitude at the step it ended:

* ``tipped``: |roll| or |pitch| above ``tilt_rad``: the robot is falling over;
* ``upright``: the pelvis came within ``min_pelvis_height_m`` (0.4 m) of the terrain *under it*
  while level, i.e. it sank or crouched, or it passed over ground higher than the feet stand on.
  ``rise_under_pelvis_m`` is that ground's height above the lower foot sole.

Squares tiles are U(0, 0.4)·c m high, as the paper states; the reference code draws U(0.1, 0.4)
(``shared/spec/reference_code_facts.md`` §5), the same relief as U(0, 0.3): our c = 0.75.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from perceptive_biped.env.config import DomainRandomizationConfig
from perceptive_biped.env.cassie_env import RANDOMIZATION_FACTOR_NAMES
from perceptive_biped.evaluation import experiments
from perceptive_biped.evaluation.episodes import run_episodes
from perceptive_biped.evaluation.policies import EvalPolicy
from perceptive_biped.robot import MOTOR_NAMES
from perceptive_biped.robot.cassie import HeightFieldConfig
from perceptive_biped.sensing.noise import NOISE_MODES
from perceptive_biped.terrain.generators import TERRAIN_TYPES, generate_terrain

RANDOMIZED_FACTORS = ("damping", "mass", "friction")
"""Factors of the domain randomisation that ``terrain_sweep(only=...)`` can draw alone."""

HEIGHT_NOISE_MODES = (*NOISE_MODES, "clean")
"""What a student's noisy heights are in a sweep: a forced mode of the noise model (evaluation's
``nominal``, as ``evaluate``), or ``clean``, the exact samples the teacher reads."""

DEFAULT_TILT_RAD = 0.5
"""Attitude [rad] (about 29°) beyond which a fall counts as ``tipped``."""


def failure_modes(trace: dict[str, np.ndarray], fell: np.ndarray | None = None, tilt_rad: float = DEFAULT_TILT_RAD) -> dict:
    """Classify the falls of a ``run_episodes(record=True)`` trace (module docstring).

    ``fell`` (N,) marks the episodes that fell (``~results.success``); without it every episode
    that ended before the last step counts, which would include an early time-out (a pelvis off
    the field). Returns the counts ``fell``, ``tipped`` and ``upright``, the fall step of each
    fall (``fall_steps``), and the median ``rise_under_pelvis_m`` [m] of the upright falls (None
    when there are none).
    """
    if not (np.isfinite(tilt_rad) and tilt_rad > 0):
        raise ValueError(f"tilt_rad must be a positive angle [rad], got {tilt_rad!r}")
    alive = np.asarray(trace["alive"], dtype=bool)
    steps, episodes = alive.shape
    # alive[t] is recorded before step t's termination is applied: an episode's last step is its
    # last True entry, and one that ended early has False after it
    fell = ~alive[-1] if fell is None else np.asarray(fell, dtype=bool)
    if fell.shape != (episodes,):
        raise ValueError(f"fell must have one entry per episode ({episodes}), got shape {fell.shape}")
    last = steps - 1 - np.argmax(alive[::-1], axis=0)
    index = np.nonzero(fell)[0]
    at = last[index]
    roll = np.asarray(trace["pelvis_roll_rad"])[at, index]
    pitch = np.asarray(trace["pelvis_pitch_rad"])[at, index]
    tipped = (np.abs(roll) > tilt_rad) | (np.abs(pitch) > tilt_rad)
    rise = np.asarray(trace["pelvis_above_feet_m"])[at, index] - np.asarray(trace["pelvis_height_m"])[at, index]
    upright_rise = rise[~tipped]
    return {
        "fell": int(fell.sum()),
        "tipped": int(tipped.sum()),
        "upright": int((~tipped).sum()),
        "fall_steps": at.tolist(),
        "rise_under_pelvis_m": float(np.median(upright_rise)) if len(upright_rise) else None,
    }


def success_by_factor(success: np.ndarray, factors: np.ndarray, bins: int = 3, rate_key: str = "success_rate") -> dict[str, list[dict]]:
    """Success rate within ``bins`` equal-count groups of episodes sorted by each randomisation
    factor (``factors`` (N, 4), columns ``RANDOMIZATION_FACTOR_NAMES``), for the factors that vary.
    Each group: its lowest and highest factor, episode count and the rate of ``success`` (any
    per-episode outcome, e.g. pass) under ``rate_key``. A factor that was not randomised (all
    equal) is left out."""
    success = np.asarray(success, dtype=bool)
    factors = np.asarray(factors, dtype=float)
    if factors.shape != (len(success), len(RANDOMIZATION_FACTOR_NAMES)):
        raise ValueError(f"factors must be ({len(success)}, {len(RANDOMIZATION_FACTOR_NAMES)}), got {factors.shape}")
    if not 1 <= bins <= len(success):
        raise ValueError(f"bins must lie in [1, {len(success)}] (the episode count), got {bins}")
    out = {}
    for column, name in enumerate(RANDOMIZATION_FACTOR_NAMES):
        values = factors[:, column]
        if np.ptp(values) == 0:
            continue
        groups = np.array_split(np.argsort(values, kind="stable"), bins)
        out[name] = [
            {"low": float(values[g].min()), "high": float(values[g].max()), "episodes": int(len(g)), rate_key: float(success[g].mean())}
            for g in groups
        ]
    return out


def seeded_layouts(terrain: str, field: HeightFieldConfig, difficulty: float, episodes: int, seed: int) -> np.ndarray:
    """(episodes, rows, cols) height fields [m] of ``terrain`` at curriculum ``difficulty``;
    episode i draws from ``default_rng([seed, i])``, so every difficulty scales the same layouts."""
    return np.stack([generate_terrain(terrain, np.random.default_rng([seed, i]), field, float(difficulty)) for i in range(episodes)])


def terrain_sweep(
    policy: EvalPolicy,
    terrain: str,
    difficulties: tuple[float, ...],
    episodes: int = 100,
    seed: int = 0,
    threads: int = 1,
    tilt_rad: float = DEFAULT_TILT_RAD,
    dynamics: str = "randomized",
    only: str | None = None,
    pelvis_mass_scale: tuple[float, float] | None = None,
    height_noise: str = "nominal",
) -> dict:
    """Run ``episodes`` forward-1 m/s episodes of ``policy`` on ``terrain`` at each curriculum
    difficulty (2 kHz physics, ``threads`` MuJoCo threads). ``dynamics`` is one of
    :data:`~perceptive_biped.evaluation.experiments.DYNAMICS`, as for ``evaluate``: ``randomized``
    draws each episode's masses, damping and friction from the training ranges with ``seed``,
    ``nominal`` runs the unrandomised robot (the reference code's benchmark) and ``reference``
    draws friction per geom (the reference code's training draws).
    ``only`` (one of ``RANDOMIZED_FACTORS``) draws that factor from its training range and keeps
    the other two nominal, to see which one costs the success. ``pelvis_mass_scale`` draws the
    pelvis mass factor from that range, every other draw unchanged
    (:class:`~perceptive_biped.env.config.DomainRandomizationConfig`). ``height_noise``
    (:data:`HEIGHT_NOISE_MODES`) is what a student's noisy heights are; other policies ignore it. Returns ``{"rows": [...], ...}``:
    per difficulty the success rate and its standard error, the mean forward speed [m/s] and the
    :func:`failure_modes` counts, :func:`success_by_factor` (terciles of each randomised factor)
    and per motor the mean fraction of steps at which the clip to the target range
    (``EvalPolicy.pd_target_margin_rad`` beyond the joint range) decided its PD target."""
    if terrain not in TERRAIN_TYPES:
        raise ValueError(f"unknown terrain {terrain!r}; allowed: {TERRAIN_TYPES}")
    if not difficulties or any(not (np.isfinite(c) and 0.0 < c <= 1.0) for c in difficulties):
        raise ValueError(f"difficulties must be a non-empty list in (0, 1], got {difficulties!r}")
    if episodes < 2:
        raise ValueError(f"episodes must be >= 2 (standard errors need two), got {episodes}")
    if height_noise not in HEIGHT_NOISE_MODES:
        raise ValueError(f"unknown height_noise {height_noise!r}; allowed: {HEIGHT_NOISE_MODES}")
    randomize, ranges = experiments.randomization_for(dynamics)
    if only is not None and (only not in RANDOMIZED_FACTORS or not randomize):
        raise ValueError(f"only must be one of {RANDOMIZED_FACTORS} with randomised dynamics, got {only!r} (dynamics={dynamics!r})")
    if pelvis_mass_scale is not None and not randomize:
        raise ValueError(f"pelvis_mass_scale needs randomised dynamics, got {pelvis_mass_scale!r} with dynamics={dynamics!r}")
    ranges = ranges or DomainRandomizationConfig()
    if pelvis_mass_scale is not None:
        ranges = dataclasses.replace(ranges, pelvis_mass_scale=tuple(pelvis_mass_scale))
    if only is not None:
        nominal = {f"{factor}_scale": (1.0, 1.0) for factor in RANDOMIZED_FACTORS if factor != only}
        ranges = dataclasses.replace(ranges, **nominal)
    sim = experiments.SimChoice(threads=threads, randomize=randomize, randomization=ranges)
    # a factor drawn alone says so; under the reference code's draws it keeps that name too
    label = dynamics if only is None else f"{only} only" + ("" if dynamics == "randomized" else f", {dynamics}")
    start = time.perf_counter()
    rows = []
    for difficulty in difficulties:
        # a fresh env per row: every row draws the same randomisation and recurrent start
        env = experiments._env_for(policy, episodes, seed, mode=height_noise, sim=sim)
        field = env.config.model.height_field
        results = run_episodes(policy, env, seeded_layouts(terrain, field, difficulty, episodes, seed), record=True)
        summary = results.summary()
        modes = failure_modes(results.trace, ~results.success, tilt_rad)
        rows.append(
            {
                "difficulty": float(difficulty),
                "success_rate": summary["success_rate"],
                "success_sem": summary["success_sem"],
                "mean_speed": summary["mean_speed"],
                **{key: modes[key] for key in ("fell", "tipped", "upright", "rise_under_pelvis_m")},
                "median_fall_step": float(np.median(modes["fall_steps"])) if modes["fall_steps"] else None,
                "success_by_factor": success_by_factor(results.success, results.randomization_factors, bins=min(3, episodes)),
                # mean over episodes of the fraction of steps at which each motor's PD target was clipped
                "clipped_target_fraction": dict(zip(MOTOR_NAMES, results.clipped_target_fraction.mean(0).round(4).tolist())),
            }
        )
    return {
        "policy": policy.name,
        "terrain": terrain,
        "episodes": episodes,
        "seed": seed,
        "tilt_rad": tilt_rad,
        "pd_target_margin_rad": policy.pd_target_margin_rad,
        "dynamics": label,
        "friction_draw": ranges.friction_draw if randomize else None,
        "pelvis_mass_scale": None if pelvis_mass_scale is None else list(pelvis_mass_scale),
        "height_noise": height_noise if "noisy_heights" in policy.groups else None,
        "wall_s": round(time.perf_counter() - start, 1),
        "rows": rows,
    }


def as_table(result: dict) -> str:
    """The sweep as a fixed-width text table (success %, speed m/s, fall counts)."""
    lines = [f"{result['policy']} on {result['terrain']}, {result['episodes']} episodes per difficulty, {result['dynamics']} dynamics", "   c  success      speed  tipped upright  rise_m"]
    for row in result["rows"]:
        rise = "-" if row["rise_under_pelvis_m"] is None else f"{row['rise_under_pelvis_m']:.2f}"
        lines.append(
            f"{row['difficulty']:4.2f}  {100 * row['success_rate']:3.0f} ± {100 * row['success_sem']:2.0f} %  {row['mean_speed']:5.2f}  {row['tipped']:6d} {row['upright']:7d}  {rise:>6}"
        )
        if "clipped_target_fraction" in row:
            clipped = row["clipped_target_fraction"]
            lines.append(f"      knee targets clipped: left {100 * clipped['left-knee']:.0f} %, right {100 * clipped['right-knee']:.0f} % of the steps")
        for name, groups in row.get("success_by_factor", {}).items():
            terciles = ", ".join(f"{g['low']:.2f}–{g['high']:.2f}: {100 * g['success_rate']:.0f} %" for g in groups)
            lines.append(f"      {name}: {terciles}")
    return "\n".join(lines)
