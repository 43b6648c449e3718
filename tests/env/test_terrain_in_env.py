"""Terrain, curriculum and noisy heights inside the batched environment."""

import numpy as np
import torch

from perceptive_biped.env import CassieEnv, EnvConfig
from perceptive_biped.sensing.noise import HeightNoiseConfig
from perceptive_biped.terrain.curriculum import TerrainConfig
from perceptive_biped.terrain.generators import TERRAIN_TYPES

GROUPS = ("proprioception", "heights", "noisy_heights", "privileged")


def test_resets_build_the_sampled_terrain_at_the_curriculum_difficulty():
    terrain = TerrainConfig(curriculum="fixed", fixed_difficulty=1.0, weights=(("stairs", 1.0), ("squares", 1.0)))
    env = CassieEnv(EnvConfig(num_envs=6, num_threads=2, terrain=terrain, observation_groups=GROUPS))
    types = {TERRAIN_TYPES[i] for i in env.terrain_type.tolist()}
    assert types <= {"stairs", "squares"} and torch.all(env.terrain_difficulty == 1.0)
    heights = env.terrain.heights
    assert (heights.flatten(1).max(1).values - heights.flatten(1).min(1).values > 0.3).all()
    # physics and height queries hold the same field
    field = env.config.model.height_field
    np.testing.assert_allclose(
        env.physics.models[2].hfield_data.reshape(heights.shape[1:]), field.data_from_heights(heights[2].numpy()), atol=1e-6
    )
    centre = heights.shape[1] // 2
    assert torch.all(heights[:, centre, centre] == 0)  # spawn at z = 0: the robot spawns standing
    obs, *_ = env.step(torch.zeros(6, 10))
    assert (obs["heights"].std(dim=1) > 0.02).all()
    assert not torch.equal(obs["heights"], obs["noisy_heights"])


def test_noise_disabled_gives_clean_noisy_heights():
    config = EnvConfig(num_envs=2, num_threads=1, observation_groups=GROUPS, height_noise=HeightNoiseConfig(enabled=False))
    obs = CassieEnv(config).get_observations()
    assert torch.equal(obs["heights"], obs["noisy_heights"])


def test_adaptive_curriculum_lowers_the_level_of_envs_that_fall():
    terrain = TerrainConfig(curriculum="adaptive", initial_difficulty=0.5)
    env = CassieEnv(EnvConfig(num_envs=3, num_threads=1, terrain=terrain, min_pelvis_height_m=2.0))
    env.step(torch.zeros(3, 10))  # every env "falls" at once
    assert torch.allclose(env.curriculum.difficulty, torch.full((3,), 0.4))
    assert torch.allclose(env.terrain_difficulty, torch.full((3,), 0.4))


def test_per_terrain_curriculum_moves_the_level_of_the_terrain_each_env_fell_on():
    terrain = TerrainConfig(curriculum="adaptive_per_terrain", initial_difficulty=0.5, weights=(("hills", 1.0), ("stairs", 1.0)))
    env = CassieEnv(EnvConfig(num_envs=4, num_threads=1, terrain=terrain, min_pelvis_height_m=2.0))
    first = env.terrain_type.clone()
    assert torch.equal(env.curriculum.terrain_index, first)
    obs, rewards, dones, extras = env.step(torch.zeros(4, 10))  # every env "falls" at once
    levels = env.curriculum.levels
    assert torch.allclose(levels[torch.arange(4), first], torch.full((4,), 0.4))
    others = torch.ones_like(levels, dtype=torch.bool)
    others[torch.arange(4), first] = False
    assert torch.all(levels[others] == 0.5)
    # the new episodes start at the level of their own drawn terrain
    torch.testing.assert_close(env.terrain_difficulty, levels[torch.arange(4), env.terrain_type])
    fell_on = {TERRAIN_TYPES[i] for i in first.tolist()}
    assert {key for key in extras["log"] if key.startswith("Terrain/fall_fraction_")} == {f"Terrain/fall_fraction_{name}" for name in fell_on}
    assert all(extras["log"][f"Terrain/fall_fraction_{name}"] == 1.0 for name in fell_on)


def test_linear_curriculum_follows_reported_env_steps():
    env = CassieEnv(EnvConfig(num_envs=2, num_threads=1))
    assert torch.all(env.terrain.heights == 0)  # the ramp has not started: flat
    env.set_env_steps(40_000_000)
    env.reset()
    assert torch.all(env.terrain_difficulty == 1.0) and (env.terrain.heights != 0).any()


def test_same_seed_same_terrain_and_noise():
    def first_obs(seed):
        terrain = TerrainConfig(curriculum="fixed", fixed_difficulty=0.8)
        env = CassieEnv(EnvConfig(num_envs=3, num_threads=1, seed=seed, terrain=terrain, observation_groups=GROUPS))
        obs, *_ = env.step(torch.zeros(3, 10))
        return env.terrain.heights.clone(), obs["noisy_heights"]

    (h1, n1), (h2, n2), (h3, _) = first_obs(4), first_obs(4), first_obs(5)
    assert torch.equal(h1, h2) and torch.equal(n1, n2) and not torch.equal(h1, h3)
