"""Vectorised foot height sampling: both feet of every env in one call."""

from __future__ import annotations

import torch

from perceptive_biped.sensing.pattern import foot_pattern
from perceptive_biped.terrain.field import TerrainHeights


class FootHeightSampler:
    """Samples the 318-point pattern around each foot, rotated by pelvis yaw.

    ``sample`` returns terrain height minus pelvis height [m], (N, 2, 318), left foot first:
    a quantity a real robot's state estimator and height map provide (DESIGN.md §1).
    """

    def __init__(self, terrain: TerrainHeights):
        self.terrain = terrain
        self.pattern = torch.as_tensor(foot_pattern(), dtype=torch.float32, device=terrain.device)

    def points_world(self, foot_xy: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
        """World xy [m] of every sample, (N, 2, 318, 2), for foot centres (N, 2, 2) and yaw (N,) [rad]."""
        cos, sin = torch.cos(yaw)[:, None, None], torch.sin(yaw)[:, None, None]
        px, py = self.pattern[:, 0], self.pattern[:, 1]
        x = cos * px - sin * py + foot_xy[..., 0:1]
        y = sin * px + cos * py + foot_xy[..., 1:2]
        return torch.stack((x, y), dim=-1)

    def sample(self, foot_xy: torch.Tensor, yaw: torch.Tensor, pelvis_z: torch.Tensor) -> torch.Tensor:
        """Terrain height minus pelvis height [m] at every sample, (N, 2, 318)."""
        points = self.points_world(foot_xy, yaw)
        n = points.shape[0]
        heights = self.terrain.height_at(points.reshape(n, -1, 2)).reshape(n, 2, -1)
        return heights - pelvis_z[:, None, None]
