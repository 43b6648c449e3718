"""The edited Cassie model against MuJoCo itself and the original Menagerie model."""

from pathlib import Path

import mujoco
import mujoco_menagerie
import numpy as np
import pytest

from perceptive_biped.robot import (
    MOTOR_NAMES,
    NEUTRAL_TARGETS_RAD,
    CassieModel,
    CassieModelConfig,
    HeightFieldConfig,
    pd_torque,
    per_motor,
)
from perceptive_biped.robot.cassie import PD_KD_PER_LEG, PD_KP_PER_LEG


@pytest.fixture(scope="module")
def cassie():
    return CassieModel()


def sole_capsule(model: mujoco.MjModel, body: int) -> int:
    """The collision capsule of a foot body: the sole the foot sites copy."""
    return next(g for g in range(model.ngeom) if model.geom_bodyid[g] == body and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE)


@pytest.fixture(scope="module")
def original():
    path = Path(mujoco_menagerie.get("agility_cassie").path()) / "cassie.xml"
    return mujoco.MjModel.from_xml_path(str(path))


def test_torque_limits_are_gear_times_motor_limits(cassie, original):
    for name in MOTOR_NAMES:
        expected = original.actuator(name).gear[0] * original.actuator(name).ctrlrange[1]
        assert cassie.model.actuator(name).forcerange == pytest.approx([-expected, expected])
        assert cassie.model.actuator(name).gear[0] == 1.0
    assert cassie.indices.torque_limit_nm == pytest.approx(per_motor((112.5, 112.5, 195.2, 195.2, 45.0)))


def test_target_ranges_are_joint_ranges_in_radians(cassie, original):
    for name in MOTOR_NAMES:
        joint = original.actuator(name).trnid[0]
        assert cassie.model.actuator(name).ctrlrange == pytest.approx(original.jnt_range[joint])
    # right hip roll is mirrored: [-22.5°, 15°]
    assert cassie.model.actuator("right-hip-roll").ctrlrange == pytest.approx(np.deg2rad([-22.5, 15.0]))


def test_indices_keep_the_joint_ranges_apart_from_the_target_ranges(cassie, original):
    joints = [original.actuator(n).trnid[0] for n in MOTOR_NAMES]
    np.testing.assert_allclose(cassie.indices.joint_range_rad, original.jnt_range[joints])
    np.testing.assert_allclose(cassie.indices.target_range_rad, cassie.indices.joint_range_rad)  # margin 0


def test_a_pd_target_margin_widens_the_target_range_and_lets_the_pd_push_past_a_limit(cassie, original):
    wide = CassieModel(CassieModelConfig(pd_target_margin_rad=0.5))
    joints = [original.actuator(n).trnid[0] for n in MOTOR_NAMES]
    np.testing.assert_allclose(wide.indices.target_range_rad, original.jnt_range[joints] + [-0.5, 0.5])
    np.testing.assert_allclose(wide.indices.joint_range_rad, original.jnt_range[joints])
    knee = MOTOR_NAMES.index("left-knee")
    joint = wide.model.actuator("left-knee").trnid[0]
    qadr, vadr = wide.model.jnt_qposadr[joint], wide.model.jnt_dofadr[joint]
    forces = {}
    for name, built in (("clipped", cassie), ("wide", wide)):
        data = mujoco.MjData(built.model)
        mujoco.mj_resetDataKeyframe(built.model, data, 0)
        data.ctrl[:] = NEUTRAL_TARGETS_RAD
        data.ctrl[knee] = original.jnt_range[joints[knee]][1] + 0.3  # 0.3 rad past the knee's extension limit
        mujoco.mj_forward(built.model, data)
        forces[name] = data.actuator_force[knee]
        q, qdot = data.qpos[qadr], data.qvel[vadr]
    kp, kd = PD_KP_PER_LEG[3], PD_KD_PER_LEG[3]
    limit = original.jnt_range[joints[knee]][1]
    # MuJoCo clamps ctrl to ctrlrange before the PD law: at margin 0 the target stops at the limit
    assert forces["clipped"] == pytest.approx(kp * (limit - q) - kd * qdot, rel=1e-9)
    assert forces["wide"] == pytest.approx(kp * (limit + 0.3 - q) - kd * qdot, rel=1e-9)
    assert forces["wide"] - forces["clipped"] == pytest.approx(kp * 0.3, rel=1e-9)  # 28.8 N·m more


def test_pd_torques_match_the_pd_law_with_saturation(cassie):
    model = cassie.model
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    kp, kd = per_motor(PD_KP_PER_LEG), per_motor(PD_KD_PER_LEG)
    joints = [model.actuator(n).trnid[0] for n in MOTOR_NAMES]
    qadr = np.array([model.jnt_qposadr[j] for j in joints])
    vadr = np.array([model.jnt_dofadr[j] for j in joints])
    saturated = 0
    for _ in range(50):
        mujoco.mj_resetDataKeyframe(model, data, 0)
        data.qpos[qadr] += rng.normal(0, 0.3, 10)
        data.qvel[vadr] = rng.normal(0, 5.0, 10)
        low, high = model.actuator_ctrlrange.T
        data.ctrl[:] = rng.uniform(low, high)
        mujoco.mj_forward(model, data)
        expected = pd_torque(data.ctrl, data.qpos[qadr], data.qvel[vadr], kp, kd, cassie.indices.torque_limit_nm)
        np.testing.assert_allclose(data.actuator_force, expected, rtol=1e-9, atol=1e-9)
        saturated += int((np.abs(expected) >= cassie.indices.torque_limit_nm - 1e-9).sum())
    assert saturated > 0, "the random states must exercise the torque limits"


def test_timestep_and_substeps_follow_the_config():
    config = CassieModelConfig(sim_hz=1000.0, policy_hz=40.0)
    assert CassieModel(config).model.opt.timestep == pytest.approx(1e-3)
    assert config.substeps == 25
    assert CassieModelConfig().substeps == 50


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"sim_hz": 1500.0}, "whole number"),
        ({"sim_hz": -1.0}, "sim_hz"),
        ({"kp": (1.0, 2.0)}, "kp"),
        ({"kd": (1.0, 1.0, 1.0, 1.0, -1.0)}, "kd"),
        ({"pd_target_margin_rad": -0.1}, "pd_target_margin_rad"),
        ({"pd_target_margin_rad": float("nan")}, "pd_target_margin_rad"),
        ({"pd_target_margin_rad": float("inf")}, "pd_target_margin_rad"),
    ],
)
def test_invalid_model_configs_are_rejected(kwargs, message):
    with pytest.raises(ValueError, match=message):
        CassieModelConfig(**kwargs)


@pytest.mark.parametrize(
    "kwargs, message",
    [({"cell_m": 0.0}, "cell_m"), ({"half_extent_m": 8.01}, "whole number"), ({"min_height_m": 3.0}, "max_height_m")],
)
def test_invalid_height_field_configs_are_rejected(kwargs, message):
    with pytest.raises(ValueError, match=message):
        HeightFieldConfig(**kwargs)


def test_height_field_replaces_the_plane_and_is_flat_at_zero(cassie):
    model = cassie.model
    assert not any(model.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE for g in range(model.ngeom))
    field = cassie.config.height_field
    assert model.hfield_nrow[0] == model.hfield_ncol[0] == field.num_vertices == 321
    elevation = model.geom_pos[cassie.indices.terrain_geom][2] + model.hfield_size[0][2] * model.hfield_data
    np.testing.assert_allclose(elevation, 0.0, atol=1e-6)
    with pytest.raises(ValueError, match="outside"):
        field.data_from_heights(np.array([3.5]))


def test_home_pose_stands_on_the_field_with_neutral_targets(cassie):
    data = mujoco.MjData(cassie.model)
    mujoco.mj_resetDataKeyframe(cassie.model, data, 0)
    np.testing.assert_allclose(data.ctrl, NEUTRAL_TARGETS_RAD)
    mujoco.mj_step(cassie.model, data, nstep=20)
    feet = {cassie.model.geom_bodyid[c.geom2] for c in data.contact[: data.ncon]} | {
        cassie.model.geom_bodyid[c.geom1] for c in data.contact[: data.ncon]
    }
    assert set(cassie.indices.foot_bodies.tolist()) <= feet


def test_foot_sensors_against_mujoco_contacts_and_geometry(cassie):
    model = cassie.model
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_step(model, data, nstep=100)
    mujoco.mj_forward(model, data)
    sensor = cassie.indices.sensor
    terrain = cassie.indices.terrain_geom
    force6 = np.zeros(6)
    for side, body in zip(("left", "right"), cassie.indices.foot_bodies):
        total = np.zeros(3)
        for i, contact in enumerate(data.contact[: data.ncon]):
            geoms = {contact.geom1, contact.geom2}
            if terrain in geoms and body in {model.geom_bodyid[g] for g in geoms}:
                mujoco.mj_contactForce(model, data, i, force6)
                total += contact.frame.reshape(3, 3).T @ force6[:3]
        reading = data.sensordata[sensor[f"{side}-foot-contact"]]
        assert reading[0] >= 1
        np.testing.assert_allclose(np.linalg.norm(reading[1:4]), np.linalg.norm(total), rtol=1e-6)
        capsule = sole_capsule(model, body)
        np.testing.assert_allclose(data.sensordata[sensor[f"{side}-foot-axis"]], data.geom_xmat[capsule].reshape(3, 3)[:, 2], atol=1e-9)
        np.testing.assert_allclose(data.sensordata[sensor[f"{side}-foot-pos"]], data.geom_xpos[capsule], atol=1e-9)


def test_home_foot_offsets_are_the_sole_capsules_under_the_hips_in_the_pelvis_frame(cassie):
    model = cassie.model
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_forward(model, data)
    pelvis_rotation = np.zeros(9)
    mujoco.mju_quat2Mat(pelvis_rotation, data.qpos[3:7])
    for side, body, offset in zip(("left", "right"), cassie.indices.foot_bodies, cassie.home_foot_offsets_m):
        capsule = sole_capsule(model, body)
        np.testing.assert_allclose(offset, pelvis_rotation.reshape(3, 3).T @ (data.geom_xpos[capsule] - data.qpos[:3]), atol=1e-9)
    left, right = cassie.home_foot_offsets_m
    np.testing.assert_allclose(left * [1, -1, 1], right, atol=1e-6)  # a symmetric stance
    assert 0.1 < left[1] < 0.2 and abs(left[0]) < 0.02 and left[2] < -0.9  # hip-wide, under the pelvis


def test_foot_axis_points_heel_to_toe_forward_in_the_home_pose(cassie):
    data = mujoco.MjData(cassie.model)
    mujoco.mj_resetDataKeyframe(cassie.model, data, 0)
    mujoco.mj_forward(cassie.model, data)
    for side in ("left", "right"):
        axis = data.sensordata[cassie.indices.sensor[f"{side}-foot-axis"]]
        assert axis[0] > 0.99 and abs(axis[2]) < 0.05


def test_training_copies_have_no_visual_geoms_and_identical_dynamics():
    visual, bare = CassieModel(visual=True), CassieModel(visual=False)
    assert bare.model.ngeom < visual.model.ngeom
    states = []
    for cassie in (visual, bare):
        data = mujoco.MjData(cassie.model)
        mujoco.mj_resetDataKeyframe(cassie.model, data, 0)
        mujoco.mj_step(cassie.model, data, nstep=200)
        states.append(data.qpos.copy())
    np.testing.assert_array_equal(states[0], states[1])
