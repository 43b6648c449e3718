"""Student distillation data: teacher rollouts on disk, sharded and memory-mapped.

Layout of a dataset directory ``DIR`` (one per split, ``DIR/train`` and ``DIR/test``):

    index.json                       fields, dtypes, shapes, shard list and episode segments
    shard_00000/<field>.npy          (steps, envs, dim) arrays; heights in float16, others float32
    shard_00000/done.npy             (steps, envs) bool: the episode ended after this step

Fields: ``proprioception`` (44), ``noisy_heights`` (636), ``heights`` (636, clean) and
``teacher_actions`` (10, the teacher's deterministic action means). Each shard is written to a
temporary directory and renamed into place, and the index is rewritten atomically after each
shard, so an interrupted collection leaves a readable dataset of the shards it finished.

A *segment* is one episode's run of steps inside one shard for one env (episodes that cross a
shard boundary become two segments, as in the reference). Batches are whole segments, padded at
the end and masked.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import torch

from perceptive_biped.training.checkpoint import write_json_atomic

FIELDS = {"proprioception": np.float32, "noisy_heights": np.float16, "heights": np.float16, "teacher_actions": np.float32}
FORMAT_VERSION = 1


def segments_of(done: np.ndarray) -> list[tuple[int, int, int]]:
    """Episode segments ``(env, start, stop)`` of a (steps, envs) done array (stop exclusive)."""
    steps, envs = done.shape
    out = []
    for env in range(envs):
        ends = np.flatnonzero(done[:, env]) + 1
        starts = np.concatenate([[0], ends])
        stops = np.concatenate([ends, [steps]])
        out += [(env, int(a), int(b)) for a, b in zip(starts, stops) if b > a]
    return out


class DatasetWriter:
    """Appends shards to a dataset directory."""

    def __init__(self, directory: Path, metadata: dict | None = None):
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        index_path = self.directory / "index.json"
        if index_path.exists():
            raise FileExistsError(f"{self.directory} already holds a dataset; choose a new --out")
        self.index = {"format": FORMAT_VERSION, "fields": {k: np.dtype(v).name for k, v in FIELDS.items()}, "shards": [], "metadata": metadata or {}}

    def add_shard(self, arrays: dict[str, np.ndarray], done: np.ndarray) -> None:
        """Write one shard of (steps, envs, dim) arrays and its (steps, envs) done flags."""
        missing = set(FIELDS) - set(arrays)
        if missing:
            raise ValueError(f"shard lacks fields {sorted(missing)}")
        name = f"shard_{len(self.index['shards']):05d}"
        tmp = Path(tempfile.mkdtemp(dir=self.directory, prefix=f".{name}.", suffix=".tmp"))
        try:
            for field, dtype in FIELDS.items():
                if arrays[field].shape[:2] != done.shape:
                    raise ValueError(f"{field} has shape {arrays[field].shape}, expected (steps, envs) = {done.shape}")
                np.save(tmp / f"{field}.npy", np.asarray(arrays[field], dtype=dtype))
            np.save(tmp / "done.npy", np.asarray(done, dtype=bool))
            for path in [tmp, *tmp.iterdir()]:
                os.chmod(path, 0o755 if path.is_dir() else 0o644)
            os.replace(tmp, self.directory / name)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        self.index["shards"].append({"name": name, "steps": int(done.shape[0]), "envs": int(done.shape[1]), "segments": segments_of(done)})
        write_json_atomic(self.directory / "index.json", self.index)


@dataclasses.dataclass
class Batch:
    """Padded sequences (T, B, ·) and the mask (T, B) of real steps."""

    proprioception: torch.Tensor
    noisy_heights: torch.Tensor
    heights: torch.Tensor
    teacher_actions: torch.Tensor
    mask: torch.Tensor


class EpisodeDataset:
    """Memory-mapped episodes of a dataset directory."""

    def __init__(self, directory: Path):
        self.directory = Path(directory)
        try:
            self.index = json.loads((self.directory / "index.json").read_text())
        except FileNotFoundError as err:
            raise FileNotFoundError(f"no dataset at {self.directory} (index.json missing)") from err
        if self.index.get("format") != FORMAT_VERSION:
            raise ValueError(f"{self.directory}: unsupported dataset format {self.index.get('format')!r}")
        self.shards = []
        for shard in self.index["shards"]:
            path = self.directory / shard["name"]
            arrays = {f: np.load(path / f"{f}.npy", mmap_mode="r") for f in FIELDS}
            self.shards.append(arrays)
        self.segments = [(s, *seg) for s, shard in enumerate(self.index["shards"]) for seg in shard["segments"]]
        if not self.segments:
            raise ValueError(f"{self.directory} holds no episodes")

    @property
    def num_steps(self) -> int:
        """Total stored steps over all envs."""
        return sum(stop - start for _, _, start, stop in self.segments)

    def batches(self, batch_size: int, rng: np.random.Generator | None = None, chunk_steps: int | None = None):
        """Yield :class:`Batch` es of ``batch_size`` whole segments (shuffled when ``rng`` is given).

        ``chunk_steps`` splits segments into pieces of at most that many steps (each piece then
        starts from a zero recurrent state); None keeps whole episodes, the paper's method.
        """
        pieces = []
        for shard, env, start, stop in self.segments:
            step = chunk_steps or (stop - start)
            pieces += [(shard, env, a, min(a + step, stop)) for a in range(start, stop, step)]
        order = rng.permutation(len(pieces)) if rng is not None else np.arange(len(pieces))
        for first in range(0, len(order), batch_size):
            chosen = [pieces[i] for i in order[first : first + batch_size]]
            length = max(stop - start for _, _, start, stop in chosen)
            out = {f: np.zeros((length, len(chosen), self.shards[0][f].shape[-1]), dtype=np.float32) for f in FIELDS}
            mask = np.zeros((length, len(chosen)), dtype=np.float32)
            for column, (shard, env, start, stop) in enumerate(chosen):
                for f in FIELDS:
                    out[f][: stop - start, column] = self.shards[shard][f][start:stop, env]
                mask[: stop - start, column] = 1.0
            yield Batch(**{f: torch.from_numpy(v) for f, v in out.items()}, mask=torch.from_numpy(mask))
