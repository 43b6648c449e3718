"""Terrain selection and the terrain curriculum (paper's linear ramp, or adaptive per env).

* ``linear`` (the paper's): difficulty c = clip((t − start) / (end − start), 0, 1) for all envs,
  where t is the total number of environment steps the trainer reports (paper: 12 M → 40 M).
* ``adaptive``: each env has its own level; at the end of an episode it rises by ``step_up``
  when the robot covered at least ``progress_fraction`` of the commanded distance and falls by
  ``step_down`` when it fell (the legged_gym / Rudin et al. rule, in difficulty units).
* ``fixed``: every env at ``fixed_difficulty`` (evaluation, tests).
* ``mixed``: at every reset, difficulty 1 with probability ``full_difficulty_probability``, else
  U(0, 1) (the reference's student data collection).

The state (mode, step count, per-env levels) round-trips through :meth:`state_dict` as plain
JSON-able values, for checkpoints.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch

from perceptive_biped.terrain.generators import TERRAIN_TYPES

CURRICULUM_MODES = ("linear", "adaptive", "fixed", "mixed")


@dataclasses.dataclass(frozen=True)
class TerrainConfig:
    """Which terrains envs get at reset and how hard they are.

    Attributes:
        enabled: False keeps every field flat (no generation at reset).
        weights: sampling weight per terrain type (``TERRAIN_TYPES``); zero-weight types never appear.
        curriculum: ``linear``, ``adaptive`` or ``fixed`` (module docstring).
        ramp_start_steps / ramp_end_steps: env steps of the linear ramp (paper: 12 M, 40 M).
        fixed_difficulty: difficulty in ``fixed`` mode.
        initial_difficulty: start level in ``adaptive`` mode.
        step_up / step_down: adaptive level changes per episode.
        progress_fraction: share of the commanded distance that counts as progress.
        full_difficulty_probability: ``mixed`` mode's chance of difficulty 1 at a reset.
    """

    enabled: bool = True
    weights: tuple[tuple[str, float], ...] = (
        ("hills", 1.0),
        ("edges", 1.0),
        ("quantized_hills", 1.0),
        ("squares", 1.0),
        ("stairs", 1.0),
        ("gaps", 0.5),
        ("flat", 0.0),
    )
    curriculum: str = "linear"
    ramp_start_steps: float = 12e6
    ramp_end_steps: float = 40e6
    fixed_difficulty: float = 1.0
    initial_difficulty: float = 0.0
    step_up: float = 0.1
    step_down: float = 0.1
    progress_fraction: float = 0.5
    full_difficulty_probability: float = 0.5

    def __post_init__(self) -> None:
        names = [name for name, _ in self.weights]
        unknown = [name for name in names if name not in TERRAIN_TYPES]
        if unknown:
            raise ValueError(f"TerrainConfig.weights: unknown terrain {unknown}; allowed: {TERRAIN_TYPES}")
        if any(not (math.isfinite(w) and w >= 0) for _, w in self.weights) or sum(w for _, w in self.weights) <= 0:
            raise ValueError(f"TerrainConfig.weights must be >= 0 with a positive sum, got {self.weights!r}")
        if self.curriculum not in CURRICULUM_MODES:
            raise ValueError(f"TerrainConfig.curriculum must be one of {CURRICULUM_MODES}, got {self.curriculum!r}")
        if not 0 <= self.ramp_start_steps < self.ramp_end_steps:
            raise ValueError(
                f"TerrainConfig: need 0 <= ramp_start_steps < ramp_end_steps, got {self.ramp_start_steps}, {self.ramp_end_steps}"
            )
        for name in ("fixed_difficulty", "initial_difficulty", "step_up", "step_down", "progress_fraction", "full_difficulty_probability"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise ValueError(f"TerrainConfig.{name} must lie in [0, 1], got {value!r}")

    def probabilities(self) -> tuple[tuple[str, ...], np.ndarray]:
        """Terrain names with positive weight and their normalised probabilities."""
        names = tuple(name for name, w in self.weights if w > 0)
        weights = np.array([w for _, w in self.weights if w > 0])
        return names, weights / weights.sum()


def resize_curriculum_state(state: dict, num_envs: int) -> dict:
    """A copy of a :meth:`TerrainCurriculum.state_dict` for ``num_envs`` envs: the saved per-env
    levels are repeated in order (env i gets saved level i mod n), so a fork to a multiple of the
    saved env count keeps every level and their mean exactly."""
    levels = list(state["difficulty"])
    if num_envs < 1 or not levels:
        raise ValueError(f"resize_curriculum_state needs num_envs >= 1 and saved levels, got {num_envs} and {len(levels)} levels")
    return {**state, "difficulty": [levels[i % len(levels)] for i in range(num_envs)]}


class TerrainCurriculum:
    """Per-env terrain difficulty under one of the curriculum modes."""

    def __init__(self, config: TerrainConfig, num_envs: int, device: torch.device | str = "cpu"):
        self.config = config
        self.env_steps = 0
        start = {"linear": 0.0, "adaptive": config.initial_difficulty, "fixed": config.fixed_difficulty, "mixed": 1.0}[
            config.curriculum
        ]
        self.difficulty = torch.full((num_envs,), start, dtype=torch.float32, device=torch.device(device))
        if config.curriculum == "linear":
            self.set_env_steps(0)

    def set_env_steps(self, env_steps: int) -> None:
        """Tell the curriculum how many env steps training has taken (drives the linear ramp)."""
        if env_steps < 0:
            raise ValueError(f"env_steps must be >= 0, got {env_steps}")
        self.env_steps = int(env_steps)
        if self.config.curriculum == "linear":
            c = self.config
            ramp = (env_steps - c.ramp_start_steps) / (c.ramp_end_steps - c.ramp_start_steps)
            self.difficulty[:] = float(np.clip(ramp, 0.0, 1.0))

    def episode_end(self, env_ids: torch.Tensor, progressed: torch.Tensor, fell: torch.Tensor) -> None:
        """Adaptive update at the end of the episodes of ``env_ids`` (no-op in other modes)."""
        if self.config.curriculum != "adaptive" or len(env_ids) == 0:
            return
        level = self.difficulty[env_ids]
        level = level + self.config.step_up * progressed.float() - self.config.step_down * fell.float()
        self.difficulty[env_ids] = level.clamp(0.0, 1.0)

    def draw_for_reset(self, env_ids: torch.Tensor, rng: np.random.Generator) -> None:
        """``mixed`` mode: draw the difficulty of the episodes about to start (no-op otherwise)."""
        if self.config.curriculum != "mixed" or len(env_ids) == 0:
            return
        full = rng.random(len(env_ids)) < self.config.full_difficulty_probability
        level = np.where(full, 1.0, rng.uniform(0.0, 1.0, len(env_ids)))
        self.difficulty[env_ids] = torch.as_tensor(level, dtype=torch.float32, device=self.difficulty.device)

    def state_dict(self) -> dict:
        """JSON-able state: mode, env steps and per-env levels."""
        return {"curriculum": self.config.curriculum, "env_steps": self.env_steps, "difficulty": self.difficulty.tolist()}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` output; raises on a mode or env-count mismatch."""
        if state.get("curriculum") != self.config.curriculum:
            raise ValueError(f"curriculum state is for mode {state.get('curriculum')!r}, this env uses {self.config.curriculum!r}")
        levels = torch.as_tensor(state["difficulty"], dtype=torch.float32)
        if levels.shape != self.difficulty.shape or not torch.all((levels >= 0) & (levels <= 1)):
            raise ValueError(f"curriculum state needs {self.difficulty.shape[0]} levels in [0, 1], got shape {tuple(levels.shape)}")
        self.env_steps = int(state["env_steps"])
        self.difficulty[:] = levels.to(self.difficulty.device)
