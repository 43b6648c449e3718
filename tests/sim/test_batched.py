"""Batched physics against plain MuJoCo, per-env isolation and divergence handling."""

import mujoco
import numpy as np
import pytest

from perceptive_biped.robot import CassieModel
from perceptive_biped.sim import BatchedPhysics


@pytest.fixture(scope="module")
def cassie():
    return CassieModel()


def test_batched_step_matches_a_plain_mujoco_loop(cassie):
    physics = BatchedPhysics(cassie, num_envs=3, num_threads=2)
    rng = np.random.default_rng(1)
    targets = cassie.model.key("home").ctrl + rng.normal(0, 0.1, (3, 10))
    physics.ctrl[:] = targets
    for _ in range(4):
        physics.step()
    for env in range(3):
        data = mujoco.MjData(cassie.model)
        mujoco.mj_resetDataKeyframe(cassie.model, data, 0)
        data.ctrl[:] = targets[env]
        mujoco.mj_step(cassie.model, data, nstep=4 * physics.substeps)
        np.testing.assert_array_equal(physics.qpos[env], data.qpos)
        np.testing.assert_array_equal(physics.qvel[env], data.qvel)


def test_per_env_parameters_and_terrain_are_isolated(cassie):
    physics = BatchedPhysics(cassie, num_envs=3, num_threads=2)
    heavier = cassie.nominal["body_mass"] * 1.5
    physics.set_parameters(np.array([1]), body_mass=heavier[None])
    raised = np.full((1, *physics.field_shape), 0.2)
    physics.set_heights(np.array([2]), raised)
    home = np.repeat(cassie.home_qpos[None], 3, 0)
    home[2, 2] += 0.2
    physics.reset(np.arange(3), home, np.zeros((3, cassie.model.nv)), np.repeat(cassie.model.key("home").ctrl[None], 3, 0))
    for _ in range(10):
        physics.step()
    np.testing.assert_array_equal(physics.parameters("body_mass")[0], cassie.nominal["body_mass"])
    np.testing.assert_allclose(physics.parameters("body_mass")[1], heavier)
    # env 2 stands on terrain 0.2 m higher: same motion, shifted up by 0.2 m
    assert physics.qpos[2, 2] - physics.qpos[0, 2] == pytest.approx(0.2, abs=2e-3)
    assert physics.qpos[1, 2] != pytest.approx(physics.qpos[0, 2], abs=1e-4)


def test_reset_sets_state_and_recomputes_sensors(cassie):
    physics = BatchedPhysics(cassie, num_envs=2, num_threads=1)
    for _ in range(5):
        physics.step()
    qpos = cassie.home_qpos.copy()
    qpos[:2] = [0.3, -0.2]
    physics.reset(np.array([1]), qpos[None], np.zeros((1, cassie.model.nv)), cassie.model.key("home").ctrl[None])
    np.testing.assert_array_equal(physics.qpos[1], qpos)
    assert physics.time[1] == pytest.approx(1.0e3)
    data = mujoco.MjData(cassie.model)
    data.qpos[:] = qpos
    data.ctrl[:] = cassie.model.key("home").ctrl
    mujoco.mj_forward(cassie.model, data)
    np.testing.assert_allclose(physics.sensordata[1], data.sensordata, atol=1e-9)


def test_a_diverging_env_is_reported_and_the_others_continue(cassie):
    physics = BatchedPhysics(cassie, num_envs=3, num_threads=2)
    physics.qvel[1, :] = np.nan
    reference = BatchedPhysics(cassie, num_envs=3, num_threads=2)
    diverged = physics.step()
    reference.step()
    assert diverged.tolist() == [False, True, False]
    assert 1 in physics.last_report.errors
    np.testing.assert_array_equal(physics.qpos[[0, 2]], reference.qpos[[0, 2]])


def test_bad_arguments_are_rejected(cassie):
    with pytest.raises(ValueError, match="num_envs"):
        BatchedPhysics(cassie, num_envs=0)
    physics = BatchedPhysics(cassie, num_envs=2, num_threads=1)
    with pytest.raises(ValueError, match="unknown per-env parameter"):
        physics.set_parameters(np.array([0]), actuator_gear=np.zeros((1, 10, 6)))
    with pytest.raises(ValueError, match="shape"):
        physics.set_heights(np.array([0]), np.zeros((1, 5, 5)))
    with pytest.raises(IndexError, match="env ids"):
        physics.set_heights(np.array([7]), np.zeros((1, *physics.field_shape)))
    before = physics.models[0].hfield_data.copy()
    with pytest.raises(ValueError, match="outside"):
        physics.set_heights(np.array([0]), np.full((1, *physics.field_shape), 9.0))
    np.testing.assert_array_equal(physics.models[0].hfield_data, before)
