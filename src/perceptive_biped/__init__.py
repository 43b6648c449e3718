"""perceptive-biped: perceptive bipedal locomotion for Cassie in MuJoCo.

Importing the package registers the gymnasium environment ``PerceptiveCassie-v0``.
"""

import os as _os

# headless machines have no display for MuJoCo's default GL backend: render through EGL
if not _os.environ.get("DISPLAY") and "MUJOCO_GL" not in _os.environ:
    _os.environ["MUJOCO_GL"] = "egl"

__version__ = "0.1.0"


def _register() -> None:
    try:
        from perceptive_biped.env.gym_env import register_envs
    except ImportError:  # pragma: no cover - gymnasium is a hard dependency
        return
    register_envs()


_register()
