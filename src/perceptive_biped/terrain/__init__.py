"""Terrain: per-env height fields (flat for now; generators and curriculum come next)."""

from perceptive_biped.terrain.field import TerrainHeights

__all__ = ["TerrainHeights"]
