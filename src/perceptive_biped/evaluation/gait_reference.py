"""Record a policy's gait as a :class:`~perceptive_biped.env.reference.GaitReference`.

The policy walks on flat ground under one constant command, exactly ``episodes`` seeded,
domain-randomised episodes at 2 kHz (as the walk check). After ``settle_steps`` steps, the motor
positions of the episodes still standing are averaged at each step of the gait clock.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from perceptive_biped.env import gait
from perceptive_biped.env.cassie_env import CassieEnv
from perceptive_biped.env.reference import GaitReference
from perceptive_biped.evaluation.episodes import WALK_CHECK_COMMANDS, run_episodes, walk_check_env

WALKING_DIRECTIONS = tuple(name for name, (v_x, v_y, _) in WALK_CHECK_COMMANDS.items() if (v_x, v_y) != (0.0, 0.0))
"""The walk check's directions that walk (a reference needs a non-zero (v_x, v_y))."""


def record_gait_reference(
    checkpoint: Path,
    direction: str = "forward",
    speed_m_s: float = 1.0,
    episodes: int = 50,
    seed: int = 0,
    settle_steps: int = 56,
) -> tuple[GaitReference, dict]:
    """Record the gait of the policy at ``checkpoint`` walking ``direction`` at ``speed_m_s`` [m/s].

    Returns the reference and a summary: how many samples each clock step averaged (the envs still
    standing after ``settle_steps`` policy steps), the fraction of episodes that did not fall and
    their mean velocity along the command [m/s]. Raises ValueError when some clock step has no
    sample, i.e. every episode fell before it.
    """
    from perceptive_biped.evaluation.policies import load_eval_policy

    if direction not in WALKING_DIRECTIONS:
        raise ValueError(f"gait-reference direction {direction!r} must be one of {WALKING_DIRECTIONS}")
    if not (math.isfinite(speed_m_s) and 0.0 < speed_m_s <= 5.0):
        raise ValueError(f"gait-reference speed must lie in (0, 5] m/s, got {speed_m_s!r}")
    if settle_steps < 0:
        raise ValueError(f"settle_steps must be ≥ 0, got {settle_steps!r}")
    policy = load_eval_policy(checkpoint)
    env = walk_check_env(policy, episodes, seed)
    period = env.config.gait_period_steps
    if settle_steps >= env.max_episode_length:
        raise ValueError(f"settle_steps {settle_steps} leaves nothing of a {env.max_episode_length}-step episode")
    unit = WALK_CHECK_COMMANDS[direction]
    command = tuple(speed_m_s * component for component in unit)
    sums = np.zeros((period, env.targets.shape[1]))
    counts = np.zeros(period, dtype=np.int64)

    def accumulate(env: CassieEnv, standing: np.ndarray) -> None:
        # the step just taken ran at clock phase (length − 1) mod period, as in CassieEnv.step
        step = env.episode_length_buf[standing].cpu().numpy() - 1
        keep = step >= settle_steps
        phases = step[keep] % period
        np.add.at(sums, phases, env.state.motor_pos[standing][keep].cpu().numpy())
        np.add.at(counts, phases, 1)

    results = run_episodes(
        policy, env, command_profile=np.tile(command, (env.max_episode_length, 1)), along=unit, on_step=accumulate
    )
    if (counts == 0).any():
        raise ValueError(f"every episode fell before clock steps {np.flatnonzero(counts == 0).tolist()} after settling {settle_steps} steps: no gait to record")
    reference = GaitReference(
        motor_pos_rad=sums / counts[:, None],
        command=command,
        stance_steps=gait.stance_steps(period, env.config.stance_ratio),
        source=f"{checkpoint} walking {direction} at {speed_m_s:g} m/s, {episodes} episodes, seed {seed}, after {settle_steps} steps",
    )
    summary = {
        "samples_per_clock_step": counts.tolist(),
        "success_rate": float(results.success.mean()),
        "mean_speed_m_s": float(results.mean_speed.mean()),
    }
    return reference, summary
