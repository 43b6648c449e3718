"""Exactly-N-episode evaluation."""

from pathlib import Path

import numpy as np
import torch

from perceptive_biped.env import CassieEnv
from perceptive_biped.env.cassie_env import PRIVILEGED_LAYOUT, RANDOMIZATION_FACTOR_NAMES
from perceptive_biped.evaluation.episodes import evaluation_env_config, run_episodes
from perceptive_biped.evaluation.policies import load_eval_policy
from perceptive_biped.robot import ACTION_SCALE_RAD, MOTOR_NAMES, NEUTRAL_TARGETS_RAD
from perceptive_biped.terrain.benchmark import step_terrain


def StandStill():
    """Zero actions: hold the neutral targets."""
    return load_eval_policy("zero")


def test_every_env_runs_exactly_one_episode_and_metrics_are_masked_after_it():
    env = CassieEnv(evaluation_env_config(6, 0, ("proprioception",), randomize=True), auto_reset=False)
    results = run_episodes(StandStill(), env)
    assert results.success.shape == (6,) and results.length_steps.max() <= 300
    fell = ~results.success
    assert np.all(results.length_steps[fell] < 300) and np.all(results.length_steps[~fell] == 300)
    summary = results.summary()
    assert summary["episodes"] == 6 and 0 <= summary["success_rate"] <= 1
    assert summary["success_sem"] == np.std(results.success.astype(float), ddof=1) / np.sqrt(6)
    assert np.all(results.mean_abs_torque > 0)


def test_on_step_sees_each_env_for_exactly_the_steps_before_its_fall():
    env = CassieEnv(evaluation_env_config(6, 0, ("proprioception",), randomize=True), auto_reset=False)
    seen = np.zeros(6, dtype=int)

    def count(env, standing):
        seen[standing] += 1

    results = run_episodes(StandStill(), env, on_step=count)
    # an env that fell is not passed on its last step; one that stood is passed on all 300
    np.testing.assert_array_equal(seen, results.length_steps - (~results.success))


def test_randomised_evaluation_episodes_differ_and_are_seeded():
    def lengths(seed):
        env = CassieEnv(evaluation_env_config(4, seed, ("proprioception",), randomize=True), auto_reset=False)
        return run_episodes(StandStill(), env).mean_abs_torque

    a, b = lengths(1), lengths(1)
    np.testing.assert_array_equal(a, b)
    assert len(np.unique(a)) == 4


def test_each_episodes_randomisation_factors_are_those_of_its_mujoco_model():
    env = CassieEnv(evaluation_env_config(3, 2, ("proprioception",), randomize=True), auto_reset=True)
    results = run_episodes(StandStill(), env)
    nominal = env.cassie.nominal
    assert results.randomization_factors.shape == (3, 4)
    assert tuple(name for name, _, _ in PRIVILEGED_LAYOUT[-4:]) == RANDOMIZATION_FACTOR_NAMES  # the critic sees the same columns
    # the zero policy falls, and auto-reset redraws the models: the factors are the episode's own
    assert not results.success.all() and not np.allclose(env.randomization_factors.numpy(), results.randomization_factors)
    again = CassieEnv(evaluation_env_config(3, 2, ("proprioception",), randomize=True), auto_reset=False)
    again.reset()
    pelvis = again.cassie.indices.pelvis_body
    for i, model in enumerate(again.physics.models):
        friction, mass, pelvis_mass, damping = results.randomization_factors[i]
        assert np.allclose(model.geom_friction / nominal["geom_friction"], friction, rtol=1e-6)
        # the env's mean also counts the massless world body's (unobservable) factor: one of nbody
        nbody = len(nominal["body_mass"])
        assert abs(np.mean(model.body_mass[1:] / nominal["body_mass"][1:]) - mass) <= 1.2 / nbody
        assert np.isclose(model.body_mass[pelvis] / nominal["body_mass"][pelvis], pelvis_mass, rtol=1e-6)
        damped = nominal["dof_damping"] > 0
        assert np.isclose(np.mean(model.dof_damping[damped] / nominal["dof_damping"][damped]), damping, rtol=1e-5)
    plain = run_episodes(StandStill(), CassieEnv(evaluation_env_config(2, 0, ("proprioception",)), auto_reset=False))
    np.testing.assert_array_equal(plain.randomization_factors, np.ones((2, 4)))


def test_pass_requires_ending_beyond_the_obstacle():
    env = CassieEnv(evaluation_env_config(2, 0, ("proprioception",)), auto_reset=False)
    terrain = step_terrain(0.1, env.config.model.height_field)
    results = run_episodes(StandStill(), env, terrain.heights, terrain.far_edge_x_m)
    assert results.passed is not None and not results.passed.any()  # standing still passes nothing


def test_the_command_trace_is_in_the_heading_frame_like_the_commands(yaw_rotation):
    import mujoco

    # the shipped blind baseline walks forward; spawned facing world +y, it walks along world +y
    policy = load_eval_policy(Path(__file__).resolve().parents[2] / "checkpoints" / "baseline")
    env = CassieEnv(evaluation_env_config(2, 0, policy.groups), auto_reset=False)
    turned = np.zeros(4)
    mujoco.mju_mulQuat(turned, np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]), env._home_qpos[3:7].copy())
    env._home_qpos[3:7] = turned
    profile = np.tile([1.0, 0.0, 0.0], (env.max_episode_length, 1))
    results = run_episodes(policy, env, command_profile=profile, record=True)
    trace = results.trace
    assert trace["actual"].shape == (300, 2, 3) and trace["alive"][-1].all()
    # the last recorded velocity against MuJoCo's own rotation of the final world-frame velocity
    for i in range(2):
        heading = yaw_rotation(env.physics.qpos[i, 3:7]).T @ env.physics.qvel[i, :2]
        np.testing.assert_allclose(trace["actual"][-1, i, :2], heading, atol=1e-4)
        np.testing.assert_allclose(trace["actual"][-1, i, 2], env.physics.qvel[i, 5], atol=1e-4)
    forward, lateral = trace["actual"][50:].mean(axis=(0, 1))[:2]
    assert forward > 0.4 and abs(lateral) < 0.3 < abs(env.state.base_pos[:, 1].mean())
    # roll from MuJoCo's rotation matrix of the final pelvis quaternion
    for i in range(2):
        rotation = np.zeros(9)
        mujoco.mju_quat2Mat(rotation, env.physics.qpos[i, 3:7].copy())
        rotation = rotation.reshape(3, 3)
        np.testing.assert_allclose(trace["pelvis_roll_rad"][-1, i], np.arctan2(rotation[2, 1], rotation[2, 2]), atol=1e-5)
        # the heading change: the final yaw from the same matrix against the spawn's π/2
        change = np.angle(np.exp(1j * (np.arctan2(rotation[1, 0], rotation[0, 0]) - np.pi / 2)))
        np.testing.assert_allclose(results.heading_change_rad[i], change, atol=1e-5)
    # on flat ground the lower foot sole stands at the ground (within a few cm while walking)
    gap = trace["pelvis_above_feet_m"] - trace["pelvis_height_m"]
    assert np.all(np.abs(np.median(gap, axis=0)) < 0.03)


def test_mean_speed_along_a_direction_is_that_projection_of_the_world_velocity():
    import dataclasses

    import pytest

    policy = load_eval_policy(Path(__file__).resolve().parents[2] / "checkpoints" / "baseline")
    config = dataclasses.replace(evaluation_env_config(2, 0, policy.groups, randomize=True), episode_length_steps=80)

    def mean_speed(along):
        env = CassieEnv(config, auto_reset=False)
        results = run_episodes(policy, env, along=along)
        return results.mean_speed, env

    default, env = mean_speed(None)
    v_x, _ = mean_speed((1.0, 0.0, 0.0))
    v_y, _ = mean_speed((0.0, 1.0, 0.0))
    yaw_rate, _ = mean_speed((0.0, 0.0, 1.0))
    mixed, _ = mean_speed((0.6, -0.8, 2.0))
    np.testing.assert_array_equal(default, v_x)  # the default is world-frame forward speed
    # same seed, same physics: the projection is linear in its weights
    np.testing.assert_allclose(mixed, 0.6 * v_x - 0.8 * v_y + 2.0 * yaw_rate, rtol=1e-5, atol=1e-6)
    # the mean forward speed times the duration is the forward displacement from the spawn point
    duration_s = 80 * env.policy_dt_s
    np.testing.assert_allclose(v_x * duration_s, env.state.base_pos[:, 0].cpu().numpy(), atol=0.05)
    assert np.all(v_x > 0.3)  # it walks forward, so the check above is not trivially 0 = 0
    with pytest.raises(ValueError, match="along must be 3 finite numbers"):
        run_episodes(policy, CassieEnv(config, auto_reset=False), along=(1.0, float("nan"), 0.0))


def test_walk_check_runs_every_direction_on_the_same_episodes():
    import pytest

    from perceptive_biped.evaluation.episodes import WALK_CHECK_COMMANDS, flat_walk_check

    shipped = Path(__file__).resolve().parents[2] / "checkpoints" / "flat_teacher"
    with pytest.raises(ValueError, match=r"unknown walk-check direction 'up'.*backward"):
        flat_walk_check(shipped, episodes=2, direction="up")
    every = flat_walk_check(shipped, episodes=2, direction="all")
    assert list(every["directions"]) == list(WALK_CHECK_COMMANDS)
    for name, result in every["directions"].items():
        assert result["command"] == list(WALK_CHECK_COMMANDS[name]) and result["episodes"] == 2
        assert 0 <= result["walking_fraction"] <= result["success_rate"]  # walking needs no fall
    alone = flat_walk_check(shipped, episodes=2, direction="backward")
    assert alone == {**{k: every[k] for k in ("checkpoint", "env_steps_trained", "min_speed_m_s")}, **every["directions"]["backward"]}
    assert every["min_speed_m_s"] == 0.7
    slow = flat_walk_check(shipped, episodes=2, direction="backward", speed=0.5)
    assert slow["command"] == [-0.5, 0.0, 0.0] and slow["min_speed_m_s"] == pytest.approx(0.35)
    assert slow["mean_speed"] != alone["mean_speed"]  # the slower command reached the policy
    with pytest.raises(ValueError, match=r"speed must lie in \(0, 5\].*got -1.0"):
        flat_walk_check(shipped, episodes=2, direction="backward", speed=-1.0)


def test_trace_means_average_only_the_standing_episodes():
    from perceptive_biped.evaluation.episodes import TRACE_COLUMNS, trace_means

    alive = np.array([[True, True, True], [True, False, True], [False, False, False]])
    height = np.array([[1.0, 0.8, 0.9], [0.7, 0.1, 0.5], [0.2, 0.2, 0.2]])
    actual = np.zeros((3, 3, 3))
    actual[..., 0] = [[1.0, 2.0, 3.0], [-1.0, 50.0, 0.0], [9.0, 9.0, 9.0]]
    actual[..., 2] = 0.5
    feet = np.zeros((3, 3, 2, 2))
    feet[..., 0, 1], feet[..., 1, 1] = 0.1, -0.1
    trace = {
        "alive": alive,
        "actual": actual,
        "pelvis_height_m": height,
        "pelvis_pitch_rad": np.full((3, 3), np.pi / 6),
        "foot_offset_m": feet,
    }
    table = trace_means(trace, (1.0, 0.0, 2.0))
    assert table.shape == (3, len(TRACE_COLUMNS))
    column = dict(zip(TRACE_COLUMNS, table.T))
    np.testing.assert_allclose(column["alive_fraction"], [1.0, 2 / 3, 0.0])
    np.testing.assert_allclose(column["pelvis_height_m"][:2], [0.9, 0.6])  # the fallen episode's 0.1 is left out
    np.testing.assert_allclose(column["velocity_along"][:2], [2.0 + 1.0, -0.5 + 1.0])  # v_x + 2·ω_z
    np.testing.assert_allclose(column["pelvis_pitch_deg"][:2], 30.0)
    np.testing.assert_allclose(column["left_foot_left_m"][:2], 0.1)
    np.testing.assert_allclose(column["right_foot_left_m"][:2], -0.1)
    assert np.all(np.isnan(table[2, 2:]))  # nobody standing: no mean


def test_walk_check_writes_a_per_step_trace(tmp_path):
    from perceptive_biped.evaluation.episodes import TRACE_COLUMNS, flat_walk_check

    shipped = Path(__file__).resolve().parents[2] / "checkpoints" / "flat_teacher"
    result = flat_walk_check(shipped, episodes=2, direction="forward", trace_dir=tmp_path)
    path = tmp_path / "walk_check_trace_forward.csv"
    assert path.read_text().splitlines()[0] == ",".join(TRACE_COLUMNS)
    column = dict(zip(TRACE_COLUMNS, np.loadtxt(path, delimiter=",", skiprows=1).T))
    assert len(column["step"]) == 300 and column["alive_fraction"][0] == 1.0
    assert column["alive_fraction"][-1] == result["success_rate"]
    standing = column["alive_fraction"] > 0
    # heading-frame speed: these two episodes drift left at ≈ 0.2 rad/s, so their world-frame
    # forward speed (the summary's) is lower, at most equal
    assert np.mean(column["velocity_along"][standing]) > max(0.7, result["mean_speed"])
    assert np.all((column["pelvis_height_m"][standing] > 0.4) & (column["pelvis_height_m"][standing] < 1.2))
    # Cassie's left foot is on its left, the right on its right, and both stay under the pelvis
    assert np.all(column["left_foot_left_m"][standing] > 0.03) and np.all(column["right_foot_left_m"][standing] < -0.03)
    assert np.all(np.abs(column["left_foot_forward_m"][standing]) < 0.6)


class KneePastItsLimit(torch.nn.Module):
    """Neutral targets, except the left knee's 0.3 rad past its extension limit."""

    def __init__(self, knee_action: float):
        super().__init__()
        self.knee_action = knee_action

    def reset(self, dones=None):
        pass

    def forward(self, obs):
        actions = torch.zeros(obs.batch_size[0], 10)
        actions[:, MOTOR_NAMES.index("left-knee")] = self.knee_action
        return actions


def test_clipped_target_fractions_count_the_steps_the_clip_decided_a_target():
    from perceptive_biped.evaluation.policies import EvalPolicy

    env = CassieEnv(evaluation_env_config(2, 0, ("proprioception",)), auto_reset=False)
    knee = MOTOR_NAMES.index("left-knee")
    limit = env.cassie.indices.joint_range_rad[knee, 1]
    action = (limit + 0.3 - NEUTRAL_TARGETS_RAD[knee]) / ACTION_SCALE_RAD[knee]
    for margin, expected in ((0.0, 1.0), (0.5, 0.0)):
        env = CassieEnv(evaluation_env_config(2, 0, ("proprioception",), pd_target_margin_rad=margin), auto_reset=False)
        policy = EvalPolicy("knee", "custom", ("proprioception",), KneePastItsLimit(action), pd_target_margin_rad=margin)
        fraction = run_episodes(policy, env).clipped_target_fraction
        assert fraction.shape == (2, 10)
        np.testing.assert_allclose(fraction[:, knee], expected)
        assert np.all(np.delete(fraction, knee, axis=1) == 0.0)  # neutral targets are inside every range
    assert run_episodes(StandStill(), CassieEnv(evaluation_env_config(2, 0, ("proprioception",)), auto_reset=False)).clipped_target_fraction.sum() == 0
