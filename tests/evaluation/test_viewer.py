"""Interactive viewer: keyboard commands and the loop that mirrors the env into MuJoCo's viewer."""

import contextlib

import mujoco
import numpy as np
import pytest

from perceptive_biped.evaluation.play import play_env
from perceptive_biped.evaluation.viewer import KeyboardCommands, run_viewer_loop
from perceptive_biped.robot.cassie import CassieModel


def test_keys_step_the_command_and_clip_to_the_limits():
    keys = KeyboardCommands(max_speed_m_s=0.25, max_yaw_rate_rad_s=1.0)
    for key in "WWW":
        keys.on_key(ord(key))
    keys.on_key(263)  # left arrow
    keys.on_key(ord("E"))
    keys.on_key(ord("E"))
    assert keys.command.tolist() == [0.25, 0.1, -0.2]
    keys.on_key(ord("Z"))  # unbound: ignored
    assert keys.command.tolist() == [0.25, 0.1, -0.2]
    keys.on_key(32)
    assert keys.command.tolist() == [0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="limits"):
        KeyboardCommands(max_speed_m_s=0.0)


class FakeViewer:
    def __init__(self, frames):
        self.frames, self.synced, self.hfields = frames, 0, []

    def is_running(self):
        return self.synced < self.frames

    def sync(self):
        self.synced += 1

    def lock(self):
        return contextlib.nullcontext()

    def update_hfield(self, hfield_id):
        self.hfields.append(hfield_id)


def test_viewer_loop_applies_the_keyboard_command_and_mirrors_the_state():
    env, policy = play_env("zero", "squares", steps=4)
    visual = CassieModel(env.config.model, visual=True)
    data = mujoco.MjData(visual.model)
    keys = KeyboardCommands(initial=(0.5, -0.1, 0.3))
    viewer = FakeViewer(frames=10)
    stats = run_viewer_loop(viewer, env, policy, keys, visual.model, data, visual.indices.terrain_hfield, realtime=False)
    assert stats.steps == 10 and viewer.synced == 10
    assert stats.resets == 2  # 4-step episodes: reset after steps 4 and 8
    assert viewer.hfields == [visual.indices.terrain_hfield]
    np.testing.assert_array_equal(visual.model.hfield_data, env.physics.terrain_data(0))
    np.testing.assert_allclose(env.commands[0].numpy(), [0.5, -0.1, 0.3], rtol=1e-6)
    np.testing.assert_array_equal(data.qpos, np.asarray(env.physics.qpos[0]))
    assert run_viewer_loop(FakeViewer(100), env, policy, keys, visual.model, data, 0, max_steps=3, realtime=False).steps == 3
