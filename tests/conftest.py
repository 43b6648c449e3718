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
