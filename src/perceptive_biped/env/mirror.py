"""Left–right mirror maps of observations and actions (reflection through the sagittal x–z plane).

Mirroring a Cassie state swaps the legs and reflects y: the left leg takes the right leg's joint
angles, hip roll and hip yaw negated (``MIRROR_SIGNS_PER_LEG``: the menagerie model gives both
legs the same roll and yaw axes, and mirrored pitch axes); a vector (x, y, z) becomes
(x, −y, z); a pseudo-vector such as an angular velocity becomes (−x, y, −z); a quaternion
(w, x, y, z) becomes (w, −x, y, −z); the command (v_x, v_y, ω_z) becomes (v_x, −v_y, −ω_z).
The gait clock moves half a period, because the mirrored left foot does what the right foot
did half a period later: (sin 2πφ, sin 2π(φ + ½)) swaps its two entries.

Each map is a signed permutation of the last axis (an involution: mirroring twice is the
identity), so it costs one gather and one multiply on tensors of any leading shape. They feed
the recurrent mirror loss in :mod:`perceptive_biped.training.mirror`; the test suite checks them
against states mirrored in MuJoCo itself.
"""

from __future__ import annotations

import functools

import numpy as np
import torch
from tensordict import TensorDict

from perceptive_biped.env.cassie_env import PROPRIOCEPTION_LAYOUT
from perceptive_biped.env.reference import MIRROR_SIGNS_PER_LEG
from perceptive_biped.sensing.pattern import RING_POINTS

MEASURED_JOINT_SIGNS_PER_LEG = np.array([1.0, 1.0, 1.0])
"""Shin, tarsus and foot encoders: pitch-axis joints, mirrored by swapping legs alone."""
MIRRORABLE_GROUPS = ("proprioception", "heights", "noisy_heights", "friction")
"""Observation groups with a mirror map (the critic-only ``privileged`` group has none: the
mirror loss acts on the actor)."""


def _swap_legs(signs_per_leg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index and sign of a leg-swapping map over (left block, right block)."""
    leg = len(signs_per_leg)
    index = np.concatenate([np.arange(leg, 2 * leg), np.arange(leg)])
    return index, np.concatenate([signs_per_leg, signs_per_leg])


def _proprioception_map() -> tuple[np.ndarray, np.ndarray]:
    """Signed permutation of the 44-d proprioception, block by block of
    ``cassie_env.PROPRIOCEPTION_LAYOUT`` (a block missing here, or of another size, is refused
    rather than mirrored wrongly)."""
    motors = _swap_legs(MIRROR_SIGNS_PER_LEG)
    joints = _swap_legs(MEASURED_JOINT_SIGNS_PER_LEG)
    by_block = {
        "motor_pos": motors,
        "motor_vel": motors,
        "joint_pos": joints,
        "joint_vel": joints,
        "pelvis_quat_heading": (np.arange(4), np.array([1.0, -1.0, 1.0, -1.0])),
        "pelvis_ang_vel": (np.arange(3), np.array([-1.0, 1.0, -1.0])),  # a pseudo-vector
        "command": (np.arange(3), np.array([1.0, -1.0, -1.0])),
        "clock": (np.array([1, 0]), np.array([1.0, 1.0])),  # half a period on
    }
    blocks = []
    for name, size, _ in PROPRIOCEPTION_LAYOUT:
        if name not in by_block or len(by_block[name][0]) != size:
            raise ValueError(f"no {size}-entry mirror map for proprioception block {name!r}")
        blocks.append(by_block[name])
    return _concatenate(blocks)


def _heights_map() -> tuple[np.ndarray, np.ndarray]:
    """Signed permutation of the 2 × 318 foot height samples: swap feet, reflect each ring.

    Point p of a ring of n points sits at angle 2πp/n − π/2 (``sensing.pattern``); reflecting
    y negates the angle, which lands on point (n/2 − p) mod n (every ring has an even count)."""
    if any(count % 2 for count in RING_POINTS):
        raise ValueError(f"the ring pattern must have an even point count per ring to mirror, got {RING_POINTS}")
    ring_index, start = [], 0
    for count in RING_POINTS:
        ring_index.append(start + (count // 2 - np.arange(count)) % count)
        start += count
    per_foot = np.concatenate(ring_index)
    index = np.concatenate([per_foot + start, per_foot])
    return index, np.ones(2 * start)


def _concatenate(blocks: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    indices, signs, offset = [], [], 0
    for index, sign in blocks:
        indices.append(index + offset)
        signs.append(sign)
        offset += len(index)
    return np.concatenate(indices), np.concatenate(signs)


@functools.cache
def _maps() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    return {
        "proprioception": _proprioception_map(),
        "heights": _heights_map(),
        "noisy_heights": _heights_map(),
        "friction": (np.array([0]), np.array([1.0])),  # a scalar per env: unchanged
        "actions": _swap_legs(MIRROR_SIGNS_PER_LEG),
    }


@functools.cache
def _map_tensors(kind: str, device: torch.device, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """``_maps()[kind]`` as tensors on ``device``, made once: the rollout mirrors every step."""
    index, signs = _maps()[kind]
    return torch.as_tensor(index, device=device), torch.as_tensor(signs, dtype=dtype, device=device)


def check_mirrorable(groups: list[str] | tuple[str, ...]) -> None:
    """Raise ``ValueError`` naming the observation ``groups`` that have no mirror map."""
    unknown = [g for g in groups if g not in MIRRORABLE_GROUPS]
    if unknown:
        raise ValueError(f"observation groups {unknown} have no mirror map; mirrorable: {list(MIRRORABLE_GROUPS)}")


def mirror_vector(values: torch.Tensor, kind: str) -> torch.Tensor:
    """Mirror the last axis of ``values`` (…, D) as the observation group or ``"actions"`` ``kind``.

    Units are unchanged (rad, rad/s, m, m/s, unitless actions). Raises ``ValueError`` for a kind
    without a map or a last axis of the wrong size.
    """
    maps = _maps()
    if kind not in maps:
        raise ValueError(f"no mirror map for {kind!r}; mirrorable: {sorted(maps)}")
    if values.shape[-1] != len(maps[kind][0]):
        raise ValueError(f"{kind} to mirror must have {len(maps[kind][0])} entries in its last axis, got shape {tuple(values.shape)}")
    index, signs = _map_tensors(kind, values.device, values.dtype)
    return values.index_select(-1, index) * signs


def mirror_actions(actions: torch.Tensor) -> torch.Tensor:
    """Mirror policy actions (…, 10): legs swapped, hip roll and yaw negated.

    Exact for PD targets too, because the neutral targets and action scales are themselves
    mirror-symmetric (``robot.cassie.NEUTRAL_TARGETS_RAD``)."""
    return mirror_vector(actions, "actions")


def mirror_observations(obs: TensorDict, groups: list[str] | tuple[str, ...]) -> TensorDict:
    """A new TensorDict with each of ``groups`` mirrored (any batch shape); other keys are left out.

    Raises ``ValueError`` naming a group that has no mirror map (``MIRRORABLE_GROUPS``)."""
    check_mirrorable(groups)
    return TensorDict({g: mirror_vector(obs[g], g) for g in groups}, batch_size=obs.batch_size, device=obs.device)
