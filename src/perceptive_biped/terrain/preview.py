"""Terrain previews: a height map and a shaded 3-D view per terrain type, with both foot patterns.

Also draws the noise modes applied to one foot pattern on a step, like the paper's figures.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from perceptive_biped.robot.cassie import HeightFieldConfig
from perceptive_biped.sensing.heights import FootHeightSampler
from perceptive_biped.sensing.noise import NOISE_MODES, HeightNoise, HeightNoiseConfig
from perceptive_biped.sensing.pattern import foot_pattern
from perceptive_biped.terrain.benchmark import step_terrain
from perceptive_biped.terrain.field import TerrainHeights
from perceptive_biped.terrain.generators import TERRAIN_TYPES, generate_terrain

FOOT_XY_M = np.array([[0.0, 0.135], [0.0, -0.135]])
"""Foot centres of the standing robot at the spawn [m] (left, right)."""
VIEW_HALF_M = 3.0


def _axes_grid(field: HeightFieldConfig) -> np.ndarray:
    return -field.half_extent_m + field.cell_m * np.arange(field.num_vertices)


def plot_terrain(name: str, heights: np.ndarray, field: HeightFieldConfig, path: Path, difficulty: float) -> None:
    """Write ``path``: the full height map and a shaded 3-D view of the central 6 m × 6 m."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LightSource

    axis = _axes_grid(field)
    pattern = foot_pattern()
    fig = plt.figure(figsize=(11, 4.8))
    ax_map = fig.add_subplot(1, 2, 1)
    image = ax_map.imshow(heights, origin="lower", extent=[axis[0], axis[-1], axis[0], axis[-1]], cmap="terrain")
    for foot, colour in zip(FOOT_XY_M, ("tab:green", "tab:red")):
        ax_map.scatter(*(pattern + foot).T, s=1.5, c=colour)
    ax_map.set(title=f"{name} (difficulty {difficulty:g}): height map", xlabel="x [m]", ylabel="y [m]")
    fig.colorbar(image, ax=ax_map, label="height [m]")

    keep = np.abs(axis) <= VIEW_HALF_M
    x, y = np.meshgrid(axis[keep], axis[keep])
    z = heights[np.ix_(keep, keep)]
    ax_3d = fig.add_subplot(1, 2, 2, projection="3d")
    colours = LightSource(azdeg=315, altdeg=45).shade(z, cmap=plt.get_cmap("terrain"), blend_mode="soft")
    ax_3d.plot_surface(x, y, z, facecolors=colours, rstride=2, cstride=2, linewidth=0, antialiased=False, shade=False)
    terrain = TerrainHeights(1, field)
    terrain.set(np.array([0]), heights[None])
    for foot, colour in zip(FOOT_XY_M, ("tab:green", "tab:red")):
        points = pattern + foot
        top = terrain.height_at(torch.as_tensor(points, dtype=torch.float32)[None])[0].numpy()
        ax_3d.scatter(points[:, 0], points[:, 1], top + 0.01, s=2, c=colour, depthshade=False)
    ax_3d.set(title="shaded view (central 6 m), foot patterns", xlabel="x [m]", ylabel="y [m]", zlabel="z [m]")
    ax_3d.view_init(elev=35, azim=-120)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_noise_modes(field: HeightFieldConfig, path: Path, seed: int = 0) -> None:
    """Write ``path``: the left-foot pattern on a 0.2 m step, clean and under each noise mode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    heights = step_terrain(0.2, field, start_x_m=0.3).heights
    terrain = TerrainHeights(1, field)
    terrain.set(np.array([0]), heights[None])
    sampler = FootHeightSampler(terrain)
    foot_xy = torch.as_tensor(FOOT_XY_M, dtype=torch.float32)[None]
    yaw, pelvis = torch.zeros(1), torch.zeros(1)
    clean = sampler.sample(foot_xy, yaw, pelvis)[0, 0].numpy()
    pattern = foot_pattern() + FOOT_XY_M[0]
    fig, axes = plt.subplots(1, 4, figsize=(16, 4.2), subplot_kw={"projection": "3d"})
    panels = [("clean", clean)]
    for index, mode in enumerate(NOISE_MODES):
        noise = HeightNoise(HeightNoiseConfig(forced_mode=mode), 1, 300, seed + index, "cpu")
        noise.reset(torch.arange(1))
        panels.append((mode, noise.sample(sampler, foot_xy, yaw, pelvis)[0, 0].numpy()))
    for ax, (title, values) in zip(axes, panels):
        ax.scatter(pattern[:, 0], pattern[:, 1], clean, s=2, c="0.7", depthshade=False)
        ax.scatter(pattern[:, 0], pattern[:, 1], values, s=3, c=values, cmap="viridis", depthshade=False)
        ax.set(title=title, xlabel="x [m]", ylabel="y [m]", zlabel="height [m]", zlim=(-0.6, 0.8))
        ax.view_init(elev=20, azim=-110)
    fig.suptitle("Left-foot height samples on a 0.2 m step (grey: clean)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_previews(out_dir: Path, difficulty: float = 1.0, seed: int = 0, field: HeightFieldConfig | None = None) -> list[Path]:
    """One PNG per terrain type plus ``noise_modes.png`` in ``out_dir``; returns the paths."""
    field = field or HeightFieldConfig()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for index, name in enumerate(TERRAIN_TYPES):
        heights = generate_terrain(name, np.random.default_rng(seed + index), field, difficulty)
        path = out_dir / f"{name}.png"
        plot_terrain(name, heights, field, path, difficulty)
        written.append(path)
    path = out_dir / "noise_modes.png"
    plot_noise_modes(field, path, seed)
    written.append(path)
    return written
