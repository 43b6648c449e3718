"""Terrain curriculum modes, terrain sampling weights and the checkpointable state."""

import json

import numpy as np
import pytest
import torch

from perceptive_biped.terrain.curriculum import TerrainConfig, TerrainCurriculum, episode_progressed, resize_curriculum_state
from perceptive_biped.terrain.generators import TERRAIN_TYPES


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


def test_a_fork_into_fixed_mode_keeps_the_step_count_and_pins_every_level():
    source = TerrainCurriculum(TerrainConfig(curriculum="adaptive_per_terrain", initial_difficulty=0.3), num_envs=3)
    source.levels[1, TERRAIN_TYPES.index("squares")] = 0.8
    source.set_env_steps(5678)
    pinned = TerrainCurriculum(TerrainConfig(curriculum="fixed", fixed_difficulty=1.0), num_envs=3)
    pinned.load_state_dict(json.loads(json.dumps(source.state_dict())))
    assert pinned.env_steps == 5678 and torch.all(pinned.difficulty == 1.0)
    pinned.draw_for_reset(torch.arange(3), np.random.default_rng(0))
    pinned.episode_end(torch.arange(3), torch.tensor([False] * 3), torch.tensor([True] * 3))
    assert torch.all(pinned.difficulty == 1.0)  # falls no longer lower it
    assert pinned.state_dict()["curriculum"] == "fixed"
    broken = {**source.state_dict(), "env_steps": -1}
    with pytest.raises(ValueError, match="env_steps"):
        TerrainCurriculum(TerrainConfig(curriculum="fixed"), num_envs=3).load_state_dict(broken)
    with pytest.raises(ValueError, match="mode"):  # a pinned run has no levels to adapt from
        TerrainCurriculum(TerrainConfig(curriculum="adaptive"), num_envs=3).load_state_dict(pinned.state_dict())


def test_per_terrain_levels_move_only_for_the_terrain_of_the_episode():
    hills, squares = TERRAIN_TYPES.index("hills"), TERRAIN_TYPES.index("squares")
    curriculum = TerrainCurriculum(TerrainConfig(curriculum="adaptive_per_terrain", initial_difficulty=0.5), num_envs=2)
    ids, rng = torch.arange(2), np.random.default_rng(0)
    # env 0 keeps succeeding on hills, env 1 keeps falling on squares
    for _ in range(3):
        curriculum.draw_for_reset(ids, rng, torch.tensor([hills, squares]))
        curriculum.episode_end(ids, torch.tensor([True, False]), torch.tensor([False, True]))
    assert curriculum.levels[0, hills] == pytest.approx(0.8) and curriculum.levels[1, squares] == pytest.approx(0.2)
    untouched = [i for i in range(len(TERRAIN_TYPES)) if i not in (hills, squares)]
    assert torch.all(curriculum.levels[:, untouched] == 0.5)
    assert curriculum.levels[0, squares] == 0.5 and curriculum.levels[1, hills] == 0.5
    # the next episode starts at the env's level for the type drawn
    curriculum.draw_for_reset(ids, rng, torch.tensor([squares, hills]))
    assert torch.allclose(curriculum.difficulty, torch.tensor([0.5, 0.5]))
    curriculum.draw_for_reset(ids, rng, torch.tensor([hills, squares]))
    assert torch.allclose(curriculum.difficulty, torch.tensor([0.8, 0.2]))
    assert curriculum.mean_levels()["hills"] == pytest.approx(0.65) and "flat" not in curriculum.mean_levels()
    with pytest.raises(ValueError, match="terrain_index"):
        curriculum.draw_for_reset(ids, rng)

    # JSON round trip, env-count resize, and an adaptive state widened to per-terrain levels
    restored = TerrainCurriculum(curriculum.config, num_envs=2)
    restored.load_state_dict(json.loads(json.dumps(curriculum.state_dict())))
    assert torch.equal(restored.levels, curriculum.levels) and torch.equal(restored.terrain_index, curriculum.terrain_index)
    wider = TerrainCurriculum(curriculum.config, num_envs=4)
    wider.load_state_dict(resize_curriculum_state(curriculum.state_dict(), 4))
    assert torch.equal(wider.levels, curriculum.levels.repeat(2, 1)) and torch.equal(wider.terrain_index, torch.tensor([hills, squares] * 2))
    adaptive = TerrainCurriculum(TerrainConfig(curriculum="adaptive"), num_envs=2)
    adaptive.difficulty[:] = torch.tensor([0.3, 0.7])
    widened = TerrainCurriculum(curriculum.config, num_envs=2)
    widened.load_state_dict(adaptive.state_dict())
    assert torch.allclose(widened.levels, torch.tensor([[0.3], [0.7]]).expand(2, len(TERRAIN_TYPES)))
    with pytest.raises(ValueError, match="mode"):  # per-terrain levels do not fold back into one
        adaptive.load_state_dict(curriculum.state_dict())
    broken = curriculum.state_dict()
    broken["levels"] = [[2.0] * len(TERRAIN_TYPES)] * 2
    with pytest.raises(ValueError, match="per-terrain levels"):
        restored.load_state_dict(broken)
    assert torch.equal(restored.levels, curriculum.levels)  # a rejected state changes nothing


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
        ({"progress_rule": "distance"}, "progress_rule must be one of"),
        ({"progress_min_path_m": -1.0}, "progress_min_path_m"),
    ],
)
def test_invalid_terrain_configs_are_rejected(kwargs, message):
    with pytest.raises(ValueError, match=message):
        TerrainConfig(**kwargs)


def test_progress_rules_against_hand_worked_episodes():
    # per episode: end point [m], commanded path length [m], commanded displacement [m], fell
    cases = {
        "forward, walked 4 of 7.5 m": ((4.0, 0.0), 7.5, (7.5, 0.0), False),
        "forward, walked 3 of 7.5 m": ((3.0, 0.0), 7.5, (7.5, 0.0), False),
        "forward 3 m then back 3 m, followed": ((0.2, 0.1), 6.0, (0.0, 0.0), False),
        "backward 5 m, walked forward instead": ((4.0, 0.0), 5.0, (-5.0, 0.0), False),
        "standing, drifted 0.3 m": ((0.3, 0.0), 0.0, (0.0, 0.0), False),
        "standing, drifted 0.7 m": ((0.7, 0.0), 0.0, (0.0, 0.0), False),
        "forward, walked 7.5 m, then fell": ((7.5, 0.0), 7.5, (7.5, 0.0), True),
    }
    end, path, displacement, fell = (torch.tensor([case[k] for case in cases.values()]) for k in range(4))
    net = episode_progressed(TerrainConfig(), end, path, displacement, fell)
    # f = 0.5: net distance >= 0.5 path; displacement error <= 0.5 max(path, 1 m)
    tracked = episode_progressed(TerrainConfig(progress_rule="commanded_displacement"), end, path, displacement, fell)
    assert dict(zip(cases, net.tolist())) == dict(zip(cases, [True, False, False, True, False, False, False]))
    assert dict(zip(cases, tracked.tolist())) == dict(zip(cases, [True, False, True, False, True, False, False]))
    stricter = TerrainConfig(progress_rule="commanded_displacement", progress_fraction=0.8, progress_min_path_m=2.0)
    # error 0.3 m <= 0.2 * 2 m; error 0.7 m is not; error 3.5 m > 0.2 * 7.5 m
    assert episode_progressed(stricter, end, path, displacement, fell).tolist() == [False, False, True, False, True, False, False]
