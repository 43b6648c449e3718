"""Each reward term on hand-built states against the paper's formulas, computed with math."""

import dataclasses
import math

import numpy as np
import pytest
import torch

from perceptive_biped.env.config import RewardConfig
from perceptive_biped.env.rewards import REWARD_TERMS, RewardInputs, compute_rewards, contact_friction_ratio

CFG = RewardConfig()


def make_inputs(**overrides) -> RewardInputs:
    n = 1
    values = dict(
        base_lin_vel=torch.zeros(n, 3),
        base_ang_vel=torch.zeros(n, 3),
        command=torch.zeros(n, 3),
        foot_force=torch.zeros(n, 2),
        foot_speed=torch.zeros(n, 2),
        foot_axis=torch.tensor([[[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]]),
        roll=torch.zeros(n),
        pitch=torch.zeros(n),
        torque=torch.zeros(n, 10),
        targets=torch.zeros(n, 10),
        previous_targets=torch.zeros(n, 10),
        joint_low=-torch.ones(10),
        joint_high=torch.ones(10),
        force_clock=torch.zeros(n, 2),
        velocity_clock=torch.zeros(n, 2),
        first_contact=torch.zeros(n, 2, dtype=torch.bool),
        air_time=torch.zeros(n, 2),
        terrain_difficulty=torch.zeros(n),
        failed=torch.zeros(n, dtype=torch.bool),
        swing_displacement=torch.zeros(n, 2, 3),
        foot_offset=torch.zeros(n, 2, 3),
        pelvis_height=torch.full((n,), 1.0),
        heading_error=torch.zeros(n),
        friction_ratio=torch.zeros(n, 2),
    )
    values.update({k: torch.as_tensor(v, dtype=values[k].dtype) for k, v in overrides.items()})
    values["gait_period_s"] = 0.7
    values["stance_s"] = 0.42
    return RewardInputs(**values)


def term(name, **overrides) -> float:
    return float(REWARD_TERMS[name](make_inputs(**overrides), CFG)[0])


def test_clock_terms():
    assert term("foot_frc", foot_force=[[150.0, 30.0]], force_clock=[[-1.0, -0.25]]) == pytest.approx(
        math.tanh(-math.pi * 150 / 300) + math.tanh(-math.pi * 0.25 * 30 / 300), rel=1e-6
    )
    assert term("foot_vel", foot_speed=[[1.0, 2.0]], velocity_clock=[[-0.5, 0.0]]) == pytest.approx(
        math.tanh(-math.pi * 0.5 * 1.0 / 2.5), rel=1e-6
    )
    assert term("clock_constant") == 1.0


def test_airtime_pays_on_first_contact_only_while_walking():
    contact = dict(first_contact=[[True, False]], air_time=[[0.7, 0.3]])
    assert term("foot_airtime", command=[[0.0, -1.0, 0.0]], **contact) == pytest.approx(0.2, rel=1e-6)
    assert term("foot_airtime", command=[[-1.0, 0.0, 0.0]], **contact) == pytest.approx(0.2, rel=1e-6)  # backward counts
    assert term("foot_airtime", command=[[0.0, 0.0, 1.0]], **contact) == 0.0


def test_single_foot():
    assert term("single_foot", foot_force=[[50.0, 5.0]]) == 1.0
    assert term("single_foot", foot_force=[[50.0, 50.0]]) == 0.0
    assert term("single_foot", foot_force=[[0.0, 0.0]]) == 0.0


def test_linear_velocity_cases():
    assert term("lin_vel", base_lin_vel=[[0.3, 0.4, 0.0]]) == pytest.approx(math.exp(-2.5 * 0.25), rel=1e-6)
    assert term("lin_vel", command=[[1.0, 0.0, 0.0]], base_lin_vel=[[1.2, 0.5, 0.0]]) == 1.0
    assert term("lin_vel", command=[[0.0, 1.0, 0.0]], base_lin_vel=[[0.9, 0.4, 0.0]]) == pytest.approx(
        math.exp(-2 * 0.6**2), rel=1e-6
    )


def test_angular_velocity_cases():
    assert term("ang_vel", base_ang_vel=[[0.0, 0.0, 0.4]]) == pytest.approx(math.exp(-5 * 0.16), rel=1e-6)
    assert term("ang_vel", command=[[0.0, 0.0, -1.0]], base_ang_vel=[[0.0, 0.0, -1.3]]) == 1.0
    assert term("ang_vel", command=[[0.0, 0.0, 1.0]], base_ang_vel=[[0.0, 0.0, 0.2]]) == pytest.approx(
        math.exp(-2 * 0.8**2), rel=1e-6
    )


def test_orthogonal_velocity_is_the_proper_projection():
    value = term("lin_ort_vel", command=[[1.0, 0.0, 0.0]], base_lin_vel=[[0.7, -0.3, 0.0]])
    assert value == pytest.approx(math.exp(-5 * 0.3), rel=1e-6)
    # a slower command: the orthogonal part of v does not depend on the commanded speed
    slow = term("lin_ort_vel", command=[[0.0, -0.3, 0.0]], base_lin_vel=[[0.2, -0.5, 0.0]])
    assert slow == pytest.approx(math.exp(-5 * 0.2), rel=1e-6)


def test_velocity_rewards_measure_a_slow_command_as_a_fraction_of_its_speed():
    # 0.15 m/s backward under a 0.3 m/s backward command is half the commanded speed
    assert term("lin_vel", command=[[-0.3, 0.0, 0.0]], base_lin_vel=[[-0.15, 0.1, 0.0]]) == pytest.approx(
        math.exp(-2 * 0.5**2), rel=1e-6
    )
    assert term("lin_vel", command=[[-0.3, 0.0, 0.0]], base_lin_vel=[[-0.31, 0.0, 0.0]]) == 1.0
    # walking forward at 0.3 m/s against it is −1 commanded speeds: exp(−2·2²)
    assert term("lin_vel", command=[[-0.3, 0.0, 0.0]], base_lin_vel=[[0.3, 0.0, 0.0]]) == pytest.approx(
        math.exp(-8.0), rel=1e-5
    )


def test_foot_orientation_uses_absolute_tilt_and_the_curriculum_blend():
    axes = [[[0.8, 0.0, 0.6], [0.8, 0.0, -0.6]]]
    assert term("foot_orient", foot_axis=axes) == pytest.approx(math.exp(-1.5 * 1.2), rel=1e-6)
    assert term("foot_orient", foot_axis=axes, terrain_difficulty=[0.25]) == pytest.approx(
        math.exp(-1.5 * 1.2) * 0.75 + 0.25, rel=1e-6
    )


def test_pelvis_terms():
    assert term("pelvis_motion", base_lin_vel=[[5.0, 5.0, 0.3]], base_ang_vel=[[0.2, -0.1, 9.0]]) == pytest.approx(
        math.exp(-(0.09 + 0.04 + 0.01)), rel=1e-6
    )
    assert term("pelvis_orient", roll=[0.1], pitch=[-0.2]) == pytest.approx(math.exp(-3 * 0.3), rel=1e-6)


def test_torque_action_and_limit_terms():
    torques = [[10.0, -20.0] + [0.0] * 8]
    assert term("torque", torque=torques) == pytest.approx(math.exp(-0.02 * 3.0), rel=1e-6)
    assert term("action", targets=[[0.5] + [0.0] * 9], previous_targets=[[-0.5] + [0.0] * 9]) == pytest.approx(
        math.exp(-5 * 0.1), rel=1e-6
    )
    assert term("action_limit", targets=[[1.5, -1.25] + [0.0] * 8]) == pytest.approx(-0.75, rel=1e-6)
    assert term("termination", failed=[True]) == -1.0
    assert term("lin_vel_mse", command=[[1.0, 0.0, 0.0]], base_lin_vel=[[0.5, 0.5, 0.0]]) == pytest.approx(
        math.exp(-2.5 * 0.5), rel=1e-6
    )


@pytest.mark.parametrize(
    ("command", "velocity", "expected"),
    [
        ([-1.0, 0.0, 0.0], [0.6, 0.3, 0.0], -0.6),  # walking forward against a backward command
        ([-1.0, 0.0, 0.0], [-0.4, 0.0, 0.0], 0.4),
        ([-1.0, 0.0, 0.0], [-2.0, 0.0, 0.0], 1.0),  # capped beyond the commanded speed
        ([1.0, 0.0, 0.0], [-3.0, 0.0, 0.0], -1.0),
        ([0.0, 0.5, 0.0], [0.0, 0.25, 0.0], 0.5),  # a fraction of the commanded speed, not m/s
        ([0.0, 0.0, 1.0], [0.7, 0.2, 0.0], 0.0),  # no walking command: nothing to follow
    ],
)
def test_lin_vel_linear_is_the_clipped_fraction_of_the_commanded_speed(command, velocity, expected):
    assert term("lin_vel_linear", command=[command], base_lin_vel=[velocity]) == pytest.approx(expected, abs=1e-6)


@pytest.mark.parametrize(
    ("command", "omega", "expected"),
    [
        ([0.0, 0.0, 1.0], 0.4, 0.4),  # turning at 0.4 of the commanded rate
        ([0.0, 0.0, -1.0], 0.4, -0.4),  # the wrong way
        ([0.0, 0.0, -0.5], -1.5, 1.0),  # capped beyond the commanded rate
        ([0.0, 0.0, 0.5], 0.25, 0.5),  # a fraction of the commanded rate, not rad/s
        ([1.0, 0.0, 0.0], 0.7, 0.0),  # no yaw command: nothing to follow
    ],
)
def test_ang_vel_linear_is_the_clipped_fraction_of_the_commanded_yaw_rate(command, omega, expected):
    assert term("ang_vel_linear", command=[command], base_ang_vel=[[0.0, 0.0, omega]]) == pytest.approx(expected, abs=1e-6)


def test_an_ang_vel_linear_weight_adds_its_weighted_term_to_the_total():
    inputs = make_inputs(command=[[0.0, 0.0, 1.0]], base_ang_vel=[[0.0, 0.0, 0.3]])
    total_default, terms_default = compute_rewards(inputs, CFG, 0.0)
    total_weighted, terms_weighted = compute_rewards(inputs, RewardConfig(ang_vel_linear=0.5), 0.0)
    assert "ang_vel_linear" not in terms_default
    assert float(total_weighted[0] - total_default[0]) == pytest.approx(0.15, abs=1e-6)


def test_total_follows_the_paper_formula_and_the_gait_switch():
    inputs = make_inputs(
        foot_force=[[100.0, 20.0]],
        force_clock=[[-1.0, 0.0]],
        first_contact=[[True, False]],
        air_time=[[0.6, 0.0]],
        command=[[1.0, 0.0, 0.0]],
        base_lin_vel=[[0.5, 0.0, 0.0]],
    )
    for c_r in (1.0, 0.0, 0.3):
        total, terms = compute_rewards(inputs, CFG, c_r)
        expected = 0.0
        for name, weight in CFG.weights().items():
            gate = c_r if name in CFG.CLOCK_TERMS else (1 - c_r) if name in CFG.AIRTIME_TERMS else 1.0
            expected += weight * gate * float(REWARD_TERMS[name](inputs, CFG)[0])
        assert float(total[0]) == pytest.approx(expected, rel=1e-6)
        assert ("foot_airtime" in terms) == (c_r < 1.0)
        assert ("foot_frc" in terms) == (c_r > 0.0)


def test_reward_config_rejects_bad_values():
    with pytest.raises(ValueError, match="lin_vel"):
        RewardConfig(lin_vel=float("nan"))
    with pytest.raises(ValueError, match="contact_threshold_n"):
        RewardConfig(contact_threshold_n=0.0)


def test_a_lin_vel_linear_weight_adds_its_weighted_term_to_the_total():
    inputs = make_inputs(command=[[-1.0, 0.0, 0.0]], base_lin_vel=[[0.6, 0.0, 0.0]])
    weighted = RewardConfig(lin_vel_linear=0.5)
    total_default, terms_default = compute_rewards(inputs, CFG, 0.0)
    total_weighted, terms_weighted = compute_rewards(inputs, weighted, 0.0)
    assert "lin_vel_linear" not in terms_default
    assert float(terms_weighted["lin_vel_linear"][0]) == pytest.approx(-0.3, abs=1e-6)
    assert float(total_weighted[0] - total_default[0]) == pytest.approx(-0.3, abs=1e-6)


@pytest.mark.parametrize(
    "command, displacement, contact, expected",
    [
        # 0.5 m/s backward over a 0.7 s period is a 0.35 m stride: half of it earns 0.5
        ([-0.5, 0.0, 0.0], [[-0.175, 0.0, 0.0], [-1.0, 0.0, 0.0]], [True, False], 0.5),
        ([-0.5, 0.0, 0.0], [[-0.175, 0.0, 0.0], [-1.0, 0.0, 0.0]], [True, True], 0.5 + 1.0),  # clipped at a full stride
        ([-0.5, 0.0, 0.0], [[0.7, 0.0, 0.0], [0.0, 0.0, 0.0]], [True, True], -1.0),  # forward under a backward command
        ([0.0, 0.5, 0.0], [[0.2, 0.07, 0.05], [0.0, 0.0, 0.0]], [True, False], 0.2),  # only the part along the command
        ([1.0, 0.0, 0.0], [[0.35, 0.0, 0.0], [0.35, 0.0, 0.0]], [False, False], 0.0),  # paid at touch-down only
        ([0.0, 0.0, 1.0], [[0.35, 0.0, 0.0], [0.35, 0.0, 0.0]], [True, True], 0.0),  # nothing to walk towards
    ],
)
def test_swing_progress_is_the_clipped_fraction_of_a_stride_along_the_command(command, displacement, contact, expected):
    value = term("swing_progress", command=[command], swing_displacement=[displacement], first_contact=[contact])
    assert value == pytest.approx(expected, abs=1e-6)


@pytest.mark.parametrize(
    "command, offset, contact, expected",
    [
        # 0.5 m/s with 0.42 s of stance puts the neutral point 0.105 m ahead: half of it earns 0.5
        ([0.5, 0.0, 0.0], [[0.0525, 0.1, 0.0], [-0.3, -0.1, 0.0]], [True, False], 0.5),
        ([-0.5, 0.0, 0.0], [[-0.3, 0.1, 0.0], [-0.0525, -0.1, 0.0]], [True, True], 1.0 + 0.5),  # behind = ahead when backing
        ([-0.5, 0.0, 0.0], [[0.3, 0.1, 0.0], [0.2, -0.1, 0.0]], [True, True], -2.0),  # feet in front under a backward command
        ([0.0, 1.0, 0.0], [[0.4, 0.105, -0.9], [0.0, 0.0, 0.0]], [True, False], 0.5),  # only the part along the command
        ([1.0, 0.0, 0.0], [[0.3, 0.0, 0.0], [0.3, 0.0, 0.0]], [False, False], 0.0),  # paid at touch-down only
        ([0.0, 0.0, 1.0], [[0.3, 0.0, 0.0], [0.3, 0.0, 0.0]], [True, True], 0.0),  # nothing to walk towards
    ],
)
def test_foot_placement_is_the_clipped_fraction_of_the_neutral_point_reached(command, offset, contact, expected):
    value = term("foot_placement", command=[command], foot_offset=[offset], first_contact=[contact])
    assert value == pytest.approx(expected, abs=1e-6)


@pytest.mark.parametrize("height_m, expected", [(1.2, 1.0), (0.9, 1.0), (0.85, math.exp(-0.25)), (0.6, math.exp(-9.0))])
def test_pelvis_height_is_one_when_upright_and_a_gaussian_below_the_target(height_m, expected):
    assert term("pelvis_height", pelvis_height=[height_m]) == pytest.approx(expected, rel=1e-5)


def test_pelvis_height_reads_its_target_and_scale_from_the_config():
    config = RewardConfig(pelvis_height_target_m=1.0, pelvis_height_scale_m=0.2)
    value = REWARD_TERMS["pelvis_height"](make_inputs(pelvis_height=[0.8]), config)
    assert float(value[0]) == pytest.approx(math.exp(-1.0), rel=1e-5)
    with pytest.raises(ValueError, match="pelvis_height_scale_m"):
        RewardConfig(pelvis_height_scale_m=0.0)


@pytest.mark.parametrize("error_rad, expected", [(0.0, 1.0), (0.5, math.exp(-1.0)), (-0.25, math.exp(-0.25)), (math.pi / 2, math.exp(-(math.pi**2)))])
def test_heading_is_a_gaussian_of_the_heading_error(error_rad, expected):
    assert term("heading", heading_error=[error_rad]) == pytest.approx(expected, rel=1e-5)
    wide = RewardConfig(heading_scale_rad=1.0)
    assert float(REWARD_TERMS["heading"](make_inputs(heading_error=[error_rad]), wide)[0]) == pytest.approx(math.exp(-(error_rad**2)), rel=1e-5)
    with pytest.raises(ValueError, match="heading_scale_rad"):
        RewardConfig(heading_scale_rad=-0.1)


def test_heading_is_off_by_default_so_the_reference_reward_is_unchanged():
    assert RewardConfig().heading == 0.0
    _, terms = compute_rewards(make_inputs(heading_error=[1.0]), RewardConfig(), 1.0)
    assert "heading" not in terms
    _, terms = compute_rewards(make_inputs(heading_error=[1.0]), RewardConfig(heading=0.3), 1.0)
    assert float(terms["heading"][0]) == pytest.approx(0.3 * math.exp(-4.0), rel=1e-5)


def test_contact_friction_ratio_is_the_tangential_over_the_normal_force_about_the_surface_normal():
    # a 30° slope rising along x; the force is 100 N along the normal plus 40 N along the slope
    angle = math.radians(30.0)
    normal = torch.tensor([-math.sin(angle), 0.0, math.cos(angle)])
    along_slope = torch.tensor([math.cos(angle), 0.0, math.sin(angle)])
    force = torch.stack([100.0 * normal + 40.0 * along_slope, 5.0 * normal + 40.0 * along_slope, -100.0 * normal])
    ratio = contact_friction_ratio(force, normal.expand(3, 3), min_normal_n=10.0)
    # loaded: 40 / 100; under the threshold (5 N) and pulling away from the surface: 0
    np.testing.assert_allclose(ratio.numpy(), [0.4, 0.0, 0.0], atol=1e-6)
    # a vertical load on that slope needs tan 30° of friction to stand
    vertical = contact_friction_ratio(torch.tensor([0.0, 0.0, 300.0]), normal, min_normal_n=10.0)
    assert float(vertical) == pytest.approx(math.tan(angle), rel=1e-5)


@pytest.mark.parametrize("ratios, expected", [([0.2, 0.3], 0.0), ([0.55, 0.2], -0.2), ([0.6, 0.45], -0.25 - 0.1), ([2.0, 0.0], -1.0)])
def test_friction_demand_charges_each_foot_for_the_friction_it_needs_beyond_the_free_share(ratios, expected):
    assert term("friction_demand", friction_ratio=[ratios]) == pytest.approx(expected, abs=1e-6)
    assert RewardConfig().friction_demand == 0.0  # off by default: the reference reward is unchanged
    loose = RewardConfig(friction_demand_free=0.5)
    assert float(REWARD_TERMS["friction_demand"](make_inputs(friction_ratio=[ratios]), loose)[0]) == pytest.approx(
        -sum(min(max(r - 0.5, 0.0), 1.0) for r in ratios), abs=1e-6
    )
    with pytest.raises(ValueError, match="friction_demand_free"):
        RewardConfig(friction_demand_free=-0.1)


def reference_inputs(command, motor_pos, reference_motor_pos, direction=(-1.0, 0.0)) -> RewardInputs:
    return dataclasses.replace(
        make_inputs(command=[command]),
        motor_pos=torch.tensor([motor_pos], dtype=torch.float32),
        reference_motor_pos=torch.tensor([reference_motor_pos], dtype=torch.float32),
        reference_direction=torch.tensor([direction], dtype=torch.float32),
    )


@pytest.mark.parametrize(
    "command, expected_gate",
    [
        ([-0.5, 0.0, 0.0], 1.0),  # along the reference
        ([-0.5, 0.25, 0.3], 1.0),  # 27° off it, turning
        ([-0.3, 0.29, 0.0], 1.0),  # 44° off
        ([-0.3, 0.31, 0.0], 0.0),  # just past 45°
        ([0.0, -1.0, 0.0], 0.0),  # sideways
        ([1.0, 0.0, 0.0], 0.0),  # forward, against a backward reference
        ([0.0, 0.0, 1.0], 0.0),  # turning in place: no walking command
    ],
)
def test_reference_motion_is_a_gaussian_of_the_rms_motor_error_gated_by_the_command(command, expected_gate):
    reference = [0.1 * j for j in range(10)]
    # errors of 0.1 rad on four motors and 0.3 rad on one: mean square 0.013 rad²
    motor = list(reference)
    for j in (0, 2, 4, 6):
        motor[j] += 0.1
    motor[9] -= 0.3
    mean_square = (4 * 0.1**2 + 0.3**2) / 10
    config = RewardConfig(reference_motion=1.0, reference_motion_files=("any",), reference_motion_scale_rad=0.15)
    value = float(REWARD_TERMS["reference_motion"](reference_inputs(command, motor, reference), config)[0])
    assert value == pytest.approx(expected_gate * math.exp(-mean_square / 0.15**2), rel=1e-5)
    exact = float(REWARD_TERMS["reference_motion"](reference_inputs(command, reference, reference), config)[0])
    assert exact == pytest.approx(expected_gate)


def test_reference_motion_pays_nothing_without_a_reference_and_needs_a_file_to_be_weighted():
    assert term("reference_motion", command=[[-1.0, 0.0, 0.0]]) == 0.0
    assert RewardConfig().reference_motion == 0.0
    with pytest.raises(ValueError, match="reference_motion_files is empty"):
        RewardConfig(reference_motion=0.5)
    with pytest.raises(ValueError, match="tuple of non-empty names"):
        RewardConfig(reference_motion_files="backward_reversed_0.5")  # a bare string would read as one file per letter
    with pytest.raises(ValueError, match="tuple of non-empty names"):
        RewardConfig(reference_motion_files=("backward_reversed_0.5", ""))


def test_saved_configs_with_the_single_reference_key_load_as_a_one_reference_tuple():
    from perceptive_biped.training.config import from_dict, to_dict

    saved = to_dict(RewardConfig())  # as sessions 53-56 wrote it: one reference name, or None
    del saved["reference_motion_files"]
    weighted = saved | {"reference_motion": 1.0}
    assert from_dict(RewardConfig, weighted | {"reference_motion_file": "backward_reversed_0.5"}).reference_motion_files == ("backward_reversed_0.5",)
    assert from_dict(RewardConfig, saved | {"reference_motion_file": None}).reference_motion_files == ()
    with pytest.raises(ValueError, match="both reference_motion_file and reference_motion_files"):
        from_dict(RewardConfig, to_dict(RewardConfig()) | {"reference_motion_file": "x"})
    with pytest.raises(ValueError, match="reference_motion_files is empty"):
        from_dict(RewardConfig, weighted | {"reference_motion_file": None})
    with pytest.raises(ValueError, match="reference_motion_scale_rad"):
        RewardConfig(reference_motion_scale_rad=0.0)
