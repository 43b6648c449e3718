"""Releasing a checkpoint as a shipped policy directory."""

import json

import pytest

from perceptive_biped.evaluation.policies import load_eval_policy
from perceptive_biped.training import checkpoint as ckpt
from perceptive_biped.training.release import curve_rows, known_records, release, steps_before_counter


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


def test_steps_before_counter_adds_warm_starts_but_not_forks(tmp_path):
    flat = {"path": "flat/iter_1", "env_steps": 100, "iteration": 1, "critic_loaded": True, "init_from": None}
    # fork of a fork of a run warm-started from a run that was itself warm-started from `flat`
    chain = {"path": "b", "env_steps": 900, "forked": True, "init_from": {"path": "a", "env_steps": 700, "forked": True, "init_from": {"path": "w", "env_steps": 40, "init_from": flat}}}
    assert steps_before_counter(chain) == 40 + 100
    assert steps_before_counter(None) == 0
    assert steps_before_counter({"path": "distilled", "epoch": 3, "env_steps": None}) is None  # a dataset student counts no env steps
    # a fork recorded without its source's history: read it from the source checkpoint, or give up
    old_fork = {"path": str(tmp_path / "source" / "iter_2"), "env_steps": 700, "forked": True}
    assert steps_before_counter(dict(old_fork)) is None
    (tmp_path / "source" / "iter_2").mkdir(parents=True)
    (tmp_path / "source" / "iter_2" / ckpt.CONFIG_FILE).write_text(json.dumps({"init_from": flat}))
    record = dict(old_fork)
    assert steps_before_counter(record) == 100 and record["init_from"] == flat
    # a warm start recorded before chains were kept counts its own steps, as releases always did
    assert steps_before_counter({"path": str(tmp_path / "gone"), "env_steps": 55, "iteration": 3}) == 55
    # a release that replaced its own warm start's directory names itself: the chain is broken, not endless
    (tmp_path / "shipped").mkdir()
    itself = {"path": str(tmp_path / "shipped"), "env_steps": 80}
    (tmp_path / "shipped" / ckpt.CONFIG_FILE).write_text(json.dumps({"init_from": itself}))
    assert steps_before_counter(dict(itself)) is None


def test_an_earlier_release_completes_a_fork_whose_source_is_gone(tmp_path):
    flat = {"path": "flat/iter_1", "env_steps": 100, "iteration": 1, "critic_loaded": True, "init_from": None}
    gone_fork = {"path": str(tmp_path / "b12" / "iter_3747"), "env_steps": 700, "forked": True}
    earlier = {"source": "b14/iter_4180", "init_from": {**gone_fork, "init_from": {"path": "a/iter_3526", "env_steps": 500, "forked": True, "init_from": flat}}}
    (tmp_path / "release.json").write_text(json.dumps(earlier))
    known = known_records([tmp_path / "release.json"])
    assert set(known) == {gone_fork["path"], "a/iter_3526", "flat/iter_1"}
    assert steps_before_counter(dict(gone_fork)) is None  # without it the chain is broken
    record = dict(gone_fork)
    assert steps_before_counter(record, known) == 100 and record["init_from"]["path"] == "a/iter_3526"
    # a source config on disk still wins over the earlier release's record
    (tmp_path / "b12" / "iter_3747").mkdir(parents=True)
    (tmp_path / "b12" / "iter_3747" / ckpt.CONFIG_FILE).write_text(json.dumps({"init_from": {"path": "w", "env_steps": 40, "init_from": None}}))
    assert steps_before_counter(dict(gone_fork), known) == 40


def test_release_command_refuses_a_missing_chain_from_file_before_writing(tmp_path, tiny_teacher):
    from perceptive_biped.cli import ReleaseArgs, run_release

    with pytest.raises(SystemExit, match="--chain-from .*missing.json: no such release.json"):
        run_release(ReleaseArgs(checkpoint=tiny_teacher(), out=tmp_path / "out", chain_from=(tmp_path / "missing.json",)))
    assert not (tmp_path / "out").exists()
