"""Batched Cassie physics on MuJoCo Warp (``mujoco-warp``): thousands of envs on one GPU.

The same compiled Cassie (PD actuators, sensors, options) as :class:`~perceptive_biped.sim.batched.BatchedPhysics`
runs as ``num_envs`` Warp worlds. Everything stays on the Warp device: state and sensors are
torch tensors sharing Warp's memory (``wp.to_torch``), and the env logic reads them without
host copies.

**Terrain.** MuJoCo Warp batches many model fields per world (masses, inertias, damping,
friction — which is how domain randomisation is done here), but not ``hfield_data``: every
world sees the same height fields. So all envs share one large height field made of one tile
per env (a ``rows × cols`` grid of the per-env field, one padding vertex between tiles), and
each env's robot lives on its own tile. The backend translates between the tile and the env's
own frame: positions written at reset are shifted to the tile's centre, and the world x, y of
the free joint and of every world-frame position sensor are shifted back when read, so the env,
its terrain queries and its height sampling see exactly the per-env field of the C backend.
Worlds never collide with each other, so neighbouring tiles are never touched; the env's field
margin keeps each robot on its tile. Tiles cost memory (4 bytes per vertex: 64 envs of the
default 321 × 321 field take 26 MB; 4096 envs 1.7 GB, or 0.4 GB with an 8 m field).

**Divergence.** MuJoCo Warp has no automatic reset; an env whose state becomes non-finite or
absurd is reported as diverged (for the caller to reset), and contact/constraint buffer
overflows raise a warning naming the buffer to enlarge.

Precision: Warp simulates in float32 (the C backend in float64); the agreement with the C
backend is measured by ``tests/sim/test_warp_backend.py`` and stated in README.md.
"""

from __future__ import annotations

import math
import warnings

import mujoco
import numpy as np
import torch

from perceptive_biped.robot.cassie import TERRAIN_NAME, CassieModel
from perceptive_biped.sim.batched import MAX_ABS_QVEL, RESET_TIME_S, BatchedPhysics, StepReport, as_env_ids

TILE_PAD_VERTICES = 1
"""Vertices between neighbouring env tiles of the shared height field."""


def import_warp():
    """``(warp, mujoco_warp)``, or an ImportError naming the package to install."""
    try:
        import mujoco_warp
        import warp
    except ImportError as err:
        raise ImportError(
            f"the warp physics backend needs the mujoco-warp package ({err}); install it with "
            "`pip install 'perceptive-biped[warp]'` (or `pip install mujoco-warp`)"
        ) from err
    return warp, mujoco_warp


def warp_device(device: str | torch.device):
    """The Warp device for a torch device name (``cpu``, ``cuda``, ``cuda:1``); clear error when absent."""
    wp, _ = import_warp()
    wp.init()
    name = str(torch.device(device))
    if name == "cuda":
        name = "cuda:0"
    try:
        return wp.get_device(name)
    except (RuntimeError, ValueError) as err:
        available = [str(d) for d in wp.get_devices()]
        raise RuntimeError(f"warp device {name!r} is not available ({err}); available: {available}") from err


class TileLayout:
    """Where each env's field lies in the shared height field.

    Env ``e`` occupies tile (row ``e // cols``, column ``e % cols``); ``offsets_m[e]`` is the world
    (x, y) [m] of its field centre.
    """

    def __init__(self, num_envs: int, vertices: int, cell_m: float):
        self.num_envs, self.vertices, self.cell_m = num_envs, vertices, cell_m
        self.cols = math.ceil(math.sqrt(num_envs))
        self.rows = math.ceil(num_envs / self.cols)
        self.pitch = vertices + TILE_PAD_VERTICES
        self.nrow = self.rows * self.pitch - TILE_PAD_VERTICES
        self.ncol = self.cols * self.pitch - TILE_PAD_VERTICES
        self.half_x_m = 0.5 * (self.ncol - 1) * cell_m
        self.half_y_m = 0.5 * (self.nrow - 1) * cell_m
        env = np.arange(num_envs)
        self.tile_row, self.tile_col = env // self.cols, env % self.cols
        centre = (vertices - 1) / 2
        self.offsets_m = np.stack(
            [
                -self.half_x_m + (self.tile_col * self.pitch + centre) * cell_m,
                -self.half_y_m + (self.tile_row * self.pitch + centre) * cell_m,
            ],
            axis=1,
        )

    def first_vertex(self, env: int) -> tuple[int, int]:
        """(row, column) in the shared field of the env tile's first vertex."""
        return int(self.tile_row[env] * self.pitch), int(self.tile_col[env] * self.pitch)


def tiled_model(cassie: CassieModel, layout: TileLayout) -> mujoco.MjModel:
    """The robot model with its height field replaced by the shared tiled field (flat)."""
    spec = cassie.spec.copy()
    hfield = spec.hfield(TERRAIN_NAME)
    field = cassie.config.height_field
    hfield.size = [layout.half_x_m, layout.half_y_m, field.elevation_range_m, 1.0]
    hfield.nrow, hfield.ncol = layout.nrow, layout.ncol
    hfield.userdata = [0.0] * (layout.nrow * layout.ncol)
    model = spec.compile()
    model.hfield_data[:] = field.data_from_heights(0.0)
    return model


class WarpPhysics:
    """``num_envs`` Cassie simulations as MuJoCo Warp worlds on ``device``.

    The interface of :class:`~perceptive_biped.sim.batched.BatchedPhysics` (``step``, ``reset``,
    ``set_heights``, ``set_parameters``, ``parameters``, ``torch_views``, ``get_data``), with
    state in the env's own frame (see the module docstring).

    Args:
        cassie: the compiled robot model.
        num_envs: number of worlds.
        device: ``cuda`` (``cuda:N``) or ``cpu`` (Warp's CPU device: slow, for tests).
        nconmax: contacts allocated per world; njmax: constraint rows per world.
    """

    PARAMETER_FIELDS = BatchedPhysics.PARAMETER_FIELDS

    def __init__(self, cassie: CassieModel, num_envs: int, device: str | torch.device = "cuda", nconmax: int = 48, njmax: int = 256):
        if int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        wp, mjw = import_warp()
        self._wp, self._mjw = wp, mjw
        self.wp_device = warp_device(device)
        self.device = torch.device("cpu") if self.wp_device.is_cpu else torch.device(f"cuda:{self.wp_device.ordinal}")
        self.cassie = cassie
        self.num_envs = int(num_envs)
        self.substeps = cassie.config.substeps
        self.timestep_s = float(cassie.model.opt.timestep)
        field = cassie.config.height_field
        self.field_shape = (field.num_vertices, field.num_vertices)
        self.layout = TileLayout(self.num_envs, field.num_vertices, field.cell_m)
        self.model = tiled_model(cassie, self.layout)
        mjm = self.model
        with wp.ScopedDevice(self.wp_device):
            self._m = mjw.put_model(mjm, batch_sizes={name: self.num_envs for name in self.PARAMETER_FIELDS})
            mjd = mujoco.MjData(mjm)
            self._d = mjw.put_data(mjm, mjd, nworld=self.num_envs, nconmax=nconmax, njmax=njmax)
        to_torch = wp.to_torch
        self._raw = {name: to_torch(getattr(self._d, name)) for name in ("qpos", "qvel", "ctrl", "sensordata", "actuator_force", "time")}
        self._hfield = to_torch(self._m.hfield_data)
        self._params = {name: to_torch(getattr(self._m, name)) for name in self.PARAMETER_FIELDS}
        self._offsets = torch.as_tensor(self.layout.offsets_m, dtype=torch.float32, device=self.device)
        # world-frame position sensors read back in the env's frame
        position_sensors = [
            np.arange(mjm.sensor_adr[i], mjm.sensor_adr[i] + 2)
            for i in range(mjm.nsensor)
            if int(mjm.sensor_type[i]) == int(mujoco.mjtSensor.mjSENS_FRAMEPOS) and int(mjm.sensor_reftype[i]) in (int(mujoco.mjtObj.mjOBJ_UNKNOWN), -1)
        ]
        self._sensor_xy = torch.as_tensor(np.stack(position_sensors) if position_sensors else np.zeros((0, 2), int), device=self.device)
        self.qpos = torch.zeros_like(self._raw["qpos"])
        self.sensordata = torch.zeros_like(self._raw["sensordata"])
        self.qvel, self.ctrl, self.actuator_force = self._raw["qvel"], self._raw["ctrl"], self._raw["actuator_force"]
        self.last_report = StepReport(np.zeros(self.num_envs, bool), {})
        self.overflows = 0
        # on a GPU the kernel sequence of a policy step (and of a forward pass) is captured once as
        # a CUDA graph: thousands of small launches per step otherwise dominate
        self.use_graphs = self.wp_device.is_cuda
        self._graphs: dict[str, object] = {}
        self.reset(
            np.arange(self.num_envs),
            np.broadcast_to(cassie.home_qpos, self.qpos.shape),
            np.zeros(tuple(self.qvel.shape)),
            np.broadcast_to(cassie.model.key("home").ctrl, tuple(self.ctrl.shape)),
        )

    # -- stepping -------------------------------------------------------------------------
    def step(self) -> np.ndarray:
        """Advance all worlds by ``substeps`` physics steps; returns the mask of diverged envs."""
        self._launch("step", self._policy_step)
        self._check_overflow()
        self._refresh()
        qpos, qvel = self._raw["qpos"], self._raw["qvel"]
        bad = ~torch.isfinite(qpos).all(dim=1) | ~torch.isfinite(qvel).all(dim=1)
        bad |= qvel.abs().amax(dim=1) > MAX_ABS_QVEL
        diverged = bad.cpu().numpy()
        self.last_report = StepReport(diverged, {int(i): "non-finite or absurd joint velocities" for i in np.flatnonzero(diverged)})
        return diverged

    def reset(self, env_ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray) -> None:
        """Set position [m, quat, rad] (env frame), velocity [m/s, rad/s] and PD targets [rad] of
        ``env_ids``; clears their warm start, applied forces and actuator state and recomputes
        every world's derived quantities. The clock restarts at :data:`RESET_TIME_S`."""
        env_ids = as_env_ids(env_ids, self.num_envs)
        if env_ids.size == 0:
            return
        for name, values in (("qpos", qpos), ("qvel", qvel), ("ctrl", ctrl)):
            expected = (len(env_ids), self._raw[name].shape[1])
            if np.shape(values) != expected:
                raise ValueError(f"reset {name} must have shape {expected}, got {np.shape(values)}")
        ids = torch.as_tensor(env_ids, device=self.device)
        world_qpos = torch.tensor(np.asarray(qpos), dtype=torch.float32, device=self.device)
        world_qpos[:, :2] += self._offsets[ids]
        self._raw["qpos"][ids] = world_qpos
        self._raw["qvel"][ids] = torch.tensor(np.asarray(qvel), dtype=torch.float32, device=self.device)
        self._raw["ctrl"][ids] = torch.tensor(np.asarray(ctrl), dtype=torch.float32, device=self.device)
        self._raw["time"][ids] = RESET_TIME_S
        to_torch = self._wp.to_torch
        for name in ("qacc_warmstart", "qfrc_applied", "xfrc_applied", "act"):
            array = getattr(self._d, name)
            if array.size:
                to_torch(array)[ids] = 0.0
        self._launch("forward", lambda: self._mjw.forward(self._m, self._d))
        self._refresh()

    def _policy_step(self) -> None:
        for _ in range(self.substeps):
            self._mjw.step(self._m, self._d)
        # derived quantities and sensors at the new state, as the C backend's stage-VEL step
        self._mjw.forward(self._m, self._d)

    def _launch(self, name: str, kernels) -> None:
        """Run ``kernels`` on the Warp device, replaying a captured CUDA graph when possible."""
        wp = self._wp
        import contextlib

        # on a GPU, launch on torch's current stream so env-side tensor writes (PD targets,
        # resets) are ordered with the physics kernels without extra synchronisation
        same_stream = wp.ScopedStream(wp.stream_from_torch(torch.cuda.current_stream(self.device))) if self.wp_device.is_cuda else contextlib.nullcontext()
        with wp.ScopedDevice(self.wp_device), same_stream:
            if not self.use_graphs:
                kernels()
                return
            if name not in self._graphs:
                try:
                    with wp.ScopedCapture() as capture:
                        kernels()
                    self._graphs[name] = capture.graph
                except Exception as err:  # capture unsupported here: run eagerly from now on
                    warnings.warn(f"CUDA graph capture failed ({err}); stepping MuJoCo Warp without graphs", RuntimeWarning, stacklevel=3)
                    self.use_graphs = False
                    kernels()
                    return
            wp.capture_launch(self._graphs[name])

    # -- per-env model fields -------------------------------------------------------------
    def set_heights(self, env_ids: np.ndarray, heights_m: np.ndarray) -> None:
        """Write terrain heights [m, world z] (len(env_ids), rows, cols) into the envs' tiles."""
        env_ids = as_env_ids(env_ids, self.num_envs)
        heights_m = np.asarray(heights_m, dtype=float)
        expected = (len(env_ids), *self.field_shape)
        if heights_m.shape != expected:
            raise ValueError(f"heights must have shape {expected}, got {heights_m.shape}")
        data = torch.as_tensor(self.cassie.config.height_field.data_from_heights(heights_m), dtype=torch.float32, device=self.device)
        grid = self._hfield.view(self.layout.nrow, self.layout.ncol)
        rows, cols = self.field_shape
        for i, env in enumerate(env_ids):  # one block copy per env, only at terrain changes
            r0, c0 = self.layout.first_vertex(int(env))
            grid[r0 : r0 + rows, c0 : c0 + cols] = data[i]

    def terrain_data(self, env: int) -> np.ndarray:
        """The env's own ``hfield_data`` (rows × cols, 0…1, flattened), as the C backend stores it."""
        r0, c0 = self.layout.first_vertex(int(as_env_ids([env], self.num_envs)[0]))
        rows, cols = self.field_shape
        grid = self._hfield.view(self.layout.nrow, self.layout.ncol)
        return grid[r0 : r0 + rows, c0 : c0 + cols].reshape(-1).cpu().numpy()

    def set_parameters(self, env_ids: np.ndarray, **fields: np.ndarray) -> None:
        """Write per-env model fields, each shaped (len(env_ids), *MjModel field shape)."""
        env_ids = as_env_ids(env_ids, self.num_envs)
        ids = torch.as_tensor(env_ids, device=self.device)
        for name, values in fields.items():
            if name not in self.PARAMETER_FIELDS:
                raise ValueError(f"unknown per-env parameter {name!r}; allowed: {self.PARAMETER_FIELDS}")
            expected = (len(env_ids), *getattr(self.cassie.model, name).shape)
            if np.shape(values) != expected:
                raise ValueError(f"{name} must have shape {expected}, got {np.shape(values)}")
            self._params[name][ids] = torch.as_tensor(np.asarray(values), dtype=torch.float32, device=self.device)

    def parameters(self, name: str) -> np.ndarray:
        """Current per-env values of a parameter field, stacked (num_envs, ...)."""
        if name not in self.PARAMETER_FIELDS:
            raise ValueError(f"unknown per-env parameter {name!r}; allowed: {self.PARAMETER_FIELDS}")
        return self._params[name].cpu().numpy().astype(float)

    # -- access ---------------------------------------------------------------------------
    def torch_views(self, device: torch.device | str | None = None) -> dict[str, torch.Tensor]:
        """``qpos`` and ``sensordata`` (env frame, refreshed in place every step), ``qvel``,
        ``ctrl`` and ``actuator_force`` (Warp's own memory) as float32 tensors on the Warp device.

        Write PD targets into ``ctrl``; never write the others. ``device`` is accepted for
        interface compatibility; the tensors stay on the simulation device.
        """
        return {"qpos": self.qpos, "qvel": self.qvel, "ctrl": self.ctrl, "sensordata": self.sensordata, "actuator_force": self.actuator_force}

    def env_state(self, env: int) -> tuple[np.ndarray, np.ndarray]:
        """Copies of one env's ``qpos`` (env frame) and ``qvel`` as float64 arrays."""
        return self.qpos[env].double().cpu().numpy(), self.qvel[env].double().cpu().numpy()

    def get_data(self, env: int) -> mujoco.MjData:
        """A materialised C MjData of one env on its own (untiled) field, for rendering or inspection."""
        model = self.cassie.copy_model()
        model.hfield_data[:] = self.terrain_data(env)
        for name in self.PARAMETER_FIELDS:
            getattr(model, name)[:] = self._params[name][env].cpu().numpy()
        data = mujoco.MjData(model)
        data.qpos[:] = self.qpos[env].cpu().numpy()
        data.qvel[:] = self.qvel[env].cpu().numpy()
        data.ctrl[:] = self.ctrl[env].cpu().numpy()
        mujoco.mj_forward(model, data)
        return data

    def _refresh(self) -> None:
        self.qpos.copy_(self._raw["qpos"])
        self.qpos[:, :2] -= self._offsets
        self.sensordata.copy_(self._raw["sensordata"])
        if len(self._sensor_xy):
            self.sensordata[:, self._sensor_xy] -= self._offsets[:, None, :]

    def _check_overflow(self) -> None:
        overflow = int(self._wp.to_torch(self._d.overflow).max()) if hasattr(self._d, "overflow") else 0
        if overflow:
            self.overflows += 1
            names = [flag.name for flag in self._mjw.OverflowType if flag and overflow & flag] if hasattr(self._mjw, "OverflowType") else [str(overflow)]
            warnings.warn(f"MuJoCo Warp buffer overflow {names}: raise nconmax/njmax of WarpPhysics", RuntimeWarning, stacklevel=3)
            self._wp.to_torch(self._d.overflow).zero_()
