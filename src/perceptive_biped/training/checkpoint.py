"""Checkpoint directories (DESIGN.md §1): safetensors + JSON, atomic, never pickled.

Layout of one checkpoint ``DIR``:

    DIR/policy.safetensors        actor weights, float32 (all a deployed policy needs)
    DIR/config.json               the training config, observation contract and counters
    DIR/training_state/           optional: critic.safetensors, optimizer.safetensors,
                                  rng.safetensors, state.json (optimizer groups, counters,
                                  curriculum, NumPy RNG state)
    DIR/policy.onnx, metadata.json  optional export (see ``perceptive_biped.policies.export``)

A checkpoint is written into a temporary sibling directory and renamed into place, and a run
directory's ``checkpoints/latest`` file is replaced atomically only afterwards, so a run killed at
any moment leaves the previous checkpoint intact and loadable.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

FORMAT_VERSION = 1
POLICY_FILE = "policy.safetensors"
CONFIG_FILE = "config.json"
STATE_DIR = "training_state"


class CheckpointError(RuntimeError):
    """A checkpoint is missing, corrupted or does not match what loads it."""


def write_json_atomic(path: Path, payload: Any) -> None:
    """Write JSON to ``path`` through a temporary file and ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "w") as handle:
        json.dump(payload, handle, indent=2)
        handle.flush()
        os.fsync(handle.fileno())
    os.chmod(tmp, 0o644)  # mkstemp creates owner-only files
    os.replace(tmp, path)


def _tensors(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: v.detach().to("cpu").contiguous() for k, v in state.items()}


def optimizer_to_tensors(state_dict: dict) -> tuple[dict[str, torch.Tensor], dict]:
    """Split a torch optimizer state dict into safetensors-able tensors and JSON-able groups."""
    tensors, scalars = {}, {}
    for index, entry in state_dict["state"].items():
        for key, value in entry.items():
            if isinstance(value, torch.Tensor):
                tensors[f"{index}.{key}"] = value
            else:
                scalars[f"{index}.{key}"] = value
    return tensors, {"param_groups": state_dict["param_groups"], "scalars": scalars}


def optimizer_from_tensors(tensors: dict[str, torch.Tensor], meta: dict) -> dict:
    """Inverse of :func:`optimizer_to_tensors`."""
    state: dict[int, dict] = {}
    for name, value in list(tensors.items()) + list(meta.get("scalars", {}).items()):
        index, key = name.split(".", 1)
        state.setdefault(int(index), {})[key] = value
    return {"state": state, "param_groups": meta["param_groups"]}


def save_checkpoint(
    directory: Path,
    policy_state: dict[str, torch.Tensor],
    config: dict,
    training_state: dict | None = None,
) -> Path:
    """Write a checkpoint directory atomically; returns its path.

    ``training_state`` may hold ``critic`` and ``optimizer`` state dicts, ``rng_tensors`` (name →
    tensor) and ``json`` (anything JSON-able).
    """
    directory = Path(directory)
    directory.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=directory.parent, prefix=f".{directory.name}.", suffix=".tmp"))
    try:
        save_file({k: v.float() if v.is_floating_point() else v for k, v in _tensors(policy_state).items()}, tmp / POLICY_FILE)
        with open(tmp / CONFIG_FILE, "w") as handle:
            json.dump({"format": FORMAT_VERSION, **config}, handle, indent=2)
        if training_state is not None:
            state_dir = tmp / STATE_DIR
            state_dir.mkdir()
            if training_state.get("critic"):
                save_file(_tensors(training_state["critic"]), state_dir / "critic.safetensors")
            opt_tensors, opt_meta = optimizer_to_tensors(training_state["optimizer"])
            save_file(_tensors(opt_tensors), state_dir / "optimizer.safetensors")
            save_file(_tensors(training_state.get("rng_tensors", {})) or {"_": torch.zeros(1)}, state_dir / "rng.safetensors")
            with open(state_dir / "state.json", "w") as handle:
                json.dump({"optimizer": opt_meta, **training_state.get("json", {})}, handle, indent=2)
        publish_directory(tmp, directory)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return directory


def _load_tensors(path: Path) -> dict[str, torch.Tensor]:
    if not path.is_file():
        raise CheckpointError(f"checkpoint file missing: {path}")
    try:
        return load_file(path)
    except (SafetensorError, OSError, ValueError) as err:
        raise CheckpointError(f"corrupted checkpoint file {path}: {err}") from err


def publish_directory(tmp: Path, directory: Path) -> None:
    """Make a finished temporary directory readable by others and rename it onto ``directory``
    (replacing an older one): the last step of every atomic directory write."""
    for path in [tmp, *tmp.rglob("*")]:  # mkdtemp is owner-only: make the result shareable
        os.chmod(path, 0o755 if path.is_dir() else 0o644)
    if directory.exists():
        shutil.rmtree(directory)
    os.replace(tmp, directory)


def load_checkpoint(directory: Path, *, training_state: bool = False) -> dict:
    """Read a checkpoint directory: ``policy`` tensors, ``config`` and optionally the training state.

    Raises :class:`CheckpointError` naming the file for a missing, corrupted or unknown-format
    checkpoint.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise CheckpointError(f"no checkpoint directory at {directory}")
    config_path = directory / CONFIG_FILE
    try:
        config = json.loads(config_path.read_text())
    except FileNotFoundError as err:
        raise CheckpointError(f"checkpoint file missing: {config_path}") from err
    except json.JSONDecodeError as err:
        raise CheckpointError(f"corrupted checkpoint file {config_path}: {err}") from err
    if config.get("format") != FORMAT_VERSION:
        raise CheckpointError(f"{config_path}: unsupported checkpoint format {config.get('format')!r} (expected {FORMAT_VERSION})")
    out = {"policy": _load_tensors(directory / POLICY_FILE), "config": config, "path": directory}
    if training_state:
        state_dir = directory / STATE_DIR
        if not state_dir.is_dir():
            raise CheckpointError(f"{directory} has no training state (it is an export or release checkpoint)")
        try:
            meta = json.loads((state_dir / "state.json").read_text())
        except (FileNotFoundError, json.JSONDecodeError) as err:
            raise CheckpointError(f"corrupted checkpoint file {state_dir / 'state.json'}: {err}") from err
        critic_path = state_dir / "critic.safetensors"
        out["critic"] = _load_tensors(critic_path) if critic_path.exists() else {}
        out["optimizer"] = optimizer_from_tensors(_load_tensors(state_dir / "optimizer.safetensors"), meta.pop("optimizer"))
        out["rng_tensors"] = _load_tensors(state_dir / "rng.safetensors")
        out["json"] = meta
    return out


def load_module_state(module: torch.nn.Module, tensors: dict[str, torch.Tensor], where: str) -> None:
    """Load tensors into a module, with a clear error on missing, unexpected or mis-shaped entries."""
    expected = module.state_dict()
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    shapes = [k for k in expected if k in tensors and tuple(expected[k].shape) != tuple(tensors[k].shape)]
    if missing or unexpected or shapes:
        details = []
        if missing:
            details.append(f"missing {missing[:5]}")
        if unexpected:
            details.append(f"unexpected {unexpected[:5]}")
        if shapes:
            details.append(
                "shape mismatch " + ", ".join(f"{k}: {tuple(tensors[k].shape)} vs {tuple(expected[k].shape)}" for k in shapes[:5])
            )
        raise CheckpointError(f"{where} does not match this model: " + "; ".join(details))
    module.load_state_dict({k: v.to(expected[k].dtype) for k, v in tensors.items()})


def latest_checkpoint(run_dir: Path) -> Path | None:
    """The checkpoint ``run_dir/checkpoints/latest`` points to, or None."""
    pointer = Path(run_dir) / "checkpoints" / "latest"
    if not pointer.is_file():
        return None
    target = Path(run_dir) / "checkpoints" / pointer.read_text().strip()
    return target if target.is_dir() else None


def resolve_checkpoint(path: Path) -> Path:
    """A checkpoint directory from ``path``: the directory itself, a run directory (its latest
    checkpoint) or a run's ``checkpoints/latest`` pointer file; a clear error otherwise."""
    path = Path(path)
    if (path / POLICY_FILE).is_file():
        return path
    if path.is_file() and path.name == "latest":
        found = latest_checkpoint(path.parent.parent)
    else:
        found = latest_checkpoint(path) if path.is_dir() else None
    if found is None:
        raise CheckpointError(f"{path}: neither a checkpoint directory (with {POLICY_FILE}) nor a run directory whose checkpoints/latest names one")
    return found


def mark_latest(run_dir: Path, checkpoint: Path) -> None:
    """Point ``run_dir/checkpoints/latest`` at ``checkpoint`` (atomic)."""
    pointer = Path(run_dir) / "checkpoints" / "latest"
    fd, tmp = tempfile.mkstemp(dir=pointer.parent, prefix=".latest.", suffix=".tmp")
    with os.fdopen(fd, "w") as handle:
        handle.write(Path(checkpoint).name)
    os.chmod(tmp, 0o644)
    os.replace(tmp, pointer)


def env_training_state(env) -> tuple[dict[str, torch.Tensor], dict]:
    """What a training checkpoint keeps of a ``CassieEnv`` and the torch RNG: ``rng_tensors``
    (torch and height-noise generator states) and JSON fields (numpy RNG, curriculum, divergence count)."""
    rng_tensors = {"torch": torch.get_rng_state()}
    if env.height_noise is not None:
        rng_tensors["noise"] = env.height_noise.generator.get_state()
    fields = {"curriculum": env.curriculum.state_dict(), "numpy_rng": env.rng.bit_generator.state, "diverged_total": env.diverged_total}
    return rng_tensors, fields


def restore_env_training_state(env, rng_tensors: dict[str, torch.Tensor], fields: dict) -> None:
    """Inverse of :func:`env_training_state` (``fields`` may hold other keys too)."""
    env.curriculum.load_state_dict(fields["curriculum"])
    env.rng.bit_generator.state = fields["numpy_rng"]
    env.diverged_total = fields["diverged_total"]
    torch.set_rng_state(rng_tensors["torch"])
    if env.height_noise is not None and "noise" in rng_tensors:
        env.height_noise.generator.set_state(rng_tensors["noise"])


def append_progress_row(csv_path: Path, row: dict) -> None:
    """Append one row to a progress CSV, writing the header (the row's keys) when the file is new.

    A row with columns the file lacks (a run resumed or forked by a version that logs more)
    first rewrites the file atomically with the union of the columns, old rows left empty there."""
    import csv

    csv_path = Path(csv_path)
    fieldnames = list(row)
    if csv_path.exists():
        with open(csv_path, newline="") as handle:
            header = next(csv.reader(handle), [])
        fieldnames = header + [key for key in row if key not in header]
        if len(fieldnames) > len(header) and header:
            with open(csv_path, newline="") as handle:
                rows = list(csv.DictReader(handle))
            _rewrite_csv(csv_path, fieldnames, rows)
    new = not csv_path.exists() or csv_path.stat().st_size == 0
    with open(csv_path, "a", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=fieldnames, restval="")
        if new:
            writer.writeheader()
        writer.writerow(row)


def drop_rows_after(csv_path: Path, column: str, last: float) -> int:
    """Rewrite a progress CSV atomically without the rows whose ``column`` exceeds ``last`` (the
    rows a killed run logged after its last checkpoint); returns how many were dropped."""
    import csv

    csv_path = Path(csv_path)
    if not csv_path.exists():
        return 0
    with open(csv_path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    kept = [row for row in rows if float(row[column]) <= last]
    if len(kept) == len(rows):
        return 0
    _rewrite_csv(csv_path, list(rows[0]), kept)
    return len(rows) - len(kept)


def _rewrite_csv(csv_path: Path, fieldnames: list[str], rows: list[dict]) -> None:
    """Replace ``csv_path`` atomically (temp file + rename) by ``rows`` under ``fieldnames``;
    columns a row lacks are left empty."""
    import csv

    tmp = csv_path.with_name(f".{csv_path.name}.tmp")
    with open(tmp, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=fieldnames, restval="")
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, csv_path)


def pd_target_margin_of(config: dict) -> float:
    """How far [rad] the PD targets of the robot a checkpoint trained on could pass the joint
    limits (``CassieModelConfig.pd_target_margin_rad``), from its ``config.json``: a teacher's or
    baseline's training env, a student's own record (its teacher's env). Checkpoints written
    before the setting existed trained with 0."""
    if config.get("kind") == "student":
        margin = config.get("pd_target_margin_rad", 0.0)
    else:
        margin = config.get("train_config", {}).get("env", {}).get("model", {}).get("pd_target_margin_rad", 0.0)
    margin = float(margin)
    if not (margin >= 0 and margin < float("inf")):
        raise CheckpointError(f"pd_target_margin_rad in the checkpoint config must be a finite angle >= 0 [rad], got {margin!r}")
    return margin
