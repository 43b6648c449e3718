"""How much friction a policy's gait asks of the terrain.

Each foot–terrain contact can only carry a tangential force up to μ times its normal force
(MuJoCo's friction cone, μ the larger slide coefficient of the two geoms). Walking the nominal
robot (μ = 1 at every foot–terrain contact) and reading, once per policy step, each
contact's force from MuJoCo (``mj_contactForce``: normal, then two tangential components in the
contact frame) gives the friction the gait uses: the share of stance contacts whose
|F_tangential| / F_normal exceeds a lower μ is the share that would slide if every coefficient
were scaled down to it, as our per-env friction factor does (training range × 0.5–1.1).

Contact forces are read from a materialised ``MjData`` per env (``mj_forward`` on its state),
one env at a time: this is a diagnostic, not a training path.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np
import torch

from perceptive_biped.env.rewards import friction_excess
from perceptive_biped.evaluation import experiments
from perceptive_biped.evaluation.episodes import run_episodes
from perceptive_biped.evaluation.policies import EvalPolicy
from perceptive_biped.evaluation.terrain_sweep import seeded_layouts
from perceptive_biped.terrain.generators import TERRAIN_TYPES

DEFAULT_FRICTION_LEVELS = (0.5, 0.6, 0.7, 0.8, 0.9)
"""Friction coefficients μ against which :func:`friction_demand` counts the stance contacts that
ask for more."""


def foot_contact_forces(env, env_id: int) -> dict[str, np.ndarray]:
    """Every foot–terrain contact of one env now: ``foot`` (0 left, 1 right), ``normal_n`` and
    ``tangential_n`` (the normal force and the magnitude of the friction force [N], from
    ``mj_contactForce`` in the contact frame) and ``world_force_n`` (k, 3), the force the terrain
    exerts on the foot in the world frame [N]. Arrays are empty when neither foot touches."""
    physics = env.physics
    model = physics.models[env_id]
    data = physics.get_data(env_id)
    terrain = env.cassie.indices.terrain_geom
    feet = {int(geom): side for side, geom in enumerate(env.cassie.indices.foot_geoms)}
    force = np.zeros(6)
    rows = []
    for j in range(data.ncon):
        contact = data.contact[j]
        geom1, geom2 = int(contact.geom1), int(contact.geom2)
        foot = geom2 if geom1 == terrain else geom1 if geom2 == terrain else None
        if foot not in feet:
            continue
        mujoco.mj_contactForce(model, data, j, force)
        # the contact frame's rows are the normal (from geom1 to geom2) and two tangents; the
        # force in it acts on geom2, so it is the foot's when the foot is geom2
        on_foot = contact.frame.reshape(3, 3).T @ force[:3] * (1.0 if foot == geom2 else -1.0)
        rows.append((feet[foot], force[0], float(np.hypot(force[1], force[2])), *on_foot))
    table = np.asarray(rows, dtype=float).reshape(-1, 6)
    return {
        "foot": table[:, 0].astype(int),
        "normal_n": table[:, 1],
        "tangential_n": table[:, 2],
        "world_force_n": table[:, 3:],
    }


def friction_demand(
    policy: EvalPolicy,
    terrain: str,
    difficulty: float,
    episodes: int = 16,
    seed: int = 0,
    threads: int = 1,
    dynamics: str = "nominal",
    min_normal_n: float = 50.0,
    friction_levels: tuple[float, ...] = DEFAULT_FRICTION_LEVELS,
) -> dict:
    """Walk ``episodes`` forward-1 m/s episodes of ``policy`` on ``terrain`` at curriculum
    ``difficulty`` (2 kHz physics, layouts from ``default_rng([seed, i])`` as the terrain sweep's)
    under evaluation ``dynamics``, and read every foot–terrain contact of every env not yet fallen
    once per policy step (40 Hz). Contacts with a normal force of at least ``min_normal_n`` [N] are
    stance samples. Returns their count, the percentiles (50, 90, 99) of |F_t| / F_n, the
    force-weighted mean ratio, per μ in ``friction_levels`` the share of samples whose ratio
    exceeds μ, the success rate (no fall in the episode) and the wall time [s]. ``reward_estimate``
    is what the ``friction_demand`` reward term sees at the same steps: the percentiles of
    :meth:`~perceptive_biped.env.cassie_env.CassieEnv.foot_friction_ratio` at loaded feet (each
    foot's net force about the height field's normal) and the term's mean value per env step at
    weight 1 and the env's ``friction_demand_free``."""
    if terrain not in TERRAIN_TYPES:
        raise ValueError(f"unknown terrain {terrain!r}; allowed: {TERRAIN_TYPES}")
    if not (np.isfinite(difficulty) and 0.0 <= difficulty <= 1.0):
        raise ValueError(f"difficulty must lie in [0, 1], got {difficulty!r}")
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if not (np.isfinite(min_normal_n) and min_normal_n > 0):
        raise ValueError(f"min_normal_n must be a positive force [N], got {min_normal_n!r}")
    if not friction_levels or any(not (np.isfinite(mu) and mu > 0) for mu in friction_levels):
        raise ValueError(f"friction_levels must be positive coefficients, got {friction_levels!r}")
    randomize, ranges = experiments.randomization_for(dynamics)
    start = time.perf_counter()
    env = experiments._env_for(policy, episodes, seed, sim=experiments.SimChoice(threads=threads, randomize=randomize, randomization=ranges))
    normals, ratios, estimates, charges = [], [], [], []
    free_share = env.config.rewards.friction_demand_free

    def read_stance(env, standing: np.ndarray) -> None:
        estimate = env.foot_friction_ratio()[torch.as_tensor(standing, dtype=torch.long)]
        estimates.append(estimate.cpu().numpy())
        charges.append(friction_excess(estimate, free_share).cpu().numpy())
        for env_id in standing:
            contacts = foot_contact_forces(env, int(env_id))
            stance = contacts["normal_n"] >= min_normal_n
            normals.append(contacts["normal_n"][stance])
            ratios.append(contacts["tangential_n"][stance] / contacts["normal_n"][stance])

    layouts = seeded_layouts(terrain, env.config.model.height_field, difficulty, episodes, seed)
    results = run_episodes(policy, env, layouts, on_step=read_stance)
    normal = np.concatenate(normals) if normals else np.zeros(0)
    ratio = np.concatenate(ratios) if ratios else np.zeros(0)
    samples = int(ratio.size)
    estimate = np.concatenate(estimates) if estimates else np.zeros((0, 2))
    loaded = estimate[estimate > 0]
    charge = np.concatenate(charges) if charges else np.zeros(0)
    return {
        "policy": policy.name,
        "terrain": terrain,
        "difficulty": float(difficulty),
        "episodes": episodes,
        "seed": seed,
        "dynamics": dynamics,
        "min_normal_n": float(min_normal_n),
        "stance_samples": samples,
        "ratio_percentiles": {str(q): float(np.percentile(ratio, q)) for q in (50, 90, 99)} if samples else None,
        "force_weighted_mean_ratio": float((ratio * normal).sum() / normal.sum()) if samples else None,
        "share_above": {f"{mu:g}": float((ratio > mu).mean()) if samples else None for mu in friction_levels},
        "reward_estimate": {
            "loaded_foot_samples": int(loaded.size),
            "ratio_percentiles": {str(q): float(np.percentile(loaded, q)) for q in (50, 90, 99)} if loaded.size else None,
            "friction_demand_free": float(free_share),
            "charge_per_step": float(charge.mean()) if charge.size else None,
        },
        "success_rate": float(results.success.mean()),
        "wall_s": round(time.perf_counter() - start, 1),
    }
