"""Exactly-N-episode evaluation of a policy in the batched environment.

Every env runs exactly one episode (no auto-reset, so short failed episodes are not
over-represented, unlike the reference's benchmark), with a fixed command, no domain
randomisation, deterministic actions and a fresh recurrent state. Metrics per episode:

* ``success`` — no fall in the episode (the paper's definition);
* ``pass`` — success and the pelvis ended beyond ``far_edge_x_m`` (when an obstacle is given);
* ``mean_speed`` — mean world-frame forward velocity v_x [m/s] while alive (or, with ``along``, the
  mean velocity along a given direction: world-frame (v_x, v_y) [m/s] and the pelvis yaw rate ω_z
  [rad/s] projected on it);
* ``mean_abs_torque`` — mean |τ| over the 10 motors and the steps alive [N·m].

Aggregates are means with standard errors of the mean.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from perceptive_biped.env.cassie_env import CassieEnv
from perceptive_biped.env.config import CommandConfig, DomainRandomizationConfig, EnvConfig
from perceptive_biped.env.rotations import roll_pitch_from_quat, rotate_into_heading, wrap_angle
from perceptive_biped.robot.cassie import CassieModelConfig, HeightFieldConfig

EVALUATION_FIELD = HeightFieldConfig(half_extent_m=11.0)
"""Evaluation fields are larger than training ones (±11 m): 300 steps at up to 1.3 m/s stay on them,
so a fast policy's episodes are not cut short by the field edge."""
from perceptive_biped.terrain.curriculum import TerrainConfig

FORWARD_ONLY = CommandConfig(
    zero=0.0, turn_in_place=0.0, forward=1.0, backward=0.0, left=0.0, right=0.0, random_heading=0.0, resample_during_episode=False
)

WALK_CHECK_COMMANDS = {
    "forward": (1.0, 0.0, 0.0),
    "backward": (-1.0, 0.0, 0.0),
    "left": (0.0, 1.0, 0.0),
    "right": (0.0, -1.0, 0.0),
    "turn_left": (0.0, 0.0, 1.0),
    "turn_right": (0.0, 0.0, -1.0),
}
"""The walk check's constant commands (v_x [m/s], v_y [m/s], ω_z [rad/s]): the command mix's walking
and turning cases at its unit speed and yaw rate (``CommandConfig`` defaults)."""


@dataclasses.dataclass
class EpisodeResults:
    """Per-episode arrays (length N) and their aggregates."""

    success: np.ndarray
    passed: np.ndarray | None
    mean_speed: np.ndarray
    mean_abs_torque: np.ndarray
    length_steps: np.ndarray
    trace: dict[str, np.ndarray] | None = None
    randomization_factors: np.ndarray | None = None
    """(N, 4) each episode's domain-randomisation factors, columns ``RANDOMIZATION_FACTOR_NAMES``
    (friction, mean body mass, pelvis mass, mean damping; all 1 on the nominal robot)."""
    clipped_target_fraction: np.ndarray | None = None
    """(N, 10) per episode and motor (``MOTOR_NAMES`` order), the fraction of its steps whose PD
    target the policy put beyond the target range, so that the clip decided the torque."""
    heading_change_rad: np.ndarray | None = None
    """(N,) each episode's pelvis yaw at its end (or fall) minus its yaw at the start, wrapped to
    (−π, π] [rad]: the drift that the heading-frame commands leave unchecked."""

    def summary(self) -> dict[str, float]:
        """Means and standard errors of the mean."""

        def mean_sem(values: np.ndarray) -> tuple[float, float]:
            values = np.asarray(values, dtype=float)
            sem = float(values.std(ddof=1) / np.sqrt(len(values))) if len(values) > 1 else 0.0
            return float(values.mean()), sem

        out = {"episodes": int(len(self.success))}
        for name, values in (("success", self.success), ("speed", self.mean_speed), ("torque", self.mean_abs_torque)):
            mean, sem = mean_sem(values)
            key = {"success": "success_rate", "speed": "mean_speed", "torque": "mean_abs_torque"}[name]
            out[key], out[f"{name}_sem"] = mean, sem
        if self.passed is not None:
            out["pass_rate"], out["pass_sem"] = mean_sem(self.passed)
        out["mean_length_steps"] = float(np.mean(self.length_steps))
        return out


def evaluation_env_config(
    episodes: int,
    seed: int,
    groups: tuple[str, ...],
    sim_hz: float = 2000.0,
    num_threads: int = 0,
    randomize: bool = False,
    sim_backend: str = "mujoco",
    device: str = "cpu",
    pd_target_margin_rad: float = 0.0,
) -> EnvConfig:
    """Env config for evaluation: forward 1 m/s, 2 kHz physics, a ±11 m field, flat until set.

    Without randomisation every episode on the same terrain is the same simulation; ``randomize``
    draws masses, damping and friction per episode from ``seed`` so episodes differ.
    ``sim_backend``/``device`` pick the physics (``mujoco`` on CPU, or ``warp`` on a GPU).
    ``pd_target_margin_rad`` [rad] is how far PD targets may pass the joint limits
    (:class:`~perceptive_biped.robot.cassie.CassieModelConfig`): give the one the policy trained with.
    """
    return EnvConfig(
        num_envs=episodes,
        seed=seed,
        num_threads=num_threads,
        sim_backend=sim_backend,
        device=device,
        model=CassieModelConfig(sim_hz=sim_hz, height_field=EVALUATION_FIELD, pd_target_margin_rad=pd_target_margin_rad),
        commands=FORWARD_ONLY,
        randomization=DomainRandomizationConfig(enabled=randomize),
        terrain=TerrainConfig(enabled=False),
        observation_groups=groups,
    )


def walk_check_env(policy, episodes: int, seed: int) -> CassieEnv:
    """The walk check's env for ``policy`` (an :class:`EvalPolicy`): ``episodes`` seeded,
    domain-randomised episodes on flat ground at 2 kHz, no auto-reset, the policy's PD target margin."""
    config = evaluation_env_config(episodes, seed, policy.groups, randomize=True, pd_target_margin_rad=policy.pd_target_margin_rad)
    return CassieEnv(config, auto_reset=False)


def run_episodes(
    policy,
    env: CassieEnv,
    heights_m: np.ndarray | None = None,
    far_edge_x_m: float | None = None,
    command_profile: np.ndarray | None = None,
    record: bool = False,
    along: tuple[float, float, float] | None = None,
    on_step: Callable[[CassieEnv, np.ndarray], None] | None = None,
) -> EpisodeResults:
    """Run one episode in every env of ``env`` with ``policy`` (an :class:`EvalPolicy`).

    ``heights_m`` is one field (rows, cols) for every env or one per env (N, rows, cols); None keeps
    the fields. ``command_profile`` (T, 3) sets every env's command at each step. With ``record``,
    the result carries ``trace``: commanded and actual (heading-frame v_x, v_y [m/s], ω_z [rad/s])
    velocities per step, (T, N, 3) each, the alive mask (T, N), the pelvis height above the terrain
    ``pelvis_height_m``, its height above the lower foot sole ``pelvis_above_feet_m`` [m], pitch
    ``pelvis_pitch_rad`` (positive nose down) and roll ``pelvis_roll_rad`` (T, N), and
    the feet's xy positions relative to the pelvis in the heading frame ``foot_offset_m`` (T, N, 2
    feet, 2: forward, left) [m]. ``along`` (a, b, w) makes
    ``mean_speed`` the mean of a·v_x + b·v_y [m/s] + w·ω_z [rad/s], world-frame v_x, v_y and the
    pelvis yaw rate ω_z (default (1, 0, 0): forward velocity v_x). ``on_step(env, standing)`` is
    called after every step with the ids of the envs whose episode has not ended in a fall, to
    read what the summary does not keep (contact forces, say).
    """
    n = env.num_envs
    if heights_m is not None:
        heights = np.asarray(heights_m)
        env.set_terrain(np.arange(n), heights if heights.ndim == 3 else np.repeat(heights[None], n, axis=0))
    policy.to(env.device)
    obs = env.reset()
    # read now: with auto-reset on, an env that falls redraws them for an episode nobody counts
    factors = env.randomization_factors.cpu().numpy().copy()
    start_yaw = env.state.yaw.clone()
    policy.reset(n)
    device = env.device
    alive = torch.ones(n, dtype=torch.bool, device=device)
    failed = torch.zeros(n, dtype=torch.bool, device=device)
    speed_sum = torch.zeros(n, device=device)
    torque_sum = torch.zeros(n, device=device)
    clipped_steps = torch.zeros(n, env.targets.shape[1], device=device)
    steps = torch.zeros(n, device=device)
    trace_keys = ("commanded", "actual", "alive", "pelvis_height_m", "pelvis_above_feet_m", "pelvis_pitch_rad", "pelvis_roll_rad", "foot_offset_m")
    trace = {key: [] for key in trace_keys}
    projection = torch.as_tensor((1.0, 0.0, 0.0) if along is None else along, dtype=torch.float32, device=device)
    if projection.shape != (3,) or not torch.isfinite(projection).all():
        raise ValueError(f"along must be 3 finite numbers (v_x, v_y, ω_z weights), got {along!r}")
    for t in range(env.max_episode_length):
        if command_profile is not None:
            env.commands[:] = torch.as_tensor(command_profile[t], dtype=torch.float32, device=device)
            obs = env.get_observations()  # the policy sees the new command
        commanded = env.commands.clone()
        actions = policy.act(obs)
        obs, _, dones, extras = env.step(actions)
        if record:
            # heading frame, like the commands: world-frame v_y would pick up v_x sin(heading drift)
            actual = rotate_into_heading(env.state.base_lin_vel_world, env.state.yaw)
            actual[:, 2] = env.state.base_ang_vel[:, 2]
            trace["commanded"].append(commanded.cpu().numpy())
            trace["actual"].append(actual.cpu().numpy())
            trace["alive"].append(alive.cpu().numpy().copy())
            state = env.state
            trace["pelvis_height_m"].append(state.pelvis_height.cpu().numpy().copy())
            roll, pitch = roll_pitch_from_quat(state.base_quat)
            trace["pelvis_above_feet_m"].append((state.base_pos[:, 2] - state.foot_pos[:, :, 2].min(dim=1).values).cpu().numpy())
            trace["pelvis_pitch_rad"].append(pitch.cpu().numpy())
            trace["pelvis_roll_rad"].append(roll.cpu().numpy())
            offset = rotate_into_heading(state.foot_pos - state.base_pos[:, None], state.yaw[:, None])
            trace["foot_offset_m"].append(offset[..., :2].cpu().numpy())
        world_velocity = torch.cat([env.state.base_lin_vel_world[:, :2], env.state.base_ang_vel[:, 2:3]], dim=-1)
        speed_sum += torch.where(alive, world_velocity @ projection, 0.0)
        torque_sum += torch.where(alive, env.state.torque.abs().mean(-1), 0.0)
        clipped_steps += (((env.targets < env.target_low) | (env.targets > env.target_high)) & alive[:, None]).float()
        steps += alive.float()
        failed |= alive & extras["terminated"]
        if on_step is not None:
            on_step(env, torch.nonzero(alive & ~extras["terminated"]).flatten().cpu().numpy())
        alive &= ~dones
        if not alive.any() and not record:
            break
    passed = None
    if far_edge_x_m is not None:
        passed = (~failed & (env.state.base_pos[:, 0] > far_edge_x_m)).cpu().numpy()
    results = EpisodeResults(
        success=(~failed).cpu().numpy(),
        passed=passed,
        mean_speed=(speed_sum / steps.clamp(min=1)).cpu().numpy(),
        mean_abs_torque=(torque_sum / steps.clamp(min=1)).cpu().numpy(),
        length_steps=steps.cpu().numpy(),
        randomization_factors=factors,
        clipped_target_fraction=(clipped_steps / steps.clamp(min=1)[:, None]).cpu().numpy(),
        # an env that ended keeps its final state (auto_reset off), so this is its last yaw
        heading_change_rad=wrap_angle(env.state.yaw - start_yaw).cpu().numpy(),
    )
    if record:
        results.trace = {k: np.stack(v) for k, v in trace.items()}
    return results


TRACE_COLUMNS = (
    "step",
    "alive_fraction",
    "velocity_along",
    "pelvis_height_m",
    "pelvis_pitch_deg",
    "left_foot_forward_m",
    "right_foot_forward_m",
    "left_foot_left_m",
    "right_foot_left_m",
)
"""Columns of :func:`trace_means`: the policy step, the fraction of episodes not yet fallen, then
means over those episodes: heading-frame velocity along the command [m/s, rad/s for turns], pelvis
height [m] and pitch [deg, positive nose down], and each foot's position relative to the pelvis in
the heading frame [m]."""


def trace_means(trace: dict[str, np.ndarray], along: tuple[float, float, float]) -> np.ndarray:
    """Per-step means over the episodes still standing of a ``run_episodes(record=True)`` trace.

    Returns a (T, len(TRACE_COLUMNS)) array; the means are NaN at steps where every episode has
    fallen. ``along`` weighs the heading-frame (v_x, v_y, ω_z) as in :func:`run_episodes`.
    """
    alive = trace["alive"]
    count = alive.sum(axis=1)

    def mean(values: np.ndarray) -> np.ndarray:
        total = np.where(alive, values, 0.0).sum(axis=1)
        return np.divide(total, count, out=np.full(len(count), np.nan), where=count > 0)

    feet = trace["foot_offset_m"]
    columns = [
        np.arange(len(alive)),
        count / alive.shape[1],
        mean(trace["actual"] @ np.asarray(along, dtype=float)),
        mean(trace["pelvis_height_m"]),
        mean(np.degrees(trace["pelvis_pitch_rad"])),
        mean(feet[:, :, 0, 0]),
        mean(feet[:, :, 1, 0]),
        mean(feet[:, :, 0, 1]),
        mean(feet[:, :, 1, 1]),
    ]
    return np.stack(columns, axis=1)


def flat_walk_check(
    checkpoint: Path,
    episodes: int = 50,
    seed: int = 0,
    min_speed_m_s: float | None = None,
    direction: str = "forward",
    speed: float = 1.0,
    trace_dir: Path | None = None,
) -> dict:
    """The learning proof: a constant command on flat ground, exactly ``episodes`` episodes at 2 kHz.

    ``direction`` names the command (``WALK_CHECK_COMMANDS``: forward, backward, left, right at
    ``speed`` m/s, turn_left, turn_right at ``speed`` rad/s) or is ``all``, which runs each and
    returns ``{"directions": {name: result}}``. Episodes differ by their domain randomisation
    (masses, damping, friction drawn from ``seed``; every direction gets the same draws). An episode
    counts as walking when it does not fall and its mean velocity along the unit command
    (``mean_speed``: world-frame m/s, the robot starting to face world +x, or rad/s of yaw for the
    turns) is ≥ ``min_speed_m_s`` (None: 0.7 × ``speed``). With ``trace_dir``, each direction also
    writes ``trace_dir/walk_check_trace_<direction>.csv``: the per-step :func:`trace_means`
    (``TRACE_COLUMNS``), to see how and when episodes fall.
    """
    from perceptive_biped.evaluation.policies import load_eval_policy
    from perceptive_biped.training.checkpoint import load_checkpoint

    if direction != "all" and direction not in WALK_CHECK_COMMANDS:
        raise ValueError(f"unknown walk-check direction {direction!r}; allowed: {(*WALK_CHECK_COMMANDS, 'all')}")
    if not (math.isfinite(speed) and 0.0 < speed <= 5.0):
        raise ValueError(f"walk-check speed must lie in (0, 5] m/s or rad/s, got {speed!r}")
    if min_speed_m_s is None:
        min_speed_m_s = 0.7 * speed
    policy = load_eval_policy(checkpoint)
    config = load_checkpoint(Path(checkpoint))["config"]

    def check(name: str) -> dict:
        # a fresh env per direction: every direction sees the same seeded randomisation draws
        env = walk_check_env(policy, episodes, seed)
        unit = WALK_CHECK_COMMANDS[name]
        command = tuple(speed * component for component in unit)
        profile = np.tile(command, (env.max_episode_length, 1))
        results = run_episodes(policy, env, command_profile=profile, along=unit, record=trace_dir is not None)
        if trace_dir is not None:
            Path(trace_dir).mkdir(parents=True, exist_ok=True)
            np.savetxt(
                Path(trace_dir) / f"walk_check_trace_{name}.csv",
                trace_means(results.trace, unit),
                delimiter=",",
                header=",".join(TRACE_COLUMNS),
                comments="",
                fmt="%.5g",
            )
        walking = results.success & (results.mean_speed >= min_speed_m_s)
        return {"direction": name, "command": list(command), "walking_fraction": float(walking.mean()), **results.summary()}

    head = {"checkpoint": str(checkpoint), "env_steps_trained": config.get("env_steps"), "min_speed_m_s": min_speed_m_s}
    if direction == "all":
        return {**head, "directions": {name: check(name) for name in WALK_CHECK_COMMANDS}}
    return {**head, **check(direction)}
