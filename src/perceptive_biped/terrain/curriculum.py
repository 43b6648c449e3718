"""Terrain selection and the terrain curriculum (paper's linear ramp, or adaptive per env).

* ``linear`` (the paper's): difficulty c = clip((t − start) / (end − start), 0, 1) for all envs,
  where t is the total number of environment steps the trainer reports (paper: 12 M → 40 M).
* ``adaptive``: each env has its own level; at the end of an episode it rises by ``step_up``
  when the robot made progress (``progress_rule``, below) and falls by ``step_down`` when it fell
  (the legged_gym / Rudin et al. rule, in difficulty units).
* ``adaptive_per_terrain``: the same rule with one level per env *and terrain type* (legged_gym
  keeps a level per terrain column): an episode starts at its env's level for the terrain type
  drawn, and only that level moves at its end, so a hard type (squares) no longer holds back the
  level of an easy one (hills), nor the reverse.
* ``fixed``: every env at ``fixed_difficulty`` (evaluation, tests, and a fork of an adaptive run
  that pins the difficulty, as the paper's ramp does once it ends).
* ``mixed``: at every reset, difficulty 1 with probability ``full_difficulty_probability``, else
  U(0, 1) (the reference's student data collection).

Progress rules (:func:`episode_progressed`), for an episode that did not fall:

* ``net_distance`` (legged_gym's): the distance from the spawn point reaches ``progress_fraction``
  of the commanded path length ∫‖(v_x, v_y)_cmd‖ dt. Right for forward-only commands; under a
  command mix it fails correctly walked episodes (forward then backward nets ≈ 0, a turning walk
  runs a circle, a zero command has goal 0).
* ``commanded_displacement``: the end point lies within (1 − ``progress_fraction``) ·
  max(path length, ``progress_min_path_m``) of the commanded displacement ∫ R(ψ) (v_x, v_y)_cmd dt,
  the heading-frame command integrated with the robot's actual yaw ψ. A straight forward walk
  passes as under ``net_distance`` (at f = 0.5: ≥ half the path, now also in the right direction);
  backward, mixed and turning commands pass when followed; standing passes within
  (1 − f) · ``progress_min_path_m`` of the spawn point.

The state (mode, step count, per-env levels) round-trips through :meth:`state_dict` as plain
JSON-able values, for checkpoints.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch

from perceptive_biped.terrain.generators import TERRAIN_TYPES

CURRICULUM_MODES = ("linear", "adaptive", "adaptive_per_terrain", "fixed", "mixed")
PROGRESS_RULES = ("net_distance", "commanded_displacement")
ADAPTIVE_MODES = ("adaptive", "adaptive_per_terrain")


@dataclasses.dataclass(frozen=True)
class TerrainConfig:
    """Which terrains envs get at reset and how hard they are.

    Attributes:
        enabled: False keeps every field flat (no generation at reset).
        weights: sampling weight per terrain type (``TERRAIN_TYPES``); zero-weight types never appear.
        curriculum: ``linear``, ``adaptive``, ``adaptive_per_terrain``, ``fixed`` or ``mixed`` (module docstring).
        ramp_start_steps / ramp_end_steps: env steps of the linear ramp (paper: 12 M, 40 M).
        fixed_difficulty: difficulty in ``fixed`` mode.
        initial_difficulty: start level in the adaptive modes.
        step_up / step_down: adaptive level changes per episode.
        progress_fraction: share of the commanded distance that counts as progress.
        progress_rule: ``net_distance`` or ``commanded_displacement`` (module docstring).
        progress_min_path_m: ``commanded_displacement``'s floor on the path length [m], so that a
            standing or turn-in-place command has a tolerance (1 − progress_fraction) times this.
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
    progress_rule: str = "net_distance"
    progress_min_path_m: float = 1.0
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
        if self.progress_rule not in PROGRESS_RULES:
            raise ValueError(f"TerrainConfig.progress_rule must be one of {PROGRESS_RULES}, got {self.progress_rule!r}")
        if not (math.isfinite(self.progress_min_path_m) and self.progress_min_path_m >= 0):
            raise ValueError(f"TerrainConfig.progress_min_path_m must be a finite length >= 0 m, got {self.progress_min_path_m!r}")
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


def episode_progressed(
    config: TerrainConfig,
    end_xy_m: torch.Tensor,
    commanded_path_m: torch.Tensor,
    commanded_displacement_m: torch.Tensor,
    fell: torch.Tensor,
) -> torch.Tensor:
    """Whether each finished episode made progress under ``config.progress_rule`` (module docstring).

    ``end_xy_m`` (N, 2): end position relative to the spawn point [m]; ``commanded_path_m`` (N,):
    ∫‖(v_x, v_y)_cmd‖ dt [m]; ``commanded_displacement_m`` (N, 2): ∫ R(ψ) (v_x, v_y)_cmd dt [m];
    ``fell`` (N,) bool. A fallen episode never progresses.
    """
    f = config.progress_fraction
    if config.progress_rule == "net_distance":
        walked = torch.linalg.vector_norm(end_xy_m, dim=-1)
        reached = (commanded_path_m > 0) & (walked >= f * commanded_path_m)
    else:
        error = torch.linalg.vector_norm(end_xy_m - commanded_displacement_m, dim=-1)
        reached = error <= (1.0 - f) * commanded_path_m.clamp(min=config.progress_min_path_m)
    return reached & ~fell


def resize_curriculum_state(state: dict, num_envs: int) -> dict:
    """A copy of a :meth:`TerrainCurriculum.state_dict` for ``num_envs`` envs: the saved per-env
    levels are repeated in order (env i gets saved level i mod n), so a fork to a multiple of the
    saved env count keeps every level and their mean exactly."""
    saved = len(state["difficulty"])
    if num_envs < 1 or not saved:
        raise ValueError(f"resize_curriculum_state needs num_envs >= 1 and saved levels, got {num_envs} and {saved} levels")
    per_env = [key for key in ("difficulty", "levels", "terrain_index") if key in state]
    return {**state, **{key: [state[key][i % saved] for i in range(num_envs)] for key in per_env}}


class TerrainCurriculum:
    """Per-env terrain difficulty under one of the curriculum modes.

    ``difficulty`` [num_envs] is the level of each env's current episode. In
    ``adaptive_per_terrain`` mode ``levels`` [num_envs, len(TERRAIN_TYPES)] holds the level of every
    env and terrain type, and ``terrain_index`` the type of each env's current episode."""

    def __init__(self, config: TerrainConfig, num_envs: int, device: torch.device | str = "cpu"):
        self.config = config
        self.env_steps = 0
        start = {"linear": 0.0, "fixed": config.fixed_difficulty, "mixed": 1.0}.get(config.curriculum, config.initial_difficulty)
        device = torch.device(device)
        self.difficulty = torch.full((num_envs,), start, dtype=torch.float32, device=device)
        self.levels = torch.full((num_envs, len(TERRAIN_TYPES)), start, dtype=torch.float32, device=device)
        self.terrain_index = torch.zeros(num_envs, dtype=torch.long, device=device)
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
        if self.config.curriculum not in ADAPTIVE_MODES or len(env_ids) == 0:
            return
        change = self.config.step_up * progressed.float() - self.config.step_down * fell.float()
        level = (self.difficulty[env_ids] + change).clamp(0.0, 1.0)
        self.difficulty[env_ids] = level
        if self.config.curriculum == "adaptive_per_terrain":
            self.levels[env_ids, self.terrain_index[env_ids]] = level

    def draw_for_reset(self, env_ids: torch.Tensor, rng: np.random.Generator, terrain_index: torch.Tensor | None = None) -> None:
        """Set the difficulty of the episodes about to start in ``env_ids``: ``mixed`` mode draws
        it; ``adaptive_per_terrain`` takes each env's level for its drawn terrain type
        (``terrain_index``, indices into ``TERRAIN_TYPES``, required there); other modes keep it."""
        if len(env_ids) == 0:
            return
        if self.config.curriculum == "adaptive_per_terrain":
            if terrain_index is None or len(terrain_index) != len(env_ids):
                raise ValueError("adaptive_per_terrain: draw_for_reset needs one terrain_index per env id")
            terrain_index = torch.as_tensor(terrain_index, dtype=torch.long, device=self.levels.device)
            self.terrain_index[env_ids] = terrain_index
            self.difficulty[env_ids] = self.levels[env_ids, terrain_index]
        elif self.config.curriculum == "mixed":
            full = rng.random(len(env_ids)) < self.config.full_difficulty_probability
            level = np.where(full, 1.0, rng.uniform(0.0, 1.0, len(env_ids)))
            self.difficulty[env_ids] = torch.as_tensor(level, dtype=torch.float32, device=self.difficulty.device)

    def mean_levels(self) -> dict[str, float]:
        """``adaptive_per_terrain``: the mean level over envs of each sampled terrain type (else empty)."""
        if self.config.curriculum != "adaptive_per_terrain":
            return {}
        names, _ = self.config.probabilities()
        return {name: float(self.levels[:, TERRAIN_TYPES.index(name)].mean()) for name in names}

    def state_dict(self) -> dict:
        """JSON-able state: mode, env steps and per-env levels (and per-terrain levels and types)."""
        state = {"curriculum": self.config.curriculum, "env_steps": self.env_steps, "difficulty": self.difficulty.tolist()}
        if self.config.curriculum == "adaptive_per_terrain":
            state["terrain_types"] = list(TERRAIN_TYPES)
            state["levels"] = self.levels.tolist()
            state["terrain_index"] = self.terrain_index.tolist()
        return state

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` output; raises on a mode or env-count mismatch.

        An ``adaptive`` state also loads into ``adaptive_per_terrain`` (a fork that switches to
        per-terrain levels): every terrain type of an env starts at that env's saved level. Any
        state loads into ``fixed`` (a fork that pins the difficulty, as the paper's ramp does after
        its end): only the env-step count is kept, every env stays at ``fixed_difficulty``."""
        mode = state.get("curriculum")
        if self.config.curriculum == "fixed" and mode in CURRICULUM_MODES and mode != "fixed":
            env_steps = int(state["env_steps"])
            if env_steps < 0:
                raise ValueError(f"curriculum state needs env_steps >= 0, got {env_steps}")
            self.env_steps = env_steps
            return
        widening = mode == "adaptive" and self.config.curriculum == "adaptive_per_terrain"
        if mode != self.config.curriculum and not widening:
            raise ValueError(f"curriculum state is for mode {mode!r}, this env uses {self.config.curriculum!r}")
        levels = torch.as_tensor(state["difficulty"], dtype=torch.float32)
        if levels.shape != self.difficulty.shape or not torch.all((levels >= 0) & (levels <= 1)):
            raise ValueError(f"curriculum state needs {self.difficulty.shape[0]} levels in [0, 1], got shape {tuple(levels.shape)}")
        per_terrain = None
        if mode == "adaptive_per_terrain":
            if state.get("terrain_types") != list(TERRAIN_TYPES):
                raise ValueError(f"curriculum state has terrain types {state.get('terrain_types')}, this version has {list(TERRAIN_TYPES)}")
            per_terrain = torch.as_tensor(state["levels"], dtype=torch.float32)
            index = torch.as_tensor(state["terrain_index"], dtype=torch.long)
            if per_terrain.shape != self.levels.shape or not torch.all((per_terrain >= 0) & (per_terrain <= 1)):
                raise ValueError(f"curriculum state needs {tuple(self.levels.shape)} per-terrain levels in [0, 1], got {tuple(per_terrain.shape)}")
            if index.shape != self.terrain_index.shape or not torch.all((index >= 0) & (index < len(TERRAIN_TYPES))):
                raise ValueError(f"curriculum state needs {self.terrain_index.shape[0]} terrain indices, got shape {tuple(index.shape)}")
        elif widening:
            per_terrain, index = levels[:, None].expand(self.levels.shape), self.terrain_index.cpu()
        self.env_steps = int(state["env_steps"])
        self.difficulty[:] = levels.to(self.difficulty.device)
        if per_terrain is not None:
            self.levels[:] = per_terrain.to(self.levels.device)
            self.terrain_index[:] = index.to(self.terrain_index.device)
