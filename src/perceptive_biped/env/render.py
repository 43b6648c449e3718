"""Offscreen rendering of one env of a :class:`CassieEnv` with a camera that follows the pelvis."""

from __future__ import annotations

import mujoco
import numpy as np

from perceptive_biped.robot.cassie import CassieModel


class EnvRenderer:
    """Renders env ``env_index`` of a batched env to RGB arrays (H, W, 3) uint8.

    Uses a visual copy of the model (the training copies have no visuals) and that env's
    terrain. Headless machines need ``MUJOCO_GL=egl`` or ``osmesa`` (set by default when no
    display is present).
    """

    def __init__(self, env, env_index: int = 0, width: int = 640, height: int = 480):
        if not 0 <= env_index < env.num_envs:
            raise IndexError(f"env_index must lie in [0, {env.num_envs}), got {env_index}")
        self.env, self.env_index = env, env_index
        self.visual = CassieModel(env.config.model, visual=True)
        self.model = self.visual.model
        self.data = mujoco.MjData(self.model)
        self.renderer = mujoco.Renderer(self.model, height, width)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        self.camera.trackbodyid = self.visual.indices.pelvis_body
        self.camera.distance, self.camera.elevation, self.camera.azimuth = 3.0, -15.0, 135.0
        self._hfield_version: np.ndarray | None = None
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False

    def render(self, markers: tuple[np.ndarray, np.ndarray] | None = None, marker_radius_m: float = 0.012) -> np.ndarray:
        """The current frame of the tracked env, optionally with sphere ``markers``
        (positions (K, 3) [m, world], colours (K, 4) RGBA)."""
        physics, i = self.env.physics, self.env_index
        terrain = physics.terrain_data(i)
        if self._hfield_version is None or not np.array_equal(self._hfield_version, terrain):
            self.model.hfield_data[:] = terrain
            self._hfield_version = terrain.copy()
            if self.renderer._mjr_context is not None:
                mujoco.mjr_uploadHField(self.model, self.renderer._mjr_context, self.visual.indices.terrain_hfield)
        self.data.qpos[:], self.data.qvel[:] = physics.env_state(i)
        mujoco.mj_forward(self.model, self.data)
        self.renderer.update_scene(self.data, camera=self.camera)
        if markers is not None:
            scene = self.renderer.scene
            size, frame = np.array([marker_radius_m, 0.0, 0.0]), np.eye(3).ravel()
            for position, rgba in zip(*markers):
                if scene.ngeom >= scene.maxgeom:
                    break
                mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, size, np.asarray(position, float), frame, np.asarray(rgba, np.float32))
                scene.ngeom += 1
        return self.renderer.render()

    def close(self) -> None:
        """Free the GL context."""
        self.renderer.close()
