"""End-to-end training throughput (rollout + PPO update) against the physics limit, one run.

    python benchmarks/train_throughput.py --seconds 60 --preset default --sim-hz 2000

Builds the preset's trainer (same envs, threads and models as a real run), times physics alone
on its envs (PD targets held), then trains for ``--seconds`` and prints one JSON object with
``train_env_steps_per_s``, ``physics_only_steps_per_s``, ``ratio``, ``sim_hz``, ``preset`` and the
split of an iteration into collection and update.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from perceptive_biped.robot import CassieModelConfig
from perceptive_biped.training.config import PRESETS, preset
from perceptive_biped.training.trainer import Trainer


def main() -> None:
    """Parse options, measure, print JSON."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="training time measured")
    parser.add_argument("--preset", choices=PRESETS, default="default")
    parser.add_argument("--policy", choices=("teacher", "baseline"), default="teacher")
    parser.add_argument("--sim-hz", type=float, default=None, help="override the preset's physics rate")
    parser.add_argument("--num-envs", type=int, default=None)
    parser.add_argument("--threads", type=int, default=0)
    parser.add_argument("--critic", choices=("recurrent", "asymmetric"), default=None)
    parser.add_argument("--torch-threads", type=int, default=0, help="PPO update threads (0 = torch default)")
    parser.add_argument("--sim-backend", choices=("mujoco", "warp"), default="mujoco")
    parser.add_argument("--device", default="cpu", help="torch device of envs and PPO (cuda with --sim-backend warp)")
    args = parser.parse_args()

    config = preset(args.preset, args.policy)
    model = config.env.model if args.sim_hz is None else CassieModelConfig(sim_hz=args.sim_hz)
    env = dataclasses.replace(
        config.env, model=model, num_threads=args.threads, num_envs=args.num_envs or config.env.num_envs, sim_backend=args.sim_backend
    )
    config = dataclasses.replace(
        config, env=env, critic=args.critic or config.critic, checkpoint_minutes=1e6, torch_threads=args.torch_threads, device=args.device
    )

    with tempfile.TemporaryDirectory() as run_dir:
        trainer = Trainer(config, Path(run_dir), progress=False)
        physics = trainer.env.env.physics
        trainer.env.env.reset()
        physics_seconds = min(10.0, max(2.0, args.seconds / 4))
        calls, start = 0, time.perf_counter()
        while time.perf_counter() - start < physics_seconds:
            physics.step()
            calls += 1
        physics_rate = calls * physics.num_envs / (time.perf_counter() - start)
        trainer.env.env.reset()
        trainer.alg.actor.reset()
        trainer.alg.critic.reset()
        start = time.perf_counter()
        trainer.train(total_steps=10**12, max_seconds=args.seconds)
        elapsed = time.perf_counter() - start
        with open(Path(run_dir) / "progress.csv") as handle:
            rows = list(csv.DictReader(handle))
    train_rate = trainer.env_steps / elapsed
    print(
        json.dumps(
            {
                "train_env_steps_per_s": round(train_rate, 1),
                "physics_only_steps_per_s": round(physics_rate, 1),
                "ratio": round(train_rate / physics_rate, 3),
                "sim_hz": model.sim_hz,
                "preset": args.preset,
                "policy": args.policy,
                "critic": config.critic,
                "num_envs": env.num_envs,
                "threads": getattr(physics, "num_threads", None),
                "sim_backend": args.sim_backend,
                "device": args.device,
                "torch_threads": torch.get_num_threads(),
                "iterations": trainer.iteration,
                "steps_per_iteration": trainer.steps_per_iteration,
                "collect_s_per_iteration": round(float(np.mean([float(r["collect_s"]) for r in rows])), 3),
                "update_s_per_iteration": round(float(np.mean([float(r["learn_s"]) for r in rows])), 3),
                "seconds": round(elapsed, 1),
            }
        )
    )


if __name__ == "__main__":
    main()
