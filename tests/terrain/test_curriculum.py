"""Terrain curriculum modes, terrain sampling weights and the checkpointable state."""

import json

import numpy as np
import pytest
import torch

from perceptive_biped.terrain.curriculum import TerrainConfig, TerrainCurriculum, resize_curriculum_state


def test_linear_ramp_matches_the_paper_schedule():
    curriculum = TerrainCurriculum(TerrainConfig(), num_envs=3)
    for steps, expected in [(0, 0.0), (12e6, 0.0), (26e6, 0.5), (40e6, 1.0), (60e6, 1.0)]:
        curriculum.set_env_steps(int(steps))
        assert torch.allclose(curriculum.difficulty, torch.full((3,), expected))


def test_adaptive_levels_rise_with_progress_fall_with_falls_and_stay_in_range():
    curriculum = TerrainCurriculum(TerrainConfig(curriculum="adaptive", initial_difficulty=0.5), num_envs=4)
    ids = torch.arange(4)
    curriculum.episode_end(ids, torch.tensor([True, False, False, True]), torch.tensor([False, True, False, False]))
    assert torch.allclose(curriculum.difficulty, torch.tensor([0.6, 0.4, 0.5, 0.6]))
    for _ in range(20):
        curriculum.episode_end(ids[:1], torch.tensor([True]), torch.tensor([False]))
        curriculum.episode_end(ids[1:2], torch.tensor([False]), torch.tensor([True]))
    assert curriculum.difficulty[0] == 1.0 and curriculum.difficulty[1] == 0.0


def test_fixed_mode_and_state_round_trip_through_json():
    fixed = TerrainCurriculum(TerrainConfig(curriculum="fixed", fixed_difficulty=0.7), num_envs=2)
    assert torch.allclose(fixed.difficulty, torch.tensor([0.7, 0.7]))
    source = TerrainCurriculum(TerrainConfig(curriculum="adaptive"), num_envs=3)
    source.difficulty[:] = torch.tensor([0.1, 0.9, 0.3])
    source.set_env_steps(1234)
    restored = TerrainCurriculum(TerrainConfig(curriculum="adaptive"), num_envs=3)
    restored.load_state_dict(json.loads(json.dumps(source.state_dict())))
    assert torch.equal(restored.difficulty, source.difficulty) and restored.env_steps == 1234
    with pytest.raises(ValueError, match="mode"):
        TerrainCurriculum(TerrainConfig(), num_envs=3).load_state_dict(source.state_dict())
    with pytest.raises(ValueError, match="levels"):
        TerrainCurriculum(TerrainConfig(curriculum="adaptive"), num_envs=5).load_state_dict(source.state_dict())
    # a resized state loads into another env count, levels repeated in order
    wider = TerrainCurriculum(TerrainConfig(curriculum="adaptive"), num_envs=7)
    wider.load_state_dict(resize_curriculum_state(source.state_dict(), 7))
    assert torch.allclose(wider.difficulty, torch.tensor([0.1, 0.9, 0.3, 0.1, 0.9, 0.3, 0.1])) and wider.env_steps == 1234
    assert resize_curriculum_state(source.state_dict(), 2)["difficulty"] == pytest.approx([0.1, 0.9])
    assert source.state_dict()["difficulty"] == pytest.approx([0.1, 0.9, 0.3])
    with pytest.raises(ValueError, match="num_envs >= 1"):
        resize_curriculum_state(source.state_dict(), 0)


def test_mixed_mode_draws_full_difficulty_half_the_time_else_uniform():
    curriculum = TerrainCurriculum(TerrainConfig(curriculum="mixed"), num_envs=20_000)
    curriculum.draw_for_reset(torch.arange(20_000), np.random.default_rng(0))
    levels = curriculum.difficulty.numpy()
    assert abs(np.mean(levels == 1.0) - 0.5) < 0.02
    below = levels[levels < 1.0]
    assert abs(below.mean() - 0.5) < 0.02 and below.min() >= 0.0


def test_sampling_weights_normalise_and_skip_zero_weights():
    names, probabilities = TerrainConfig(weights=(("hills", 3.0), ("stairs", 1.0), ("flat", 0.0))).probabilities()
    assert names == ("hills", "stairs")
    np.testing.assert_allclose(probabilities, [0.75, 0.25])


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"weights": (("lava", 1.0),)}, "unknown terrain"),
        ({"weights": (("hills", -1.0),)}, "weights"),
        ({"curriculum": "cosine"}, "curriculum"),
        ({"ramp_start_steps": 5.0, "ramp_end_steps": 1.0}, "ramp_start_steps"),
        ({"fixed_difficulty": 1.5}, "fixed_difficulty"),
    ],
)
def test_invalid_terrain_configs_are_rejected(kwargs, message):
    with pytest.raises(ValueError, match=message):
        TerrainConfig(**kwargs)
