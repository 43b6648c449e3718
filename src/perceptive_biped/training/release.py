"""Release a trained checkpoint as a small shipped policy directory.

``release(checkpoint, out, run_dir)`` writes ``out/`` with

* ``policy.safetensors`` + ``config.json`` — float32 weights and how to rebuild them (no critic,
  optimizer or RNG state), loadable wherever a checkpoint is;
* ``policy.onnx`` + ``metadata.json`` — the deployment export;
* ``progress.csv`` + ``training_curves.png`` — the run's curve up to the released checkpoint
  (rows a killed and resumed run logged twice are kept once, the later one);
* ``release.json`` — source checkpoint, training steps, wall time, the warm start it came from
  (with that start's own ``release.json`` when it was a shipped student) and a student's teacher.

Each file is written to a temporary directory first and the directory renamed into place.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import tempfile
from pathlib import Path

from perceptive_biped.training import checkpoint as ckpt


def curve_rows(progress_csv: Path, column: str, last: float) -> list[dict]:
    """Rows of a progress CSV with ``column`` ≤ ``last``, one per value of ``column`` (the last logged)."""
    with open(progress_csv, newline="") as handle:
        rows = list(csv.DictReader(handle))
    latest: dict[float, dict] = {}
    for row in rows:
        if float(row[column]) <= last:
            latest[float(row[column])] = row
    return [latest[key] for key in sorted(latest)]


def known_records(release_jsons) -> dict[str, dict]:
    """Every ``init_from`` record (by checkpoint path) along the chains of earlier ``release.json`` files.

    A fork's source checkpoint is often deleted once its run is released; an earlier release of the
    same run still holds its history, so ``steps_before_counter`` can complete the chain from here.
    """
    known: dict[str, dict] = {}
    for path in release_jsons:
        info = json.loads(Path(path).read_text())
        record = info.get("init_from")
        while record is not None:
            if "init_from" in record:
                known.setdefault(record["path"], record)
            record = record.get("init_from")
    return known


def steps_before_counter(init_from: dict | None, known: dict[str, dict] | None = None) -> int | None:
    """Env steps trained before a run's own ``env_steps`` counter began, following its ``init_from`` chain.

    A warm start (``--init-from``) restarts the counter, so its source's steps are added; a fork
    (``--fork-from``) continues the source's counter, so they are already counted, but the
    source's own warm start is not. Records written before chains were kept are completed, in
    place, from the source checkpoint's ``config.json`` when it is still on disk, else from ``known``
    (:func:`known_records` of earlier releases). Returns 0 without
    a warm start and None where the chain is broken: a fork whose source history is unknown, or a
    source without an env-step count (a dataset-distilled student), or a chain that reads the
    same ``config.json`` twice (a release that replaced the directory it was warm-started from).
    """
    steps, record, read = 0, init_from, set()
    while record is not None:
        if "init_from" not in record:
            if record["path"] in read:
                return None
            read.add(record["path"])
            source_config = Path(record["path"]) / ckpt.CONFIG_FILE
            if source_config.exists():
                record["init_from"] = json.loads(source_config.read_text()).get("init_from")
            elif known and record["path"] in known:
                record["init_from"] = known[record["path"]]["init_from"]
            elif record.get("forked"):
                return None
        if not record.get("forked"):
            if record.get("env_steps") is None:
                return None
            steps += int(record["env_steps"])
        record = record.get("init_from")
    return steps


def _teacher_provenance(teacher: Path) -> dict:
    """``teacher`` (the training checkpoint a shipped teacher came from, where ``teacher`` is a
    release directory), ``teacher_release`` and ``teacher_env_steps`` of a DAgger student's teacher."""
    if (teacher / "release.json").exists():
        shipped = json.loads((teacher / "release.json").read_text())
        return {"teacher": shipped["source"], "teacher_release": str(teacher), "teacher_env_steps": shipped.get("env_steps")}
    config = teacher / ckpt.CONFIG_FILE
    env_steps = json.loads(config.read_text()).get("env_steps") if config.exists() else None
    return {"teacher": str(teacher), "teacher_env_steps": env_steps}


def release(checkpoint: Path, out: Path, run_dir: Path | None = None, chain_from=()) -> Path:
    """Write the shipped-policy directory ``out`` for ``checkpoint`` (see the module docstring).

    ``chain_from``: ``release.json`` files of earlier releases whose warm-start chains complete this
    one's where a fork source's ``config.json`` is gone (read before ``out`` is replaced).
    """
    from perceptive_biped.policies.export import export_checkpoint
    from perceptive_biped.training.curves import plot_curves, plot_student_curves

    checkpoint, out = Path(checkpoint), Path(out)
    data = ckpt.load_checkpoint(checkpoint)
    config = data["config"]
    kind = config.get("kind")
    student = kind == "student"
    info = {
        "source": str(checkpoint),
        "kind": kind,
        "iteration": config.get("iteration"),
        "epoch": config.get("epoch"),
        "env_steps": config.get("env_steps"),
        "init_from": config.get("init_from"),
    }
    if student and config.get("data"):
        info["data"] = config["data"]
        index = Path(config["data"]) / "index.json"
        if index.exists():  # the dataset may live elsewhere now; its provenance is worth keeping when it is here
            dataset = json.loads(index.read_text())
            metadata = dataset.get("metadata", {})
            info["teacher"], info["teacher_env_steps"] = metadata.get("teacher"), metadata.get("teacher_env_steps")
            info["dataset_steps"] = sum(shard["steps"] * shard["envs"] for shard in dataset["shards"])
    if student and config.get("teacher"):
        info.update(_teacher_provenance(Path(config["teacher"])))
    if student and info["init_from"] and (Path(info["init_from"]["path"]) / "release.json").exists():
        # a warm start from a shipped student: keep its record, as the release directory may be replaced by this one
        info["init_from_release"] = json.loads((Path(info["init_from"]["path"]) / "release.json").read_text())
    state_json = checkpoint / ckpt.STATE_DIR / "state.json"
    if state_json.exists():
        info["wall_s"] = json.loads(state_json.read_text()).get("wall_s")
    before = steps_before_counter(info["init_from"], known_records(chain_from))
    if info["env_steps"] is not None and before is not None:
        info["env_steps_including_init"] = info["env_steps"] + before
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp"))
    try:
        ckpt.save_checkpoint(tmp / "policy", data["policy"], config)  # float32, no training state
        for name in os.listdir(tmp / "policy"):
            os.replace(tmp / "policy" / name, tmp / name)
        os.rmdir(tmp / "policy")
        export_checkpoint(tmp, tmp / "policy.onnx")
        if run_dir is not None and (Path(run_dir) / "progress.csv").exists():
            if student:  # dataset-mode students count epochs, DAgger students env steps
                column, last = ("epoch", config["epoch"]) if config.get("epoch") is not None else ("env_steps", config["env_steps"])
            else:
                column, last = ("iteration", config["iteration"])
            rows = curve_rows(Path(run_dir) / "progress.csv", column, last)
            with open(tmp / "progress.csv", "w", newline="") as handle:
                writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
                writer.writeheader()
                writer.writerows(rows)
            if student:
                plot_student_curves(tmp / "progress.csv", tmp / "training_curves.png", title=out.name)
            else:
                plot_curves(tmp, tmp / "training_curves.png", title=out.name)
        ckpt.write_json_atomic(tmp / "release.json", info)
        ckpt.publish_directory(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
