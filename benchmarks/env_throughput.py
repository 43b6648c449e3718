"""Environment throughput against the physics limit, in one process and one run.

(a) physics only: the env's own batched models and threads, PD targets held, one policy step
    (all physics substeps) per call; (b) the full environment step with random actions
    (observations, rewards, terminations, resets). Both are counted in policy steps per second
    over all envs. Prints one JSON object.

    python benchmarks/env_throughput.py --num-envs 64 --sim-hz 2000 --threads 2 --seconds 10
    python benchmarks/env_throughput.py --sim-backend warp --device cuda --num-envs 4096 --field-half-extent 4
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import torch

from perceptive_biped.env import CassieEnv, EnvConfig
from perceptive_biped.robot import CassieModelConfig
from perceptive_biped.robot.cassie import HeightFieldConfig
from perceptive_biped.terrain.curriculum import TerrainConfig


def _timed(fn, seconds: float) -> tuple[int, float]:
    calls, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        fn()
        calls += 1
    return calls, time.perf_counter() - start


def main() -> None:
    """Parse options, run both measurements, print JSON."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--sim-hz", type=float, default=2000.0)
    parser.add_argument("--seconds", type=float, default=10.0, help="duration of each measurement")
    parser.add_argument("--threads", type=int, default=2, help="MuJoCo C threads (0 = all cores)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--groups",
        default="proprioception,privileged",
        help="comma-separated observation groups computed every step (e.g. add 'heights' for a teacher)",
    )
    parser.add_argument(
        "--terrain-difficulty",
        type=float,
        default=None,
        help="regenerate training terrain at every reset at this fixed difficulty (default: flat ground)",
    )
    parser.add_argument("--sim-backend", choices=("mujoco", "warp"), default="mujoco")
    parser.add_argument("--device", default="cpu", help="torch device of the env (cuda for --sim-backend warp on a GPU)")
    parser.add_argument("--field-half-extent", type=float, default=8.0, help="per-env terrain half size [m] (Warp tiles cost memory)")
    args = parser.parse_args()

    torch.set_num_threads(1)  # the env's torch ops are tiny; leave the cores to MuJoCo's threads
    config = EnvConfig(
        num_envs=args.num_envs,
        num_threads=args.threads,
        seed=args.seed,
        model=CassieModelConfig(sim_hz=args.sim_hz, height_field=HeightFieldConfig(half_extent_m=args.field_half_extent)),
        sim_backend=args.sim_backend,
        device=args.device,
        observation_groups=tuple(g.strip() for g in args.groups.split(",") if g.strip()),
        terrain=TerrainConfig(enabled=False)
        if args.terrain_difficulty is None
        else TerrainConfig(curriculum="fixed", fixed_difficulty=args.terrain_difficulty),
    )
    env = CassieEnv(config)
    generator = torch.Generator().manual_seed(args.seed)

    def env_step() -> None:
        env.step((torch.randn(env.num_envs, env.num_actions, generator=generator) * 0.2).to(env.device))

    # contact-rich states (fallen robots) step slower than standing ones: alternate short
    # chunks that both start from a fresh reset, so both paths see the same kind of states
    for _ in range(5):
        env_step()
    chunks = max(1, int(round(args.seconds)))
    physics_calls = env_calls = 0
    physics_s = env_s = 0.0
    physics_step = env.physics.step
    in_physics_s = 0.0

    def timed_physics():
        nonlocal in_physics_s
        start = time.perf_counter()
        diverged = physics_step()
        in_physics_s += time.perf_counter() - start
        return diverged

    for _ in range(chunks):
        env.reset()
        calls, elapsed = _timed(physics_step, args.seconds / chunks)
        physics_calls, physics_s = physics_calls + calls, physics_s + elapsed
        env.reset()
        env.physics.step = timed_physics
        calls, elapsed = _timed(env_step, args.seconds / chunks)
        env.physics.step = physics_step
        env_calls, env_s = env_calls + calls, env_s + elapsed

    physics_rate = physics_calls * args.num_envs / physics_s
    env_rate = env_calls * args.num_envs / env_s
    print(
        json.dumps(
            {
                "physics_only_steps_per_s": round(physics_rate, 1),
                "env_steps_per_s": round(env_rate, 1),
                "ratio": round(env_rate / physics_rate, 3),
                "num_envs": args.num_envs,
                "sim_hz": args.sim_hz,
                "substeps": config.model.substeps,
                "threads": getattr(env.physics, "num_threads", None),
                "sim_backend": args.sim_backend,
                "device": args.device,
                "observation_groups": list(config.observation_groups),
                "terrain_difficulty": args.terrain_difficulty,
                "seconds_each": args.seconds,
                "env_overhead_ms_per_step": round(1e3 * (env_s - in_physics_s) / env_calls, 3),
                "diverged_simulations": env.diverged_total,
                "machine": platform.processor() or platform.machine(),
                "torch": torch.__version__,
            }
        )
    )


if __name__ == "__main__":
    main()
