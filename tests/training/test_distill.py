"""Dataset round trip, collection and distillation end to end (tiny, on CPU)."""

import csv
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


def test_student_presets():
    paper, default = student_preset("paper"), student_preset("default")
    assert (paper.batch_size, paper.learning_rate, paper.epochs, paper.chunk_steps) == (12, 1e-3, 100, None)
    assert default.chunk_steps is not None and default.epochs < paper.epochs
    with pytest.raises(ValueError, match="unknown student preset"):
        student_preset("fastest")
