"""Per-env terrain height fields and exact height queries on MuJoCo's own triangles.

MuJoCo renders and collides a height field as two triangles per grid cell, split along the
diagonal from vertex (row r, col c) to (r + 1, c + 1). :meth:`TerrainHeights.height_at`
interpolates on exactly those triangles, so it agrees with ``mj_ray`` to float32 precision
everywhere, step edges included (DESIGN.md §1). Terrain generators (next issue) fill the
fields; until then every field is flat at z = 0.
"""

from __future__ import annotations

import numpy as np
import torch

from perceptive_biped.robot.cassie import HeightFieldConfig


class TerrainHeights:
    """Heights [m, world z] of every env's field, (num_envs, rows, cols), rows along +y.

    Vertex (r, c) sits at x = −half + c·cell, y = −half + r·cell (the field is centred on the
    world origin, which is each env's spawn point).
    """

    def __init__(self, num_envs: int, config: HeightFieldConfig, device: torch.device | str = "cpu"):
        self.config = config
        self.device = torch.device(device)
        n = config.num_vertices
        self.heights = torch.zeros(num_envs, n, n, dtype=torch.float32, device=self.device)

    @property
    def num_envs(self) -> int:
        """Number of fields."""
        return self.heights.shape[0]

    def set(self, env_ids: torch.Tensor | np.ndarray, heights_m: np.ndarray | torch.Tensor) -> None:
        """Replace the fields of ``env_ids`` with (len(env_ids), rows, cols) heights [m]."""
        values = torch.as_tensor(heights_m, dtype=torch.float32, device=self.device)
        ids = torch.as_tensor(env_ids, dtype=torch.long, device=self.device)
        if values.shape != (len(ids), *self.heights.shape[1:]):
            raise ValueError(f"heights must have shape {(len(ids), *self.heights.shape[1:])}, got {tuple(values.shape)}")
        self.heights[ids] = values

    def height_at(self, xy: torch.Tensor, env_ids: torch.Tensor | None = None) -> torch.Tensor:
        """Terrain height [m] under world points ``xy`` (E, P, 2) [m] → (E, P).

        ``env_ids`` selects the fields (default: all envs, E = num_envs). Points outside the
        field are clamped to its edge.
        """
        fields = self.heights if env_ids is None else self.heights[env_ids]
        n = fields.shape[-1]
        cell, half = self.config.cell_m, self.config.half_extent_m
        u = ((xy[..., 0] + half) / cell).clamp(0.0, n - 1.0)
        v = ((xy[..., 1] + half) / cell).clamp(0.0, n - 1.0)
        col = u.floor().clamp(max=n - 2)
        row = v.floor().clamp(max=n - 2)
        fu, fv = u - col, v - row
        col, row = col.long(), row.long()
        flat = fields.reshape(fields.shape[0], -1)
        base = row * n + col

        def vertex(offset: int) -> torch.Tensor:
            return torch.gather(flat, 1, base + offset)

        h00, h01, h10, h11 = vertex(0), vertex(1), vertex(n), vertex(n + 1)
        lower = h00 + fu * (h01 - h00) + fv * (h11 - h01)  # triangle (r,c),(r,c+1),(r+1,c+1)
        upper = h00 + fv * (h10 - h00) + fu * (h11 - h10)  # triangle (r,c),(r+1,c),(r+1,c+1)
        return torch.where(fu >= fv, lower, upper)

    def normal_at(self, xy: torch.Tensor, env_ids: torch.Tensor | None = None) -> torch.Tensor:
        """Unit upward terrain normal under world points ``xy`` (E, P, 2) [m] → (E, P, 3).

        Each slope is the minmod of the one-sided differences of :meth:`height_at` one cell
        either side in x and in y: the smaller of the two when they agree in sign, else 0. That
        is the exact normal of a plane and within a cell's curvature of a smooth hill's, and it
        stays level on a tile or tread top next to its edge, where a central difference would
        tilt it by the edge's height over two cells.
        """
        step = self.config.cell_m
        offsets = torch.tensor([[step, 0.0], [-step, 0.0], [0.0, step], [0.0, -step], [0.0, 0.0]], dtype=xy.dtype, device=xy.device)
        points = (xy[..., None, :] + offsets).reshape(xy.shape[0], -1, 2)
        heights = self.height_at(points, env_ids).reshape(*xy.shape[:-1], 5)
        centre = heights[..., 4]

        def minmod(ahead: torch.Tensor, behind: torch.Tensor) -> torch.Tensor:
            forward, backward = (ahead - centre) / step, (centre - behind) / step
            smaller = torch.where(forward.abs() < backward.abs(), forward, backward)
            return torch.where(forward * backward > 0, smaller, torch.zeros_like(smaller))

        slope_x, slope_y = minmod(heights[..., 0], heights[..., 1]), minmod(heights[..., 2], heights[..., 3])
        normal = torch.stack([-slope_x, -slope_y, torch.ones_like(slope_x)], dim=-1)
        return normal / torch.linalg.vector_norm(normal, dim=-1, keepdim=True)

    def inside(self, xy: torch.Tensor, margin_m: float) -> torch.Tensor:
        """Whether world points ``xy`` (..., 2) lie at least ``margin_m`` inside the field."""
        limit = self.config.half_extent_m - margin_m
        return (xy.abs() <= limit).all(-1)
