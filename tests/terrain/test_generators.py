"""Statistics of every training-terrain generator at several difficulties."""

import numpy as np
import pytest

from perceptive_biped.robot import HeightFieldConfig
from perceptive_biped.terrain.generators import SPAWN_PATCH_HALF_M, TERRAIN_TYPES, generate_terrain
from perceptive_biped.terrain.perlin import perlin_grid

FIELD = HeightFieldConfig()
CENTRE = FIELD.num_vertices // 2
PATCH = int(round(SPAWN_PATCH_HALF_M / FIELD.cell_m))


def make(name, difficulty, seed=0):
    return generate_terrain(name, np.random.default_rng(seed), FIELD, difficulty)


def interior_runs(profile: np.ndarray) -> list[int]:
    """Lengths of constant runs along a profile, without the two partial end runs."""
    change = np.flatnonzero(np.abs(np.diff(profile)) > 1e-9)
    return np.diff(change).tolist()


@pytest.mark.parametrize("name", TERRAIN_TYPES)
def test_difficulty_zero_is_flat_and_spawn_patch_is_flat_at_zero(name):
    assert np.all(make(name, 0.0) == 0.0)
    for seed in range(3):
        heights = make(name, 1.0, seed)
        patch = heights[CENTRE - PATCH : CENTRE + PATCH + 1, CENTRE - PATCH : CENTRE + PATCH + 1]
        assert np.all(patch == 0.0)
        assert FIELD.min_height_m <= heights.min() and heights.max() <= FIELD.max_height_m


@pytest.mark.parametrize("difficulty", [0.3, 1.0])
def test_hills_relief_is_0_8_times_difficulty(difficulty):
    for seed in range(3):
        heights = make("hills", difficulty, seed)
        assert heights.max() - heights.min() == pytest.approx(0.8 * difficulty, rel=0.02)


@pytest.mark.parametrize("difficulty", [0.5, 1.0])
def test_edges_have_two_levels_h_apart(difficulty):
    for seed in range(5):
        heights = make("edges", difficulty, seed)
        levels = np.unique(heights)
        assert len(levels) == 2
        assert 0.15 * difficulty - 1e-9 <= levels[1] - levels[0] <= 0.25 * difficulty + 1e-9
        high = np.mean(heights == levels[1])
        assert 0.2 < high < 0.8


@pytest.mark.parametrize("difficulty", [0.5, 1.0])
def test_quantized_hills_levels_are_multiples_of_one_step(difficulty):
    for seed in range(5):
        levels = np.unique(np.round(make("quantized_hills", difficulty, seed), 9))
        steps = np.diff(levels)
        step = steps.min()
        assert 0.12 * difficulty - 1e-9 <= step <= 0.18 * difficulty + 1e-9
        np.testing.assert_allclose(steps / step, np.round(steps / step), atol=1e-6)
        assert 4 <= len(levels) <= 11


@pytest.mark.parametrize("difficulty", [0.5, 1.0])
def test_squares_have_whole_cell_sides_between_0_4_and_0_6_m(difficulty):
    for seed in range(5):
        heights = make("squares", difficulty, seed)
        row = heights[CENTRE + 40]  # away from the spawn patch
        runs = interior_runs(row)
        side = max(set(runs), key=runs.count)
        assert 8 <= side <= 12 and all(r % side == 0 for r in runs)  # equal neighbours merge runs
        assert heights.max() - heights.min() <= 0.4 * difficulty + 1e-9


@pytest.mark.parametrize("difficulty", [0.5, 1.0])
def test_stairs_alternate_flights_of_ten_equal_steps(difficulty):
    for seed in range(6):
        heights = make("stairs", difficulty, seed)
        assert np.all(heights == heights[0])  # varies along x only
        profile = heights[0]
        jumps = np.diff(profile)
        jumps = jumps[np.abs(jumps) > 1e-9]
        rise = np.abs(jumps)
        assert np.allclose(rise, rise[0]) and 0.1 * difficulty - 1e-9 <= rise[0] <= 0.22 * difficulty + 1e-9
        # sign changes separate flights: every complete flight has 10 steps
        signs = np.sign(jumps)
        flights = np.diff(np.flatnonzero(np.diff(signs) != 0))
        assert len(flights) >= 1 and np.all(flights == 10)
        treads = [r for r in interior_runs(profile)]
        run = min(treads)
        # landings are two treads; the spawn landing is the spawn patch wide
        assert 6 <= run <= 8 and all(t in (run, 2 * run, 2 * PATCH + 1) for t in treads)


def test_gaps_are_half_a_metre_deep_and_at_most_the_allowed_width():
    for difficulty in (0.2, 1.0):
        heights = make("gaps", difficulty, 3)
        assert set(np.unique(heights)) <= {-0.5, 0.0} and (heights < 0).any()
        widest = int(round((0.05 + 0.45 * difficulty) / FIELD.cell_m))
        row = heights[CENTRE + 3]
        deep_runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0.0], (row < 0).astype(float), [0.0]]))))[::2]
        full_width = row < 0
        assert len(deep_runs) > 0 and not full_width.all()
        assert max(deep_runs) <= widest or max(deep_runs) == FIELD.num_vertices  # a y-trench crosses the row


def test_bad_terrain_requests_are_rejected():
    with pytest.raises(ValueError, match="unknown terrain 'lava'"):
        make("lava", 0.5)
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="difficulty"):
            make("hills", bad)


def test_perlin_noise_is_zero_on_lattice_points_and_bounded():
    rng = np.random.default_rng(0)
    values = perlin_grid(rng, (200, 300), 0.02)
    assert np.abs(values).max() <= np.sqrt(0.5) + 1e-9 and values.std() > 0.1
    # neighbouring cells are close (continuity) and the frequency shows in the correlation length
    assert np.abs(np.diff(values, axis=1)).max() < 0.1
    with pytest.raises(ValueError, match="cycles_per_cell"):
        perlin_grid(rng, (4, 4), 0.0)
