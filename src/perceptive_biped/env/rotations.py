"""Quaternion and frame helpers on batched torch tensors (quaternions are (w, x, y, z))."""

from __future__ import annotations

import torch


def quat_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product ``a ⊗ b`` of (..., 4) quaternions."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        dim=-1,
    )


def wrap_angle(angle: torch.Tensor) -> torch.Tensor:
    """Angles [rad] wrapped to (−π, π]."""
    return torch.pi - torch.remainder(torch.pi - angle, 2 * torch.pi)


def yaw_from_quat(quat: torch.Tensor) -> torch.Tensor:
    """Heading [rad] of (..., 4) quaternions: the z angle of extrinsic x-y-z Euler angles."""
    w, x, y, z = quat.unbind(-1)
    return torch.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def roll_pitch_from_quat(quat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Roll and pitch [rad] of (..., 4) quaternions (extrinsic x-y-z Euler angles)."""
    w, x, y, z = quat.unbind(-1)
    roll = torch.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = torch.asin(torch.clamp(2.0 * (w * y - z * x), -1.0, 1.0))
    return roll, pitch


def heading_frame_quat(quat: torch.Tensor) -> torch.Tensor:
    """``q_yaw⁻¹ ⊗ q``: orientation with the heading removed (DESIGN.md §1), sign-fixed w ≥ 0."""
    half_yaw = 0.5 * yaw_from_quat(quat)
    zeros = torch.zeros_like(half_yaw)
    inverse_yaw = torch.stack((torch.cos(half_yaw), zeros, zeros, -torch.sin(half_yaw)), dim=-1)
    result = quat_multiply(inverse_yaw, quat)
    return torch.where(result[..., :1] < 0, -result, result)


def rotate_into_heading(vec_world: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Express world (..., 3) vectors in the heading frame of the given yaw [rad] (z unchanged)."""
    cos, sin = torch.cos(yaw), torch.sin(yaw)
    x, y, z = vec_world.unbind(-1)
    return torch.stack((cos * x + sin * y, -sin * x + cos * y, z), dim=-1)
