"""Console entry point and the throughput benchmark script."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from perceptive_biped.cli import DemoArgs, InfoArgs, run_demo, run_info

ROOT = Path(__file__).resolve().parents[2]


def test_demo_rollout_reports_what_it_did(tmp_path, capsys):
    summary = run_demo(DemoArgs(policy="random", num_envs=2, steps=40, threads=1, json_out=tmp_path / "demo.json"))
    assert summary["policy_steps"] == 40 and summary["simulated_s"] == 1.0
    assert summary["episodes_finished"] >= summary["falls"] >= 0
    assert json.loads((tmp_path / "demo.json").read_text())["num_envs"] == 2
    assert "Random-action rollout" in capsys.readouterr().out


def test_info_lists_the_observation_contract(capsys):
    info = run_info(InfoArgs(json=True))
    assert sum(block["size"] for block in info["proprioception"]) == 44
    assert json.loads(capsys.readouterr().out)["observation_groups"]["heights"] == 636


def test_console_script_help():
    result = subprocess.run([sys.executable, "-m", "perceptive_biped.cli", "--help"], capture_output=True, text=True, check=True)
    assert "demo" in result.stdout and "info" in result.stdout


def test_env_throughput_benchmark_prints_json():
    result = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "env_throughput.py"), "--num-envs", "4", "--seconds", "1", "--threads", "1"],
        capture_output=True,
        text=True,
        check=True,
    )
    report = json.loads(result.stdout.strip().splitlines()[-1])
    for key in ("physics_only_steps_per_s", "env_steps_per_s", "ratio", "num_envs", "sim_hz", "threads"):
        assert key in report
    assert report["num_envs"] == 4 and report["threads"] == 1 and report["ratio"] > 0


def test_terrain_preview_writes_one_png_per_terrain_and_the_noise_modes(tmp_path):
    from perceptive_biped.cli import TerrainPreviewArgs, run_terrain_preview
    from perceptive_biped.terrain.generators import TERRAIN_TYPES

    paths = run_terrain_preview(TerrainPreviewArgs(out=tmp_path, difficulty=0.5))
    assert sorted(p.name for p in paths) == sorted([f"{n}.png" for n in TERRAIN_TYPES] + ["noise_modes.png"])
    for path in paths:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000


def test_terrain_generation_benchmark_prints_json():
    result = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "terrain_generation.py"), "--repeats", "2", "--num-envs", "2"],
        capture_output=True,
        text=True,
        check=True,
    )
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert set(report["generate_ms_per_field"]) >= {"hills", "stairs", "gaps"}
    assert report["reset_ms_per_env_with_terrain"] > 0


def test_train_throughput_benchmark_prints_json():
    result = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "train_throughput.py"), "--seconds", "3", "--num-envs", "4", "--threads", "1"],
        capture_output=True,
        text=True,
        check=True,
    )
    report = json.loads(result.stdout.strip().splitlines()[-1])
    for key in ("train_env_steps_per_s", "physics_only_steps_per_s", "ratio", "sim_hz", "preset"):
        assert key in report
    assert report["iterations"] >= 1 and 0 < report["ratio"] < 2


def test_collect_and_train_student_commands(tmp_path, tiny_teacher):
    from perceptive_biped.cli import CollectArgs, run_collect, run_train_student
    from perceptive_biped.training.dataset import EpisodeDataset

    teacher = tiny_teacher()
    assert run_collect(CollectArgs(teacher=teacher, out=tmp_path / "data", steps=64, num_envs=2, threads=1)) == {"train": 64, "test": 14}
    rows = run_train_student(["--data", str(tmp_path / "data"), "--run-dir", str(tmp_path / "s"), "--config.epochs", "2", "--no-progress"])
    assert rows[-1]["epoch"] == 2
    assert dict(EpisodeDataset(tmp_path / "data" / "train").index["metadata"]["env"]["terrain"]["weights"])["gaps"] == 0.0
    run_collect(CollectArgs(teacher=teacher, out=tmp_path / "gaps", steps=16, num_envs=2, threads=1, test_fraction=0.0, gaps_weight=0.5))
    assert dict(EpisodeDataset(tmp_path / "gaps" / "train").index["metadata"]["env"]["terrain"]["weights"])["gaps"] == 0.5
    dagger = ["--mode", "dagger", "--teacher", str(teacher), "--run-dir", str(tmp_path / "d"), "--dagger.num-envs", "2", "--dagger.tbptt-steps", "10", "--threads", "1", "--no-progress"]
    distilled = tmp_path / "s" / "checkpoints" / "epoch_0002"
    rows = run_train_student([*dagger, "--dagger.total-steps", "40", "--init-from", str(distilled), "--max-minutes", "5"])
    assert rows[-1]["env_steps"] == 40
    rows = run_train_student([*dagger, "--dagger.total-steps", "60", "--resume"])
    assert [r["env_steps"] for r in rows] == [60]
    assert json.loads((tmp_path / "d" / "checkpoints" / "steps_000000060" / "config.json").read_text())["init_from"]["epoch"] == 2
    with pytest.raises(SystemExit, match="dagger only"):
        run_train_student(["--data", str(tmp_path / "data"), "--run-dir", str(tmp_path / "s2"), "--init-from", str(distilled)])
    with pytest.raises(SystemExit, match="--max-minutes must be > 0"):
        run_train_student([*dagger, "--max-minutes", "0"])


def test_policy_demo_writes_a_video_per_terrain_and_a_summary(tmp_path, tiny_teacher):
    import pytest

    teacher = tiny_teacher()
    try:
        summary = run_demo(DemoArgs(policy=str(teacher), out=tmp_path / "demo", steps=6))
    except Exception as err:  # no OpenGL backend
        pytest.skip(f"offscreen rendering unavailable: {err}")
    assert set(summary["terrains"]) == {"hills", "edges", "quantized_hills", "squares", "stairs", "flat"}
    for terrain in summary["terrains"]:
        assert (tmp_path / "demo" / f"{terrain}.mp4").stat().st_size > 1000
    saved = json.loads((tmp_path / "demo" / "summary.json").read_text())
    assert saved["steps"] == 6 and saved["difficulty"] == 0.4
    with pytest.raises(ValueError, match=r"difficulty must lie in \[0, 1\], got 1.5"):
        run_demo(DemoArgs(policy=str(teacher), out=tmp_path / "demo2", steps=2, difficulty=1.5))


def test_demo_picks_the_best_shipped_policy(tmp_path, monkeypatch, tiny_teacher):
    import shutil

    import pytest

    from perceptive_biped.evaluation import policies
    from perceptive_biped.training.checkpoint import CheckpointError

    monkeypatch.setattr(policies, "shipped_checkpoint_dirs", lambda: [tmp_path / "none", tmp_path / "checkpoints"])
    with pytest.raises(CheckpointError, match="no shipped policy"):
        policies.shipped_policy()
    teacher = tiny_teacher()
    shutil.copytree(teacher, tmp_path / "checkpoints" / "flat_teacher")
    assert policies.shipped_policy() == tmp_path / "checkpoints" / "flat_teacher"
    shutil.copytree(teacher, tmp_path / "checkpoints" / "teacher")
    assert policies.shipped_policy() == tmp_path / "checkpoints" / "teacher"
    # the real repository ships at least the flat-ground teacher
    monkeypatch.undo()
    assert policies.shipped_policy().name in policies.SHIPPED_ORDER


def test_train_rejects_a_negative_thread_count(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "perceptive_biped.cli", "train", "teacher", "--run-dir", str(tmp_path / "run"), "--threads", "-1"],
        capture_output=True,
        text=True,
    )
    assert result.returncode != 0 and "--threads must be >= 0" in result.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("policy", ["teacher", "baseline"])
def test_ppo_update_kl_benchmark_sees_no_kl_before_the_first_gradient_step(tmp_path, policy):
    import dataclasses

    from perceptive_biped.training.config import preset
    from perceptive_biped.training.trainer import Trainer

    config = preset("default", policy)
    config = dataclasses.replace(
        config,
        # 6-step episodes time out inside every 8-step rollout, so the recurrent minibatches must
        # also replay trajectories that start at a reset from their stored hidden state
        env=dataclasses.replace(config.env, num_envs=4, num_threads=1, episode_length_steps=6),
        ppo=dataclasses.replace(config.ppo, num_steps_per_env=8, num_mini_batches=2, num_learning_epochs=2),
    )
    Trainer(config, tmp_path / "run", progress=False).train(total_steps=32)
    before = sorted(p.name for p in (tmp_path / "run").rglob("*"))
    result = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "ppo_update_kl.py"), "--run-dir", str(tmp_path / "run"), "--iterations", "2"],
        capture_output=True,
        text=True,
        check=True,
    )
    report = json.loads(result.stdout.strip().splitlines()[-1])
    # rollout and update evaluate the recurrent policy identically, so only gradient steps move it
    assert report["first_minibatch_kl"] == [0.0, 0.0]
    assert report["minibatches_per_update"] == 4 and all(len(update) == 4 for update in report["updates"])
    assert report["median_minibatch_kl_after_first"] > 0
    assert sorted(p.name for p in (tmp_path / "run").rglob("*")) == before  # the run itself is untouched


def test_train_fork_takes_its_defaults_from_the_checkpoint(tmp_path, tiny_teacher):
    from perceptive_biped.cli import run_train
    from perceptive_biped.training.checkpoint import CONFIG_FILE

    source = tiny_teacher()
    # a run directory forks from its latest checkpoint
    fork = ["teacher", "--run-dir", str(tmp_path / "fork"), "--fork-from", str(source.parent.parent), "--no-progress"]
    final = run_train([*fork, "--config.ppo.desired-kl", "0.03", "--total-steps", "32"])
    saved = json.loads((final / CONFIG_FILE).read_text())
    # num_envs 2 and 8 steps per env come from the source, not from the default preset
    assert saved["train_config"]["env"]["num_envs"] == 2 and saved["train_config"]["ppo"]["num_steps_per_env"] == 8
    assert saved["train_config"]["ppo"]["desired_kl"] == 0.03 and saved["iteration"] == 2 and saved["init_from"]["iteration"] == 1
    with pytest.raises(SystemExit, match="drop --preset"):
        run_train(["teacher", "--preset", "flat", "--run-dir", str(tmp_path / "f2"), "--fork-from", str(source)])
    with pytest.raises(SystemExit, match="neither a checkpoint directory"):
        run_train(["teacher", "--run-dir", str(tmp_path / "f3"), f"--fork-from={tmp_path / 'missing'}"])
    assert not (tmp_path / "f2").exists() and not (tmp_path / "f3").exists()


def test_compare_runs_benchmark_compares_a_column_after_the_fork(tmp_path):
    import csv

    for name, slope in (("a", 0.01), ("b", 0.02)):
        (tmp_path / name).mkdir()
        with open(tmp_path / name / "progress.csv", "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=["iteration", "env_steps", "wall_s", "collect_s", "learn_s", "mean_return", "terrain_difficulty"])
            writer.writeheader()
            for i in range(1, 41):  # difficulty 0 up to the fork at iteration 20, then rising by `slope`
                difficulty = 0.0 if i <= 20 else slope * (i - 20)
                writer.writerow({"iteration": i, "env_steps": 100 * i, "wall_s": i, "collect_s": 1, "learn_s": 1, "mean_return": i, "terrain_difficulty": difficulty})
    result = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "compare_runs.py"), str(tmp_path / "a"), str(tmp_path / "b"), "--after-iteration", "20",
         "--column", "terrain_difficulty", "--thresholds", "0.2", "--x", "env_steps", "--plot", str(tmp_path / "ab.png")],
        capture_output=True, text=True, check=True,
    )
    report = json.loads(result.stdout)
    a, b = report[str(tmp_path / "a")], report[str(tmp_path / "b")]
    assert a["iterations"] == b["iterations"] == 20
    assert a["first_reached"]["0.2"] is None  # a peaks at 0.2 only in its last iteration; the 10-average stays below
    # b's 10-iteration mean ending at iteration k is 0.02 (k - 24.5): 0.19 at 34, 0.21 at 35
    assert b["first_reached"]["0.2"] == {"wall_s": 35.0, "env_steps": 3500}
    assert abs(b["mean_last_100"] - 0.02 * 10.5) < 1e-9 and (tmp_path / "ab.png").stat().st_size > 1000
    bad = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "compare_runs.py"), str(tmp_path / "a"), "--column", "nope"], capture_output=True, text=True)
    assert bad.returncode != 0 and "no column 'nope'" in bad.stderr


def test_compare_runs_leaves_empty_iterations_out_of_the_means_and_exports_one_csv(tmp_path):
    import csv

    (tmp_path / "a").mkdir()
    with open(tmp_path / "a" / "progress.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=["iteration", "env_steps", "wall_s", "collect_s", "learn_s", "Terrain/fall_fraction_gaps"])
        writer.writeheader()
        for i in range(1, 21):  # falls on gaps 0.5 in even iterations; no gap episode ended in odd ones
            writer.writerow({"iteration": i, "env_steps": 10 * i, "wall_s": i, "collect_s": 1, "learn_s": 1, "Terrain/fall_fraction_gaps": 0.5 if i % 2 == 0 else "nan"})
    out = tmp_path / "arms.csv"
    result = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "compare_runs.py"), str(tmp_path / "a"), "--after-iteration", "4",
         "--column", "Terrain/fall_fraction_gaps", "--thresholds", "0.5", "--csv", str(out), "--csv-columns", "Terrain/fall_fraction_gaps", "level_gaps"],
        capture_output=True, text=True, check=True,
    )
    summary = json.loads(result.stdout)[str(tmp_path / "a")]
    # read as 0, the NaN iterations would halve every mean to 0.25 and the threshold would never be reached
    assert summary["final_smoothed"] == 0.5 and summary["mean_last_100"] == 0.5
    assert summary["first_reached"]["0.5"] == {"wall_s": 14.0, "env_steps": 140}
    with open(out, newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert list(rows[0]) == ["arm", "iteration", "env_steps", "wall_s", "Terrain/fall_fraction_gaps", "level_gaps"]
    assert [r["iteration"] for r in rows] == [str(i) for i in range(5, 21)]
    assert rows[0]["arm"] == "a" and rows[1]["Terrain/fall_fraction_gaps"] == "0.5" and rows[0]["level_gaps"] == ""


def test_evaluate_caps_torch_threads_at_its_thread_count(tmp_path):
    import torch

    from perceptive_biped.cli import EvaluateArgs, run_evaluate
    from perceptive_biped.training.checkpoint import CheckpointError

    saved = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        with pytest.raises(CheckpointError):
            run_evaluate(EvaluateArgs(policy=(str(tmp_path / "missing"),), threads=1))  # fails loading, after the cap
        assert torch.get_num_threads() == 1
        torch.set_num_threads(2)
        with pytest.raises(CheckpointError):
            run_evaluate(EvaluateArgs(policy=(str(tmp_path / "missing"),), threads=0))  # 0 keeps torch's default
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(saved)


def test_input_column_weights_benchmark_measures_each_groups_columns_and_the_gate_shift(tmp_path):
    import numpy as np
    from safetensors.numpy import save_file

    # actor input: 3 proprioception columns, 1 friction column, then 2 foot-latent columns
    weights = np.zeros((8, 6), dtype=np.float32)
    weights[:, :3] = 0.5
    weights[:, 3] = np.array([0.1, -0.4, 0, 0, 0, 0, 0, 0.3], dtype=np.float32)
    weights[:, 4:] = 9.0  # latents: not a flat group, must not leak into any group's statistics
    checkpoint = tmp_path / "ckpt"
    checkpoint.mkdir()
    save_file({"rnn.rnn.weight_ih_l0": weights, "obs_normalizer._std": np.array([[1, 1, 1, 0.2]], dtype=np.float32)}, str(checkpoint / "policy.safetensors"))
    (checkpoint / "config.json").write_text(json.dumps({
        "obs_groups": {"actor": ["proprioception", "friction", "heights"]},
        "group_dims": {"proprioception": 3, "friction": 1, "heights": 636},
    }))
    script = str(ROOT / "benchmarks" / "input_column_weights.py")
    result = subprocess.run([sys.executable, script, str(checkpoint), "--group", "friction", "--low", "0.5", "--high", "1.1"],
                            capture_output=True, text=True, check=True)
    report = json.loads(result.stdout)
    assert report["groups"]["proprioception"]["mean_abs_weight"] == pytest.approx(0.5)
    assert report["groups"]["proprioception"]["min_column_l2"] == pytest.approx(0.5 * 8 ** 0.5)
    assert report["groups"]["friction"]["mean_abs_weight"] == pytest.approx(0.8 / 8)
    assert report["groups"]["friction"]["mean_column_l2"] == pytest.approx((0.01 + 0.16 + 0.09) ** 0.5)
    # a 0.6 move of the raw friction factor is 3 normalised units; the largest |w| is 0.4
    assert report["gate_shift"]["max"] == pytest.approx(0.4 * 3.0) and report["gate_shift"]["mean"] == pytest.approx(0.1 * 3.0)
    bad = subprocess.run([sys.executable, script, str(checkpoint), "--group", "proprioception", "--low", "0", "--high", "1"], capture_output=True, text=True)
    assert bad.returncode == 2 and "one-column flat group" in bad.stderr and "['proprioception', 'friction']" in bad.stderr
