"""Releasing a checkpoint as a shipped policy directory."""

import json

import pytest

from perceptive_biped.evaluation.policies import load_eval_policy
from perceptive_biped.training import checkpoint as ckpt
from perceptive_biped.training.release import curve_rows, release


def test_release_writes_weights_onnx_curves_without_training_state(tmp_path, tiny_teacher):
    pytest.importorskip("onnx")
    source = tiny_teacher()
    run_dir = source.parent.parent
    # a killed-and-resumed run logged iteration 1 twice and iteration 9 after this checkpoint
    lines = (run_dir / "progress.csv").read_text().splitlines()
    first = lines[1].split(",")
    stale = list(first)
    stale[0] = "9"
    (run_dir / "progress.csv").write_text("\n".join(lines + [",".join(first), ",".join(stale)]) + "\n")
    out = release(source, tmp_path / "shipped" / "teacher", run_dir)
    names = {p.name for p in out.iterdir()}
    assert names == {"policy.safetensors", "config.json", "policy.onnx", "metadata.json", "progress.csv", "training_curves.png", "release.json"}
    assert not (out / ckpt.STATE_DIR).exists()
    info = json.loads((out / "release.json").read_text())
    assert info["kind"] == "teacher" and info["env_steps"] == 16 and info["source"] == str(source)
    assert [row["iteration"] for row in curve_rows(out / "progress.csv", "iteration", 99)] == ["1"]
    assert load_eval_policy(out).kind == "teacher"
    # releasing again replaces the directory
    assert release(source, out) == out and not (out / "progress.csv").exists()
    with pytest.raises(ckpt.CheckpointError):
        release(tmp_path / "missing", tmp_path / "x")
