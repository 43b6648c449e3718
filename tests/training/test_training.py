"""Trainer: checkpoints, exact resume, schedules, corrupted/mismatched checkpoints, gloo data parallelism."""

import csv
import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from perceptive_biped.training import checkpoint as ckpt
from perceptive_biped.training.config import PPOConfig, ScheduleConfig, TrainConfig, from_dict, preset, to_dict
from perceptive_biped.training.release import steps_before_counter
from perceptive_biped.training.trainer import Trainer, load_policy, scale_column_updates

ROOT = Path(__file__).resolve().parents[2]


def tiny(policy="teacher", critic="asymmetric", **schedule) -> TrainConfig:
    config = preset("default", policy)
    return dataclasses.replace(
        config,
        critic=critic,
        env=dataclasses.replace(config.env, num_envs=4, num_threads=1),
        ppo=dataclasses.replace(config.ppo, num_steps_per_env=8, num_mini_batches=2, num_learning_epochs=1),
        schedule=dataclasses.replace(config.schedule, **schedule) if schedule else config.schedule,
    )


def test_config_json_round_trip_for_every_preset():
    for name in ("default", "paper", "flat", "terrain"):
        config = preset(name, "baseline")
        assert from_dict(TrainConfig, json.loads(json.dumps(to_dict(config)))) == config
    with pytest.raises(ValueError, match="unknown preset"):
        preset("fastest")
    with pytest.raises(ValueError, match="unknown TrainConfig fields"):
        from_dict(TrainConfig, {"learning_speed": 3})
    with pytest.raises(ValueError, match="num_steps_per_env"):
        PPOConfig(num_steps_per_env=0)


def test_paper_preset_has_the_papers_hyperparameters():
    config = preset("paper")
    ppo, schedule = config.ppo, config.schedule
    assert ppo.num_steps_per_env * config.env.num_envs == pytest.approx(50_000, rel=0.01)
    assert (ppo.learning_rate, ppo.num_learning_epochs, ppo.gamma, ppo.lam, ppo.clip_param) == (1e-4, 5, 0.99, 0.95, 0.2)
    assert config.critic == "recurrent" and config.env.model.sim_hz == 2000
    assert (schedule.gait_switch_steps, schedule.terrain_ramp_start_steps, schedule.total_steps) == (10e6, 12e6, 60e6)
    scaled = ScheduleConfig(scale=0.1)
    assert scaled.steps("gait_switch_steps") == 1_000_000 and scaled.steps("total_steps") == 6_000_000


def test_terrain_preset_continues_the_flat_recipe_on_an_adaptive_terrain_curriculum():
    flat, terrain = preset("flat"), preset("terrain")
    assert terrain.env.commands == flat.env.commands and terrain.env.commands.forward == 1.0
    assert terrain.env.terrain.enabled and terrain.env.terrain.curriculum == "adaptive"
    assert terrain.schedule.gait_switch_steps == flat.schedule.gait_switch_steps
    assert not flat.env.terrain.enabled


def test_init_from_warm_starts_weights_but_not_counters(tmp_path):
    source = Trainer(tiny(), tmp_path / "source", progress=False)
    source_ckpt = source.train(total_steps=source.steps_per_iteration)
    warm = Trainer(tiny(), tmp_path / "warm", progress=False, init_from=source_ckpt)
    for name, value in source.alg.actor.state_dict().items():
        assert torch.equal(warm.alg.actor.state_dict()[name], value), name
    for name, value in source.alg.critic.state_dict().items():
        assert torch.equal(warm.alg.critic.state_dict()[name], value), name
    assert warm.env_steps == 0 and warm.iteration == 0
    assert warm.init_from == {"path": str(source_ckpt), "env_steps": source.env_steps, "iteration": 1, "critic_loaded": True, "init_from": None}
    saved = warm.train(total_steps=warm.steps_per_iteration)
    assert json.loads((saved / ckpt.CONFIG_FILE).read_text())["init_from"]["env_steps"] == source.env_steps
    # a fork of the warm-started run goes on from its counter and keeps its history: only the warm start is added
    fork = Trainer(tiny(), tmp_path / "fork", progress=False, fork_from=saved)
    assert fork.env_steps == warm.env_steps and fork.init_from["init_from"] == warm.init_from
    assert steps_before_counter(fork.init_from) == source.env_steps
    # resuming the warm-started run keeps the provenance
    assert Trainer(tiny(), tmp_path / "warm", progress=False, resume=True).init_from == warm.init_from
    # a recurrent critic cannot take the asymmetric critic's weights: actor only
    other_critic = Trainer(tiny(critic="recurrent"), tmp_path / "other", progress=False, init_from=source_ckpt)
    assert other_critic.init_from["critic_loaded"] is False
    # a teacher folds into a blind baseline (policies test checks the fold); a baseline cannot seed a teacher
    blind = Trainer(tiny("baseline"), tmp_path / "b", progress=False, init_from=source_ckpt)
    torch.testing.assert_close(blind.alg.actor.state_dict()["mlp.0.weight"], source.alg.actor.state_dict()["mlp.0.weight"])
    blind_ckpt = blind.train(total_steps=blind.steps_per_iteration)
    with pytest.raises(ckpt.CheckpointError, match="needs a teacher checkpoint"):
        Trainer(tiny(), tmp_path / "t", progress=False, init_from=blind_ckpt)
    with pytest.raises(ValueError, match="one of resume, init_from and fork_from"):
        Trainer(tiny(), tmp_path / "warm", progress=False, resume=True, init_from=source_ckpt)


def test_a_fork_that_gives_the_teacher_friction_starts_acting_as_its_source_and_trains(tmp_path):
    source = Trainer(tiny(), tmp_path / "source", progress=False)
    saved = source.train(total_steps=2 * source.steps_per_iteration)
    config = dataclasses.replace(tiny(), actor_privileged=("friction",))
    assert config.actor_groups == ["proprioception", "friction", "heights"]
    fork = Trainer(config, tmp_path / "fork", progress=False, fork_from=saved)
    assert fork.iteration == 2 and fork.env_steps == source.env_steps
    old, new = source.alg.actor.state_dict(), fork.alg.actor.state_dict()
    assert torch.equal(new["rnn.rnn.weight_ih_l0"][:, :44], old["rnn.rnn.weight_ih_l0"][:, :44])
    assert torch.equal(new["rnn.rnn.weight_ih_l0"][:, 44], torch.zeros(1024))
    assert torch.equal(new["rnn.rnn.weight_ih_l0"][:, 45:], old["rnn.rnn.weight_ih_l0"][:, 44:])
    widened_state = {k: v.clone() for k, v in fork.alg.actor.state_dict().items()}
    first = fork.save("widened", mark_latest=False)
    widened, widened_config = load_policy(first)
    original, _ = load_policy(saved)
    assert widened_config["obs_groups"]["actor"] == config.actor_groups and widened_config["group_dims"]["friction"] == 1
    obs = fork.env.env.get_observations()
    assert obs["friction"].std() > 0  # the randomised friction reaches the actor
    with torch.inference_mode():
        torch.testing.assert_close(widened(obs), original(obs), rtol=0, atol=1e-6)
    # the padded optimizer state fits: PPO updates run, give the friction input weight, and resume exactly
    after = fork.train(total_steps=fork.env_steps + fork.steps_per_iteration)
    assert fork.alg.actor.state_dict()["rnn.rnn.weight_ih_l0"][:, 44].abs().sum() > 0
    resumed = Trainer(tiny(), tmp_path / "fork", progress=False, resume=True)
    assert resumed.config.actor_privileged == ("friction",) and resumed.iteration == 3
    for name, value in fork.alg.actor.state_dict().items():
        assert torch.equal(resumed.alg.actor.state_dict()[name], value), name
    assert after.name == "iter_000003"
    # a warm start widens too; the other way round (dropping an input) is refused
    warm = Trainer(config, tmp_path / "warm", progress=False, init_from=saved)
    assert warm.alg.actor.state_dict()["rnn.rnn.weight_ih_l0"].shape == (1024, 237)
    with pytest.raises(ckpt.CheckpointError, match="only widen"):
        Trainer(tiny(), tmp_path / "narrow", progress=False, init_from=after)
    # the same fork with a 20x learning rate on the friction column: same rollout, the column moves far more
    fast = Trainer(dataclasses.replace(config, actor_privileged_lr_scale=20.0), tmp_path / "fast", progress=False, fork_from=saved)
    fast.train(total_steps=fast.env_steps + fast.steps_per_iteration)
    start = widened_state["rnn.rnn.weight_ih_l0"]
    moved = {name: (run.alg.actor.state_dict()["rnn.rnn.weight_ih_l0"] - start).abs().mean(0) for name, run in (("slow", fork), ("fast", fast))}
    assert moved["fast"][44] > 10 * moved["slow"][44]
    assert moved["fast"][:44].mean() < 1.5 * moved["slow"][:44].mean()  # the other inputs keep their rate
    assert Trainer(tiny(), tmp_path / "fast", progress=False, resume=True).config.actor_privileged_lr_scale == 20.0
    with pytest.raises(ValueError, match="actor_privileged is empty"):
        dataclasses.replace(tiny(), actor_privileged_lr_scale=20.0)
    with pytest.raises(ValueError, match="finite number > 0"):
        dataclasses.replace(config, actor_privileged_lr_scale=0.0)
    with pytest.raises(ValueError, match="actor stays blind"):
        dataclasses.replace(tiny("baseline"), actor_privileged=("friction",))
    with pytest.raises(ValueError, match="must be distinct groups"):
        dataclasses.replace(tiny(), actor_privileged=("pelvis_mass",))


def test_scaled_column_updates_equal_adam_with_a_larger_rate_on_those_columns():
    torch.manual_seed(0)
    inputs, targets = torch.randn(5, 8), torch.randn(3, 8)
    start = torch.randn(3, 5)
    scaled_columns, other_columns = [1, 3], [0, 2, 4]
    weight = torch.nn.Parameter(start.clone())
    optimizer = torch.optim.Adam([weight], lr=0.01)
    scale_column_updates(optimizer, weight, scaled_columns, 7.0)
    # reference: the columns as two tensors in two Adam parameter groups, the scaled one at 7x the rate
    slow, fast = torch.nn.Parameter(start[:, other_columns].clone()), torch.nn.Parameter(start[:, scaled_columns].clone())
    reference = torch.optim.Adam([{"params": [slow], "lr": 0.01}, {"params": [fast], "lr": 0.07}])
    for _ in range(6):
        for opt, matrix in ((optimizer, lambda: weight), (reference, lambda: torch.stack([slow[:, 0], fast[:, 0], slow[:, 1], fast[:, 1], slow[:, 2]], 1))):
            opt.zero_grad()
            ((matrix() @ inputs - targets) ** 2).sum().backward()
            opt.step()
    torch.testing.assert_close(weight.detach()[:, other_columns], slow.detach())
    torch.testing.assert_close(weight.detach()[:, scaled_columns], fast.detach())
    assert not torch.allclose(weight.detach(), start)


@pytest.mark.parametrize("policy, critic", [("teacher", "asymmetric"), ("baseline", "recurrent")])
def test_checkpoint_round_trip_and_resume_continue_counters_and_state(tmp_path, policy, critic):
    trainer = Trainer(tiny(policy, critic), tmp_path, progress=False)
    first = trainer.train(total_steps=2 * trainer.steps_per_iteration)
    assert first.name == "iter_000002" and ckpt.latest_checkpoint(tmp_path) == first
    actor, config = load_policy(first)
    for name, value in trainer.alg.actor.state_dict().items():
        torch.testing.assert_close(actor.state_dict()[name], value)
    assert config["iteration"] == 2 and config["kind"] == policy

    resumed = Trainer(tiny(policy, critic), tmp_path, resume=True, progress=False)
    assert (resumed.iteration, resumed.env_steps) == (2, 2 * trainer.steps_per_iteration)
    assert resumed.alg.learning_rate == trainer.alg.learning_rate
    torch.testing.assert_close(resumed.alg.optimizer.state_dict()["state"][0]["exp_avg"], trainer.alg.optimizer.state_dict()["state"][0]["exp_avg"])
    for name, value in trainer.alg.critic.state_dict().items():
        torch.testing.assert_close(resumed.alg.critic.state_dict()[name], value)
    final = resumed.train(total_steps=3 * trainer.steps_per_iteration)
    assert final.name == "iter_000003" and resumed.iteration == 3
    rows = (tmp_path / "progress.csv").read_text().strip().splitlines()
    assert [int(r.split(",")[0]) for r in rows[1:]] == [1, 2, 3]
    assert json.loads((tmp_path / "versions.json").read_text())["torch"] == torch.__version__
    assert (tmp_path / "config.json").is_file() and any((tmp_path / "tensorboard").iterdir())


def test_schedules_switch_the_gait_reward_and_ramp_the_terrain(tmp_path):
    trainer = Trainer(tiny(gait_switch_steps=64, terrain_ramp_start_steps=0, terrain_ramp_end_steps=128), tmp_path, progress=False)
    trainer.apply_schedules()
    assert trainer.env.env.gait_clock_factor == 1.0
    trainer.train(total_steps=4 * trainer.steps_per_iteration)  # 32 env steps per iteration
    trainer.apply_schedules()
    assert trainer.env.env.gait_clock_factor == 0.0
    assert float(trainer.env.env.curriculum.difficulty[0]) == pytest.approx(1.0)


def test_corrupted_and_mismatched_checkpoints_give_clear_errors(tmp_path):
    trainer = Trainer(tiny(), tmp_path / "run", progress=False)
    good = trainer.train(total_steps=trainer.steps_per_iteration)
    broken = tmp_path / "broken"
    shutil.copytree(good, broken)
    (broken / "policy.safetensors").write_bytes((good / "policy.safetensors").read_bytes()[:100])
    with pytest.raises(ckpt.CheckpointError, match="corrupted checkpoint file .*policy.safetensors"):
        load_policy(broken)
    shutil.copy(good / "policy.safetensors", broken / "policy.safetensors")
    (broken / "config.json").write_text("{not json")
    with pytest.raises(ckpt.CheckpointError, match="corrupted checkpoint file .*config.json"):
        load_policy(broken)
    with pytest.raises(ckpt.CheckpointError, match="no checkpoint directory"):
        load_policy(tmp_path / "nowhere")
    # a baseline's weights in a teacher's checkpoint: shapes do not match
    baseline = Trainer(tiny("baseline"), tmp_path / "baseline", progress=False).train(total_steps=32)
    mismatched = tmp_path / "mismatched"
    shutil.copytree(good, mismatched)
    shutil.copy(baseline / "policy.safetensors", mismatched / "policy.safetensors")
    with pytest.raises(ckpt.CheckpointError, match="does not match this model"):
        load_policy(mismatched)
    with pytest.raises(FileNotFoundError, match="--resume"):
        Trainer(tiny(), tmp_path / "empty", resume=True, progress=False)


def test_a_write_killed_midway_leaves_the_last_checkpoint_loadable(tmp_path, monkeypatch):
    trainer = Trainer(tiny(), tmp_path, progress=False)
    first = trainer.train(total_steps=trainer.steps_per_iteration)

    def die(*args, **kwargs):
        raise KeyboardInterrupt("killed while writing")

    monkeypatch.setattr(ckpt, "save_file", die)
    trainer.iteration += 1
    with pytest.raises(KeyboardInterrupt):
        trainer.save()
    monkeypatch.undo()
    assert ckpt.latest_checkpoint(tmp_path) == first
    load_policy(first)
    leftovers = [p for p in (tmp_path / "checkpoints").iterdir() if p.name.endswith(".tmp")]
    assert leftovers == []


@pytest.mark.timeout(300)
def test_two_process_gloo_run_keeps_weights_synchronised(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    command = [
        sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2", "--master_port=29517",
        "-m", "perceptive_biped.cli", "train", "teacher", "--run-dir", str(tmp_path),
        "--config.env.num-envs", "2", "--config.env.num-threads", "1",
        "--config.ppo.num-steps-per-env", "8", "--config.ppo.num-mini-batches", "1", "--config.ppo.num-learning-epochs", "1",
        "--total-steps", "96", "--no-progress",
    ]  # fmt: skip
    result = subprocess.run(command, capture_output=True, text=True, env=env, cwd=ROOT, timeout=280)
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads((tmp_path / "distributed.json").read_text())
    assert report["world_size"] == 2 and report["synchronised"]
    actor, config = load_policy(ckpt.latest_checkpoint(tmp_path))
    assert config["env_steps"] == 96 and config["iteration"] == 3  # 2 processes x 2 envs x 8 steps per iteration


def test_periodic_evaluation_keeps_the_best_checkpoint(tmp_path):
    config = dataclasses.replace(tiny(), eval_every_steps=32, eval_episodes=2)
    trainer = Trainer(config, tmp_path, progress=False)
    trainer.train(total_steps=2 * trainer.steps_per_iteration)
    report = json.loads((tmp_path / "eval_latest.json").read_text())
    assert set(report) >= {"flat", "step_0.20", "stair_descent_0.12", "score", "best_score"}
    assert (tmp_path / "checkpoints" / "best" / "policy.safetensors").is_file()
    assert ckpt.latest_checkpoint(tmp_path).name == "iter_000002"  # best does not move latest
    import csv

    rows = list(csv.DictReader(open(tmp_path / "evaluations.csv")))
    assert [(row["iteration"], row["env_steps"]) for row in rows] == [("1", "32"), ("2", "64")]
    assert float(rows[-1]["score"]) == report["score"]


def test_periodic_evaluation_runs_the_configured_conditions_and_a_fork_to_others_starts_its_own_csv(tmp_path):
    from perceptive_biped.evaluation.ablation import OBSTACLES
    from perceptive_biped.training.config import EVAL_OBSTACLES, RELEASE_CHECK_CONDITIONS

    assert set(EVAL_OBSTACLES) == set(OBSTACLES)  # every configurable obstacle has a benchmark terrain
    config = dataclasses.replace(tiny(), eval_every_steps=32, eval_episodes=2)
    Trainer(config, tmp_path / "source", progress=False).train(total_steps=32)
    source = ckpt.latest_checkpoint(tmp_path / "source")
    release_check = dataclasses.replace(config, eval_conditions=RELEASE_CHECK_CONDITIONS)
    assert from_dict(TrainConfig, json.loads(json.dumps(to_dict(release_check)))) == release_check
    fork = Trainer(release_check, tmp_path / "fork", fork_from=source, progress=False)
    assert not (tmp_path / "fork" / "evaluations.csv").exists()  # the source's scores are another benchmark's
    fork.train(total_steps=64)
    report = json.loads((tmp_path / "fork" / "eval_latest.json").read_text())
    keys = ["stair_descent_0.16", "step_0.30", "trench_0.40", "trench_0.20"]
    assert set(report) == {*keys, "score", "best_score", "env_steps"}
    assert report["score"] == pytest.approx(np.mean([report[k] for k in keys]))
    assert all(report[k] in (0.0, 0.5, 1.0) for k in keys)  # pass rates over 2 episodes
    rows = list(csv.DictReader(open(tmp_path / "fork" / "evaluations.csv")))
    assert list(rows[0]) == ["iteration", "env_steps", *keys, "score"] and [row["env_steps"] for row in rows] == ["64"]
    # a fork that keeps the benchmark keeps its history
    Trainer(config, tmp_path / "same", fork_from=source, progress=False)
    assert (tmp_path / "same" / "evaluations.csv").read_text() == (tmp_path / "source" / "evaluations.csv").read_text()


@pytest.mark.parametrize(
    "conditions, message",
    [(("step:0",), "step:0"), (("stairs:0.1",), "stairs:0.1"), (("step",), "'step'"), ((), "at least one"), (("step:0.3", "step:0.30"), "duplicate")],
)
def test_bad_benchmark_conditions_are_refused_by_name(conditions, message):
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(tiny(), eval_conditions=conditions)


def test_a_failing_evaluation_does_not_stop_training(tmp_path, monkeypatch):
    config = dataclasses.replace(tiny(), eval_every_steps=32, eval_episodes=2)
    trainer = Trainer(config, tmp_path, progress=False)

    def broken():
        raise TypeError("stale module")

    monkeypatch.setattr(trainer, "evaluate_now", broken)
    with pytest.warns(RuntimeWarning, match="periodic evaluation .* failed"):
        final = trainer.train(total_steps=2 * trainer.steps_per_iteration)
    assert final.name == "iter_000002" and not (tmp_path / "eval_latest.json").exists()


def test_resume_drops_progress_rows_logged_after_the_checkpoint(tmp_path):
    trainer = Trainer(tiny(), tmp_path, progress=False)
    trainer.train(total_steps=2 * trainer.steps_per_iteration)
    path = tmp_path / "progress.csv"
    lines = path.read_text().splitlines()
    stale = lines[-1].split(",")
    stale[0] = "3"  # an iteration a killed run logged but never checkpointed
    path.write_text("\n".join(lines + [",".join(stale)]) + "\n")
    resumed = Trainer(tiny(), tmp_path, resume=True, progress=False)
    resumed.train(total_steps=3 * trainer.steps_per_iteration)
    iterations = [line.split(",")[0] for line in path.read_text().splitlines()[1:]]
    assert iterations == ["1", "2", "3"]


@pytest.mark.timeout(240)
def test_sigterm_finishes_the_iteration_and_writes_a_checkpoint(tmp_path):
    import signal
    import time

    command = [
        sys.executable, "-m", "perceptive_biped.cli", "train", "baseline", "--run-dir", str(tmp_path),
        "--config.env.num-envs", "2", "--config.env.num-threads", "1", "--config.ppo.num-steps-per-env", "8",
        "--config.ppo.num-mini-batches", "1", "--total-steps", "100000000", "--no-progress",
    ]  # fmt: skip
    process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    progress = tmp_path / "progress.csv"
    deadline = time.monotonic() + 180
    while (not progress.exists() or len(progress.read_text().splitlines()) < 3) and time.monotonic() < deadline:
        time.sleep(0.5)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 0, stderr[-2000:]
    rows = len(progress.read_text().strip().splitlines()) - 1
    latest = ckpt.latest_checkpoint(tmp_path)
    assert latest is not None and json.loads((latest / "config.json").read_text())["iteration"] == rows


def test_training_curves_are_plotted_from_progress_csv(tmp_path):
    from perceptive_biped.training.curves import plot_curves

    trainer = Trainer(tiny(), tmp_path, progress=False)
    trainer.train(total_steps=3 * trainer.steps_per_iteration)
    png = plot_curves(tmp_path)
    assert png.read_bytes()[:4] == b"\x89PNG" and png.stat().st_size > 10_000
    with pytest.raises(FileNotFoundError, match="progress.csv"):
        plot_curves(tmp_path / "nothing")


def test_progress_rows_break_falls_down_by_command(tmp_path):
    config = tiny()
    # standing at 1 m counts as a fall: every episode ends in one on its first step
    config = dataclasses.replace(config, env=dataclasses.replace(config.env, min_pelvis_height_m=2.0))
    trainer = Trainer(config, tmp_path, progress=False)
    trainer.train(total_steps=trainer.steps_per_iteration)
    with open(tmp_path / "progress.csv", newline="") as handle:
        (row,) = list(csv.DictReader(handle))
    by_command = {key: float(value) for key, value in row.items() if key.startswith("Command/fall_fraction_")}
    assert len(by_command) == 6 and float(row["Episode/fall_fraction"]) == 1.0
    logged = [value for value in by_command.values() if np.isfinite(value)]
    assert len(logged) >= 2 and all(value == 1.0 for value in logged)  # 32 episodes under the full command mix


def test_per_terrain_series_reads_the_columns_a_run_logged_later_as_nan_before():
    from perceptive_biped.training.curves import moving_mean, per_terrain_series

    smoothed = moving_mean(np.array([1.0, np.nan, 3.0, np.nan, np.nan, np.nan]), window=2)
    np.testing.assert_allclose(smoothed, [1.0, 3.0, 3.0, np.nan, np.nan])

    rows = [{"env_steps": "1", "level_hills": "", "level_stairs": ""}, {"env_steps": "2", "level_hills": "0.4", "level_stairs": "0.1"}]
    series = per_terrain_series(rows, "level_")
    assert list(series) == ["hills", "stairs"] and np.isnan(series["hills"][0]) and series["stairs"][1] == 0.1
    assert per_terrain_series(rows, "Terrain/fall_fraction_") == {} and per_terrain_series([], "level_") == {}


def test_checkpoint_files_are_readable_by_others(tmp_path):
    directory = ckpt.save_checkpoint(tmp_path / "c", {"w": torch.zeros(2)}, {"kind": "teacher"})
    assert oct(directory.stat().st_mode)[-3:] == "755"
    assert oct((directory / "policy.safetensors").stat().st_mode)[-3:] == "644"


def test_threads_override_applies_on_resume_and_leaves_results_unchanged(tmp_path):
    saved_threads = torch.get_num_threads()
    try:
        Trainer(tiny(), tmp_path / "one", progress=False).train(total_steps=32)
        shutil.copytree(tmp_path / "one", tmp_path / "two")
        resumed = {}
        for name, threads in (("one", 1), ("two", 2)):
            trainer = Trainer(tiny(), tmp_path / name, resume=True, progress=False, threads=threads)
            assert (trainer.config.torch_threads, trainer.config.env.num_threads) == (threads, threads)
            assert trainer.env.env.physics.num_threads == threads
            trainer.train(total_steps=64)
            resumed[name] = trainer.alg.actor.state_dict()
        for key, value in resumed["one"].items():
            torch.testing.assert_close(resumed["two"][key], value, rtol=1e-4, atol=1e-5)
    finally:
        torch.set_num_threads(saved_threads)


def with_curriculum(config: TrainConfig, mode: str) -> TrainConfig:
    return dataclasses.replace(config, env=dataclasses.replace(config.env, terrain=dataclasses.replace(config.env.terrain, curriculum=mode)))


def levelled_adaptive_run(run_dir: Path) -> tuple[TrainConfig, Trainer, Path]:
    """A one-iteration adaptive-curriculum run whose four envs are then set to levels 0.1–0.4 and checkpointed."""
    config = with_curriculum(tiny(), "adaptive")
    trainer = Trainer(config, run_dir, progress=False)
    trainer.train(total_steps=trainer.steps_per_iteration)
    trainer.env.env.curriculum.difficulty[:] = torch.tensor([0.1, 0.2, 0.3, 0.4])
    return config, trainer, trainer.save()


def test_fork_continues_the_whole_training_state_under_a_new_config(tmp_path):
    source = Trainer(tiny(), tmp_path / "source", progress=False)
    source_ckpt = source.train(total_steps=2 * source.steps_per_iteration)
    source_rows = (tmp_path / "source" / "progress.csv").read_text()

    # with the same config a fork is the resumed run, weight for weight
    shutil.copytree(tmp_path / "source", tmp_path / "resumed")
    resumed = Trainer(tiny(), tmp_path / "resumed", resume=True, progress=False)
    resumed.train(total_steps=3 * source.steps_per_iteration)
    same = Trainer(tiny(), tmp_path / "same", fork_from=source_ckpt, progress=False)
    assert (same.iteration, same.env_steps) == (2, 2 * source.steps_per_iteration)
    assert same.init_from == {"path": str(source_ckpt), "env_steps": same.env_steps, "iteration": 2, "forked": True, "init_from": None}
    same.train(total_steps=3 * source.steps_per_iteration)
    for name, value in resumed.alg.actor.state_dict().items():
        torch.testing.assert_close(same.alg.actor.state_dict()[name], value)
    assert [line.split(",")[0] for line in (tmp_path / "same" / "progress.csv").read_text().splitlines()[1:]] == ["1", "2", "3"]

    # another PPO setting and a fixed learning rate: the new config is used and saved, the source is untouched
    changed = tiny()
    changed = dataclasses.replace(changed, ppo=dataclasses.replace(changed.ppo, schedule="fixed", learning_rate=7e-5, desired_kl=0.02))
    fork = Trainer(changed, tmp_path / "fork", fork_from=source_ckpt, progress=False)
    assert fork.alg.learning_rate == 7e-5 and fork.alg.desired_kl == 0.02
    torch.testing.assert_close(fork.env.env.curriculum.difficulty, source.env.env.curriculum.difficulty)
    fork_ckpt = fork.train(total_steps=3 * source.steps_per_iteration)
    saved = json.loads((fork_ckpt / ckpt.CONFIG_FILE).read_text())
    assert saved["train_config"]["ppo"]["desired_kl"] == 0.02 and saved["init_from"]["forked"] is True
    assert (tmp_path / "source" / "progress.csv").read_text() == source_rows
    assert ckpt.latest_checkpoint(tmp_path / "source") == source_ckpt

    with pytest.raises(FileExistsError, match="already holds a run"):
        Trainer(tiny(), tmp_path / "fork", fork_from=source_ckpt, progress=False)
    # more envs: same weights and counters, the per-env levels repeated (env i gets level i mod 4)
    adaptive, levelled, levelled_ckpt = levelled_adaptive_run(tmp_path / "levelled")
    wider = dataclasses.replace(adaptive, env=dataclasses.replace(adaptive.env, num_envs=8))
    widened = Trainer(wider, tmp_path / "wider", fork_from=levelled_ckpt, progress=False)
    assert widened.env.num_envs == 8 and widened.steps_per_iteration == 2 * levelled.steps_per_iteration
    torch.testing.assert_close(widened.env.env.curriculum.difficulty, torch.tensor([0.1, 0.2, 0.3, 0.4] * 2))
    for name, value in levelled.alg.actor.state_dict().items():
        torch.testing.assert_close(widened.alg.actor.state_dict()[name], value)
    widened.train(total_steps=levelled.env_steps + widened.steps_per_iteration)
    assert (widened.iteration, widened.env_steps) == (2, 3 * levelled.steps_per_iteration)
    with pytest.raises(ckpt.CheckpointError, match="needs a baseline checkpoint"):
        Trainer(tiny("baseline"), tmp_path / "blind", fork_from=source_ckpt, progress=False)
    with pytest.raises(ValueError, match="not resume and fork_from"):
        Trainer(tiny(), tmp_path / "source", resume=True, fork_from=source_ckpt, progress=False)
    corrupted = tmp_path / "corrupted" / "iter_000002"
    shutil.copytree(source_ckpt, corrupted)
    (corrupted / ckpt.CONFIG_FILE).write_text("{not json")
    with pytest.raises(ckpt.CheckpointError, match="corrupted checkpoint file .*config.json"):
        Trainer(tiny(), tmp_path / "from_corrupted", fork_from=corrupted, progress=False)
    assert not (tmp_path / "from_corrupted" / "progress.csv").exists()  # nothing copied before the check


def test_a_fork_to_per_terrain_levels_starts_every_terrain_at_the_saved_level_and_logs_them(tmp_path):
    import csv

    adaptive, source, source_ckpt = levelled_adaptive_run(tmp_path / "source")
    # the source's periodic evaluations up to the fork come along, later ones do not
    (tmp_path / "source" / "evaluations.csv").write_text("iteration,env_steps,score\n1,32,0.5\n2,64,0.6\n")
    per_terrain = with_curriculum(adaptive, "adaptive_per_terrain")
    fork = Trainer(per_terrain, tmp_path / "fork", fork_from=source_ckpt, progress=False)
    assert (tmp_path / "fork" / "evaluations.csv").read_text().splitlines() == ["iteration,env_steps,score", "1,32,0.5"]
    levels = fork.env.env.curriculum.levels
    torch.testing.assert_close(levels, torch.tensor([[0.1], [0.2], [0.3], [0.4]]).expand_as(levels))
    torch.testing.assert_close(fork.env.env.terrain_difficulty, torch.tensor([0.1, 0.2, 0.3, 0.4]))
    fork.train(total_steps=2 * source.steps_per_iteration)
    with open(tmp_path / "fork" / "progress.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    names, _ = per_terrain.env.terrain.probabilities()
    assert [row["iteration"] for row in rows] == ["1", "2"]
    assert rows[0]["level_hills"] == "" and all(0.0 <= float(rows[1][f"level_{name}"]) <= 1.0 for name in names)
    assert f"Terrain/fall_fraction_{names[0]}" in rows[0]


def test_a_fork_of_a_flat_ground_run_onto_terrain_starts_the_curriculum_at_its_start_levels(tmp_path):
    base = tiny()
    flat = dataclasses.replace(base, env=dataclasses.replace(base.env, terrain=dataclasses.replace(base.env.terrain, enabled=False)))
    source = Trainer(flat, tmp_path / "flat", progress=False)
    source_ckpt = source.train(total_steps=2 * source.steps_per_iteration)
    terrain = with_curriculum(dataclasses.replace(base, env=dataclasses.replace(base.env, num_envs=8)), "adaptive_per_terrain")
    fork = Trainer(terrain, tmp_path / "terrain", fork_from=source_ckpt, progress=False)
    # the flat run's mode and levels are dropped; counters, weights and optimizer come along
    assert (fork.iteration, fork.env_steps) == (2, source.env_steps)
    assert fork.env.env.curriculum.env_steps == source.env_steps
    torch.testing.assert_close(fork.env.env.curriculum.levels, torch.zeros(8, fork.env.env.curriculum.levels.shape[1]))
    torch.testing.assert_close(fork.env.env.terrain_difficulty, torch.zeros(8))
    for name, value in source.alg.actor.state_dict().items():
        torch.testing.assert_close(fork.alg.actor.state_dict()[name], value)
    fork.train(total_steps=source.env_steps + fork.steps_per_iteration)
    assert fork.iteration == 3
    # a terrain source keeps its mode rule: linear levels do not load into per-terrain levels
    ramp = Trainer(base, tmp_path / "ramp", progress=False)
    ramp_ckpt = ramp.train(total_steps=ramp.steps_per_iteration)
    with pytest.raises(ValueError, match="curriculum state is for mode"):
        Trainer(with_curriculum(base, "adaptive_per_terrain"), tmp_path / "ramp_fork", fork_from=ramp_ckpt, progress=False)


def test_progress_rows_with_new_columns_rewrite_the_header_and_keep_old_rows(tmp_path):
    path = tmp_path / "progress.csv"
    ckpt.append_progress_row(path, {"iteration": 1, "loss": 0.5})
    ckpt.append_progress_row(path, {"iteration": 2, "loss": 0.4, "level_hills": 0.3})
    ckpt.append_progress_row(path, {"iteration": 3, "level_hills": 0.35, "loss": 0.3})  # any key order
    assert path.read_text().splitlines() == ["iteration,loss,level_hills", "1,0.5,", "2,0.4,0.3", "3,0.3,0.35"]
    assert not list(tmp_path.glob(".*.tmp"))


def test_resolve_checkpoint_accepts_a_checkpoint_a_run_directory_or_its_latest_pointer(tmp_path):
    trainer = Trainer(tiny(), tmp_path / "run", progress=False)
    final = trainer.train(total_steps=trainer.steps_per_iteration)
    for given in (final, tmp_path / "run", tmp_path / "run" / "checkpoints" / "latest"):
        assert ckpt.resolve_checkpoint(given) == final
    for bad in (tmp_path / "missing", tmp_path, tmp_path / "run" / "progress.csv"):
        with pytest.raises(ckpt.CheckpointError, match="neither a checkpoint directory"):
            ckpt.resolve_checkpoint(bad)



def test_the_mirror_loss_panel_is_drawn_only_for_runs_that_log_it(tmp_path):
    from perceptive_biped.training.curves import PANELS, curve_panels, plot_curves

    plain = [{"env_steps": "1", "loss_symmetry": ""}, {"env_steps": "2"}]
    mirrored = [{"env_steps": "1", "loss_symmetry": ""}, {"env_steps": "2", "loss_symmetry": "0.08"}]
    assert curve_panels(plain) == list(PANELS)
    assert curve_panels(mirrored)[: len(PANELS)] == list(PANELS)
    assert [key for key, _ in curve_panels(mirrored)[len(PANELS) :]] == ["loss_symmetry"]

    header = "iteration,env_steps,wall_s,loss_symmetry\n"
    (tmp_path / "progress.csv").write_text(header + "".join(f"{i},{i * 100},{i},{1 / (i + 1)}\n" for i in range(12)))
    png = plot_curves(tmp_path)
    assert png.read_bytes()[:4] == b"\x89PNG"
