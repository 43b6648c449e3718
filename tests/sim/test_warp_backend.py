"""MuJoCo Warp backend on Warp's CPU device against the C backend (tiny sizes).

Measured agreement (float32 Warp vs float64 C, 3 envs on flat / hills / stairs, PD targets held
at home + N(0, 0.1) rad for 1 s = 40 policy steps at 2 kHz, the robot sagging and falling):
qpos within 2e-4 after one step and 8.4e-3 after 1 s; in the env (random actions, 40 steps on
difficulty-0.5 terrain) the 40-step returns agree within 1.1 % (single steps differ by up to 0.25
when a contact event lands one policy step apart), heights within 0.021 m and proprioception
within 0.11. The bounds below leave a factor of two to three.
"""

import dataclasses

import numpy as np
import pytest
import torch

pytest.importorskip("mujoco_warp")

from perceptive_biped.env import PROPRIOCEPTION_LAYOUT, CassieEnv, EnvConfig  # noqa: E402
from perceptive_biped.robot import CassieModel, CassieModelConfig  # noqa: E402
from perceptive_biped.sim import BatchedPhysics  # noqa: E402
from perceptive_biped.sim.warp_backend import TileLayout, WarpPhysics, warp_device  # noqa: E402
from perceptive_biped.terrain.curriculum import TerrainConfig  # noqa: E402
from perceptive_biped.terrain.generators import generate_terrain  # noqa: E402


@pytest.fixture(scope="module")
def cassie():
    return CassieModel(CassieModelConfig(sim_hz=2000.0))


def test_tiles_do_not_overlap_and_centre_each_env_field():
    layout = TileLayout(num_envs=5, vertices=11, cell_m=0.5)
    assert (layout.rows, layout.cols) == (2, 3)
    corners = {layout.first_vertex(e) for e in range(5)}
    assert len(corners) == 5 and all(r % 12 == 0 and c % 12 == 0 for r, c in corners)
    # the centre vertex of env e's tile sits at offsets_m[e]
    for env in range(5):
        r0, c0 = layout.first_vertex(env)
        x = -layout.half_x_m + (c0 + 5) * 0.5
        y = -layout.half_y_m + (r0 + 5) * 0.5
        np.testing.assert_allclose(layout.offsets_m[env], [x, y])


def test_warp_trajectories_match_the_c_backend_over_one_second(cassie):
    n = 3
    warp, c = WarpPhysics(cassie, n, "cpu"), BatchedPhysics(cassie, n, 1)
    rng = np.random.default_rng(0)
    field = cassie.config.height_field
    heights = np.stack([np.zeros((field.num_vertices,) * 2), generate_terrain("hills", rng, field, 0.5), generate_terrain("stairs", rng, field, 0.3)])
    ctrl = np.repeat(cassie.model.key("home").ctrl[None], n, 0) + np.concatenate([np.zeros((1, 10)), rng.normal(0, 0.1, (2, 10))])
    qpos = np.repeat(cassie.home_qpos[None], n, 0)
    for physics in (warp, c):
        physics.set_heights(np.arange(n), heights)
        physics.reset(np.arange(n), qpos, np.zeros((n, cassie.model.nv)), ctrl)
    np.testing.assert_allclose(warp.qpos.numpy(), c.qpos, atol=1e-6)
    np.testing.assert_allclose(warp.terrain_data(2), c.terrain_data(2), atol=1e-6)
    for step in range(40):
        assert not warp.step().any() and not c.step().any()
        if step == 0:
            np.testing.assert_allclose(warp.qpos.numpy(), c.qpos, atol=5e-4)
    np.testing.assert_allclose(warp.qpos.numpy(), c.qpos, atol=2e-2)
    # world-frame position sensors come back in each env's own frame
    foot = cassie.indices.sensor["left-foot-origin"]
    np.testing.assert_allclose(warp.sensordata.numpy()[:, foot], c.sensordata[:, foot], atol=2e-2)


def test_per_env_parameters_terrain_and_divergence_are_isolated(cassie):
    physics = WarpPhysics(cassie, 3, "cpu")
    heavier = cassie.nominal["body_mass"] * 1.5
    physics.set_parameters(np.array([1]), body_mass=heavier[None])
    physics.set_heights(np.array([2]), np.full((1, *physics.field_shape), 0.2))
    home = np.repeat(cassie.home_qpos[None], 3, 0)
    home[2, 2] += 0.2
    physics.reset(np.arange(3), home, np.zeros((3, cassie.model.nv)), np.repeat(cassie.model.key("home").ctrl[None], 3, 0))
    for _ in range(10):
        physics.step()
    np.testing.assert_allclose(physics.parameters("body_mass")[0], cassie.nominal["body_mass"], rtol=1e-6)
    np.testing.assert_allclose(physics.parameters("body_mass")[1], heavier, rtol=1e-6)
    qpos = physics.qpos.numpy()
    assert qpos[2, 2] - qpos[0, 2] == pytest.approx(0.2, abs=2e-3)
    assert abs(qpos[1, 2] - qpos[0, 2]) > 1e-4
    physics.qvel[1, :] = float("nan")
    assert physics.step().tolist() == [False, True, False]
    assert 1 in physics.last_report.errors
    with pytest.raises(ValueError, match="unknown per-env parameter"):
        physics.set_parameters(np.array([0]), actuator_gear=np.zeros((1, 10, 6)))
    with pytest.raises(ValueError, match="outside"):
        physics.set_heights(np.array([0]), np.full((1, *physics.field_shape), 9.0))


def proprioception_blocks() -> dict[str, list[int]]:
    """Column indices of each named block of the proprioception, from the env's layout."""
    blocks, start = {}, 0
    for name, size, _ in PROPRIOCEPTION_LAYOUT:
        blocks[name], start = list(range(start, start + size)), start + size
    return blocks


def test_env_on_warp_matches_the_env_on_c_mujoco():
    base = EnvConfig(
        num_envs=3,
        seed=3,
        num_threads=1,
        model=CassieModelConfig(sim_hz=2000.0),
        terrain=TerrainConfig(curriculum="fixed", fixed_difficulty=0.5),
        observation_groups=("proprioception", "heights", "privileged"),
    )
    warp_env, c_env = CassieEnv(dataclasses.replace(base, sim_backend="warp")), CassieEnv(base)
    torch.testing.assert_close(warp_env.get_observations()["proprioception"], c_env.get_observations()["proprioception"], atol=1e-5, rtol=0)
    generator = torch.Generator().manual_seed(0)
    return_w = return_c = 0.0
    for _ in range(40):
        actions = torch.randn(3, 10, generator=generator) * 0.1
        obs_w, reward_w, done_w, _ = warp_env.step(actions)
        obs_c, reward_c, done_c, _ = c_env.step(actions)
        assert torch.equal(done_w, done_c)
        return_w, return_c = return_w + reward_w, return_c + reward_c
    assert ((return_w - return_c).abs() / return_c).max() < 0.03
    assert (obs_w["heights"] - obs_c["heights"]).abs().max() < 0.05
    # Contacts make 40 random-action steps mildly chaotic, and Warp's CPU code generation differs
    # between machines, so velocities are bounded relative to their size and positions tightly.
    # Measured on this project's dev machine: 0.0145 rad and 0.16 of the RMS velocity.
    blocks = proprioception_blocks()
    gap = (obs_w["proprioception"] - obs_c["proprioception"]).abs()
    positions, velocities = blocks["motor_pos"] + blocks["joint_pos"], blocks["motor_vel"] + blocks["joint_vel"]
    assert gap[:, positions].max() < 0.06
    assert gap[:, velocities].max() < 0.5 * obs_c["proprioception"][:, velocities].pow(2).mean().sqrt()
    assert gap[:, blocks["pelvis_quat_heading"]].max() < 0.05


def test_unavailable_device_or_package_gives_a_clear_error(monkeypatch):
    import warp

    if not any(d.is_cuda for d in warp.get_devices()):
        with pytest.raises(RuntimeError, match="warp device 'cuda:0' is not available"):
            warp_device("cuda")
    import builtins

    real_import = builtins.__import__

    def no_warp(name, *args, **kwargs):
        if name.startswith("mujoco_warp"):
            raise ImportError("No module named 'mujoco_warp'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_warp)
    from perceptive_biped.sim.warp_backend import import_warp

    with pytest.raises(ImportError, match="pip install 'perceptive-biped\\[warp\\]'"):
        import_warp()
    with pytest.raises(ValueError, match="sim_backend"):
        EnvConfig(sim_backend="bullet")


def test_evaluation_and_collection_run_on_the_warp_backend(tmp_path, tiny_teacher):
    from perceptive_biped.evaluation.episodes import evaluation_env_config, run_episodes
    from perceptive_biped.evaluation.policies import load_eval_policy
    from perceptive_biped.terrain.benchmark import step_terrain
    from perceptive_biped.training.dataset import EpisodeDataset
    from perceptive_biped.training.distill import collect

    teacher = tiny_teacher()
    policy = load_eval_policy(teacher)
    config = dataclasses.replace(evaluation_env_config(2, 0, policy.groups, sim_backend="warp"), episode_length_steps=5)
    env = CassieEnv(config, auto_reset=False)
    obstacle = step_terrain(0.1, env.config.model.height_field)
    results = run_episodes(policy, env, obstacle.heights, obstacle.far_edge_x_m)
    assert results.length_steps.tolist() == [5.0, 5.0] and results.passed.shape == (2,)
    written = collect(teacher, tmp_path / "data", steps=8, num_envs=2, shard_steps=4, progress=False, sim_backend="warp")
    assert written == {"train": 8, "test": 2}
    assert EpisodeDataset(tmp_path / "data" / "train").num_steps == 8


def test_ppo_training_runs_on_the_warp_backend(tmp_path):
    from perceptive_biped.training.config import preset
    from perceptive_biped.training.trainer import Trainer

    config = preset("default")
    config = dataclasses.replace(
        config,
        env=dataclasses.replace(config.env, num_envs=2, sim_backend="warp"),
        ppo=dataclasses.replace(config.ppo, num_steps_per_env=4, num_mini_batches=1, num_learning_epochs=1),
    )
    trainer = Trainer(config, tmp_path / "run", progress=False)
    checkpoint = trainer.train(total_steps=8)
    assert trainer.env_steps == 8 and checkpoint.name == "iter_000001"
