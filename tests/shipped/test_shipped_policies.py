"""The committed policies load, match their ONNX export and carry their evidence files."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from perceptive_biped.policies.export import run_onnx
from perceptive_biped.training.trainer import load_policy

CHECKPOINTS = Path(__file__).resolve().parents[2] / "checkpoints"
SHIPPED = CHECKPOINTS / "flat_teacher"


def release_of(name: str) -> dict:
    """The ``release.json`` that ``perceptive-biped release`` wrote for ``checkpoints/<name>``."""
    return json.loads((CHECKPOINTS / name / "release.json").read_text())


def onnx_matches_pytorch(directory: Path) -> dict:
    """Assert the directory's ONNX export reproduces its PyTorch actions; return its config."""
    actor, config = load_policy(directory)
    generator = torch.Generator().manual_seed(0)
    obs = TensorDict({"proprioception": torch.randn(1, 44, generator=generator), "heights": -1.0 + 0.1 * torch.randn(1, 636, generator=generator)}, batch_size=[1])
    actor.reset()
    with torch.no_grad():
        expected = actor(obs).numpy()
    zeros = np.zeros((2, 1, 256), dtype=np.float32)
    inputs = {"proprioception": obs["proprioception"].numpy(), "h_in": zeros, "c_in": zeros}
    if "heights" in config["obs_groups"]["actor"]:
        inputs["heights"] = obs["heights"].numpy()
    got = run_onnx(directory / "policy.onnx", inputs)
    np.testing.assert_allclose(got[0], expected, atol=1e-5)
    return config


@pytest.mark.parametrize("kind", ["teacher", "baseline"])
def test_terrain_release_is_consistent(kind):
    directory = CHECKPOINTS / kind
    config = onnx_matches_pytorch(directory)
    release = release_of(kind)
    assert release["kind"] == config["kind"] == kind and release["env_steps"] == config["env_steps"] > 0
    flat_steps = json.loads((SHIPPED / "walk_check.json").read_text())["env_steps_trained"]
    assert release["env_steps_including_init"] - release["env_steps"] == flat_steps  # forks add nothing; the flat warm start does
    assert not (directory / "training_state").exists()
    iterations = [int(line.split(",")[0]) for line in (directory / "progress.csv").read_text().splitlines()[1:]]
    assert iterations == list(range(1, config["iteration"] + 1))  # each iteration once, up to the release
    assert (directory / "training_curves.png").stat().st_size > 10_000


def test_flat_teacher_loads_and_its_onnx_matches_pytorch():
    config = onnx_matches_pytorch(SHIPPED)
    check = json.loads((SHIPPED / "walk_check.json").read_text())
    assert check["episodes"] == 50 and check["env_steps_trained"] == config["env_steps"]
    assert (SHIPPED / "training_curves.png").stat().st_size > 10_000 and (SHIPPED / "progress.csv").stat().st_size > 0


def test_baseline_shared_the_flat_phase_and_had_no_more_terrain_steps_than_the_teacher():
    teacher, baseline = release_of("teacher"), release_of("baseline")
    assert baseline["env_steps_including_init"] - baseline["env_steps"] == teacher["env_steps_including_init"] - teacher["env_steps"]
    # each was picked by the same obstacle check from its own run; the blind one must not have trained longer
    assert 0.95 * teacher["env_steps"] <= baseline["env_steps"] <= teacher["env_steps"]


def test_student_release_matches_its_onnx_and_names_its_teacher():
    from perceptive_biped.policies.export import StudentStep
    from perceptive_biped.training.distill import load_student

    directory = CHECKPOINTS / "student"
    student, config = load_student(directory)
    step = StudentStep(student)
    state = student.initial_state(1)
    states = [state.gru1, state.gru2, state.lstm_h, state.lstm_c]
    generator = torch.Generator().manual_seed(0)
    proprioception, heights = torch.randn(1, 44, generator=generator), -1.0 + 0.1 * torch.randn(1, 636, generator=generator)
    with torch.no_grad():
        expected = step(proprioception, heights, *states)
    inputs = {"proprioception": proprioception.numpy(), "noisy_heights": heights.numpy()}
    inputs.update({name: s.numpy() for name, s in zip(("gru1_in", "gru2_in", "h_in", "c_in"), states)})
    got = run_onnx(directory / "policy.onnx", inputs)
    np.testing.assert_allclose(got[0], expected[0].numpy(), atol=1e-5)
    release, teacher = release_of("student"), release_of("teacher")
    # Its last stage (dataset or DAgger) was labelled by the checkpoint the shipped teacher was released from.
    assert release["kind"] == "student" and release["teacher"] == teacher["source"] and release["teacher_env_steps"] == teacher["env_steps"]
    counts = [int(line.split(",")[0]) for line in (directory / "progress.csv").read_text().splitlines()[1:]]
    if config["epoch"] is not None:  # dataset distillation: one row per epoch
        assert counts == list(range(1, config["epoch"] + 1))
    else:  # DAgger: one row per update, up to the released env step, fine-tuned from a student of this teacher or an earlier one
        assert counts == sorted(set(counts)) and counts[-1] == config["env_steps"] == release["env_steps"]
        assert release["init_from_release"]["teacher_env_steps"] <= teacher["env_steps"]  # earlier stages had this teacher or an earlier one
    assert (directory / "training_curves.png").stat().st_size > 10_000
