"""Interactive viewer: a policy walking in MuJoCo's window, steered from the keyboard.

Keys (GLFW codes, as MuJoCo's passive viewer reports them):

* ``w`` / ``s`` or Up / Down — forward velocity ± 0.1 m/s
* ``a`` / ``d`` or Left / Right — lateral velocity ± 0.1 m/s (left positive)
* ``q`` / ``e`` or Page Up / Page Down — yaw rate ± 0.1 rad/s (counter-clockwise positive)
* Space — zero command (stand)

Commands are clipped to the env's command ranges (``CommandConfig.speed_m_s`` and
``yaw_rate_rad_s``). MuJoCo's viewer also binds some letters to its own render toggles; the arrow
and page keys steer without them. The loop is paced to real time, resets the robot when it
falls or the episode ends, and keeps running until the window is closed.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Protocol

import mujoco
import numpy as np
import torch

INTERACTIVE_EPISODE_STEPS = 36_000
"""Episode limit of the interactive viewer (15 min at 40 Hz); falls and the field edge reset sooner."""
VELOCITY_STEP_M_S = 0.1
YAW_STEP_RAD_S = 0.1

# GLFW key codes → (command index, sign)
KEY_BINDINGS: dict[int, tuple[int, float]] = {
    ord("W"): (0, 1.0), 265: (0, 1.0),  # up
    ord("S"): (0, -1.0), 264: (0, -1.0),  # down
    ord("A"): (1, 1.0), 263: (1, 1.0),  # left
    ord("D"): (1, -1.0), 262: (1, -1.0),  # right
    ord("Q"): (2, 1.0), 266: (2, 1.0),  # page up
    ord("E"): (2, -1.0), 267: (2, -1.0),  # page down
}
KEY_STOP = 32  # space


class KeyboardCommands:
    """Velocity command (v_x [m/s], v_y [m/s], ω_z [rad/s]) edited by key presses."""

    def __init__(self, max_speed_m_s: float = 1.0, max_yaw_rate_rad_s: float = 1.0, initial: tuple[float, float, float] = (0.0, 0.0, 0.0)):
        if not (max_speed_m_s > 0 and max_yaw_rate_rad_s > 0):
            raise ValueError(f"command limits must be > 0, got {max_speed_m_s}, {max_yaw_rate_rad_s}")
        self.limits = np.array([max_speed_m_s, max_speed_m_s, max_yaw_rate_rad_s])
        self.command = np.clip(np.asarray(initial, dtype=np.float64), -self.limits, self.limits)

    def on_key(self, keycode: int) -> None:
        """Apply one key press (unbound keys are ignored)."""
        if keycode == KEY_STOP:
            self.command[:] = 0.0
            return
        binding = KEY_BINDINGS.get(int(keycode))
        if binding is None:
            return
        index, sign = binding
        step = YAW_STEP_RAD_S if index == 2 else VELOCITY_STEP_M_S
        # round so repeated presses land exactly on the 0.1 grid (no 0.30000000000000004 drift)
        self.command[index] = float(np.clip(round(self.command[index] + sign * step, 6), -self.limits[index], self.limits[index]))


class ViewerHandle(Protocol):
    """The part of ``mujoco.viewer.Handle`` the loop uses (a fake in tests)."""

    def is_running(self) -> bool: ...

    def sync(self) -> None: ...

    def lock(self): ...

    def update_hfield(self, hfield_id: int) -> None: ...


@dataclasses.dataclass
class ViewerStats:
    """What an interactive session did."""

    steps: int = 0
    resets: int = 0
    falls: int = 0


def run_viewer_loop(
    viewer: ViewerHandle,
    env,
    policy,
    keys: KeyboardCommands,
    model: mujoco.MjModel,
    data: mujoco.MjData,
    hfield_id: int,
    max_steps: int | None = None,
    realtime: bool = True,
) -> ViewerStats:
    """Step ``policy`` in env 0 of ``env`` with ``keys``' command and mirror it into ``viewer``.

    ``model``/``data`` are the visual copy the viewer shows; ``max_steps`` bounds the session
    (None: until the window closes); ``realtime`` paces steps to the policy period [s].
    """
    stats = ViewerStats()
    model.hfield_data[:] = env.physics.terrain_data(0)
    viewer.update_hfield(hfield_id)
    obs = env.reset()
    policy.reset(1)
    period_s = env.policy_dt_s
    while viewer.is_running() and (max_steps is None or stats.steps < max_steps):
        started = time.perf_counter()
        env.commands[0] = torch.as_tensor(keys.command, dtype=env.commands.dtype)
        obs = env.get_observations()  # the policy sees the new command
        obs, _, dones, extras = env.step(policy.act(obs))
        stats.steps += 1
        if bool(dones[0]):
            stats.falls += int(bool(extras["terminated"][0]))
            stats.resets += 1
            obs = env.reset()
            policy.reset(1)
        with viewer.lock():
            data.qpos[:], data.qvel[:] = env.physics.env_state(0)
            mujoco.mj_forward(model, data)
        viewer.sync()
        if realtime:
            time.sleep(max(0.0, period_s - (time.perf_counter() - started)))
    return stats


def interactive(policy_spec: str, terrain: str = "flat", seed: int = 0, size: float | None = None) -> ViewerStats:
    """Open MuJoCo's viewer window on ``terrain`` and steer ``policy_spec`` from the keyboard
    (needs a display; see the module docstring for the keys)."""
    import mujoco.viewer

    from perceptive_biped.evaluation.play import play_env
    from perceptive_biped.robot.cassie import CassieModel

    env, policy = play_env(policy_spec, terrain, steps=INTERACTIVE_EPISODE_STEPS, seed=seed, size=size)
    limits = env.config.commands
    keys = KeyboardCommands(limits.speed_m_s, limits.yaw_rate_rad_s)
    visual = CassieModel(env.config.model, visual=True)
    data = mujoco.MjData(visual.model)
    print(__doc__.split("\n\n")[1])
    with mujoco.viewer.launch_passive(visual.model, data, key_callback=keys.on_key) as viewer:
        viewer.cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        viewer.cam.trackbodyid = visual.indices.pelvis_body
        viewer.cam.distance = 3.0
        return run_viewer_loop(viewer, env, policy, keys, visual.model, data, visual.indices.terrain_hfield)
