"""Terrain: per-env height fields, exact height queries and the grid-exact benchmark terrains.

Training-terrain generators and the curriculum come with the terrain issue.
"""

from perceptive_biped.terrain.benchmark import BenchmarkTerrain, stair_descent_terrain, step_terrain, trench_terrain
from perceptive_biped.terrain.field import TerrainHeights

__all__ = ["BenchmarkTerrain", "TerrainHeights", "stair_descent_terrain", "step_terrain", "trench_terrain"]
