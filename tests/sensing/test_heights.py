"""The 318-point foot pattern and height sampling against MuJoCo's kinematics and mj_ray."""

import math

import mujoco
import numpy as np
import pytest
import torch

from perceptive_biped.env import CassieEnv, EnvConfig
from perceptive_biped.sensing import RING_POINTS, RING_RADII_M, foot_pattern


def test_pattern_rings_and_ordering():
    pattern = foot_pattern()
    assert pattern.shape == (318, 2)
    radii = np.linalg.norm(pattern, axis=1)
    start = 0
    for radius, count in zip(RING_RADII_M, RING_POINTS):
        np.testing.assert_allclose(radii[start : start + count], radius)
        start += count
    np.testing.assert_allclose(pattern[0], [0.0, -0.08], atol=1e-12)  # p = 0: the robot's right
    np.testing.assert_allclose(pattern[2], [0.08, 0.0], atol=1e-12)  # a quarter turn later: forward


def test_heights_on_flat_ground_are_minus_the_pelvis_height():
    env = CassieEnv(EnvConfig(num_envs=2, num_threads=1, observation_groups=("heights",)))
    heights = env.get_observations()["heights"].numpy()
    np.testing.assert_allclose(heights, -env.physics.qpos[:, 2:3].repeat(636, 1), atol=1e-6)


def test_heights_on_rough_terrain_match_mj_ray_at_the_rotated_pattern():
    env = CassieEnv(EnvConfig(num_envs=2, num_threads=1, observation_groups=("heights",)))
    rng = np.random.default_rng(0)
    n = env.physics.field_shape[0]
    rough = rng.uniform(-0.05, 0.05, (1, n, n))
    rough[0, :, 180:200] += 0.3  # a step ahead of the spawn
    env.set_terrain(np.array([1]), rough)
    yaw = 0.7
    qpos = env.cassie.home_qpos.copy()
    yaw_quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(yaw_quat, np.array([0.0, 0.0, 1.0]), yaw)
    mujoco.mju_mulQuat(qpos[3:7], yaw_quat, env.cassie.home_qpos[3:7])
    qpos[2] += 0.3
    env.physics.reset(np.array([1]), qpos[None], np.zeros((1, env.cassie.model.nv)), env.cassie.model.key("home").ctrl[None])
    env.state = env._read_state()
    heights = env.get_observations()["heights"][1].numpy().reshape(2, 318)

    model = env.physics.models[1]
    data = env.physics.get_data(1)
    terrain_only = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)
    geom = np.array([-1], dtype=np.int32)
    pattern = foot_pattern()
    checked = 0
    for foot, body in enumerate(env.cassie.indices.foot_bodies):
        centre = data.xpos[body]
        for k in range(0, 318, 7):
            offset = np.zeros(3)
            mujoco.mju_rotVecQuat(offset, np.array([*pattern[k], 0.0]), yaw_quat)
            x, y = centre[0] + offset[0], centre[1] + offset[1]
            distance = mujoco.mj_ray(model, data, np.array([x, y, 5.0]), np.array([0, 0, -1.0]), terrain_only, 1, -1, geom)
            assert heights[foot, k] == pytest.approx(5.0 - distance - data.qpos[2], abs=1e-3)
            checked += 1
    assert checked > 80
    assert heights.max() - heights.min() > 0.25  # the step is in view
    assert math.isclose(float(env.state.yaw[1]), yaw, abs_tol=1e-5)


def test_set_terrain_rejects_out_of_range_heights_without_writing():
    env = CassieEnv(EnvConfig(num_envs=1, num_threads=1))
    before = env.terrain.heights.clone()
    with pytest.raises(ValueError, match="outside"):
        env.set_terrain(np.array([0]), np.full((1, *env.physics.field_shape), 5.0))
    assert torch.equal(env.terrain.heights, before)
