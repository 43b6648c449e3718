"""How far one PPO update moves a policy: per-minibatch KL and the adaptive learning rate.

    python benchmarks/ppo_update_kl.py --run-dir resume/terrain_teacher --iterations 3

Copies the run directory to a temporary one (the original is never written), resumes it, and for
``--iterations`` rollouts records, for every minibatch of the update, the mean, median and max
KL(old ‖ new) of the action distribution that rsl_rl's adaptive schedule sees, and the learning
rate it then uses. Prints one JSON object. The first minibatch of each update is evaluated before
any gradient step, so its KL must be 0: a non-zero value would mean the update re-evaluates the
recurrent policy differently from the rollout (hidden states, normalisation).
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import tempfile
from pathlib import Path

import torch

from perceptive_biped.training.config import TrainConfig
from perceptive_biped.training.trainer import Trainer


def main() -> None:
    """Parse options, measure, print JSON."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--run-dir", type=Path, required=True, help="run directory with checkpoints/latest")
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    if args.iterations < 1:
        raise SystemExit(f"--iterations must be >= 1, got {args.iterations}")
    with tempfile.TemporaryDirectory() as scratch:
        run_dir = Path(scratch) / "run"
        shutil.copytree(args.run_dir, run_dir)
        trainer = Trainer(TrainConfig(), run_dir, resume=True, progress=False, threads=args.threads)
        alg = trainer.alg
        records: list[dict[str, float]] = []
        kl_of = alg.actor.get_kl_divergence

        def recording_kl(old, new):  # rsl_rl calls this once per minibatch, before adapting the lr
            kl = kl_of(old, new)
            records.append({"mean": kl.mean().item(), "median": kl.median().item(), "max": kl.max().item(), "lr": alg.learning_rate})
            return kl

        alg.actor.get_kl_divergence = recording_kl
        obs = trainer.env.get_observations()
        updates = []
        for _ in range(args.iterations):
            trainer.apply_schedules()
            alg.train_mode()
            obs, _ = trainer.collect_rollout(obs)
            with torch.inference_mode():
                alg.compute_returns(obs)
            alg.update()
            updates.append(records.copy())
            records.clear()
    ppo = trainer.config.ppo
    after_first = [r["mean"] for update in updates for r in update[1:]]
    print(
        json.dumps(
            {
                "run_dir": str(args.run_dir),
                "checkpoint_env_steps": trainer.env_steps,
                "samples_per_update": trainer.steps_per_iteration,
                "minibatches_per_update": ppo.num_mini_batches * ppo.num_learning_epochs,
                "desired_kl": ppo.desired_kl,
                "first_minibatch_kl": [update[0]["mean"] for update in updates],
                "median_minibatch_kl_after_first": statistics.median(after_first) if after_first else None,
                "fraction_above_2x_desired": (
                    sum(k > 2 * ppo.desired_kl for k in after_first) / max(len(after_first), 1) if ppo.desired_kl else None
                ),
                "learning_rates": sorted({round(r["lr"], 9) for update in updates for r in update}),
                "updates": updates,
            }
        )
    )


if __name__ == "__main__":
    main()
