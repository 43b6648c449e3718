"""Offscreen play: a policy walking over a named terrain, to MP4 and/or a filmstrip PNG."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from perceptive_biped.env.cassie_env import CassieEnv
from perceptive_biped.evaluation.episodes import evaluation_env_config
from perceptive_biped.evaluation.policies import load_eval_policy
from perceptive_biped.sensing.noise import HeightNoiseConfig
from perceptive_biped.terrain.benchmark import stair_descent_terrain, step_terrain, trench_terrain
from perceptive_biped.terrain.generators import TERRAIN_TYPES, generate_terrain

BENCHMARK_TERRAINS = {"step": (step_terrain, 0.2), "trench": (trench_terrain, 0.3), "stair_descent": (stair_descent_terrain, 0.12)}
PLAY_TERRAINS = TERRAIN_TYPES + tuple(BENCHMARK_TERRAINS)


def terrain_heights(name: str, field, seed: int, size: float | None = None, difficulty: float = 1.0) -> np.ndarray:
    """Heights [m] of a training terrain at curriculum ``difficulty`` in [0, 1] or of a benchmark
    terrain (default size, or ``size`` m)."""
    if not 0.0 <= difficulty <= 1.0:
        raise ValueError(f"difficulty must lie in [0, 1], got {difficulty}")
    if name in BENCHMARK_TERRAINS:
        build, default = BENCHMARK_TERRAINS[name]
        return build(default if size is None else size, field).heights
    if name not in TERRAIN_TYPES:
        raise ValueError(f"unknown terrain {name!r}; allowed: {PLAY_TERRAINS}")
    return generate_terrain(name, np.random.default_rng(seed), field, difficulty)


def play_env(policy_spec: str, terrain: str, steps: int = 300, seed: int = 0, size: float | None = None, difficulty: float = 1.0):
    """One evaluation env (2 kHz, no randomisation, nominal height noise) on ``terrain`` (training
    terrains at ``difficulty``) with episodes of ``steps`` policy steps, and the loaded policy;
    clear errors for bad names."""
    if terrain not in PLAY_TERRAINS:
        raise ValueError(f"unknown terrain {terrain!r}; allowed: {PLAY_TERRAINS}")
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    policy = load_eval_policy(policy_spec, seed=seed)
    groups = tuple(dict.fromkeys(policy.groups + ("proprioception", "heights") + (("noisy_heights",) if policy.kind == "student" else ())))
    config = dataclasses.replace(
        evaluation_env_config(1, seed, groups, num_threads=1, pd_target_margin_rad=policy.pd_target_margin_rad),
        episode_length_steps=steps,
        height_noise=HeightNoiseConfig(forced_mode="nominal"),
    )
    env = CassieEnv(config, auto_reset=False)
    env.set_terrain(np.array([0]), terrain_heights(terrain, config.model.height_field, seed, size, difficulty)[None])
    return env, policy


def play(
    policy_spec: str,
    terrain: str = "flat",
    video: Path | None = None,
    filmstrip: Path | None = None,
    steps: int = 300,
    show_heights: bool = False,
    seed: int = 0,
    size: float | None = None,
    width: int = 640,
    height: int = 480,
    render: bool = True,
    difficulty: float = 1.0,
    frame_every: int = 1,
) -> dict:
    """Walk ``policy_spec`` (checkpoint, random or zero) forward at 1 m/s over ``terrain`` (a
    training terrain at curriculum ``difficulty``, or a benchmark obstacle of ``size`` m).

    Writes an MP4 (``video``, one frame every ``frame_every`` policy steps: software rendering of
    the large height field costs ≈ 0.15 s per 480 × 360 frame) and/or a row of six frames
    (``filmstrip``). With ``show_heights``
    the height samples are drawn, coloured green (left) / red (right), or for students from
    green (sample within 2 cm of the truth) to magenta (≥ 20 cm off) by their noise.
    """
    if frame_every < 1:
        raise ValueError(f"frame_every must be >= 1, got {frame_every}")
    env, policy = play_env(policy_spec, terrain, steps, seed, size, difficulty)
    config = env.config
    from perceptive_biped.env.render import EnvRenderer

    render = render and (video is not None or filmstrip is not None)
    renderer = EnvRenderer(env, 0, width=width, height=height) if render else None
    obs = env.reset()
    policy.reset(1)
    frames, fell, distance, steps_done = [], False, 0.0, 0
    for step in range(steps):
        actions = policy.act(obs)
        if renderer is not None and step % frame_every == 0:
            frames.append(renderer.render(_markers(env, obs) if show_heights else None))
        obs, _, dones, extras = env.step(actions)
        steps_done += 1
        if bool(extras["terminated"][0]):
            fell = True
        if bool(dones[0]):
            break
    distance = float(env.state.base_pos[0, 0])
    if renderer is not None:
        renderer.close()
    if video is not None:
        import imageio.v2 as imageio

        Path(video).parent.mkdir(parents=True, exist_ok=True)
        imageio.mimwrite(video, frames, fps=config.model.policy_hz / frame_every, codec="libx264", macro_block_size=1)
    if filmstrip is not None:
        import imageio.v2 as imageio

        picks = np.linspace(0, len(frames) - 1, num=min(6, len(frames))).round().astype(int)
        Path(filmstrip).parent.mkdir(parents=True, exist_ok=True)
        imageio.imwrite(filmstrip, np.concatenate([frames[i] for i in picks], axis=1))
    seconds = steps_done * env.policy_dt_s
    return {
        "policy": policy.name,
        "terrain": terrain,
        "frames": len(frames),
        "steps": steps_done,
        "fell": fell,
        "distance_m": distance,
        "mean_speed_m_s": distance / seconds if seconds else 0.0,
    }


def _markers(env: CassieEnv, obs) -> tuple[np.ndarray, np.ndarray]:
    s = env.state
    xy = env.height_sampler.points_world(s.foot_origin[:1, :, :2], s.yaw[:1])[0].reshape(-1, 2)
    clean = obs["heights"][0].numpy()
    values = obs["noisy_heights"][0].numpy() if "noisy_heights" in obs.keys() else clean
    z = values + float(s.base_pos[0, 2])
    positions = np.concatenate([xy.numpy(), z[:, None]], axis=1)
    if "noisy_heights" in obs.keys():
        error = np.clip((np.abs(values - clean) - 0.02) / 0.18, 0.0, 1.0)
        colours = np.stack([error, 1.0 - error, error, np.ones_like(error)], axis=1)
    else:
        half = len(z) // 2
        colours = np.array([[0.1, 0.8, 0.1, 1.0]] * half + [[0.9, 0.1, 0.1, 1.0]] * (len(z) - half))
    return positions, colours
