"""Distillation cost and quality per preset on one collected dataset, in one process and one run.

For each preset: seconds per epoch, and the test loss (whole episodes from a zero state, the
deployment condition) after every epoch within a wall-clock budget; plus the dataset's size on
disk and the process's peak resident memory. With ``--dagger-teacher`` a DAgger run gets the same
budget (its collection time included) and is scored on the same test split. Prints one JSON object.

    perceptive-biped collect --teacher checkpoints/teacher --steps 200000 --out data/bench
    python benchmarks/distill_presets.py --data data/bench --minutes 6 --presets paper default \
        --dagger-teacher checkpoints/teacher
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import tempfile
import time
from pathlib import Path

import torch

from perceptive_biped.training.dataset import EpisodeDataset
from perceptive_biped.training.distill import STUDENT_PRESETS, DaggerConfig, StudentTrainer, dataset_losses, load_student, student_preset, train_dagger


def directory_bytes(path: Path) -> int:
    """Total size of the files under ``path`` [bytes]."""
    return sum(f.stat().st_size for f in Path(path).rglob("*") if f.is_file())


def main() -> None:
    """Parse options, train each preset for the budget, print JSON."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, required=True, help="dataset from perceptive-biped collect (train/ and test/)")
    parser.add_argument("--minutes", type=float, default=5.0, help="wall-clock budget per preset")
    parser.add_argument("--presets", nargs="+", default=list(STUDENT_PRESETS), choices=STUDENT_PRESETS)
    parser.add_argument("--torch-threads", type=int, default=2)
    parser.add_argument("--dagger-teacher", type=Path, default=None, help="also run DAgger with this teacher for the same budget")
    parser.add_argument("--dagger-envs", type=int, default=32)
    args = parser.parse_args()
    torch.set_num_threads(args.torch_threads)
    train = EpisodeDataset(args.data / "train")
    out = {
        "dataset_train_steps": train.num_steps,
        "dataset_disk_mb": round(directory_bytes(args.data) / 2**20, 1),
        "minutes_per_preset": args.minutes,
        "torch_threads": args.torch_threads,
        "presets": {},
    }
    for name in args.presets:
        config = student_preset(name)
        with tempfile.TemporaryDirectory() as run_dir:
            trainer = StudentTrainer(config, args.data, Path(run_dir))
            rows, start = [], time.perf_counter()
            while time.perf_counter() - start < 60 * args.minutes and trainer.epoch < config.epochs:
                rows += trainer.train(epochs=1, progress=False)
        train_s = [rows[0]["wall_s"]] + [b["wall_s"] - a["wall_s"] for a, b in zip(rows, rows[1:])]
        out["presets"][name] = {
            "config": {k: getattr(config, k) for k in ("batch_size", "chunk_steps", "learning_rate")},
            "epochs_done": len(rows),
            "seconds_per_epoch": round(sum(train_s) / len(train_s), 2),
            "curve": [{"epoch": r["epoch"], "train_wall_s": r["wall_s"], "test_loss": round(r["test_loss"], 5), "test_action": round(r["test_action"], 5)} for r in rows],
            "best_test_loss": round(min(r["test_loss"] for r in rows), 5),
        }
    if args.dagger_teacher is not None:
        with tempfile.TemporaryDirectory() as run_dir:
            start = time.perf_counter()
            config = DaggerConfig(total_steps=10**12, num_envs=args.dagger_envs, checkpoint_every_steps=10**12)  # one checkpoint, at the end
            rows = train_dagger(args.dagger_teacher, Path(run_dir), config, num_threads=args.torch_threads, progress=False, max_seconds=60 * args.minutes)
            elapsed = time.perf_counter() - start
            student, _ = load_student(next((Path(run_dir) / "checkpoints").glob("steps_*")))
            test = dataset_losses(student, EpisodeDataset(args.data / "test"))
        out["dagger"] = {
            "num_envs": args.dagger_envs,
            "env_steps": rows[-1]["env_steps"],
            "wall_s": round(elapsed, 1),
            "test_loss": round(test["loss"], 5),
            "test_action": round(test["action"], 5),
        }
    out["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    out["machine"] = platform.processor() or platform.machine()
    print(json.dumps(out))


if __name__ == "__main__":
    main()
