"""rsl_rl VecEnv and gymnasium adapters."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from rsl_rl.env import VecEnv
from tensordict import TensorDict

import perceptive_biped  # noqa: F401  (registers PerceptiveCassie-v0)
from perceptive_biped.env import EnvConfig
from perceptive_biped.env.gym_env import PerceptiveCassieEnv
from perceptive_biped.env.rsl_rl_env import RslRlCassieEnv


def test_rsl_rl_vec_env_contract():
    env = RslRlCassieEnv(EnvConfig(num_envs=3, num_threads=1, observation_groups=("proprioception", "heights", "privileged")))
    assert isinstance(env, VecEnv)
    assert (env.num_envs, env.num_actions, env.max_episode_length) == (3, 10, 300)
    obs = env.get_observations()
    assert isinstance(obs, TensorDict) and obs.batch_size == torch.Size([3])
    assert obs["heights"].shape == (3, 636)
    obs, rewards, dones, extras = env.step(torch.zeros(3, 10))
    assert rewards.shape == (3,) and dones.dtype == torch.long
    assert extras["time_outs"].shape == (3,) and isinstance(extras["log"], dict)
    assert torch.equal(env.episode_length_buf, torch.ones(3, dtype=torch.long))


def test_gymnasium_env_passes_the_env_checker():
    env = PerceptiveCassieEnv()
    check_env(env, skip_render_check=True)
    env.close()


def test_gym_make_spaces_and_seeded_resets():
    env = gym.make("PerceptiveCassie-v0")
    assert env.observation_space["heights"].shape == (2, 318)
    assert env.observation_space["proprioception"].shape == (44,)
    assert env.action_space.shape == (10,)
    first, _ = env.reset(seed=5)
    second, _ = env.reset(seed=5)
    for key in first:
        np.testing.assert_array_equal(first[key], second[key])
    obs, reward, terminated, truncated, info = env.step(np.zeros(10, dtype=np.float32))
    assert np.isfinite(reward) and not terminated and not truncated
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3, dtype=np.float32))
    env.close()


def test_gymnasium_episode_terminates_on_a_fall():
    env = PerceptiveCassieEnv(min_pelvis_height_m=2.0)
    env.reset(seed=0)
    _, _, terminated, truncated, _ = env.step(np.zeros(10, dtype=np.float32))
    assert terminated and not truncated


def test_rgb_array_rendering():
    env = PerceptiveCassieEnv(render_mode="rgb_array")
    env.reset(seed=0)
    try:
        frame = env.render()
    except Exception as err:  # no OpenGL backend on this machine
        pytest.skip(f"offscreen rendering unavailable: {err}")
    assert frame.shape == (360, 480, 3) and frame.dtype == np.uint8
    assert frame.std() > 5  # an actual picture, not a blank buffer
    env.close()
    with pytest.raises(ValueError, match="render_mode"):
        PerceptiveCassieEnv(render_mode="human")
