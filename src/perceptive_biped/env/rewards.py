"""Reward terms: one small pure function per term, each returning a (num_envs,) tensor.

Formulas are the paper's (section "Reward"), with the reference code's action-limit term and
the DESIGN.md §1 decisions: ω-reward at zero command exp(−5ω²); airtime gated on the
commanded xy speed (norm); foot orientation with absolute values; action-limit penalty on the
unclipped PD targets with per-leg ranges. Weights live in :class:`RewardConfig`; the clock
terms are scaled by the gait-clock factor c_r and the airtime terms by (1 − c_r).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

import torch

from perceptive_biped.env.config import RewardConfig


@dataclasses.dataclass
class RewardInputs:
    """Everything the reward terms read, for N envs (units in brackets).

    Attributes:
        base_lin_vel: pelvis linear velocity in the heading frame (N, 3) [m/s].
        base_ang_vel: pelvis angular velocity in the body frame (N, 3) [rad/s].
        command: (v_x, v_y, ω_z) in the heading frame (N, 3) [m/s, m/s, rad/s].
        foot_force: contact-force norm per foot (N, 2) [N].
        foot_speed: foot linear speed per foot (N, 2) [m/s].
        foot_axis: unit heel→toe vector per foot in world (N, 2, 3).
        roll, pitch: pelvis roll and pitch (N,) [rad].
        torque: actuator torques (N, 10) [N·m].
        targets: PD targets of this step before clipping (N, 10) [rad].
        previous_targets: PD targets of the previous step (N, 10) [rad].
        joint_low, joint_high: joint ranges the targets should respect (10,) [rad].
        force_clock, velocity_clock: k_frc, k_vel of this step's phase per foot (N, 2).
        first_contact: feet that touched down this step after being in the air (N, 2) bool.
        air_time: air time accumulated before that touch-down (N, 2) [s].
        terrain_difficulty: curriculum factor per env (N,) in [0, 1].
        failed: envs that fell this step (N,) bool.
        swing_displacement: per foot, its position now minus its position on the last step it was in
            contact, in the heading frame (N, 2, 3) [m]; read at ``first_contact``, it is how far that
            swing carried the foot.
        gait_period_s: the gait clock's period [s].
        foot_offset: per foot, its position relative to the pelvis minus the same at the home pose, in
            the heading frame (N, 2, 3) [m]: how far the foot is from where it stands under its hip.
        pelvis_height: pelvis height above the terrain under it (N,) [m].
        stance_s: how long each foot is in stance per gait period [s].
        heading_error: pelvis yaw minus the commanded heading ψ₀ + ∫ω_cmd dt, wrapped to (−π, π]
            (N,) [rad], ψ₀ the yaw at the episode's start.
        friction_ratio: per foot, the friction coefficient its contact asks for, |F_t| / F_n of the
            terrain's net force on it about the terrain normal under it, 0 off the ground (N, 2)
            (:func:`contact_friction_ratio`).
        motor_pos: motor positions (N, 10) [rad], ``MOTOR_NAMES`` order.
        reference_motor_pos: per env, the motor positions of the gait reference nearest its command
            at this step's clock phase (N, 10) [rad], or None without a reference
            (``reference_motion`` then pays 0).
        reference_direction: per env, that reference command's unit (v_x, v_y) direction (N, 2),
            heading frame; given, with ``motor_pos``, whenever ``reference_motor_pos`` is.
    """

    base_lin_vel: torch.Tensor
    base_ang_vel: torch.Tensor
    command: torch.Tensor
    foot_force: torch.Tensor
    foot_speed: torch.Tensor
    foot_axis: torch.Tensor
    roll: torch.Tensor
    pitch: torch.Tensor
    torque: torch.Tensor
    targets: torch.Tensor
    previous_targets: torch.Tensor
    joint_low: torch.Tensor
    joint_high: torch.Tensor
    force_clock: torch.Tensor
    velocity_clock: torch.Tensor
    first_contact: torch.Tensor
    air_time: torch.Tensor
    terrain_difficulty: torch.Tensor
    failed: torch.Tensor
    swing_displacement: torch.Tensor
    gait_period_s: float
    foot_offset: torch.Tensor
    pelvis_height: torch.Tensor
    stance_s: float
    heading_error: torch.Tensor
    friction_ratio: torch.Tensor
    motor_pos: torch.Tensor | None = None
    reference_motor_pos: torch.Tensor | None = None
    reference_direction: torch.Tensor | None = None


def contact_friction_ratio(force: torch.Tensor, normal: torch.Tensor, min_normal_n: float) -> torch.Tensor:
    """|F_t| / F_n per foot: the friction coefficient the contact force ``force`` (..., 3) [N] needs
    against a surface of unit normal ``normal`` (..., 3), with F_n = F·n and F_t = F − F_n·n; 0 where
    F_n ≤ ``min_normal_n`` [N] (a foot in the air or barely touching, whose ratio is noise).

    With the foot's net contact force this is what a single contact carrying it would need: a
    foot sliding under friction μ sits at μ, and a foot stands only where μ is at least its ratio.
    """
    normal_force = (force * normal).sum(-1)
    tangential = torch.linalg.vector_norm(force - normal_force[..., None] * normal, dim=-1)
    loaded = normal_force > min_normal_n
    return torch.where(loaded, tangential / torch.clamp(normal_force, min=min_normal_n), torch.zeros_like(normal_force))


def foot_frc(x: RewardInputs, cfg: RewardConfig) -> torch.Tensor:
    """Σ_f tanh(π·k_frc,f·F_f/300): penalises foot force during swing."""
    return torch.tanh(math.pi * x.force_clock * x.foot_force / cfg.foot_force_scale_n).sum(-1)


def foot_vel(x: RewardInputs, cfg: RewardConfig) -> torch.Tensor:
    """Σ_f tanh(π·k_vel,f·u_f/2.5): penalises foot speed during stance."""
    return torch.tanh(math.pi * x.velocity_clock * x.foot_speed / cfg.foot_speed_scale_m_s).sum(-1)


def clock_constant(x: RewardInputs, cfg: RewardConfig) -> torch.Tensor:
    """The constant 1 of the clock phase (paper's +0.2 · c_r)."""
    return torch.ones_like(x.roll)


def foot_airtime(x: RewardInputs, cfg: RewardConfig) -> torch.Tensor:
    """Σ_f (t_air,f − 0.5)·[first contact_f], only while a walking command is given (‖c_xy‖ > 0.01)."""
    walking = torch.linalg.vector_norm(x.command[:, :2], dim=-1) > 0.01
    paid = ((x.air_time - cfg.airtime_target_s) * x.first_contact).sum(-1)
    return paid * walking


def single_foot(x: RewardInputs, cfg: RewardConfig) -> torch.Tensor:
    """1 when exactly one foot carries more than the contact threshold."""
    return ((x.foot_force > cfg.contact_threshold_n).sum(-1) == 1).to(x.roll.dtype)


def _along_command(x: RewardInputs) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Planar command c_xy (N, 2) [m/s], pelvis velocity v_xy (N, 2) [m/s], f = c·v / ‖c‖² (N,), the
    velocity along the command as a fraction of the commanded speed (0 at zero command), and whether
    the command is to stand (N,) (c_xy = 0).

    For the paper's unit-speed commands f is c·v; the division lets slower commands
    (``CommandConfig.min_speed_m_s``) ask for their own speed.
    """
    command, velocity = x.command[:, :2], x.base_lin_vel[:, :2]
    return command, velocity, _fraction_of_command(velocity, command), (command**2).sum(-1) == 0


def _fraction_of_command(vector: torch.Tensor, command: torch.Tensor) -> torch.Tensor:
    """v·c / ‖c‖² over the last axis (broadcast): the part of ``vector`` along ``command`` in units of
    the command's own length (0 for a zero command)."""
    return (vector * command).sum(-1) / torch.clamp((command**2).sum(-1), min=1e-12)


def lin_vel(x: RewardInputs, cfg: RewardConfig) -> torch.Tensor:
    """Velocity along the command: exp(−2.5‖v‖²) at zero command, 1 at or beyond it, else
    exp(−2(f − 1)²) with f = c·v / ‖c‖² (c·v for the paper's unit commands)."""
    _, velocity, fraction, standing = _along_command(x)
    still = torch.exp(-2.5 * (velocity**2).sum(-1))
    moving = torch.where(fraction >= 1.0, torch.ones_like(fraction), torch.exp(-2.0 * (fraction - 1.0) ** 2))
    return torch.where(standing, still, moving)


def ang_vel(x: RewardInputs, cfg: RewardConfig) -> torch.Tensor:
    """Yaw rate: exp(−5ω²) at zero command, 1 at or beyond it, else exp(−2(c_ω·ω − 1)²)."""
    command, omega = x.command[:, 2], x.base_ang_vel[:, 2]
    along = command * omega
    standing = torch.exp(-5.0 * omega**2)
    moving = torch.where(along >= 1.0, torch.ones_like(along), torch.exp(-2.0 * (along - 1.0) ** 2))
    return torch.where(command == 0, standing, moving)


def lin_ort_vel(x: RewardInputs, cfg: RewardConfig) -> torch.Tensor:
    """exp(−5‖v − (c·v / ‖c‖²)c‖) [v in m/s]: penalises velocity orthogonal to the commanded direction."""
    command, velocity, fraction, _ = _along_command(x)
    return torch.exp(-5.0 * torch.linalg.vector_norm(velocity - fraction[:, None] * command, dim=-1))


def foot_orient(x: RewardInputs, cfg: RewardConfig) -> torch.Tensor:
    """exp(−1.5(|ẑ·ψ_l| + |ẑ·ψ_r|))·(1 − c) + c: flat feet, relaxed as terrain difficulty c rises."""
    tilt = x.foot_axis[..., 2].abs().sum(-1)
    c = x.terrain_difficulty
    return torch.exp(-1.5 * tilt) * (1.0 - c) + c


def pelvis_motion(x: RewardInputs, cfg: RewardConfig) -> torch.Tensor:
    """exp(−(v_z² + ω_x² + ω_y²)): penalises pelvis bobbing and rocking."""
    v_z = x.base_lin_vel[:, 2]
    return torch.exp(-(v_z**2 + x.base_ang_vel[:, 0] ** 2 + x.base_ang_vel[:, 1] ** 2))


def pelvis_orient(x: RewardInputs, cfg: RewardConfig) -> torch.Tensor:
    """exp(−3(|roll| + |pitch|)): keeps the pelvis level."""
    return torch.exp(-3.0 * (x.roll.abs() + x.pitch.abs()))


def torque(x: RewardInputs, cfg: RewardConfig) -> torch.Tensor:
    """exp(−0.02·mean|τ|) with τ in N·m."""
    return torch.exp(-0.02 * x.torque.abs().mean(-1))


def action(x: RewardInputs, cfg: RewardConfig) -> torch.Tensor:
    """exp(−5·mean|a_t − a_{t−1}|) on the PD targets [rad]."""
    return torch.exp(-5.0 * (x.targets - x.previous_targets).abs().mean(-1))


def action_limit(x: RewardInputs, cfg: RewardConfig) -> torch.Tensor:
    """−Σ_j (excess of the unclipped target beyond joint j's range) [rad]."""
    above = torch.clamp(x.targets - x.joint_high, min=0.0)
    below = torch.clamp(x.joint_low - x.targets, min=0.0)
    return -(above + below).sum(-1)


def termination(x: RewardInputs, cfg: RewardConfig) -> torch.Tensor:
    """−1 on a fall (weight 0 by default, as the reference)."""
    return -x.failed.to(x.roll.dtype)


def lin_vel_mse(x: RewardInputs, cfg: RewardConfig) -> torch.Tensor:
    """exp(−2.5‖c_xy − v_xy‖²) (weight 0 by default, as the reference)."""
    return torch.exp(-2.5 * ((x.command[:, :2] - x.base_lin_vel[:, :2]) ** 2).sum(-1))


def lin_vel_linear(x: RewardInputs, cfg: RewardConfig) -> torch.Tensor:
    """clip(c·v / ‖c‖², −1, 1) for a walking command c_xy [m/s], 0 at zero command (dimensionless).

    The velocity along the command as a fraction of the commanded speed: −1 walking at that speed
    the opposite way, 1 at or beyond it. Linear in between, unlike ``lin_vel`` and ``lin_vel_mse``.
    """
    _, _, fraction, standing = _along_command(x)
    return torch.where(standing, torch.zeros_like(fraction), torch.clamp(fraction, -1.0, 1.0))


def ang_vel_linear(x: RewardInputs, cfg: RewardConfig) -> torch.Tensor:
    """clip(ω / c_ω, −1, 1) for a yaw-rate command c_ω ≠ 0 [rad/s], 0 at zero yaw command (dimensionless).

    The yaw rate ω as a fraction of the commanded one: −1 turning at that rate the wrong way, 1 at or
    beyond it. Linear in between, unlike ``ang_vel``, whose exp kernel pays a policy that turns at
    0.4 of the command half as much as one that turns fully, and one that does not turn at all 0.14.
    """
    # the one-axis case of lin_vel_linear's fraction, 0 at a zero command
    return torch.clamp(_fraction_of_command(x.base_ang_vel[:, 2:3], x.command[:, 2:3]), -1.0, 1.0)


def swing_progress(x: RewardInputs, cfg: RewardConfig) -> torch.Tensor:
    """Σ_f clip(d_f·c / (‖c‖²·T), −1, 1)·[first contact_f] for a walking command c_xy, 0 at zero command.

    d_f is the xy distance [m] foot f's swing just carried it (``swing_displacement``) and T the gait
    period [s]: walking at the commanded speed, each foot travels ‖c‖·T per swing, so a full stride
    along the command earns 1 and a stride against it −1. Stepping in place earns 0, which is what
    the exp-shaped velocity terms cannot tell apart from leaning back until the robot falls.
    """
    command, _, _, standing = _along_command(x)
    # d·c / ‖c‖² [s] is how long the commanded velocity takes to cover d along it; a full stride takes T
    fraction = torch.clamp(_fraction_of_command(x.swing_displacement[..., :2], command[:, None]) / x.gait_period_s, -1.0, 1.0)
    paid = (fraction * x.first_contact).sum(-1)
    return torch.where(standing, torch.zeros_like(paid), paid)


def foot_placement(x: RewardInputs, cfg: RewardConfig) -> torch.Tensor:
    """Σ_f clip(o_f·c / (‖c‖²·T_s/2), −1, 1)·[first contact_f] for a walking command c_xy, 0 at zero command.

    o_f is where foot f touched down relative to its stance point under the hip [m] (``foot_offset``)
    and T_s the stance time [s]. Raibert's neutral point for walking at ‖c‖ is ‖c‖·T_s/2 ahead of the
    hip along the command: landing there or further earns 1, under the hip 0, as far behind it −1. A
    backward lean that plants the feet in front of the pelvis under a backward command pays −1 per
    touch-down.
    """
    command, _, _, standing = _along_command(x)
    # o·c / ‖c‖² [s] is how long the commanded velocity takes to cover o along it
    fraction = torch.clamp(_fraction_of_command(x.foot_offset[..., :2], command[:, None]) / (0.5 * x.stance_s), -1.0, 1.0)
    paid = (fraction * x.first_contact).sum(-1)
    return torch.where(standing, torch.zeros_like(paid), paid)


def pelvis_height(x: RewardInputs, cfg: RewardConfig) -> torch.Tensor:
    """1 at or above ``pelvis_height_target_m``, else exp(−((h − target)/scale)²) with h, target and
    scale in m: an upright pelvis, at every command."""
    below = torch.clamp(cfg.pelvis_height_target_m - x.pelvis_height, min=0.0)
    return torch.exp(-((below / cfg.pelvis_height_scale_m) ** 2))


def heading(x: RewardInputs, cfg: RewardConfig) -> torch.Tensor:
    """exp(−(δ/s)²) with δ the heading error [rad] and s ``heading_scale_rad``: 1 on the commanded
    heading, e⁻¹ at s off it, at every command."""
    return torch.exp(-((x.heading_error / cfg.heading_scale_rad) ** 2))


def friction_excess(friction_ratio: torch.Tensor, free_share: float) -> torch.Tensor:
    """Σ_f clip(μ_f − μ_free, 0, 1) over the last axis (feet): how much more friction than
    ``free_share`` the contacts ask for, each foot's share capped at 1 (dimensionless)."""
    return torch.clamp(friction_ratio - free_share, 0.0, 1.0).sum(-1)


def friction_demand(x: RewardInputs, cfg: RewardConfig) -> torch.Tensor:
    """−Σ_f clip(μ_f − μ_free, 0, 1), μ_f the friction coefficient foot f's contact asks for
    (``friction_ratio``) and μ_free ``friction_demand_free``: stance forces that would slide on a
    more slippery surface cost in proportion to how much more friction they need."""
    return -friction_excess(x.friction_ratio, cfg.friction_demand_free)


REFERENCE_COMMAND_COS = math.cos(math.radians(45.0))
"""``reference_motion`` pays only while the walking command is within 45° of the reference's."""


def reference_motion(x: RewardInputs, cfg: RewardConfig) -> torch.Tensor:
    """exp(−mean_j (q_j − q_ref,j(φ))² / σ²) while the command points the reference's way, else 0.

    q are the 10 motor positions [rad], q_ref(φ) the gait reference's at this step's clock phase φ
    and σ ``reference_motion_scale_rad`` [rad]: 1 on the reference, e⁻¹ at an RMS error of σ. The
    gate is a walking command c_xy within 45° of the reference direction d (c·d ≥ ‖c‖ cos 45°),
    so a backward reference shapes backward walking and nothing else. With several references,
    each env's inputs carry the one nearest its command.
    """
    if x.reference_motor_pos is None:
        return torch.zeros_like(x.roll)
    command = x.command[:, :2]
    speed = torch.linalg.vector_norm(command, dim=-1)
    along = (command * x.reference_direction).sum(-1)
    gate = (speed > 0) & (along >= REFERENCE_COMMAND_COS * speed)
    squared = ((x.motor_pos - x.reference_motor_pos) ** 2).mean(-1)
    return torch.exp(-squared / cfg.reference_motion_scale_rad**2) * gate


REWARD_TERMS: dict[str, Callable[[RewardInputs, RewardConfig], torch.Tensor]] = {
    name: globals()[name] for name in RewardConfig.TERMS
}


def compute_rewards(
    inputs: RewardInputs, config: RewardConfig, gait_clock_factor: float
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Total reward (N,) and each weighted term (N,) (terms with weight 0 are skipped)."""
    terms: dict[str, torch.Tensor] = {}
    total = torch.zeros_like(inputs.roll)
    for name, weight in config.weights().items():
        if name in config.CLOCK_TERMS:
            weight *= gait_clock_factor
        elif name in config.AIRTIME_TERMS:
            weight *= 1.0 - gait_clock_factor
        if weight == 0.0:
            continue
        value = weight * REWARD_TERMS[name](inputs, config)
        terms[name] = value
        total = total + value
    return total, terms
