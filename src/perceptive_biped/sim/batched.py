"""Batched Cassie physics on MuJoCo's C thread pool (``mujoco.batch``).

Every environment runs on its own copy of the compiled model, so each has its own terrain
(``hfield_data``) and its own randomised masses, damping and friction; copies cost nothing
in stepping speed (DESIGN.md §2). One :meth:`BatchedPhysics.step` advances all envs by all
physics substeps of one policy step entirely in C, on ``num_threads`` threads, with the GIL
released.

State is exposed as live NumPy arrays (``qpos``, ``qvel``, ``ctrl``, ``sensordata``,
``actuator_force``) and as zero-copy torch views of them (:meth:`torch_views`), so the env
logic reads MuJoCo's memory directly.

Divergence: MuJoCo resets a simulation whose accelerations blow up (``mjWARN_BADQACC``)
to the model defaults and continues, and raises for hard errors. Both are detected here
(the simulation clock falls behind, or ``SimulationError`` names the simulation, or the state
is non-finite or absurd), reported per env by :meth:`step`, and left for the caller to reset.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from typing import Protocol

import mujoco
import mujoco.batch
import numpy as np
import torch

from perceptive_biped.robot.cassie import CassieModel

RESET_TIME_S = 1.0e3
"""Simulation clock at reset. MuJoCo's automatic reset restarts the clock at 0, far below this,
which is how an automatic reset is told apart from normal stepping (its warning counter is not
exposed by the batch)."""
MAX_ABS_QVEL = 1.0e3
"""|q̇| beyond this [m/s, rad/s] is treated as a diverged simulation."""


class PhysicsBackend(Protocol):
    """What the environment needs from a physics backend (C MuJoCo now, MuJoCo Warp later)."""

    num_envs: int
    substeps: int

    def step(self) -> np.ndarray:
        """Advance every env by one policy step; return a bool mask of diverged envs."""

    def reset(self, env_ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray) -> None:
        """Set the state of ``env_ids`` and recompute their derived quantities."""

    def set_heights(self, env_ids: np.ndarray, heights_m: np.ndarray) -> None:
        """Write per-env terrain heights (num, rows, cols) [m]."""

    def set_parameters(self, env_ids: np.ndarray, **fields: np.ndarray) -> None:
        """Write per-env model fields (body_mass, body_inertia, dof_damping, geom_friction)."""

    def torch_views(self, device: torch.device) -> dict[str, torch.Tensor]:
        """State arrays as torch tensors (zero-copy where the device allows)."""

    def terrain_data(self, env: int) -> np.ndarray:
        """One env's ``hfield_data`` (0…1, flattened rows × cols)."""

    def env_state(self, env: int) -> tuple[np.ndarray, np.ndarray]:
        """Copies of one env's qpos and qvel (env frame)."""


def as_env_ids(env_ids: np.ndarray | torch.Tensor, num_envs: int) -> np.ndarray:
    """Env indices (array, list or tensor) as a flat int64 array; IndexError outside [0, num_envs)."""
    if isinstance(env_ids, torch.Tensor):
        env_ids = env_ids.cpu().numpy()
    ids = np.asarray(env_ids, dtype=np.int64).ravel()
    if ids.size and (ids.min() < 0 or ids.max() >= num_envs):
        raise IndexError(f"env ids must lie in [0, {num_envs}), got {ids.tolist()}")
    return ids


@dataclasses.dataclass
class StepReport:
    """Diagnostics of the most recent :meth:`BatchedPhysics.step`."""

    diverged: np.ndarray
    errors: dict[int, str]


def default_num_threads() -> int:
    """Physics threads: every core this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - non-Linux
        return os.cpu_count() or 1


class BatchedPhysics:
    """``num_envs`` Cassie simulations stepped together in C.

    Args:
        cassie: the compiled robot model whose copies the envs run on.
        num_envs: number of simulations (≥ 1).
        num_threads: C threads for stepping (0 = all cores).
    """

    PARAMETER_FIELDS = ("body_mass", "body_inertia", "dof_damping", "geom_friction")

    def __init__(self, cassie: CassieModel, num_envs: int, num_threads: int = 0):
        if int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if int(num_threads) != num_threads or num_threads < 0:
            raise ValueError(f"num_threads must be >= 0 (0 = all cores), got {num_threads!r}")
        self.cassie = cassie
        self.num_envs = int(num_envs)
        self.num_threads = int(num_threads) or default_num_threads()
        self.substeps = cassie.config.substeps
        self.timestep_s = float(cassie.model.opt.timestep)
        self.models = [cassie.copy_model() for _ in range(self.num_envs)]
        self._batch = mujoco.batch.Batch(cassie.model, self.num_envs, nthread=self.num_threads)
        self._batch.set_models(self.models)
        # derived fields must be bound before the first call, or they read zeros until the next
        self.qpos = self._batch.bind("qpos")
        self.qvel = self._batch.bind("qvel")
        self.ctrl = self._batch.bind("ctrl")
        self.time = self._batch.bind("time")
        self.sensordata = self._batch.bind("sensordata")
        self.actuator_force = self._batch.bind("actuator_force")
        field = cassie.config.height_field
        self.field_shape = (field.num_vertices, field.num_vertices)
        self.last_report = StepReport(np.zeros(self.num_envs, bool), {})
        self.reset(
            np.arange(self.num_envs),
            np.broadcast_to(cassie.home_qpos, self.qpos.shape),
            np.zeros(self.qvel.shape),
            np.broadcast_to(cassie.model.key("home").ctrl, self.ctrl.shape),
        )

    # -- stepping -------------------------------------------------------------------------
    def step(self) -> np.ndarray:
        """Advance all envs by ``substeps`` physics steps (one policy step).

        Returns a bool mask (num_envs,) of envs that diverged during this step; their state is
        unusable until :meth:`reset`. Healthy envs are never affected by a diverging one.
        """
        expected_time = self.time + self.substeps * self.timestep_s
        errors: dict[int, str] = {}
        failed = np.zeros(self.num_envs, bool)
        try:
            self._batch.step(nstep=self.substeps, stage=mujoco.mjtStage.mjSTAGE_VEL)
        except mujoco.batch.SimulationError as err:
            failed[err.ids] = True
            errors = {int(i): self._batch.error(int(i)) for i in err.ids}
        # MuJoCo's automatic reset on bad accelerations restarts the clock at 0
        auto_reset = self.time < np.minimum(expected_time, RESET_TIME_S) - 0.5 * self.timestep_s
        bad_state = ~np.isfinite(self.qpos).all(axis=1) | ~np.isfinite(self.qvel).all(axis=1)
        bad_state |= np.abs(self.qvel).max(axis=1, initial=0.0) > MAX_ABS_QVEL
        diverged = failed | auto_reset | bad_state
        for i in np.flatnonzero(auto_reset & ~failed):
            errors[int(i)] = "MuJoCo reset the simulation after unstable accelerations (mjWARN_BADQACC)"
        for i in np.flatnonzero(bad_state & ~failed & ~auto_reset):
            errors[int(i)] = "non-finite or absurd joint velocities"
        self.last_report = StepReport(diverged, errors)
        return diverged

    def reset(self, env_ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray) -> None:
        """Set position [m, quat, rad], velocity [m/s, rad/s] and PD targets [rad] of ``env_ids``.

        Each array has one row per id, in the order of ``env_ids``.
        Clears everything else of their state (warm start, applied forces, time) and recomputes
        their derived quantities and sensors with ``mj_forward``. The clock restarts at
        :data:`RESET_TIME_S`.
        """
        env_ids = self._check_ids(env_ids)
        if env_ids.size == 0:
            return
        for name, values in (("qpos", qpos), ("qvel", qvel), ("ctrl", ctrl)):
            expected = (len(env_ids), getattr(self, name).shape[1])
            if np.shape(values) != expected:
                raise ValueError(f"reset {name} must have shape {expected}, got {np.shape(values)}")
        self._batch.reset(env_ids, stage=mujoco.mjtStage.mjSTAGE_NONE)
        self.qpos[env_ids] = qpos
        self.qvel[env_ids] = qvel
        self.ctrl[env_ids] = ctrl
        self.time[env_ids] = RESET_TIME_S
        self._batch.forward(env_ids)

    # -- per-env model fields -------------------------------------------------------------
    def set_heights(self, env_ids: np.ndarray, heights_m: np.ndarray) -> None:
        """Write terrain heights [m, world z] of shape (len(env_ids), rows, cols) into the envs' fields.

        Rows run along +y and columns along +x, centred on the world origin (MuJoCo's layout).
        """
        env_ids = self._check_ids(env_ids)
        heights_m = np.asarray(heights_m, dtype=float)
        expected = (len(env_ids), *self.field_shape)
        if heights_m.shape != expected:
            raise ValueError(f"heights must have shape {expected}, got {heights_m.shape}")
        data = self.cassie.config.height_field.data_from_heights(heights_m)
        for i, env in enumerate(env_ids):
            self.models[env].hfield_data[:] = data[i].ravel()
        self._batch.set_models(self.models)

    def set_parameters(self, env_ids: np.ndarray, **fields: np.ndarray) -> None:
        """Write per-env model fields, each shaped (len(env_ids), *MjModel field shape)."""
        env_ids = self._check_ids(env_ids)
        for name, values in fields.items():
            if name not in self.PARAMETER_FIELDS:
                raise ValueError(
                    f"unknown per-env parameter {name!r}; allowed: {self.PARAMETER_FIELDS}"
                )
            expected = (len(env_ids), *getattr(self.cassie.model, name).shape)
            if np.shape(values) != expected:
                raise ValueError(f"{name} must have shape {expected}, got {np.shape(values)}")
            for i, env in enumerate(env_ids):
                getattr(self.models[env], name)[:] = values[i]
        self._batch.set_models(self.models)

    def parameters(self, name: str) -> np.ndarray:
        """Current per-env values of a parameter field, stacked (num_envs, ...)."""
        if name not in self.PARAMETER_FIELDS:
            raise ValueError(f"unknown per-env parameter {name!r}; allowed: {self.PARAMETER_FIELDS}")
        return np.stack([getattr(m, name) for m in self.models])

    # -- access ---------------------------------------------------------------------------
    def torch_views(self, device: torch.device | str = "cpu") -> dict[str, torch.Tensor]:
        """``qpos``, ``qvel``, ``ctrl``, ``sensordata``, ``actuator_force`` as torch tensors.

        On CPU these are zero-copy views of MuJoCo's arrays (read them after each step; never
        write the derived ones). On another device they are copies made at call time.
        """
        arrays = {
            "qpos": self.qpos,
            "qvel": self.qvel,
            "ctrl": self.ctrl,
            "sensordata": self.sensordata,
            "actuator_force": self.actuator_force,
        }
        with warnings.catch_warnings():
            # read-only MuJoCo outputs: torch warns that it cannot protect them from writes
            warnings.simplefilter("ignore", UserWarning)
            views = {k: torch.from_numpy(v) for k, v in arrays.items()}
        if torch.device(device).type != "cpu":
            views = {k: v.to(device) for k, v in views.items()}
        return views

    def terrain_data(self, env: int) -> np.ndarray:
        """The env's ``hfield_data`` (rows × cols, 0…1, flattened)."""
        return self.models[int(self._check_ids([env])[0])].hfield_data

    def env_state(self, env: int) -> tuple[np.ndarray, np.ndarray]:
        """Copies of one env's ``qpos`` [m, quat, rad] and ``qvel`` [m/s, rad/s]."""
        return self.qpos[env].copy(), self.qvel[env].copy()

    def get_data(self, env: int) -> mujoco.MjData:
        """A materialised MjData of one env (for rendering or inspection)."""
        data = mujoco.MjData(self.models[env])
        data.qpos[:] = self.qpos[env]
        data.qvel[:] = self.qvel[env]
        data.ctrl[:] = self.ctrl[env]
        mujoco.mj_forward(self.models[env], data)
        return data

    def _check_ids(self, env_ids: np.ndarray) -> np.ndarray:
        return as_env_ids(env_ids, self.num_envs)


SIM_BACKENDS = ("mujoco", "warp")
"""Physics backends: MuJoCo's C engine on CPU threads, or MuJoCo Warp (GPU; CPU for tests)."""


def make_physics(cassie: CassieModel, num_envs: int, backend: str = "mujoco", num_threads: int = 0, device: str = "cpu") -> PhysicsBackend:
    """The batched physics of ``backend`` (``SIM_BACKENDS``): C MuJoCo on ``num_threads`` threads,
    or MuJoCo Warp on the Warp device matching torch ``device``."""
    if backend == "mujoco":
        return BatchedPhysics(cassie, num_envs, num_threads)
    if backend == "warp":
        from perceptive_biped.sim.warp_backend import WarpPhysics

        return WarpPhysics(cassie, num_envs, device)
    raise ValueError(f"unknown physics backend {backend!r}; allowed: {SIM_BACKENDS}")
