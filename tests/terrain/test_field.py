"""Height queries on MuJoCo's own height-field triangles, checked against mj_ray."""

import mujoco
import numpy as np
import pytest
import torch

from perceptive_biped.robot import CassieModel, CassieModelConfig, HeightFieldConfig
from perceptive_biped.terrain import TerrainHeights


def test_height_at_matches_mj_ray_on_a_rough_field():
    field = HeightFieldConfig(half_extent_m=2.0, cell_m=0.25)
    cassie = CassieModel(CassieModelConfig(height_field=field))
    n = field.num_vertices
    rng = np.random.default_rng(0)
    heights = rng.uniform(-1.0, 1.0, (n, n))
    heights[8:10, :] = 1.5  # a sharp step
    cassie.model.hfield_data[:] = field.data_from_heights(heights).ravel()
    data = mujoco.MjData(cassie.model)
    mujoco.mj_forward(cassie.model, data)

    terrain = TerrainHeights(1, field)
    terrain.set(np.array([0]), heights[None])
    points = rng.uniform(-1.95, 1.95, (400, 2))
    ours = terrain.height_at(torch.as_tensor(points, dtype=torch.float32)[None])[0].numpy()
    terrain_only = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)  # geom group 0: the field, not the robot
    geom = np.array([-1], dtype=np.int32)
    for (x, y), height in zip(points, ours):
        distance = mujoco.mj_ray(cassie.model, data, np.array([x, y, 5.0]), np.array([0, 0, -1.0]), terrain_only, 1, -1, geom)
        assert geom[0] == cassie.indices.terrain_geom
        assert height == pytest.approx(5.0 - distance, abs=1e-3)


def test_height_at_clamps_outside_and_reports_inside():
    field = HeightFieldConfig(half_extent_m=2.0, cell_m=0.5)
    terrain = TerrainHeights(2, field)
    ramp = np.tile(np.arange(field.num_vertices, dtype=float), (field.num_vertices, 1))  # rises along x
    terrain.set(np.array([1]), ramp[None])
    xy = torch.tensor([[[10.0, 0.0], [-10.0, 0.0], [0.25, 0.0]]])
    np.testing.assert_allclose(terrain.height_at(xy.expand(2, -1, -1)).numpy(), [[0, 0, 0], [8, 0, 4.5]])
    inside = terrain.inside(torch.tensor([[0.0, 0.0], [1.5, 0.0], [0.0, -1.2]]), margin_m=0.6)
    assert inside.tolist() == [True, False, True]


def test_normal_at_is_the_exact_normal_of_a_plane_and_upward_on_flat_ground():
    config = HeightFieldConfig(half_extent_m=2.0, cell_m=0.05)
    field = TerrainHeights(2, config)
    coordinate = -config.half_extent_m + config.cell_m * np.arange(config.num_vertices)
    x, y = np.meshgrid(coordinate, coordinate)  # rows run along y, columns along x
    slope_x, slope_y = 0.15, -0.4
    field.set([1], (slope_x * x + slope_y * y)[None])
    points = torch.tensor([[[0.0, 0.0], [0.37, -1.12], [1.5, 0.83]]]).expand(2, -1, -1).contiguous()
    normal = field.normal_at(points)
    expected = np.array([-slope_x, -slope_y, 1.0]) / np.linalg.norm([-slope_x, -slope_y, 1.0])
    np.testing.assert_allclose(normal[1].numpy(), np.broadcast_to(expected, (3, 3)), atol=1e-5)
    np.testing.assert_allclose(normal[0].numpy(), np.broadcast_to([0.0, 0.0, 1.0], (3, 3)), atol=1e-7)
    # one env's normal from env_ids matches the full batch's
    np.testing.assert_allclose(field.normal_at(points[:1], torch.tensor([1])).numpy(), normal[1:].numpy())


def test_normal_at_stays_level_on_a_tile_top_next_to_its_edge():
    config = HeightFieldConfig(half_extent_m=2.0, cell_m=0.05)
    field = TerrainHeights(1, config)
    coordinate = -config.half_extent_m + config.cell_m * np.arange(config.num_vertices)
    tile = np.where(np.broadcast_to(coordinate, (len(coordinate),) * 2) >= 0.5, 0.3, 0.0)  # a 30 cm rise at x = 0.5 m
    field.set([0], tile[None])
    # the piecewise-linear field (MuJoCo's too) ramps up between the vertices at 0.45 and 0.5 m: on
    # the top and below the ramp, a fraction of a cell from it, a central difference would tilt both
    points = torch.tensor([[[0.52, 0.0], [0.43, 0.3], [1.0, -0.2]]])
    np.testing.assert_allclose(field.normal_at(points)[0].numpy(), np.broadcast_to([0.0, 0.0, 1.0], (3, 3)), atol=1e-7)
    # on a smooth hill the slope is within a cell's curvature of the analytic one
    x, y = np.meshgrid(coordinate, coordinate)
    field.set([0], (0.2 * np.sin(2.0 * x) * np.cos(1.5 * y))[None])
    point = np.array([0.3, 0.4])
    slope = np.array([0.4 * np.cos(2.0 * point[0]) * np.cos(1.5 * point[1]), -0.3 * np.sin(2.0 * point[0]) * np.sin(1.5 * point[1])])
    expected = np.array([*-slope, 1.0]) / np.linalg.norm([*-slope, 1.0])
    np.testing.assert_allclose(field.normal_at(torch.tensor(point[None, None], dtype=torch.float32))[0, 0].numpy(), expected, atol=0.02)
