"""Velocity-command sampling (the reference's distribution; drawn at reset and mid-episode)."""

from __future__ import annotations

import numpy as np
import torch

from perceptive_biped.env.config import CommandConfig

COMMAND_KINDS = ("still", "turn", "forward", "left", "backward", "right")
"""What :func:`command_kind` calls a command: standing, turning in place, or walking mostly
forward, left, backward or right (its xy direction within ±45° of that axis)."""


def sample_commands(
    rng: np.random.Generator, count: int, config: CommandConfig, difficulty: np.ndarray | None = None
) -> np.ndarray:
    """Draw ``count`` commands (v_x [m/s], v_y [m/s], ω_z [rad/s]) in the heading frame.

    Cases (``CommandConfig.CASES``): standing still; turning in place at ±ω; walking forward,
    backward, left or right at the commanded speed; and walking in a uniformly random direction
    with a yaw rate of −ω, 0 or +ω. Walking commands are unit-speed in xy (times ``speed_m_s``),
    or, with ``min_speed_m_s`` set, each at a speed drawn uniformly from [min_speed_m_s, speed_m_s].
    With ``max_backward_speed_m_s`` set, a command with v_x below −max_backward_speed_m_s has its
    (v_x, v_y) scaled so that v_x = −max_backward_speed_m_s (its direction kept), and with
    ``max_lateral_speed_m_s`` set, one with |v_y| above it is scaled so that |v_y| = that cap.
    With ``backward_speed_at_full_difficulty_m_s`` set, the backward cap of command i follows the
    terrain difficulty ``difficulty[i]`` ∈ [0, 1] of its episode (``CommandConfig``), and
    ``difficulty`` (count,) is required.
    """
    backward_cap = _backward_cap_m_s(config, count, difficulty)
    case = rng.choice(len(config.CASES), size=count, p=np.asarray(config.probabilities))
    heading = np.zeros(count)
    walking = np.zeros(count, bool)
    yaw_rate = np.zeros(count)
    for index, angle in ((2, 0.0), (3, np.pi), (4, np.pi / 2), (5, -np.pi / 2)):
        heading[case == index] = angle
        walking[case == index] = True
    turning = case == 1
    yaw_rate[turning] = rng.choice([-1.0, 1.0], size=int(turning.sum()))
    random = case == 6
    heading[random] = rng.uniform(0.0, 2 * np.pi, size=int(random.sum()))
    yaw_rate[random] = rng.choice([-1.0, 0.0, 1.0], size=int(random.sum()))
    walking |= random
    speed = np.where(walking, config.speed_m_s, 0.0)
    if config.min_speed_m_s is not None:
        # drawn only when set, so the paper's distribution keeps its random stream (same seed, same rollout)
        speed = np.where(walking, rng.uniform(config.min_speed_m_s, config.speed_m_s, size=count), 0.0)
    commands = np.stack(
        [speed * np.cos(heading), speed * np.sin(heading), yaw_rate * config.yaw_rate_rad_s], axis=-1
    )
    # deterministic rescales, not draws: the random stream stays the paper's. Each only shortens
    # (v_x, v_y), so the lateral cap, applied second, cannot undo the backward one
    if backward_cap is not None:
        _shorten_to_cap(commands, -commands[:, 0], backward_cap)
    if config.max_lateral_speed_m_s is not None:
        _shorten_to_cap(commands, np.abs(commands[:, 1]), config.max_lateral_speed_m_s)
    # cos(π/2) is 6e-17, not 0: snap so "zero lateral command" is exactly zero
    commands[np.abs(commands) < 1e-12] = 0.0
    return commands


def _backward_cap_m_s(config: CommandConfig, count: int, difficulty: np.ndarray | None) -> float | np.ndarray | None:
    """The backward speed cap [m/s] of each of ``count`` commands: None (no cap), one cap for all,
    or (count,) caps interpolated over the terrain difficulty (``CommandConfig``)."""
    if config.backward_speed_at_full_difficulty_m_s is None:
        return config.max_backward_speed_m_s
    if difficulty is None:
        raise ValueError("CommandConfig.backward_speed_at_full_difficulty_m_s is set: sample_commands needs each command's terrain difficulty")
    difficulty = np.asarray(difficulty, dtype=np.float64)
    if difficulty.shape != (count,) or not np.all((difficulty >= 0) & (difficulty <= 1)):
        spread = f", from {difficulty.min()} to {difficulty.max()}" if difficulty.size else ""
        raise ValueError(f"sample_commands needs {count} terrain difficulties in [0, 1], got shape {difficulty.shape}{spread}")
    easy = config.speed_m_s if config.max_backward_speed_m_s is None else config.max_backward_speed_m_s
    return easy + difficulty * (config.backward_speed_at_full_difficulty_m_s - easy)


def _shorten_to_cap(commands: np.ndarray, component_speed: np.ndarray, cap_m_s: float | np.ndarray) -> None:
    """Scale, in place, each command's (v_x, v_y) [m/s] whose ``component_speed`` [m/s] exceeds
    ``cap_m_s`` (one cap, or one per command) so that it equals the cap, its direction kept; the
    others are left as they are."""
    commands[:, :2] *= (cap_m_s / np.maximum(component_speed, cap_m_s))[:, None]


def command_kind(commands: torch.Tensor) -> torch.Tensor:
    """Index into ``COMMAND_KINDS`` of each (v_x [m/s], v_y [m/s], ω_z [rad/s]) command (N, 3).

    Zero xy velocity is ``still`` (with ω_z = 0) or ``turn``; otherwise the xy direction picks the
    nearest axis (exactly between two, it picks forward or backward: round half to even).
    """
    moving = torch.linalg.vector_norm(commands[:, :2], dim=-1) > 0
    angle = torch.atan2(commands[:, 1], commands[:, 0])
    quadrant = torch.remainder(torch.round(angle / (torch.pi / 2)), 4).long()  # 0 forward, 1 left, 2 back, 3 right
    standing = torch.where(commands[:, 2] == 0, 0, 1)
    return torch.where(moving, 2 + quadrant, standing)
