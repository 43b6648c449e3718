"""The committed policies load, match their ONNX export and carry their evidence files."""

import json
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from perceptive_biped.policies.export import run_onnx
from perceptive_biped.training.trainer import load_policy

SHIPPED = Path(__file__).resolve().parents[2] / "checkpoints" / "flat_teacher"


def test_flat_teacher_loads_and_its_onnx_matches_pytorch():
    actor, config = load_policy(SHIPPED)
    assert config["kind"] == "teacher" and config["env_steps"] > 0
    obs = TensorDict({"proprioception": torch.randn(1, 44), "heights": torch.full((1, 636), -1.0)}, batch_size=[1])
    actor.reset()
    with torch.no_grad():
        expected = actor(obs).numpy()
    zeros = np.zeros((2, 1, 256), dtype=np.float32)
    got = run_onnx(SHIPPED / "policy.onnx", {"proprioception": obs["proprioception"].numpy(), "heights": obs["heights"].numpy(), "h_in": zeros, "c_in": zeros})
    np.testing.assert_allclose(got[0], expected, atol=1e-5)
    check = json.loads((SHIPPED / "walk_check.json").read_text())
    assert check["episodes"] == 50 and check["env_steps_trained"] == config["env_steps"]
    assert (SHIPPED / "training_curves.png").stat().st_size > 10_000 and (SHIPPED / "progress.csv").stat().st_size > 0
