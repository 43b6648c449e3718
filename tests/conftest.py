"""Test set-up: point mujoco_menagerie at the offline copy when MENAGERIE_ROOT is unset."""

import os
from pathlib import Path

_shared = Path(__file__).resolve().parents[1].parent / "shared" / "menagerie"
if not os.environ.get("MENAGERIE_ROOT") and _shared.is_dir():
    os.environ["MENAGERIE_ROOT"] = str(_shared)

# MuJoCo picks its GL backend when first imported: headless test runs render through EGL
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

# two processes each spinning two OpenMP threads on a 2-core machine slow PPO updates ~100x:
# tests (and the benchmark scripts they start) use one torch thread
os.environ.setdefault("OMP_NUM_THREADS", "1")


import pytest  # noqa: E402


@pytest.fixture
def tiny_teacher(tmp_path):
    """A teacher checkpoint trained for one tiny iteration (random-ish weights, real format)."""
    import dataclasses

    from perceptive_biped.training.config import preset
    from perceptive_biped.training.trainer import Trainer

    def make(policy: str = "teacher", name: str = "teacher", pd_target_margin_rad: float = 0.0, actor_privileged: tuple[str, ...] = ()):
        config = dataclasses.replace(preset("default", policy), actor_privileged=actor_privileged)
        model = dataclasses.replace(config.env.model, pd_target_margin_rad=pd_target_margin_rad)
        config = dataclasses.replace(
            config,
            env=dataclasses.replace(config.env, num_envs=2, num_threads=1, model=model),
            ppo=dataclasses.replace(config.ppo, num_steps_per_env=8, num_mini_batches=1, num_learning_epochs=1),
        )
        return Trainer(config, tmp_path / name, progress=False).train(total_steps=16)

    return make


@pytest.fixture
def yaw_rotation():
    """``rotation(quat)``: the 2 × 2 matrix R(ψ) of a (w, x, y, z) quaternion's yaw ψ, taken from
    MuJoCo's own rotation matrix (R(ψ) maps heading-frame xy to world xy, R(ψ)ᵀ the reverse)."""
    import mujoco
    import numpy as np

    def rotation(quat) -> "np.ndarray":
        matrix = np.zeros(9)
        mujoco.mju_quat2Mat(matrix, np.asarray(quat, dtype=float))
        yaw = np.arctan2(matrix[3], matrix[0])
        return np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])

    return rotation
