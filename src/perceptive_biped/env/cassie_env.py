"""The batched Cassie locomotion environment (paper's observations, actions, rewards, resets).

One policy step, for all envs at once:

    actions → PD targets (scale + neutral, clipped to the joint ranges) → MuJoCo steps every
    env by all physics substeps in C → state read once into torch tensors → terminations,
    rewards, command changes → resets of finished envs → observation groups.

No per-env Python loop runs on the step path; resets loop only over the model copies of the
envs being reset (to write their randomised parameters).

Observation groups (DESIGN.md §1): ``proprioception`` (44), ``heights`` (2×318 flattened,
left foot first: terrain height minus pelvis height, sampled around each foot body origin and
rotated by pelvis yaw), ``noisy_heights``
(2×318; zeros until then), ``privileged`` (:data:`PRIVILEGED_LAYOUT`) and ``friction``
(:data:`FRICTION_LAYOUT`, the privileged friction factor alone, for a teacher actor). Only the groups in
``EnvConfig.observation_groups`` are computed.

Terrain: every env's field is flat until :meth:`CassieEnv.set_terrain` writes one (the terrain
generators and curriculum of the next issue will call it at reset).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math

import numpy as np
import torch
from tensordict import TensorDict

from perceptive_biped.env import gait
from perceptive_biped.env.commands import COMMAND_KINDS, command_kind, sample_commands
from perceptive_biped.env.config import EnvConfig
from perceptive_biped.env.randomization import sample_parameters
from perceptive_biped.env.reference import GaitReference, load_reference
from perceptive_biped.env.rewards import RewardInputs, compute_rewards, contact_friction_ratio
from perceptive_biped.env.rotations import heading_frame_quat, roll_pitch_from_quat, rotate_into_heading, wrap_angle, yaw_from_quat
from perceptive_biped.robot.cassie import ACTION_SCALE_RAD, NEUTRAL_TARGETS_RAD, SIDES, CassieModel
from perceptive_biped.sensing import HEIGHT_POINTS_PER_FOOT
from perceptive_biped.sensing.heights import FootHeightSampler
from perceptive_biped.sensing.noise import HeightNoise
from perceptive_biped.sim.batched import as_env_ids, make_physics
from perceptive_biped.terrain.curriculum import TerrainCurriculum, episode_progressed
from perceptive_biped.terrain.field import TerrainHeights
from perceptive_biped.terrain.generators import TERRAIN_TYPES, generate_terrain

NUM_ACTIONS = 10
PROPRIOCEPTION_LAYOUT = (
    ("motor_pos", 10, "rad: L hip-roll, hip-yaw, hip-pitch, knee, foot, then R"),
    ("motor_vel", 10, "rad/s, same order"),
    ("joint_pos", 6, "rad: L shin, tarsus, foot, then R"),
    ("joint_vel", 6, "rad/s, same order"),
    ("pelvis_quat_heading", 4, "pelvis orientation in the heading frame (w, x, y, z)"),
    ("pelvis_ang_vel", 3, "rad/s, pelvis body frame"),
    ("command", 3, "v_x, v_y [m/s], ω_z [rad/s] in the heading frame"),
    ("clock", 2, "sin 2πφ, sin 2π(φ + 0.5)"),
)
"""Name, size and meaning of each block of the 44-d proprioception (reference layout)."""
PROPRIOCEPTION_DIM = sum(size for _, size, _ in PROPRIOCEPTION_LAYOUT)
HEIGHTS_DIM = 2 * HEIGHT_POINTS_PER_FOOT
RANDOMIZATION_FACTOR_LAYOUT = (
    ("friction_factor", 1, "effective foot–terrain friction randomisation factor"),
    ("mass_factor", 1, "mean body-mass randomisation factor"),
    ("pelvis_mass_factor", 1, "pelvis mass randomisation factor"),
    ("damping_factor", 1, "mean damping randomisation factor (damped DOFs)"),
)
"""The domain-randomisation factors the critic sees, in ``CassieEnv.randomization_factors`` order."""
PRIVILEGED_LAYOUT = (
    ("base_lin_vel", 3, "m/s, heading frame"),
    ("pelvis_height", 1, "m above the terrain under the pelvis"),
    ("foot_force", 6, "N, world frame, L then R"),
    ("foot_lin_vel", 6, "m/s, heading frame, L then R"),
    ("foot_pos", 6, "m, relative to the pelvis, heading frame, L then R"),
    *RANDOMIZATION_FACTOR_LAYOUT,
)
"""Name, size and meaning of each block of the critic-only ``privileged`` group."""
RANDOMIZATION_FACTOR_NAMES = tuple(name for name, _, _ in RANDOMIZATION_FACTOR_LAYOUT)
"""Columns of ``CassieEnv.randomization_factors`` (N, 4), the last four privileged blocks."""
PRIVILEGED_DIM = sum(size for _, size, _ in PRIVILEGED_LAYOUT)
FRICTION_LAYOUT = RANDOMIZATION_FACTOR_LAYOUT[:1]
"""The ``friction`` group: the privileged friction factor alone, the one a teacher actor may read
(no height sample says how slippery a slope is)."""
GROUP_DIMS = {
    "proprioception": PROPRIOCEPTION_DIM,
    "heights": HEIGHTS_DIM,
    "noisy_heights": HEIGHTS_DIM,
    "privileged": PRIVILEGED_DIM,
    "friction": sum(size for _, size, _ in FRICTION_LAYOUT),
}


@dataclasses.dataclass
class CassieState:
    """The state read out once per step, as float32 tensors on the env device."""

    base_pos: torch.Tensor  # (N, 3) m, world
    base_quat: torch.Tensor  # (N, 4)
    base_lin_vel_world: torch.Tensor  # (N, 3) m/s
    base_ang_vel: torch.Tensor  # (N, 3) rad/s, body frame
    motor_pos: torch.Tensor  # (N, 10) rad
    motor_vel: torch.Tensor  # (N, 10) rad/s
    joint_pos: torch.Tensor  # (N, 6) rad
    joint_vel: torch.Tensor  # (N, 6) rad/s
    foot_force: torch.Tensor  # (N, 2, 3) N, world
    foot_origin: torch.Tensor  # (N, 2, 3) m, world: foot body origins
    foot_pos: torch.Tensor  # (N, 2, 3) m, world
    foot_lin_vel: torch.Tensor  # (N, 2, 3) m/s, world
    foot_axis: torch.Tensor  # (N, 2, 3) heel→toe unit vector, world
    torque: torch.Tensor  # (N, 10) N·m
    yaw: torch.Tensor  # (N,) rad
    pelvis_height: torch.Tensor  # (N,) m above the terrain under the pelvis

    def per_foot_in_heading(self, world: torch.Tensor) -> torch.Tensor:
        """Rotate per-foot world vectors (N, 2, 3) into each env's heading frame (same units)."""
        return rotate_into_heading(world, self.yaw[:, None].expand(-1, 2))

    @functools.cached_property
    def feet_from_pelvis(self) -> torch.Tensor:
        """Each foot sole's position minus the pelvis's, in the heading frame (N, 2, 3) [m]; the reward
        and the privileged observation both read it, so it is rotated once per step."""
        return self.per_foot_in_heading(self.foot_pos - self.base_pos[:, None])


class CassieEnv:
    """``num_envs`` Cassies walking on per-env terrain, stepped in MuJoCo's C threads.

    Tensors in and out live on ``config.device``. See the module docstring for the step.
    """

    def __init__(self, config: EnvConfig | None = None, *, auto_reset: bool = True):
        self.config = config = config or EnvConfig()
        self.auto_reset = auto_reset
        self.device = torch.device(config.device)
        self.num_envs = config.num_envs
        self.num_actions = NUM_ACTIONS
        self.max_episode_length = config.episode_length_steps
        self.policy_dt_s = config.model.policy_dt_s
        self.cassie = CassieModel(config.model, visual=False)
        self.physics = make_physics(self.cassie, config.num_envs, config.sim_backend, config.num_threads, config.device)
        self.terrain = TerrainHeights(config.num_envs, config.model.height_field, self.device)
        self.height_sampler = FootHeightSampler(self.terrain)
        self.curriculum = TerrainCurriculum(config.terrain, config.num_envs, self.device)
        self.height_noise = None
        if "noisy_heights" in config.observation_groups:
            # its own stream, so asking for noisy heights leaves every other draw unchanged
            self.height_noise = HeightNoise(
                config.height_noise, config.num_envs, config.episode_length_steps, config.seed + 1, self.device
            )
        self.rng = np.random.default_rng(config.seed)
        self.gait_clock_factor = float(config.gait_clock_factor)

        idx = self.cassie.indices
        sensor = idx.sensor
        as_long = lambda values: torch.as_tensor(np.asarray(values), dtype=torch.long)  # noqa: E731
        self._motor_qpos, self._motor_qvel = as_long(idx.motor_qpos), as_long(idx.motor_qvel)
        self._joint_qpos, self._joint_qvel = as_long(idx.measured_qpos), as_long(idx.measured_qvel)

        def foot_sensor(kind: str, skip: int = 0) -> torch.Tensor:
            return as_long(
                [np.arange(sensor[f"{side}-foot-{kind}"].start + skip, sensor[f"{side}-foot-{kind}"].stop) for side in SIDES]
            )

        self._foot_force_idx = foot_sensor("contact", skip=1)  # after the "found" count
        self._foot_origin_idx = foot_sensor("origin")
        self._foot_pos_idx = foot_sensor("pos")
        self._foot_vel_idx = foot_sensor("linvel")
        self._foot_axis_idx = foot_sensor("axis")
        self._views = self.physics.torch_views("cpu")

        as_float = lambda values: torch.as_tensor(np.asarray(values), dtype=torch.float32, device=self.device)  # noqa: E731
        self.action_scale = as_float(ACTION_SCALE_RAD)
        self.neutral_targets = as_float(NEUTRAL_TARGETS_RAD)
        self.target_low = as_float(idx.target_range_rad[:, 0])
        self.target_high = as_float(idx.target_range_rad[:, 1])
        self.joint_low = as_float(idx.joint_range_rad[:, 0])
        self.joint_high = as_float(idx.joint_range_rad[:, 1])
        period, stance = config.gait_period_steps, config.stance_ratio
        self.force_clock = as_float(gait.foot_force_clock(period, stance))
        self.velocity_clock = as_float(gait.foot_velocity_clock(period, stance))
        self._home_qpos = self.cassie.home_qpos.copy()
        self._home_ctrl = self.cassie.model.key("home").ctrl.copy()
        self._home_foot_offset = as_float(self.cassie.home_foot_offsets_m)
        self.gait_references: tuple[GaitReference, ...] = self._load_gait_references(config)
        """The ``reference_motion`` term's gait references (``RewardConfig.reference_motion_files``)."""
        self._reference_motor_pos = self._reference_direction = None
        if self.gait_references:
            self._reference_motor_pos = as_float(np.stack([r.motor_pos_rad for r in self.gait_references]))
            self._reference_direction = as_float(np.array([r.direction for r in self.gait_references]))

        n, dev = self.num_envs, self.device
        self.episode_length_buf = torch.zeros(n, dtype=torch.long, device=dev)
        self.commands = torch.zeros(n, 3, device=dev)
        self.command_change_step = torch.full((n,), -1, dtype=torch.long, device=dev)
        self.targets = self.neutral_targets.repeat(n, 1)
        self.previous_targets = self.targets.clone()
        self.air_time = torch.zeros(n, 2, device=dev)
        self.foot_anchor = torch.zeros(n, 2, 3, device=dev)
        """Each foot's world position [m] on the last step it was in contact (its touch-down swing starts there)."""
        self.terrain_difficulty = torch.zeros(n, device=dev)
        """Difficulty each env's current terrain was generated with."""
        self.terrain_type = torch.zeros(n, dtype=torch.long, device=dev)
        """Index into ``TERRAIN_TYPES`` of each env's current terrain."""
        self._field_is_flat = np.ones(n, dtype=bool)
        self.commanded_distance = torch.zeros(n, device=dev)
        """Commanded path length ∫‖(v_x, v_y)_cmd‖ dt of each env's episode so far [m]."""
        self.commanded_displacement = torch.zeros(n, 2, device=dev)
        """Commanded displacement ∫ R(ψ) (v_x, v_y)_cmd dt [m], world frame, with the robot's actual yaw ψ."""
        self.heading_target = torch.zeros(n, device=dev)
        """Commanded heading ψ₀ + ∫ω_cmd dt of each env's episode [rad], ψ₀ its yaw at the reset."""
        self.randomization_factors = torch.ones(n, 4, device=dev)
        self.episode_returns = torch.zeros(n, device=dev)
        self.episode_term_sums = {name: torch.zeros(n, device=dev) for name in config.rewards.TERMS}
        self.diverged_total = 0
        self.state: CassieState
        self.reset()

    # -- public API -------------------------------------------------------------------------
    def reset(self) -> TensorDict:
        """Reset every env and return the observation groups."""
        self._reset_envs(np.arange(self.num_envs))
        return self.get_observations()

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        """Apply actions (num_envs, 10) for one policy step.

        Returns observations (after auto-reset of finished envs), rewards (N,), dones (N,) and
        extras with ``time_outs`` (N,) (bootstrappable ends: time limit, field edge),
        ``terminated`` (N,) (falls and diverged simulations) and ``log`` (episode statistics
        of the envs that finished, per reward term). With ``auto_reset=False`` finished envs
        keep their final state until :meth:`reset_envs`.
        """
        actions = self._check_actions(actions)
        targets = actions * self.action_scale + self.neutral_targets
        ctrl = self._views["ctrl"]
        ctrl.copy_(torch.clamp(targets, self.target_low, self.target_high).to(ctrl.device, ctrl.dtype))
        self.previous_targets, self.targets = self.targets, targets

        diverged_np = self.physics.step()
        self.state = self._read_state()
        phase = self.episode_length_buf % self.config.gait_period_steps
        self.episode_length_buf += 1

        state, cfg = self.state, self.config
        foot_force = torch.linalg.vector_norm(state.foot_force, dim=-1)
        in_contact = foot_force > cfg.rewards.contact_threshold_n
        self.air_time += self.policy_dt_s * (~in_contact)
        first_contact = in_contact & (self.air_time > 0)
        air_time_at_contact = self.air_time.clone()
        self.air_time *= ~in_contact

        failed = (state.pelvis_height < cfg.min_pelvis_height_m) | (state.pelvis_height > cfg.max_pelvis_height_m)
        diverged = torch.as_tensor(diverged_np, device=self.device)
        failed &= ~diverged
        off_field = ~self.terrain.inside(state.base_pos[:, :2], cfg.field_margin_m)
        time_out = ((self.episode_length_buf >= self.max_episode_length) | off_field) & ~failed & ~diverged

        roll, pitch = roll_pitch_from_quat(state.base_quat)
        self.heading_target += self.commands[:, 2] * self.policy_dt_s
        inputs = RewardInputs(
            base_lin_vel=rotate_into_heading(state.base_lin_vel_world, state.yaw),
            base_ang_vel=state.base_ang_vel,
            command=self.commands,
            foot_force=foot_force,
            foot_speed=torch.linalg.vector_norm(state.foot_lin_vel, dim=-1),
            foot_axis=state.foot_axis,
            roll=roll,
            pitch=pitch,
            torque=state.torque,
            targets=self.targets,
            previous_targets=self.previous_targets,
            joint_low=self.joint_low,
            joint_high=self.joint_high,
            force_clock=self.force_clock[:, phase].T,
            velocity_clock=self.velocity_clock[:, phase].T,
            first_contact=first_contact,
            air_time=air_time_at_contact,
            terrain_difficulty=self.terrain_difficulty,
            failed=failed,
            swing_displacement=state.per_foot_in_heading(state.foot_pos - self.foot_anchor),
            gait_period_s=cfg.gait_period_steps * self.policy_dt_s,
            foot_offset=state.feet_from_pelvis - self._home_foot_offset,
            pelvis_height=state.pelvis_height,
            stance_s=cfg.stance_ratio * cfg.gait_period_steps * self.policy_dt_s,
            heading_error=wrap_angle(state.yaw - self.heading_target),
            friction_ratio=self.foot_friction_ratio(),
            motor_pos=state.motor_pos,
            **self._reference_inputs(phase),
        )
        self.foot_anchor = torch.where(in_contact[..., None], state.foot_pos, self.foot_anchor)
        rewards, terms = compute_rewards(inputs, cfg.rewards, self.gait_clock_factor)
        # a diverged env's state is garbage: it earns nothing this step
        rewards = torch.where(diverged, torch.zeros_like(rewards), rewards)
        self.episode_returns += rewards
        for name, value in terms.items():
            self.episode_term_sums[name] += torch.where(diverged, torch.zeros_like(value), value)

        self.commanded_distance += torch.linalg.vector_norm(self.commands[:, :2], dim=-1) * self.policy_dt_s
        # rotating by −ψ takes the heading-frame command to the world frame (its third entry, ω_z, is unused)
        self.commanded_displacement += rotate_into_heading(self.commands, -state.yaw)[:, :2] * self.policy_dt_s
        if self.height_noise is not None:
            self.height_noise.advance(self.episode_length_buf)
        if cfg.commands.resample_during_episode:
            change = self.episode_length_buf == self.command_change_step
            if bool(change.any()):
                ids = torch.nonzero(change).flatten()
                new = sample_commands(self.rng, len(ids), cfg.commands, self._command_difficulty(ids))
                self.commands[ids] = torch.as_tensor(new, dtype=torch.float32, device=self.device)

        dones = failed | time_out | diverged
        extras: dict = {"time_outs": time_out.clone(), "terminated": failed | diverged, "log": {}}
        if bool(dones.any()):
            done_ids = torch.nonzero(dones).flatten()
            extras["log"] = self._episode_log(done_ids, failed, diverged, time_out)
            progressed = episode_progressed(
                cfg.terrain,
                state.base_pos[done_ids, :2],
                self.commanded_distance[done_ids],
                self.commanded_displacement[done_ids],
                failed[done_ids],
            )
            self.curriculum.episode_end(done_ids, progressed, failed[done_ids])
            if self.auto_reset:
                self._reset_envs(done_ids.cpu().numpy())
        extras["log"]["Sim/diverged_total"] = float(self.diverged_total)
        return self.get_observations(), rewards, dones, extras

    def reset_envs(self, env_ids: np.ndarray | torch.Tensor) -> TensorDict:
        """Reset only ``env_ids`` (new randomisation, command and state) and return all observations."""
        self._reset_envs(as_env_ids(env_ids, self.num_envs))
        return self.get_observations()

    def foot_friction_ratio(self) -> torch.Tensor:
        """Per foot, the friction coefficient its contact asks for now (N, 2): |F_t| / F_n of the
        terrain's net force on it about the terrain normal under its sole, 0 below the reward's
        contact threshold [N] (:func:`~perceptive_biped.env.rewards.contact_friction_ratio`)."""
        state = self.state
        normal = self.terrain.normal_at(state.foot_pos[..., :2])
        # MuJoCo's contact sensor reports the force on the terrain; the foot gets its opposite
        return contact_friction_ratio(-state.foot_force, normal, self.config.rewards.contact_threshold_n)

    def set_terrain(self, env_ids: np.ndarray | torch.Tensor, heights_m: np.ndarray) -> None:
        """Give ``env_ids`` new terrain: heights [m] (len(env_ids), rows, cols), rows along +y.

        Writes both the physics fields and the env's height queries; takes effect for contact
        at once and for the spawn height at the envs' next reset. Heights outside the field's
        range raise before anything is written.
        """
        ids = as_env_ids(env_ids, self.num_envs)
        self.physics.set_heights(ids, heights_m)
        self.terrain.set(ids, heights_m)
        self._field_is_flat[ids] = ~np.any(np.asarray(heights_m) != 0, axis=(1, 2))

    def set_env_steps(self, env_steps: int) -> None:
        """Tell the terrain curriculum how many env steps training has taken (next resets use it)."""
        self.curriculum.set_env_steps(env_steps)

    def seed(self, seed: int) -> None:
        """Re-seed every random draw of the env (takes effect from the next reset)."""
        self.rng = np.random.default_rng(seed)
        if self.height_noise is not None:
            self.height_noise.generator.manual_seed(int(seed) + 1)

    def get_observations(self) -> TensorDict:
        """The configured observation groups as a TensorDict of (num_envs, dim) tensors."""
        groups = {}
        for name in self.config.observation_groups:
            groups[name] = getattr(self, f"_observe_{name}")()
        return TensorDict(groups, batch_size=[self.num_envs], device=self.device)

    def set_gait_clock_factor(self, factor: float) -> None:
        """Set c_r ∈ [0, 1]: 1 = clock-based gait rewards, 0 = airtime rewards (the paper's switch)."""
        if not 0.0 <= float(factor) <= 1.0:
            raise ValueError(f"gait clock factor must lie in [0, 1], got {factor!r}")
        self.gait_clock_factor = float(factor)

    # -- internals --------------------------------------------------------------------------
    def _check_actions(self, actions: torch.Tensor) -> torch.Tensor:
        if not isinstance(actions, torch.Tensor):
            actions = torch.as_tensor(np.asarray(actions, dtype=np.float32))
        if actions.shape != (self.num_envs, self.num_actions):
            raise ValueError(
                f"actions must have shape ({self.num_envs}, {self.num_actions}), got {tuple(actions.shape)}"
            )
        actions = actions.to(device=self.device, dtype=torch.float32)
        finite = torch.isfinite(actions).all(dim=1)
        if not bool(finite.all()):
            bad = torch.nonzero(~finite).flatten().tolist()
            raise ValueError(f"actions contain NaN or inf for envs {bad[:10]}{'...' if len(bad) > 10 else ''}")
        return actions

    @staticmethod
    def _load_gait_references(config: EnvConfig) -> tuple[GaitReference, ...]:
        """The configured gait references, each checked against this env's gait clock, and their
        directions pairwise at least 90° apart so that their 45° command gates do not overlap."""
        period = config.gait_period_steps
        stance = gait.stance_steps(period, config.stance_ratio)
        names = config.rewards.reference_motion_files
        references = tuple(load_reference(name) for name in names)
        for name, reference in zip(names, references):
            if (reference.period_steps, reference.stance_steps) != (period, stance):
                raise ValueError(
                    f"gait reference {name!r} has a {reference.period_steps}-step period with "
                    f"{reference.stance_steps} stance steps; this env's clock has {period} and {stance}"
                )
        for (first, first_reference), (second, second_reference) in itertools.combinations(zip(names, references), 2):
            cosine = float(np.dot(first_reference.direction, second_reference.direction))
            if cosine > 1e-6:
                raise ValueError(
                    f"gait references {first!r} and {second!r} point {math.degrees(math.acos(min(cosine, 1.0))):.0f}° apart; "
                    "references must be at least 90° apart, so that each command is shaped by at most one"
                )
        return references

    def _reference_inputs(self, phase: torch.Tensor) -> dict[str, torch.Tensor | None]:
        """Per env, the motor positions [rad] at clock step ``phase`` and the unit direction of the
        gait reference whose direction is nearest the command (``RewardInputs`` fields)."""
        if self._reference_motor_pos is None:
            return {"reference_motor_pos": None, "reference_direction": None}
        nearest = (self.commands[:, :2] @ self._reference_direction.T).argmax(dim=1)
        return {"reference_motor_pos": self._reference_motor_pos[nearest, phase], "reference_direction": self._reference_direction[nearest]}

    def _read_state(self) -> CassieState:
        v = self._views
        # copies: the physics buffers change at the next step (float32 Warp buffers would alias)
        qpos = v["qpos"].to(self.device, torch.float32, copy=True)
        qvel = v["qvel"].to(self.device, torch.float32, copy=True)
        sensors = v["sensordata"].to(self.device, torch.float32, copy=True)
        quat = qpos[:, 3:7]
        return CassieState(
            base_pos=qpos[:, :3],
            base_quat=quat,
            base_lin_vel_world=qvel[:, :3],
            base_ang_vel=qvel[:, 3:6],
            motor_pos=qpos[:, self._motor_qpos],
            motor_vel=qvel[:, self._motor_qvel],
            joint_pos=qpos[:, self._joint_qpos],
            joint_vel=qvel[:, self._joint_qvel],
            foot_force=sensors[:, self._foot_force_idx],
            foot_origin=sensors[:, self._foot_origin_idx],
            foot_pos=sensors[:, self._foot_pos_idx],
            foot_lin_vel=sensors[:, self._foot_vel_idx],
            foot_axis=sensors[:, self._foot_axis_idx],
            torque=v["actuator_force"].to(self.device, torch.float32, copy=True),
            yaw=yaw_from_quat(quat),
            pelvis_height=qpos[:, 2] - self.terrain.height_at(qpos[:, None, :2])[:, 0],
        )

    def _reset_envs(self, env_ids: np.ndarray) -> None:
        env_ids = np.asarray(env_ids, dtype=np.int64)
        count = len(env_ids)
        if count == 0:
            return
        cfg = self.config
        indices = self.cassie.indices
        params = sample_parameters(
            self.rng, count, self.cassie.nominal, cfg.randomization, pelvis_body=indices.pelvis_body,
            contact_geoms=(indices.terrain_geom, tuple(indices.foot_geoms.tolist())),
        )
        self.physics.set_parameters(env_ids, **params.fields)
        damped = self.cassie.nominal["dof_damping"] > 0
        factors = np.stack(
            [
                params.friction_factor,
                params.mass_factor.mean(axis=1),
                params.mass_factor[:, self.cassie.indices.pelvis_body],
                params.damping_factor[:, damped].mean(axis=1),
            ],
            axis=1,
        )
        ids = torch.as_tensor(env_ids, device=self.device)
        self.randomization_factors[ids] = torch.as_tensor(factors, dtype=torch.float32, device=self.device)

        if cfg.terrain.enabled:
            self._regenerate_terrain(env_ids, ids)
        qpos = np.repeat(self._home_qpos[None], count, axis=0)
        spawn_height = self.terrain.height_at(torch.zeros(count, 1, 2, device=self.device), ids)[:, 0]
        qpos[:, 2] += spawn_height.cpu().numpy()

        self.episode_length_buf[ids] = 0
        self.targets[ids] = self.neutral_targets
        self.previous_targets[ids] = self.neutral_targets
        self.air_time[ids] = 0.0
        self.commanded_distance[ids] = 0.0
        self.commanded_displacement[ids] = 0.0
        self.episode_returns[ids] = 0.0
        for sums in self.episode_term_sums.values():
            sums[ids] = 0.0
        commands = sample_commands(self.rng, count, cfg.commands, self._command_difficulty(ids))
        self.commands[ids] = torch.as_tensor(commands, dtype=torch.float32, device=self.device)
        qvel = np.zeros((count, self.physics.qvel.shape[1]))
        # the free joint's linear velocity is in the world frame, which the home pose's heading matches
        qvel[:, :2] = cfg.reset_speed_fraction * commands[:, :2]
        self.physics.reset(env_ids, qpos, qvel, np.repeat(self._home_ctrl[None], count, 0))
        change = self.rng.integers(1, cfg.episode_length_steps, size=count)
        self.command_change_step[ids] = torch.as_tensor(change, device=self.device)
        if self.height_noise is not None:
            self.height_noise.reset(ids)
        self.state = self._read_state()
        self.foot_anchor[ids] = self.state.foot_pos[ids]
        self.heading_target[ids] = self.state.yaw[ids]

    def _command_difficulty(self, ids: torch.Tensor) -> np.ndarray | None:
        """Terrain difficulty [0, 1] of the episodes of ``ids`` as the command distribution reads it:
        the episode's level, 0 on flat ground (a ``flat`` terrain type, or terrain disabled). None
        when the distribution does not read it, so resets skip the device-to-host copy."""
        if self.config.commands.backward_speed_at_full_difficulty_m_s is None:
            return None
        if not self.config.terrain.enabled:
            return np.zeros(len(ids))
        flat = self.terrain_type[ids] == TERRAIN_TYPES.index("flat")
        return torch.where(flat, 0.0, self.terrain_difficulty[ids]).cpu().numpy().astype(np.float64)

    def _regenerate_terrain(self, env_ids: np.ndarray, ids: torch.Tensor) -> None:
        """Draw each reset env's terrain type and build it at its curriculum difficulty."""
        names, probabilities = self.config.terrain.probabilities()
        choice = self.rng.choice(len(names), size=len(env_ids), p=probabilities)
        type_index = torch.as_tensor([TERRAIN_TYPES.index(names[c]) for c in choice], device=self.device)
        self.curriculum.draw_for_reset(ids, self.rng, type_index)
        difficulty = self.curriculum.difficulty[ids].cpu().numpy()
        field = self.config.model.height_field
        changed, heights = [], []
        for k, env in enumerate(env_ids):
            flat = names[choice[k]] == "flat" or difficulty[k] == 0.0
            if flat and self._field_is_flat[env]:
                continue  # nothing to write: the field is already flat
            heights.append(np.zeros((field.num_vertices,) * 2) if flat else generate_terrain(names[choice[k]], self.rng, field, float(difficulty[k])))
            changed.append(env)
        if changed:
            self.set_terrain(np.array(changed), np.stack(heights))
        self.terrain_type[ids] = type_index
        self.terrain_difficulty[ids] = torch.as_tensor(difficulty, dtype=torch.float32, device=self.device)

    def _episode_log(
        self, done_ids: torch.Tensor, failed: torch.Tensor, diverged: torch.Tensor, time_out: torch.Tensor
    ) -> dict[str, float]:
        diverged_now = int(diverged.sum())
        self.diverged_total += diverged_now
        lengths = self.episode_length_buf[done_ids].float()
        log = {
            "Episode/length_steps": float(lengths.mean()),
            "Episode/return": float(self.episode_returns[done_ids].mean()),
            "Episode/fall_fraction": float(failed[done_ids].float().mean()),
            "Episode/time_out_fraction": float(time_out[done_ids].float().mean()),
            "Sim/diverged_step": float(diverged_now),
            "Terrain/mean_difficulty": float(self.terrain_difficulty[done_ids].mean()),
        }
        for name, sums in self.episode_term_sums.items():
            log[f"Episode_Reward/{name}"] = float((sums[done_ids] / lengths).mean())
        fell = failed[done_ids].float()
        # which command the robot falls under (the one in force when the episode ended)
        kinds = command_kind(self.commands[done_ids])
        for index in torch.unique(kinds).tolist():
            log[f"Command/fall_fraction_{COMMAND_KINDS[index]}"] = float(fell[kinds == index].mean())
        if self.config.terrain.enabled:  # which terrain type makes the robot fall
            types = self.terrain_type[done_ids]
            for index in torch.unique(types).tolist():
                log[f"Terrain/fall_fraction_{TERRAIN_TYPES[index]}"] = float(fell[types == index].mean())
        return log

    def _observe_proprioception(self) -> torch.Tensor:
        s = self.state
        clock_phase = (self.episode_length_buf % self.config.gait_period_steps).float()
        angle = 2 * torch.pi * clock_phase / self.config.gait_period_steps
        clock = torch.stack((torch.sin(angle), torch.sin(angle + torch.pi)), dim=-1)
        return torch.cat(
            (
                s.motor_pos,
                s.motor_vel,
                s.joint_pos,
                s.joint_vel,
                heading_frame_quat(s.base_quat),
                s.base_ang_vel,
                self.commands,
                clock,
            ),
            dim=-1,
        )

    def _observe_heights(self) -> torch.Tensor:
        s = self.state
        heights = self.height_sampler.sample(s.foot_origin[..., :2], s.yaw, s.base_pos[:, 2])
        return heights.reshape(self.num_envs, HEIGHTS_DIM)

    def _observe_noisy_heights(self) -> torch.Tensor:
        s = self.state
        noisy = self.height_noise.sample(self.height_sampler, s.foot_origin[..., :2], s.yaw, s.base_pos[:, 2])
        return noisy.reshape(self.num_envs, HEIGHTS_DIM)

    def _observe_privileged(self) -> torch.Tensor:
        s = self.state
        foot_vel = s.per_foot_in_heading(s.foot_lin_vel)
        return torch.cat(
            (
                rotate_into_heading(s.base_lin_vel_world, s.yaw),
                s.pelvis_height[:, None],
                s.foot_force.reshape(self.num_envs, 6),
                foot_vel.reshape(self.num_envs, 6),
                s.feet_from_pelvis.reshape(self.num_envs, 6),
                self.randomization_factors,
            ),
            dim=-1,
        )

    def _observe_friction(self) -> torch.Tensor:
        return self.randomization_factors[:, :1].clone()
