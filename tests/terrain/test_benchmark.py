"""Grid-exact benchmark terrains."""

import numpy as np
import pytest

from perceptive_biped.robot import HeightFieldConfig
from perceptive_biped.terrain.benchmark import stair_descent_terrain, step_terrain, trench_terrain

FIELD = HeightFieldConfig()
X = -FIELD.half_extent_m + FIELD.cell_m * np.arange(FIELD.num_vertices)


def test_step_is_one_metre_long_starting_one_metre_ahead():
    terrain = step_terrain(0.3, FIELD)
    profile = terrain.heights[0]
    assert np.all(terrain.heights == profile)  # constant along y
    raised = X[profile == 0.3]
    assert raised.min() == pytest.approx(1.0) and raised.max() == pytest.approx(1.95)
    assert len(raised) == 20 and terrain.far_edge_x_m == pytest.approx(1.95)


@pytest.mark.parametrize("width_m", [0.05, 0.15, 0.25, 0.35, 0.45, 0.5])
def test_trench_widths_are_exact(width_m):
    terrain = trench_terrain(width_m, FIELD)
    deep = terrain.heights[0] == -0.5
    assert deep.sum() == round(width_m / 0.05)
    assert X[deep].min() == pytest.approx(1.0)
    assert terrain.far_edge_x_m == pytest.approx(1.0 + width_m)


def test_stair_descent_has_ten_drops_with_a_35_cm_run():
    terrain = stair_descent_terrain(0.16, FIELD)
    profile = terrain.heights[0]
    levels = np.unique(np.round(profile, 9))
    assert len(levels) == 11 and levels.min() == pytest.approx(-1.6)
    for drop in range(10):
        on_tread = (X >= 1.0 + 0.35 * drop - 1e-9) & (X < 1.0 + 0.35 * (drop + 1) - 1e-9)
        if drop < 9:
            assert np.allclose(profile[on_tread], -0.16 * (drop + 1))
    assert np.all(profile[X < 1.0 - 1e-9] == 0.0)


def test_bad_benchmark_sizes_are_rejected():
    with pytest.raises(ValueError, match="whole number"):
        trench_terrain(0.07, FIELD)
    with pytest.raises(ValueError, match="trench width"):
        trench_terrain(-0.1, FIELD)
    with pytest.raises(ValueError, match="step height"):
        step_terrain(-0.1, FIELD)
    with pytest.raises(ValueError, match="stair rise"):
        stair_descent_terrain(0.35, FIELD)
