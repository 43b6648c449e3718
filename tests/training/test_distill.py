"""Dataset round trip, collection and distillation end to end (tiny, on CPU)."""

import csv
import dataclasses
import importlib.util
import json

import numpy as np
import pytest
import torch

from perceptive_biped.training.dataset import DatasetWriter, EpisodeDataset, segments_of
from perceptive_biped.training.distill import StudentTrainConfig, StudentTrainer, collect, load_student, student_preset
from perceptive_biped.training.release import release


def test_dataset_round_trip_preserves_values_and_episode_boundaries(tmp_path):
    rng = np.random.default_rng(0)
    steps, envs = 7, 3
    arrays = {
        "proprioception": rng.normal(size=(steps, envs, 44)).astype(np.float32),
        "noisy_heights": rng.normal(size=(steps, envs, 636)).astype(np.float16),
        "heights": rng.normal(size=(steps, envs, 636)).astype(np.float16),
        "teacher_actions": rng.normal(size=(steps, envs, 10)).astype(np.float32),
    }
    done = np.zeros((steps, envs), bool)
    done[2, 0] = done[6, 0] = done[4, 2] = True
    writer = DatasetWriter(tmp_path / "train")
    writer.add_shard(arrays, done)
    with pytest.raises(FileExistsError):
        DatasetWriter(tmp_path / "train")
    dataset = EpisodeDataset(tmp_path / "train")
    assert sorted(dataset.segments) == sorted([(0, 0, 0, 3), (0, 0, 3, 7), (0, 1, 0, 7), (0, 2, 0, 5), (0, 2, 5, 7)])
    assert dataset.num_steps == steps * envs
    assert isinstance(dataset.shards[0]["heights"], np.memmap)
    batch = next(dataset.batches(batch_size=10))
    assert batch.mask.shape == (7, 5) and batch.mask.sum() == 21
    column = [s[1:] for s in dataset.segments].index((2, 0, 5))
    np.testing.assert_array_equal(batch.proprioception[:5, column].numpy(), arrays["proprioception"][:5, 2])
    np.testing.assert_array_equal(batch.heights[:5, column].numpy(), arrays["heights"][:5, 2].astype(np.float32))
    assert torch.all(batch.proprioception[5:, column] == 0) and torch.all(batch.mask[5:, column] == 0)
    chunks = list(dataset.batches(batch_size=100, chunk_steps=2))[0]
    assert chunks.mask.shape[0] == 2
    assert segments_of(np.array([[False], [True]])) == [(0, 0, 2)]


def test_collect_and_distill_end_to_end_lowers_both_losses(tmp_path, tiny_teacher):
    teacher = tiny_teacher()
    written = collect(teacher, tmp_path / "data", steps=240, num_envs=4, shard_steps=30, num_threads=1, progress=False)
    assert written == {"train": 240, "test": 48}
    train = EpisodeDataset(tmp_path / "data" / "train")
    assert train.num_steps == 240 and len(train.index["shards"]) == 2
    trainer = StudentTrainer(StudentTrainConfig(epochs=6, batch_size=4, learning_rate=1e-3), tmp_path / "data", tmp_path / "student")
    rows = trainer.train(progress=False)
    assert rows[-1]["train_action"] < rows[0]["train_action"]
    assert rows[-1]["train_reconstruction"] < rows[0]["train_reconstruction"]
    assert "test_loss" in rows[-1]
    student, saved = load_student(tmp_path / "student" / "checkpoints" / "epoch_0006")
    assert saved["epoch"] == 6
    if importlib.util.find_spec("onnx") is not None:  # a released student records its data and teacher
        shipped = release(tmp_path / "student" / "checkpoints" / "epoch_0006", tmp_path / "shipped", tmp_path / "student")
        info = json.loads((shipped / "release.json").read_text())
        assert info["kind"] == "student" and info["epoch"] == 6 and info["dataset_steps"] == 240
        assert info["teacher"] == str(teacher) and info["data"] == str(tmp_path / "data" / "train")
        assert [row["epoch"] for row in csv.DictReader(open(shipped / "progress.csv"))] == [str(e) for e in range(1, 7)]
    baseline = tiny_teacher("baseline", "baseline")
    with pytest.raises(ValueError, match="collection needs a teacher"):
        collect(baseline, tmp_path / "data2", steps=8, num_envs=2, progress=False)


def test_distillation_resumes_exactly(tmp_path, tiny_teacher):
    teacher = tiny_teacher()
    collect(teacher, tmp_path / "data", steps=48, num_envs=4, shard_steps=6, progress=False)
    config = StudentTrainConfig(epochs=3, batch_size=2, learning_rate=1e-3, chunk_steps=4)
    straight = StudentTrainer(config, tmp_path / "data", tmp_path / "straight")
    straight_rows = straight.train(progress=False)
    first = StudentTrainer(config, tmp_path / "data", tmp_path / "resumed")
    first.train(epochs=2, progress=False)
    # a row logged after the last checkpoint (killed before saving) must not survive the resume
    with open(tmp_path / "resumed" / "progress.csv", "a") as handle:
        handle.write(",".join(["3"] + ["0"] * (len(straight_rows[0]) - 1)) + "\n")
    resumed = StudentTrainer(StudentTrainConfig(epochs=99), tmp_path / "data", tmp_path / "resumed", resume=True)
    assert resumed.epoch == 2 and resumed.config == config  # the saved config wins
    last = resumed.train(progress=False)
    assert [row["epoch"] for row in last] == [3]
    assert last[0]["train_loss"] == pytest.approx(straight_rows[-1]["train_loss"], rel=1e-5)
    for name, value in straight.student.state_dict().items():
        torch.testing.assert_close(resumed.student.state_dict()[name], value, rtol=1e-5, atol=1e-6)
    epochs = [int(line.split(",")[0]) for line in (tmp_path / "resumed" / "progress.csv").read_text().splitlines()[1:]]
    assert epochs == [1, 2, 3]
    with pytest.raises(FileNotFoundError, match="names no checkpoint"):
        StudentTrainer(config, tmp_path / "data", tmp_path / "nothing", resume=True)


def test_dagger_mode_trains_on_student_rollouts_and_checkpoints(tmp_path, tiny_teacher):
    from perceptive_biped.training.distill import DaggerConfig, train_dagger

    teacher = tiny_teacher()
    rows = train_dagger(teacher, tmp_path / "dagger", DaggerConfig(total_steps=240, num_envs=4, tbptt_steps=10), num_threads=1, progress=False)
    assert len(rows) == 6 and rows[-1]["env_steps"] == 240
    assert all(np.isfinite(r["loss"]) for r in rows)
    assert rows[-1]["loss"] < rows[0]["loss"]
    student, saved = load_student(tmp_path / "dagger" / "checkpoints" / "steps_000000240")
    assert saved["env_steps"] == 240


def test_students_record_the_pd_target_margin_of_the_robot_they_learned_on(tmp_path, tiny_teacher):
    from perceptive_biped.evaluation.policies import load_eval_policy
    from perceptive_biped.training.distill import DaggerConfig, DaggerTrainer

    teacher = tiny_teacher(pd_target_margin_rad=0.3)
    trainer = DaggerTrainer(teacher, tmp_path / "dagger", DaggerConfig(total_steps=40, num_envs=4, tbptt_steps=10), num_threads=1)
    assert trainer.env.config.model.pd_target_margin_rad == 0.3  # the student acts on the teacher's robot
    trainer.train(progress=False)
    _, saved = load_student(tmp_path / "dagger" / "checkpoints" / "steps_000000040")
    assert saved["pd_target_margin_rad"] == 0.3
    assert load_eval_policy(tmp_path / "dagger").pd_target_margin_rad == 0.3
    collect(teacher, tmp_path / "data", steps=40, num_envs=4, shard_steps=10, num_threads=1, progress=False)
    StudentTrainer(StudentTrainConfig(epochs=1, batch_size=4), tmp_path / "data", tmp_path / "student").train(progress=False)
    _, saved = load_student(tmp_path / "student" / "checkpoints" / "epoch_0001")
    assert saved["pd_target_margin_rad"] == 0.3


def test_a_teacher_that_reads_friction_labels_dagger_and_collection_with_its_own_inputs(tmp_path, tiny_teacher):
    from perceptive_biped.training.distill import DaggerConfig, DaggerTrainer, collect, teacher_inputs
    from perceptive_biped.training.trainer import load_policy

    teacher = tiny_teacher(name="friction_teacher", actor_privileged=("friction",))
    actor, _ = load_policy(teacher)
    config = DaggerConfig(total_steps=40, num_envs=4, tbptt_steps=10)
    trainer = DaggerTrainer(teacher, tmp_path / "dagger", config, num_threads=1)
    assert "friction" in trainer.env.config.observation_groups
    obs = trainer.env.get_observations()
    assert list(teacher_inputs(actor, obs).keys()) == ["proprioception", "friction", "heights"]
    # the student adopts the teacher's proprioception statistics, not its friction column
    torch.testing.assert_close(trainer.student.proprio_mean, actor.obs_normalizer.mean[:44])
    trainer.train(progress=False)
    assert (tmp_path / "dagger" / "checkpoints" / "steps_000000040").is_dir()
    assert collect(teacher, tmp_path / "data", steps=20, num_envs=2, shard_steps=10, num_threads=1, test_fraction=0.0, progress=False) == {"train": 20}


def _dagger_weights(run_dir):
    return load_student(run_dir / "checkpoints" / open(run_dir / "checkpoints" / "latest").read().strip())[0].state_dict()


def test_dagger_resume_continues_exactly_as_the_uninterrupted_run(tmp_path, tiny_teacher):
    from perceptive_biped.training.distill import DaggerConfig, train_dagger
    from perceptive_biped.training.checkpoint import latest_checkpoint

    teacher = tiny_teacher()
    config = DaggerConfig(total_steps=240, num_envs=4, tbptt_steps=10, checkpoint_every_steps=120)
    whole = train_dagger(teacher, tmp_path / "whole", config, num_threads=1, progress=False)
    assert sorted(p.name for p in (tmp_path / "whole" / "checkpoints").iterdir() if p.is_dir()) == ["steps_000000120", "steps_000000240"]
    first = train_dagger(teacher, tmp_path / "split", dataclasses.replace(config, total_steps=120), num_threads=1, progress=False)
    assert [r["env_steps"] for r in first] == [40, 80, 120]
    with open(tmp_path / "split" / "progress.csv", "a") as handle:  # a row a killed run logged after its checkpoint
        handle.write("160,1.0,9.0,9.0,9.0\n")
    # a resumed run takes --dagger.total-steps from the command, everything else from the checkpoint
    rest = train_dagger(teacher, tmp_path / "split", dataclasses.replace(config, learning_rate=0.5), num_threads=1, progress=False, resume=True)
    assert [r["env_steps"] for r in rest] == [160, 200, 240]
    assert [r["loss"] for r in first + rest] == [r["loss"] for r in whole]
    whole_weights, split_weights = _dagger_weights(tmp_path / "whole"), _dagger_weights(tmp_path / "split")
    assert all(torch.equal(whole_weights[k], split_weights[k]) for k in whole_weights)
    with open(tmp_path / "split" / "progress.csv") as handle:
        assert [int(r["env_steps"]) for r in csv.DictReader(handle)] == [40, 80, 120, 160, 200, 240]
    assert latest_checkpoint(tmp_path / "split").name == "steps_000000240"
    assert train_dagger(teacher, tmp_path / "split", config, num_threads=1, progress=False, resume=True) == []


def test_dagger_starts_from_a_distilled_student_and_releases(tmp_path, tiny_teacher):
    from perceptive_biped.policies.student import StudentPolicy
    from perceptive_biped.training import checkpoint as ckpt
    from perceptive_biped.training.distill import DaggerConfig, DaggerTrainer

    teacher = tiny_teacher()
    torch.manual_seed(5)
    initial = StudentPolicy()
    initial.set_normalization(torch.full((44,), 0.5), torch.full((44,), 2.0))
    ckpt.save_checkpoint(tmp_path / "distilled", initial.state_dict(), {"kind": "student", "epoch": 3})
    config = DaggerConfig(total_steps=80, num_envs=4, tbptt_steps=10)
    trainer = DaggerTrainer(teacher, tmp_path / "dagger", config, num_threads=1, init_from=tmp_path / "distilled")
    assert all(torch.equal(value, initial.state_dict()[k]) for k, value in trainer.student.state_dict().items())
    trainer.train(progress=False)
    student, saved = load_student(tmp_path / "dagger" / "checkpoints" / "steps_000000080")
    assert saved["init_from"] == {"path": str(tmp_path / "distilled"), "epoch": 3, "env_steps": None}
    assert saved["teacher"] == str(teacher) and saved["env_steps"] == 80
    assert torch.equal(student.proprio_mean, torch.full((44,), 0.5))  # the distilled student's normalisation is kept
    assert not torch.equal(student.action_head.weight, initial.action_head.weight)
    if importlib.util.find_spec("onnx") is not None:
        shipped = release(tmp_path / "dagger" / "checkpoints" / "steps_000000080", tmp_path / "shipped", tmp_path / "dagger")
        info = json.loads((shipped / "release.json").read_text())
        assert info["env_steps"] == 80 and info["init_from"]["epoch"] == 3
        with open(shipped / "progress.csv") as handle:
            assert [int(r["env_steps"]) for r in csv.DictReader(handle)] == [40, 80]
        assert (shipped / "training_curves.png").stat().st_size > 0
        assert info["teacher"] == str(teacher) and info["teacher_env_steps"] == json.loads((teacher / "config.json").read_text())["env_steps"]
        assert "init_from_release" not in info  # the warm start was a checkpoint, not a release
        # a DAgger student from a shipped student and a shipped teacher names where both came from
        shipped_teacher = release(teacher, tmp_path / "shipped_teacher")
        again = DaggerTrainer(shipped_teacher, tmp_path / "dagger2", dataclasses.replace(config, total_steps=40), num_threads=1, init_from=shipped)
        again.train(progress=False)
        info2 = json.loads((release(tmp_path / "dagger2" / "checkpoints" / "steps_000000040", tmp_path / "shipped") / "release.json").read_text())
        assert info2["teacher"] == str(teacher) and info2["teacher_release"] == str(shipped_teacher)
        assert info2["init_from_release"] == info and info2["init_from"]["path"] == str(shipped)


def test_gaps_weight_puts_trenches_in_the_dagger_terrain_mix_and_survives_a_resume(tmp_path, tiny_teacher):
    from perceptive_biped.terrain.generators import TERRAIN_TYPES
    from perceptive_biped.training.distill import STUDENT_TERRAINS, DaggerConfig, DaggerTrainer, student_terrains

    assert dict(STUDENT_TERRAINS.weights)["gaps"] == 0.0  # the paper's student mix has no gaps
    assert dict(student_terrains(0.5).weights) == {**dict(STUDENT_TERRAINS.weights), "gaps": 0.5}
    teacher = tiny_teacher()
    # six terrains at weight 1 beside gaps at 1e6: P(no gaps in 8 draws) ~ 5e-5, and the seed fixes the draw
    config = DaggerConfig(total_steps=40, num_envs=8, tbptt_steps=10, gaps_weight=1e6)
    trainer = DaggerTrainer(teacher, tmp_path / "d", config, num_threads=1)
    assert dict(trainer.env.config.terrain.weights)["gaps"] == 1e6
    trainer.train(progress=False)
    assert {TERRAIN_TYPES[i] for i in trainer.env.terrain_type.tolist()} == {"gaps"}
    plain = DaggerTrainer(teacher, tmp_path / "plain", dataclasses.replace(config, gaps_weight=0.0), num_threads=1)
    plain.env.reset()
    assert "gaps" not in {TERRAIN_TYPES[i] for i in plain.env.terrain_type.tolist()}
    resumed = DaggerTrainer(teacher, tmp_path / "d", dataclasses.replace(config, total_steps=80, gaps_weight=0.0), num_threads=1, resume=True)
    assert resumed.config.gaps_weight == 1e6 and dict(resumed.env.config.terrain.weights)["gaps"] == 1e6
    for bad in (-0.5, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="gaps_weight must be a finite number >= 0"):
            DaggerConfig(gaps_weight=bad)
    with pytest.raises(ValueError, match="gaps_weight"):
        collect(teacher, tmp_path / "never", steps=8, num_envs=2, gaps_weight=-1.0, progress=False)
    assert not (tmp_path / "never").exists()


def test_dagger_terrain_weights_and_full_difficulty_share_shape_the_mix_and_survive_a_resume(tmp_path, tiny_teacher):
    from perceptive_biped.terrain.generators import TERRAIN_TYPES
    from perceptive_biped.training.distill import STUDENT_TERRAINS, DaggerConfig, DaggerTrainer, student_terrains

    assert student_terrains() == STUDENT_TERRAINS  # no overrides: the paper's mix, half the resets at difficulty 1
    mix = dict(student_terrains(0.5, (("squares", 3.0), ("flat", 0.0))).weights)
    assert mix == {**dict(STUDENT_TERRAINS.weights), "gaps": 0.5, "squares": 3.0, "flat": 0.0}
    teacher = tiny_teacher()
    # squares at 1e6 beside five terrains at 1: P(another type in 8 draws) ~ 4e-5, and the seed fixes the draw
    config = DaggerConfig(total_steps=40, num_envs=8, tbptt_steps=10, terrain_weights=(("squares", 1e6),), full_difficulty_probability=1.0)
    trainer = DaggerTrainer(teacher, tmp_path / "d", config, num_threads=1)
    trainer.train(progress=False)
    assert {TERRAIN_TYPES[i] for i in trainer.env.terrain_type.tolist()} == {"squares"}
    assert trainer.env.terrain_difficulty.tolist() == [1.0] * 8
    resumed = DaggerTrainer(teacher, tmp_path / "d", dataclasses.replace(config, total_steps=80, terrain_weights=()), num_threads=1, resume=True)
    assert resumed.config.terrain_weights == (("squares", 1e6),) and resumed.env.config.terrain.full_difficulty_probability == 1.0
    # none at difficulty 1: every reset draws U(0, 1), so 8 draws of exactly 1.0 cannot happen
    easy = DaggerTrainer(teacher, tmp_path / "easy", dataclasses.replace(config, full_difficulty_probability=0.0), num_threads=1)
    easy.env.reset()
    assert (easy.env.terrain_difficulty < 1.0).all()
    for bad, match in (
        ((("squares", -1.0),), "override for 'squares' must be a finite number >= 0"),
        ((("squares", float("nan")),), "override for 'squares'"),
        ((("lava", 1.0),), r"unknown terrain \['lava'\]"),
        ((("hills", 1.0), ("hills", 2.0)), "name a terrain twice"),
    ):
        with pytest.raises(ValueError, match=match):
            DaggerConfig(terrain_weights=bad)
    with pytest.raises(ValueError, match="gaps weight given twice"):
        DaggerConfig(gaps_weight=1.0, terrain_weights=(("gaps", 2.0),))
    with pytest.raises(ValueError, match="full_difficulty_probability must lie in"):
        DaggerConfig(full_difficulty_probability=1.5)


def test_dagger_rejects_bad_starts_and_configs(tmp_path, tiny_teacher):
    from perceptive_biped.training import checkpoint as ckpt
    from perceptive_biped.training.distill import DaggerConfig, DaggerTrainer

    teacher = tiny_teacher()
    config = DaggerConfig(total_steps=40, num_envs=2, tbptt_steps=10)
    with pytest.raises(FileNotFoundError, match="names no checkpoint"):
        DaggerTrainer(teacher, tmp_path / "empty", config, num_threads=1, resume=True)
    with pytest.raises(ckpt.CheckpointError, match="not a student"):
        DaggerTrainer(teacher, tmp_path / "d", config, num_threads=1, init_from=teacher)
    with pytest.raises(ValueError, match="needs a teacher"):
        DaggerTrainer(tiny_teacher("baseline", "baseline"), tmp_path / "d", config, num_threads=1)
    DaggerTrainer(teacher, tmp_path / "d", config, num_threads=1).train(progress=False)
    with pytest.raises(FileExistsError, match="pass --resume"):
        DaggerTrainer(teacher, tmp_path / "d", config, num_threads=1)
    with pytest.raises(ValueError, match="not both"):
        DaggerTrainer(teacher, tmp_path / "d", config, num_threads=1, init_from=teacher, resume=True)
    ckpt.save_checkpoint(tmp_path / "dataset_run" / "checkpoints" / "epoch_0001", {}, {"kind": "student", "epoch": 1}, {"optimizer": {"state": {}, "param_groups": []}})
    ckpt.mark_latest(tmp_path / "dataset_run", tmp_path / "dataset_run" / "checkpoints" / "epoch_0001")
    with pytest.raises(ckpt.CheckpointError, match="not a DAgger student checkpoint"):
        DaggerTrainer(teacher, tmp_path / "dataset_run", config, num_threads=1, resume=True)
    with pytest.raises(ValueError, match="checkpoint_every_steps"):
        DaggerConfig(checkpoint_every_steps=0)
    with pytest.raises(ValueError, match="learning_rate"):
        DaggerConfig(learning_rate=0.0)


def test_student_presets():
    paper, default = student_preset("paper"), student_preset("default")
    assert (paper.batch_size, paper.learning_rate, paper.epochs, paper.chunk_steps) == (12, 1e-3, 100, None)
    assert default.chunk_steps is not None and default.epochs < paper.epochs
    with pytest.raises(ValueError, match="unknown student preset"):
        student_preset("fastest")
