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


def test_commanded_displacement_integrates_the_heading_frame_command_at_the_actual_yaw(yaw_rotation):
    import mujoco

    env = CassieEnv(EnvConfig(num_envs=3, num_threads=1, terrain=TerrainConfig(enabled=False), min_pelvis_height_m=0.0))
    ids = np.arange(3)
    # spawn facing 1 rad to the left so that heading and world frames differ
    qpos = env.physics.qpos.copy()
    spawn = np.zeros(4)
    mujoco.mju_axisAngle2Quat(spawn, np.array([0.0, 0.0, 1.0]), 1.0)
    for i in ids:
        mujoco.mju_mulQuat(qpos[i, 3:7], spawn, qpos[i, 3:7].copy())
    env.physics.reset(ids, qpos, np.zeros_like(env.physics.qvel), np.repeat(env._home_ctrl[None], 3, 0))
    env.commands[:] = torch.tensor([[1.0, 0.0, 0.0], [0.0, -0.5, 0.3], [-0.6, 0.4, 0.0]])
    env.command_change_step[:] = 10**6
    expected = np.zeros((3, 2))
    generator = torch.Generator().manual_seed(0)
    for _ in range(20):
        env.step(torch.randn(3, 10, generator=generator) * 0.3)
        for i in ids:
            expected[i] += env.policy_dt_s * yaw_rotation(env.physics.qpos[i, 3:7]) @ env.commands[i, :2].numpy()
    assert not env.episode_length_buf.eq(0).any()  # no env ended (and was reset) on the way
    np.testing.assert_allclose(env.commanded_displacement.numpy(), expected, atol=1e-5)
    np.testing.assert_allclose(env.commanded_distance.numpy(), 20 * env.policy_dt_s * np.array([1.0, 0.5, np.hypot(0.6, 0.4)]), rtol=1e-5)
    assert np.linalg.norm(expected[0] - [20 * env.policy_dt_s, 0.0]) > 0.1  # the yaw mattered
    env.reset_envs(np.array([0]))
    assert torch.all(env.commanded_displacement[0] == 0) and torch.all(env.commanded_displacement[1] != 0)


def test_a_difficulty_scaled_backward_cap_reads_each_episodes_terrain_at_reset_and_mid_episode():
    from perceptive_biped.env import CommandConfig

    commands = CommandConfig(
        zero=0.0, turn_in_place=0.0, forward=0.0, backward=1.0, left=0.0, right=0.0, random_heading=0.0,
        max_backward_speed_m_s=0.75, backward_speed_at_full_difficulty_m_s=0.3,
    )
    terrain = TerrainConfig(curriculum="fixed", fixed_difficulty=0.5, weights=(("hills", 1.0), ("flat", 1.0)))
    env = CassieEnv(EnvConfig(num_envs=8, num_threads=1, terrain=terrain, commands=commands))
    on_flat = env.terrain_type == TERRAIN_TYPES.index("flat")
    assert 0 < int(on_flat.sum()) < 8  # this seed draws both types
    expected = torch.where(on_flat, -0.75, -(0.75 + 0.5 * (0.3 - 0.75)))  # 0.525 m/s on the level-0.5 hills
    torch.testing.assert_close(env.commands[:, 0], expected)
    env.command_change_step[:] = env.episode_length_buf + 1  # every env draws its mid-episode command now
    env.step(torch.zeros(8, 10))
    alive = env.episode_length_buf == 1
    assert bool(alive.any())
    torch.testing.assert_close(env.commands[alive, 0], expected[alive])
    flat_only = CassieEnv(EnvConfig(num_envs=2, num_threads=1, terrain=TerrainConfig(enabled=False), commands=commands))
    torch.testing.assert_close(flat_only.commands[:, 0], torch.full((2,), -0.75))
