"""Benchmark terrains with grid-exact geometry (DESIGN.md §1).

Every feature starts and ends on cell boundaries and measures a whole number of cells, so the
nominal sizes are the simulated ones (the reference's float floor division quantised trench
widths). All vary along x only, start ``start_x_m`` (1 m) ahead of the spawn, and are returned as
heights [m] on the env's height-field grid (rows along +y, columns along +x, spawn at the centre),
with the x of the obstacle's far edge for the "pass" metric.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from perceptive_biped.robot.cassie import HeightFieldConfig

TRENCH_DEPTH_M = 0.5
STEP_LENGTH_M = 1.0
STAIR_RUN_M = 0.35
STAIR_DROPS = 10


@dataclasses.dataclass(frozen=True)
class BenchmarkTerrain:
    """Heights (rows, cols) [m] and the x [m] of the obstacle's far edge."""

    heights: np.ndarray
    far_edge_x_m: float


def _cells(length_m: float, field: HeightFieldConfig, what: str) -> int:
    cells = length_m / field.cell_m
    if not (cells >= 1 and abs(cells - round(cells)) < 1e-6):
        raise ValueError(f"{what} must be a positive whole number of {field.cell_m} m cells, got {length_m} m")
    return int(round(cells))


def _column_x(field: HeightFieldConfig) -> np.ndarray:
    return -field.half_extent_m + field.cell_m * np.arange(field.num_vertices)


def _start_column(field: HeightFieldConfig, start_x_m: float) -> int:
    return int(round((start_x_m + field.half_extent_m) / field.cell_m))


def _profile_to_field(profile: np.ndarray, field: HeightFieldConfig) -> np.ndarray:
    return np.repeat(profile[None, :], field.num_vertices, axis=0)


def step_terrain(height_m: float, field: HeightFieldConfig, start_x_m: float = 1.0) -> BenchmarkTerrain:
    """A box ``height_m`` high and 1 m long starting ``start_x_m`` ahead of the spawn."""
    if not 0 < height_m <= field.max_height_m:
        raise ValueError(f"step height must lie in (0, {field.max_height_m}] m, got {height_m}")
    first, length = _start_column(field, start_x_m), _cells(STEP_LENGTH_M, field, "step length")
    profile = np.zeros(field.num_vertices)
    profile[first : first + length] = height_m
    return BenchmarkTerrain(_profile_to_field(profile, field), float(_column_x(field)[first + length - 1]))


def trench_terrain(width_m: float, field: HeightFieldConfig, start_x_m: float = 1.0) -> BenchmarkTerrain:
    """A 0.5 m deep trench ``width_m`` wide (a whole number of cells) starting ``start_x_m`` ahead."""
    first, width = _start_column(field, start_x_m), _cells(width_m, field, "trench width")
    profile = np.zeros(field.num_vertices)
    profile[first : first + width] = -TRENCH_DEPTH_M
    return BenchmarkTerrain(_profile_to_field(profile, field), float(_column_x(field)[first + width]))


def stair_descent_terrain(
    rise_m: float, field: HeightFieldConfig, run_m: float = STAIR_RUN_M, drops: int = STAIR_DROPS, start_x_m: float = 1.0
) -> BenchmarkTerrain:
    """``drops`` steps down of ``rise_m`` each with a ``run_m`` run, the first at ``start_x_m``."""
    if not 0 < rise_m * drops <= -field.min_height_m:
        raise ValueError(f"stair rise must lie in (0, {-field.min_height_m / drops}] m for {drops} drops, got {rise_m}")
    first, run = _start_column(field, start_x_m), _cells(run_m, field, "stair run")
    profile = np.zeros(field.num_vertices)
    for drop in range(drops):
        profile[first + drop * run :] = -(drop + 1) * rise_m
    return BenchmarkTerrain(_profile_to_field(profile, field), float(_column_x(field)[first + (drops - 1) * run]))
