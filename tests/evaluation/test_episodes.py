"""Exactly-N-episode evaluation."""

from pathlib import Path

import numpy as np

from perceptive_biped.env import CassieEnv
from perceptive_biped.evaluation.episodes import evaluation_env_config, run_episodes
from perceptive_biped.evaluation.policies import load_eval_policy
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


def test_randomised_evaluation_episodes_differ_and_are_seeded():
    def lengths(seed):
        env = CassieEnv(evaluation_env_config(4, seed, ("proprioception",), randomize=True), auto_reset=False)
        return run_episodes(StandStill(), env).mean_abs_torque

    a, b = lengths(1), lengths(1)
    np.testing.assert_array_equal(a, b)
    assert len(np.unique(a)) == 4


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
