"""Typed configuration of the locomotion environment.

Every number defaults to the paper (where it gives one) or the reference code (where the
paper is silent), with the decisions of DESIGN.md §1. All configs validate on construction
and name the bad value and the allowed range.
"""

from __future__ import annotations

import dataclasses
import math

from perceptive_biped.robot.cassie import CassieModelConfig
from perceptive_biped.sensing.noise import HeightNoiseConfig
from perceptive_biped.terrain.curriculum import TerrainConfig

OBSERVATION_GROUPS = ("proprioception", "heights", "noisy_heights", "privileged", "friction")
"""Observation groups, named the same in rsl_rl TensorDicts and gymnasium Dicts. ``friction`` is
the one privileged factor a teacher actor may read (``TrainConfig.actor_privileged``)."""


def _check_range(owner: str, name: str, value: float, low: float, high: float) -> None:
    if not (math.isfinite(value) and low <= value <= high):
        raise ValueError(f"{owner}.{name} must lie in [{low}, {high}], got {value!r}")


def _check_factor_range(owner: str, name: str, bounds: tuple[float, float]) -> None:
    low, high = bounds
    if not (math.isfinite(low) and math.isfinite(high) and 0 < low <= high):
        raise ValueError(f"{owner}.{name} must be (low, high) with 0 < low <= high, got {bounds!r}")


@dataclasses.dataclass(frozen=True)
class CommandConfig:
    """Velocity-command distribution (reference code's, which sums to 1; DESIGN.md §1).

    Commands are (v_x [m/s], v_y [m/s], ω_z [rad/s]) in the pelvis heading frame, drawn at
    every reset and once more at a uniformly random step of each episode.
    """

    zero: float = 0.15
    turn_in_place: float = 0.05
    forward: float = 0.42
    backward: float = 0.14
    left: float = 0.07
    right: float = 0.07
    random_heading: float = 0.10
    speed_m_s: float = 1.0
    yaw_rate_rad_s: float = 1.0
    resample_during_episode: bool = True
    min_speed_m_s: float | None = None
    """None (the paper): every walking command at ``speed_m_s``. Else each walking command's speed
    is drawn uniformly from [min_speed_m_s, speed_m_s] [m/s]. Slow commands give a policy that so far
    walks only forward a reachable first target, such as slow backward walking; the velocity rewards measure
    the velocity as a fraction of the commanded speed."""
    max_backward_speed_m_s: float | None = None
    """None (the paper): backward commands as fast as the others. Else every walking command whose
    backward speed −v_x exceeds this [m/s] is scaled down, direction kept, to −v_x = this: the
    backward case and the backward half of the random headings. Flat-ground policies that walk
    forward at 0.9 m/s have so far fallen within 2 s under every 1 m/s backward command, and a cap
    of 0.5 or 0.2 m/s has not yet stopped those falls (docs/measurements/command_mix, session 24)."""
    max_lateral_speed_m_s: float | None = None
    """None (the paper): sideways commands as fast as the others. Else every walking command whose
    sideways speed |v_y| exceeds this [m/s] is scaled down, direction kept, to |v_y| = this: the left
    and right cases and the sideways parts of the random headings. The paper's own policies walk
    sideways slower than commanded (its §IV, command following: the hips' roll range limits the
    step width); flat-ground policies of ours fall in 58–70 % of 1 m/s left-command episodes
    (docs/measurements/command_mix, session 60)."""

    backward_speed_at_full_difficulty_m_s: float | None = None
    """None: the backward cap above is the same on every terrain. Else the backward cap follows the
    terrain difficulty d ∈ [0, 1] of the episode the command is drawn for: cap₀ + d · (this − cap₀)
    [m/s], where cap₀ is ``max_backward_speed_m_s`` (``speed_m_s`` when that is None); a ``flat``
    terrain type counts as d = 0. Set below cap₀, backward walking on hard ground is asked only at a
    walk, while easy ground keeps the faster commands: terrain policies under a 0.75 m/s backward cap
    have ended 82 % of their backward episodes in a fall, and under a 0.4 m/s cap on all ground
    66 %, while their terrain levels kept sinking (docs/measurements/command_mix, sessions 69–70).
    Measured with 0.75 → 0.3 m/s from the 41.82 M reverse fork, the levels sank faster still
    (0.448 → 0.381 in 2.99 M steps, session 71); the paper's command shares held them."""

    CASES = ("zero", "turn_in_place", "forward", "backward", "left", "right", "random_heading")

    def __post_init__(self) -> None:
        for name in self.CASES:
            _check_range("CommandConfig", name, getattr(self, name), 0.0, 1.0)
        total = sum(self.probabilities)
        if abs(total - 1.0) > 1e-6:
            raise ValueError(f"CommandConfig probabilities must sum to 1, got {total:.6f}")
        _check_range("CommandConfig", "speed_m_s", self.speed_m_s, 0.0, 5.0)
        _check_range("CommandConfig", "yaw_rate_rad_s", self.yaw_rate_rad_s, 0.0, 5.0)
        for name in ("min_speed_m_s", "max_backward_speed_m_s", "max_lateral_speed_m_s", "backward_speed_at_full_difficulty_m_s"):
            if getattr(self, name) is not None:
                _check_range("CommandConfig", name, getattr(self, name), 0.01, self.speed_m_s)

    @property
    def probabilities(self) -> tuple[float, ...]:
        """Case probabilities in ``CASES`` order."""
        return tuple(getattr(self, name) for name in self.CASES)


@dataclasses.dataclass(frozen=True)
class DomainRandomizationConfig:
    """Per-reset multiplicative randomisation (Siekmann RSS-21 ranges, as the reference).

    Damping: each DOF independently; mass: each body independently, with its inertia scaled
    by the same factor; friction (``friction_draw``): ``per_env`` draws one factor per env for
    every geom, so MuJoCo's max-rule over contact pairs keeps the effective friction uniform
    over the range; ``per_geom`` draws every coefficient of every geom independently, as the
    reference code does, so a foot–terrain contact gets the larger of two draws (the effective
    factor has density rising towards the top of the range: with the default (0.5, 1.1), 1/9
    of the foot–terrain contacts fall below × 0.7, against 1/3 per env).
    ``pelvis_mass_scale`` gives the pelvis its own range (None: ``mass_scale``, like every body).
    It maps the pelvis's own uniform draw onto that range, so with the same seed every other
    factor, terrain and noise stays the same: an intervention on the pelvis mass alone.
    """

    enabled: bool = True
    damping_scale: tuple[float, float] = (0.5, 3.5)
    mass_scale: tuple[float, float] = (0.5, 1.7)
    friction_scale: tuple[float, float] = (0.5, 1.1)
    pelvis_mass_scale: tuple[float, float] | None = None
    friction_draw: str = "per_env"

    FRICTION_DRAWS = ("per_env", "per_geom")

    def __post_init__(self) -> None:
        if self.friction_draw not in self.FRICTION_DRAWS:
            raise ValueError(f"DomainRandomizationConfig.friction_draw must be one of {self.FRICTION_DRAWS}, got {self.friction_draw!r}")
        for name in ("damping_scale", "mass_scale", "friction_scale"):
            _check_factor_range("DomainRandomizationConfig", name, getattr(self, name))
        if self.pelvis_mass_scale is not None:
            _check_factor_range("DomainRandomizationConfig", "pelvis_mass_scale", self.pelvis_mass_scale)


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """Reward weights (paper's formula plus the reference's action-limit term).

    ``r = (w_frc r_frc + w_vel r_vel + w_const) c_r + (w_air r_air + w_one r_one)(1 − c_r) + Σ w_i r_i``
    where ``c_r`` is the gait-clock factor (1 before the gait-reward switch, 0 after).
    """

    foot_frc: float = 0.25
    foot_vel: float = 0.25
    clock_constant: float = 0.2
    foot_airtime: float = 1.0
    single_foot: float = 0.1
    lin_vel: float = 0.2
    ang_vel: float = 0.2
    lin_ort_vel: float = 0.05
    foot_orient: float = 0.05
    pelvis_motion: float = 0.05
    pelvis_orient: float = 0.05
    torque: float = 0.025
    action: float = 0.025
    action_limit: float = 0.1
    termination: float = 0.0
    lin_vel_mse: float = 0.0
    # not in the paper or the reference (weight 0): stays linear far from the command, where the
    # exp-shaped velocity terms are flat and give no gradient for reversing a forward gait
    lin_vel_linear: float = 0.0
    # not in the paper or the reference (weight 0): the yaw-rate analogue of lin_vel_linear. Our
    # full-mix policies turn at 0.1-0.45 of a 1 rad/s command (docs/measurements/command_mix/),
    # where the exp-shaped ang_vel still pays 0.2-0.55 of its maximum
    ang_vel_linear: float = 0.0
    # not in the paper or the reference (weight 0): pays each touch-down for the distance the swing
    # carried the foot along the command, so stepping back is rewarded before the velocity is reached
    swing_progress: float = 0.0
    # not in the paper or the reference (weight 0): pays each touch-down for landing ahead of the
    # hip along the command (Raibert's neutral point), which a backward lean with the feet in
    # front of the pelvis loses at every step
    foot_placement: float = 0.0
    # not in the paper or the reference (weight 0): pays an upright pelvis, which a crouch loses
    pelvis_height: float = 0.0
    pelvis_height_target_m: float = 0.9
    pelvis_height_scale_m: float = 0.1
    # not in the paper or the reference (weight 0): pays holding the commanded heading ψ₀ + ∫ω_cmd dt.
    # The commands live in the heading frame, so nothing else resists a slow yaw drift, and our
    # perceptive policies turn along stair steps instead of walking down them
    # (docs/measurements/heading_drift/)
    heading: float = 0.0
    heading_scale_rad: float = 0.5
    # not in the paper or the reference (weight 0): charges stance forces for the friction they need
    # beyond friction_demand_free. Our policies fail hills when friction is × 0.5–0.7 of nominal, and
    # on hills the whole stance sits nearer the friction cone's edge
    # (docs/measurements/evaluation_dynamics/, docs/measurements/friction_demand_reward/)
    friction_demand: float = 0.0
    friction_demand_free: float = 0.35
    # not in the paper or the reference (weight 0): pays matching a recorded gait's motor positions
    # at each clock step while the command points that gait's way. Sessions 21-26 shaped the
    # reward five ways without our policies ever stepping backward; a forward gait played backward
    # in time shows them that step (env/reference.py, docs/measurements/command_mix/). Several
    # gaits (backward, left, right) each shape their own commands: the one nearest the command pays
    reference_motion: float = 0.0
    reference_motion_scale_rad: float = 0.3
    reference_motion_files: tuple[str, ...] = ()
    contact_threshold_n: float = 10.0
    airtime_target_s: float = 0.5
    foot_force_scale_n: float = 300.0
    foot_speed_scale_m_s: float = 2.5

    CLOCK_TERMS = ("foot_frc", "foot_vel", "clock_constant")
    AIRTIME_TERMS = ("foot_airtime", "single_foot")
    TERMS = (
        "foot_frc",
        "foot_vel",
        "clock_constant",
        "foot_airtime",
        "single_foot",
        "lin_vel",
        "ang_vel",
        "lin_ort_vel",
        "foot_orient",
        "pelvis_motion",
        "pelvis_orient",
        "torque",
        "action",
        "action_limit",
        "termination",
        "lin_vel_mse",
        "lin_vel_linear",
        "ang_vel_linear",
        "swing_progress",
        "foot_placement",
        "pelvis_height",
        "heading",
        "friction_demand",
        "reference_motion",
    )

    def __post_init__(self) -> None:
        for name in self.TERMS:
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"RewardConfig.{name} must be finite, got {value!r}")
        for name in ("contact_threshold_n", "foot_force_scale_n", "foot_speed_scale_m_s", "pelvis_height_target_m", "pelvis_height_scale_m", "heading_scale_rad", "reference_motion_scale_rad"):
            if not getattr(self, name) > 0:
                raise ValueError(f"RewardConfig.{name} must be > 0, got {getattr(self, name)!r}")
        _check_range("RewardConfig", "airtime_target_s", self.airtime_target_s, 0.0, 10.0)
        _check_range("RewardConfig", "friction_demand_free", self.friction_demand_free, 0.0, 10.0)
        if isinstance(self.reference_motion_files, str) or not all(isinstance(f, str) and f for f in self.reference_motion_files):
            raise ValueError(f"RewardConfig.reference_motion_files must be a tuple of non-empty names or paths, got {self.reference_motion_files!r}")
        object.__setattr__(self, "reference_motion_files", tuple(self.reference_motion_files))
        if self.reference_motion != 0.0 and not self.reference_motion_files:
            raise ValueError(
                f"RewardConfig.reference_motion is {self.reference_motion!r} but reference_motion_files is empty: "
                "name a gait reference (perceptive-biped record-gait writes one)"
            )

    @staticmethod
    def migrate_dict(data: dict) -> dict:
        """A saved reward config with pre-session-57 keys in today's form: the single
        ``reference_motion_file`` (a name or None) becomes ``reference_motion_files``."""
        if "reference_motion_file" not in data:
            return data
        data = dict(data)
        single = data.pop("reference_motion_file")
        if "reference_motion_files" in data:
            raise ValueError("a reward config has both reference_motion_file and reference_motion_files")
        data["reference_motion_files"] = [] if single is None else [single]
        return data

    def weights(self) -> dict[str, float]:
        """Term name → weight."""
        return {name: getattr(self, name) for name in self.TERMS}


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """The batched Cassie locomotion environment.

    Attributes:
        terrain: terrain types, weights and curriculum (flat while the difficulty is 0).
        height_noise: the noise model behind ``noisy_heights``.
        num_envs: parallel environments.
        seed: seeds every random draw of the env (commands, randomisation, resets).
        device: torch device of the env logic and returned tensors.
        num_threads: MuJoCo C threads (0 = all cores).
        sim_backend: ``mujoco`` (C MuJoCo on CPU threads) or ``warp`` (MuJoCo Warp on ``device``:
            a GPU, or Warp's CPU device for tests).
        episode_length_steps: policy steps per episode before a (bootstrapped) time-out.
        gait_period_steps: gait-clock period in policy steps (28 = 0.7 s at 40 Hz).
        stance_ratio: fraction of the gait period each foot is in stance.
        min_pelvis_height_m / max_pelvis_height_m: failure when the pelvis height above the
            terrain under it leaves this range.
        field_margin_m: episode times out when the pelvis comes this close to the field edge.
        gait_clock_factor: c_r at start (1 = clock-based gait rewards, 0 = airtime rewards).
        reset_speed_fraction: each episode starts with the whole robot moving at this fraction of
            its commanded xy velocity (0 = at rest, the paper's reset), so that its first steps
            must catch a motion along the command (not in the paper or the reference).
        observation_groups: groups computed and returned; others are never computed.
        raise_on_invalid_action: NaN/inf actions raise (True) instead of being rejected silently.
    """

    model: CassieModelConfig = dataclasses.field(default_factory=CassieModelConfig)
    commands: CommandConfig = dataclasses.field(default_factory=CommandConfig)
    randomization: DomainRandomizationConfig = dataclasses.field(default_factory=DomainRandomizationConfig)
    rewards: RewardConfig = dataclasses.field(default_factory=RewardConfig)
    terrain: TerrainConfig = dataclasses.field(default_factory=TerrainConfig)
    height_noise: HeightNoiseConfig = dataclasses.field(default_factory=HeightNoiseConfig)
    num_envs: int = 64
    seed: int = 0
    device: str = "cpu"
    num_threads: int = 0
    sim_backend: str = "mujoco"
    episode_length_steps: int = 300
    gait_period_steps: int = 28
    stance_ratio: float = 0.6
    min_pelvis_height_m: float = 0.4
    max_pelvis_height_m: float = 3.0
    field_margin_m: float = 1.0
    gait_clock_factor: float = 1.0
    reset_speed_fraction: float = 0.0
    observation_groups: tuple[str, ...] = ("proprioception", "privileged")

    def __post_init__(self) -> None:
        for name in ("num_envs", "episode_length_steps", "gait_period_steps"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"EnvConfig.{name} must be a positive integer, got {value!r}")
        if not isinstance(self.num_threads, int) or self.num_threads < 0:
            raise ValueError(f"EnvConfig.num_threads must be >= 0 (0 = all cores), got {self.num_threads!r}")
        if not isinstance(self.seed, int):
            raise ValueError(f"EnvConfig.seed must be an integer, got {self.seed!r}")
        if self.sim_backend not in ("mujoco", "warp"):
            raise ValueError(f"EnvConfig.sim_backend must be 'mujoco' or 'warp', got {self.sim_backend!r}")
        _check_range("EnvConfig", "stance_ratio", self.stance_ratio, 0.0, 1.0)
        _check_range("EnvConfig", "gait_clock_factor", self.gait_clock_factor, 0.0, 1.0)
        _check_range("EnvConfig", "reset_speed_fraction", self.reset_speed_fraction, 0.0, 1.5)
        if not 0 <= self.min_pelvis_height_m < self.max_pelvis_height_m:
            raise ValueError(
                "EnvConfig: need 0 <= min_pelvis_height_m < max_pelvis_height_m, got "
                f"{self.min_pelvis_height_m}, {self.max_pelvis_height_m}"
            )
        half = self.model.height_field.half_extent_m
        _check_range("EnvConfig", "field_margin_m", self.field_margin_m, 0.0, half - 0.5)
        unknown = [g for g in self.observation_groups if g not in OBSERVATION_GROUPS]
        if unknown or not self.observation_groups:
            raise ValueError(
                f"EnvConfig.observation_groups: unknown or empty {unknown or list(self.observation_groups)}; "
                f"allowed: {OBSERVATION_GROUPS}"
            )
        try:
            import torch

            torch.device(self.device)
        except (RuntimeError, TypeError) as err:
            raise ValueError(f"EnvConfig.device {self.device!r} is not a torch device: {err}") from err
