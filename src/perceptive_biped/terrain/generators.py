"""Training-terrain generators: pure functions of (rng, field, difficulty) → heights [m].

Each returns a (rows, cols) array on the env's height-field grid (rows along +y, columns along
+x, spawn at the centre), with a flat spawn patch and the spawn at height 0. Parameters are the
paper's ("Terrain Generation"); where it is silent, the reference code's (reference facts §5):

* ``hills``: Perlin(2.5 m) + 0.2·Perlin(0.71 m), normalised to [0, 0.8 m];
* ``edges``: Perlin(1 m) quantised to two levels {0, h}, h ~ U(0.15, 0.25) m;
* ``quantized_hills``: Perlin(2.5 m) quantised to steps of h ~ U(0.12, 0.18) m (bins 0.2 wide);
* ``squares``: a grid of squares with sides d ∈ [0.4, 0.6] m (whole cells) of height U(0, 0.4) m;
* ``stairs``: alternating ascending and descending flights of 10 equal steps along x with run
  d ∈ [0.3, 0.4] m (whole cells) and rise r ~ U(0.1, 0.22) m, a landing at top and bottom,
  up-first or down-first at random;
* ``gaps`` (not in the paper): 0.5 m deep trenches across x and y, spaced 1–2 m apart, widths
  up to 0.05 + 0.45·difficulty m, so the policy meets gaps before the trench benchmark;
* ``flat``.

All heights are multiplied by the curriculum difficulty c ∈ [0, 1] (gaps scale their widths
instead, since a shallow gap is no gap); c = 0 gives flat ground for every type.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from perceptive_biped.robot.cassie import HeightFieldConfig
from perceptive_biped.terrain.perlin import perlin_grid

SPAWN_PATCH_HALF_M = 0.3
"""Half-size of the square flat patch the robot spawns on [m]."""
STAIR_STEPS_PER_FLIGHT = 10
GAP_DEPTH_M = 0.5

Generator = Callable[[np.random.Generator, HeightFieldConfig, float], np.ndarray]


def _shape(field: HeightFieldConfig) -> tuple[int, int]:
    return field.num_vertices, field.num_vertices


def _frequency(wavelength_m: float, field: HeightFieldConfig) -> float:
    return field.cell_m / wavelength_m


def _whole_cells(rng: np.random.Generator, low_m: float, high_m: float, field: HeightFieldConfig) -> int:
    """A length drawn uniformly among the whole numbers of cells within [low_m, high_m]."""
    low, high = int(np.ceil(low_m / field.cell_m - 1e-9)), int(np.floor(high_m / field.cell_m + 1e-9))
    return int(rng.integers(low, high + 1))


def flat(rng: np.random.Generator, field: HeightFieldConfig, difficulty: float) -> np.ndarray:
    """Flat ground at height 0."""
    return np.zeros(_shape(field))


def hills(rng: np.random.Generator, field: HeightFieldConfig, difficulty: float) -> np.ndarray:
    """Two-octave Perlin hills normalised to [0, 0.8·c] m."""
    shape = _shape(field)
    value = perlin_grid(rng, shape, _frequency(2.5, field)) + 0.2 * perlin_grid(rng, shape, _frequency(0.71, field))
    value = (value - value.min()) / max(value.max() - value.min(), 1e-12)
    return 0.8 * difficulty * value


def edges(rng: np.random.Generator, field: HeightFieldConfig, difficulty: float) -> np.ndarray:
    """Perlin noise (1 m wavelength) thresholded at 0 into the levels {0, h·c}."""
    height = rng.uniform(0.15, 0.25)
    high = perlin_grid(rng, _shape(field), _frequency(1.0, field)) >= 0.0
    return np.where(high, height * difficulty, 0.0)


def quantized_hills(rng: np.random.Generator, field: HeightFieldConfig, difficulty: float) -> np.ndarray:
    """Perlin hills (2.5 m) quantised into bins 0.2 wide, each level h·c higher than the last."""
    step = rng.uniform(0.12, 0.18)
    value = perlin_grid(rng, _shape(field), _frequency(2.5, field))
    level = np.floor((value + 1.0) / 0.2)
    return (level - level.min()) * step * difficulty


def squares(rng: np.random.Generator, field: HeightFieldConfig, difficulty: float) -> np.ndarray:
    """Square tiles of side d ∈ [0.4, 0.6] m (whole cells), each U(0, 0.4)·c m high."""
    side = _whole_cells(rng, 0.4, 0.6, field)
    rows, cols = _shape(field)
    offset = rng.integers(0, side, size=2)
    tile_row = (np.arange(rows) + offset[0]) // side
    tile_col = (np.arange(cols) + offset[1]) // side
    tiles = rng.uniform(0.0, 0.4, size=(tile_row[-1] + 1, tile_col[-1] + 1))
    return tiles[tile_row[:, None], tile_col[None, :]] * difficulty


def stair_levels(num_blocks: int) -> np.ndarray:
    """Step level of block |b| = 0, 1, …: landing 0, 1…10, landing 10, 9…1, then repeating."""
    n = STAIR_STEPS_PER_FLIGHT
    period = np.concatenate([[0], np.arange(1, n + 1), [n], np.arange(n - 1, 0, -1)])
    return period[np.arange(num_blocks) % len(period)]


def stairs(rng: np.random.Generator, field: HeightFieldConfig, difficulty: float) -> np.ndarray:
    """Alternating flights of 10 steps along x, built outward from a landing at the spawn."""
    run = _whole_cells(rng, 0.3, 0.4, field)
    rise = rng.uniform(0.1, 0.22) * rng.choice([-1.0, 1.0])
    rows, cols = _shape(field)
    spawn = cols // 2
    # block 0 is the landing the spawn stands on (at least the spawn patch wide); blocks count
    # outward in both directions
    patch = int(round(SPAWN_PATCH_HALF_M / field.cell_m))
    distance = np.abs(np.arange(cols) - spawn)
    block = np.where(distance <= patch, 0, 1 + (distance - patch - 1) // run)
    level = stair_levels(int(block.max()) + 1)[block]
    return np.repeat((level * rise * difficulty)[None, :], rows, axis=0)


def gaps(rng: np.random.Generator, field: HeightFieldConfig, difficulty: float) -> np.ndarray:
    """0.5 m deep trenches across x and across y, 1–2 m apart, widths 0.05…(0.05 + 0.45·c) m."""
    heights = np.zeros(_shape(field))
    if difficulty <= 0:
        return heights
    n = field.num_vertices
    centre = n // 2
    widest = 0.05 + 0.45 * difficulty
    for axis in (0, 1):
        for direction in (-1, 1):
            distance = SPAWN_PATCH_HALF_M + rng.uniform(0.5, 1.5)
            while distance < field.half_extent_m:
                width = _whole_cells(rng, 0.05, widest, field)
                start = centre + direction * int(round(distance / field.cell_m))
                lo, hi = (start, start + width) if direction > 0 else (start - width + 1, start + 1)
                lo, hi = max(lo, 0), min(hi, n)
                if axis == 0:
                    heights[:, lo:hi] = -GAP_DEPTH_M
                else:
                    heights[lo:hi, :] = -GAP_DEPTH_M
                distance += width * field.cell_m + rng.uniform(1.0, 2.0)
    return heights


TERRAIN_GENERATORS: dict[str, Generator] = {
    "flat": flat,
    "hills": hills,
    "edges": edges,
    "quantized_hills": quantized_hills,
    "squares": squares,
    "stairs": stairs,
    "gaps": gaps,
}
TERRAIN_TYPES = tuple(TERRAIN_GENERATORS)


def finish_spawn(heights: np.ndarray, field: HeightFieldConfig) -> np.ndarray:
    """Flatten the spawn patch to the height under the spawn and shift the spawn to z = 0."""
    n = field.num_vertices
    centre, half = n // 2, int(round(SPAWN_PATCH_HALF_M / field.cell_m))
    spawn_height = heights[centre, centre]
    out = heights - spawn_height
    out[centre - half : centre + half + 1, centre - half : centre + half + 1] = 0.0
    return out


def generate_terrain(name: str, rng: np.random.Generator, field: HeightFieldConfig, difficulty: float) -> np.ndarray:
    """Heights [m] of terrain type ``name`` at curriculum ``difficulty`` ∈ [0, 1], spawn at 0.

    Raises ValueError for an unknown type, a difficulty outside [0, 1], or heights that do not
    fit the height field's range.
    """
    if name not in TERRAIN_GENERATORS:
        raise ValueError(f"unknown terrain {name!r}; allowed: {TERRAIN_TYPES}")
    if not (np.isfinite(difficulty) and 0.0 <= difficulty <= 1.0):
        raise ValueError(f"terrain difficulty must lie in [0, 1], got {difficulty!r}")
    heights = finish_spawn(TERRAIN_GENERATORS[name](rng, field, float(difficulty)), field)
    field.data_from_heights(heights)  # validates the range before anything is written
    return heights
