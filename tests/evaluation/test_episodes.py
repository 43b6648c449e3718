"""Exactly-N-episode evaluation."""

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
