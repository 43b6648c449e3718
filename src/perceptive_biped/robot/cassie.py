"""The Cassie model: MuJoCo Menagerie's ``agility_cassie`` edited with MjSpec.

Edits, and why:

* The ten ``motor`` actuators (motor-side torque with a gear) become joint-level PD
  actuators (MuJoCo ``position`` actuators, gear 1) with the paper's output-side gains
  ``P = [100, 100, 88, 96, 50]`` N·m/rad and ``D = [10, 10, 8, 9.6, 5]`` N·m·s/rad per leg.
  The torque limit is the real one, ``gear × motor-side limit`` (±112.5, 112.5, 195.2,
  195.2, 45 N·m), and the PD target range (``ctrlrange``) is the joint range, widened by
  ``CassieModelConfig.pd_target_margin_rad`` on each side (0 by default: targets stop at the joint
  limits; the reference code never clips them). PD therefore runs inside MuJoCo at the physics
  rate, which is what the paper's 2 kHz PD loop does.
* The ``floor`` plane is replaced by a height field (``terrain``) that each environment
  overwrites with its own terrain; it is flat at creation.
* Sensors are added for each foot: contact with the terrain (contact count + net force in the
  world frame), the foot body origin (centre of the height-sample pattern), and the sole site's
  position, linear velocity and heel→toe axis. The pelvis IMU
  (framequat, gyro) is the model's own.
* Training copies discard visuals (23 MB → 0.5 MB per copy, bit-identical dynamics).

Known fidelity gap (DESIGN.md §1): Agility's speed-dependent torque derating and 3 ms torque
delay are not modelled.
"""

from __future__ import annotations

import copy
import dataclasses
import os
from functools import cached_property
from pathlib import Path

import mujoco
import numpy as np

SIDES = ("left", "right")
LEG_MOTOR_JOINTS = ("hip-roll", "hip-yaw", "hip-pitch", "knee", "foot")
"""Actuated joints of one leg, in the order of the reference's observation and action."""
LEG_MEASURED_JOINTS = ("shin", "tarsus", "foot")
"""Unactuated-side joint encoders of one leg (the reference's ``joint.position`` order)."""

MOTOR_NAMES = tuple(f"{side}-{joint}" for side in SIDES for joint in LEG_MOTOR_JOINTS)
MEASURED_JOINT_NAMES = tuple(f"{side}-{joint}" for side in SIDES for joint in LEG_MEASURED_JOINTS)

PD_KP_PER_LEG = (100.0, 100.0, 88.0, 96.0, 50.0)
"""Paper's P gains per leg joint [N·m/rad], output side."""
PD_KD_PER_LEG = (10.0, 10.0, 8.0, 9.6, 5.0)
"""Paper's D gains per leg joint [N·m·s/rad], output side."""

NEUTRAL_TARGETS_RAD = np.array(
    [0.0045, 0.0, 0.4973, -1.1997, -1.5968, -0.0045, 0.0, 0.4973, -1.1997, -1.5968]
)
"""Standing PD targets [rad]; the right hip roll is mirrored (the reference uses +0.0045 for both)."""
ACTION_SCALE_RAD = np.array([0.4, 0.4, 1.0, 1.0, 1.0] * 2)
"""PD target = action × scale + neutral [rad per unit action]."""

TERRAIN_NAME = "terrain"
FOOT_SITE_NAMES = tuple(f"{side}-foot-sole" for side in SIDES)
MENAGERIE_ROBOT = "agility_cassie"


@dataclasses.dataclass(frozen=True)
class HeightFieldConfig:
    """Geometry of the per-env terrain height field.

    The field is centred on the spawn point (world origin) and spans
    ``±half_extent_m`` in x and y with vertices every ``cell_m``. Heights must lie in
    ``[min_height_m, max_height_m]`` (metres, world z).
    """

    half_extent_m: float = 8.0
    cell_m: float = 0.05
    min_height_m: float = -3.0
    max_height_m: float = 3.0

    def __post_init__(self) -> None:
        if not self.cell_m > 0:
            raise ValueError(f"HeightFieldConfig.cell_m must be > 0, got {self.cell_m}")
        if not self.half_extent_m >= 1.0:
            raise ValueError(
                f"HeightFieldConfig.half_extent_m must be >= 1 m, got {self.half_extent_m}"
            )
        cells = 2 * self.half_extent_m / self.cell_m
        if abs(cells - round(cells)) > 1e-6:
            raise ValueError(
                "HeightFieldConfig: 2*half_extent_m must be a whole number of cells, got "
                f"half_extent_m={self.half_extent_m}, cell_m={self.cell_m}"
            )
        if not self.max_height_m > self.min_height_m:
            raise ValueError(
                "HeightFieldConfig: max_height_m must exceed min_height_m, got "
                f"[{self.min_height_m}, {self.max_height_m}]"
            )

    @property
    def num_vertices(self) -> int:
        """Vertices per side of the square field."""
        return int(round(2 * self.half_extent_m / self.cell_m)) + 1

    def data_from_heights(self, heights_m: np.ndarray | float) -> np.ndarray | float:
        """MuJoCo ``hfield_data`` (0…1) for world-z heights [m]; raises outside the range."""
        heights = np.asarray(heights_m, dtype=float)
        low, high = heights.min(initial=np.inf), heights.max(initial=-np.inf)
        if low < self.min_height_m - 1e-9 or high > self.max_height_m + 1e-9:
            raise ValueError(
                f"terrain heights span [{low:.3f}, {high:.3f}] m, outside the height field's "
                f"[{self.min_height_m}, {self.max_height_m}] m (HeightFieldConfig)"
            )
        return (heights - self.min_height_m) / self.elevation_range_m

    @property
    def elevation_range_m(self) -> float:
        """MuJoCo's ``size[2]``: world-z span of normalised data 0…1 [m]."""
        return self.max_height_m - self.min_height_m


@dataclasses.dataclass(frozen=True)
class CassieModelConfig:
    """How the Cassie model is built.

    ``sim_hz`` is the physics and PD rate; the policy runs at ``policy_hz``; the
    number of physics substeps per policy step is their ratio, which must be whole.
    """

    sim_hz: float = 2000.0
    policy_hz: float = 40.0
    kp: tuple[float, ...] = PD_KP_PER_LEG
    kd: tuple[float, ...] = PD_KD_PER_LEG
    height_field: HeightFieldConfig = dataclasses.field(default_factory=HeightFieldConfig)
    pd_target_margin_rad: float = 0.0
    """How far [rad] a PD target may lie beyond its joint's range before it is clipped. 0 (the
    default, and every checkpoint written before the setting existed) stops targets at the joint
    limits, which caps the PD torque pushing towards a limit at ``kp·(limit − q)``: about 53 N·m
    on a knee at its neutral −1.2 rad, against its 195 N·m motor limit; a margin of 0.5 rad raises
    that to about 101 N·m. The reference code does not clip targets at all."""

    def __post_init__(self) -> None:
        if not (self.sim_hz > 0 and self.policy_hz > 0):
            raise ValueError(
                f"sim_hz and policy_hz must be > 0, got sim_hz={self.sim_hz}, "
                f"policy_hz={self.policy_hz}"
            )
        ratio = self.sim_hz / self.policy_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"sim_hz / policy_hz must be a positive whole number, got "
                f"{self.sim_hz} / {self.policy_hz} = {ratio}"
            )
        for name in ("kp", "kd"):
            gains = getattr(self, name)
            if len(gains) != len(LEG_MOTOR_JOINTS) or any(g < 0 for g in gains):
                raise ValueError(
                    f"{name} must be {len(LEG_MOTOR_JOINTS)} non-negative per-leg gains "
                    f"{LEG_MOTOR_JOINTS}, got {gains}"
                )
        if not (np.isfinite(self.pd_target_margin_rad) and self.pd_target_margin_rad >= 0):
            raise ValueError(f"pd_target_margin_rad must be a finite angle >= 0 [rad], got {self.pd_target_margin_rad!r}")

    @property
    def substeps(self) -> int:
        """Physics steps per policy step."""
        return int(round(self.sim_hz / self.policy_hz))

    @property
    def policy_dt_s(self) -> float:
        """Policy period [s]."""
        return 1.0 / self.policy_hz


def _menagerie_spec() -> mujoco.MjSpec:
    """The Menagerie Cassie scene as an MjSpec (downloads it once unless MENAGERIE_ROOT is set)."""
    try:
        import mujoco_menagerie
    except ImportError as err:  # pragma: no cover - a hard dependency
        raise ImportError("perceptive-biped needs the 'mujoco-menagerie' package") from err
    robot = mujoco_menagerie.get(MENAGERIE_ROBOT)
    try:
        root = Path(robot.path())
    except Exception as err:
        raise RuntimeError(
            f"could not obtain the Menagerie model {MENAGERIE_ROBOT!r}: {err}. Offline, set "
            "MENAGERIE_ROOT to the absolute path of a local mujoco_menagerie checkout "
            f"(currently {os.environ.get('MENAGERIE_ROOT')!r})."
        ) from err
    return mujoco.MjSpec.from_file(str(root / "scene.xml"))


def build_cassie_spec(config: CassieModelConfig, *, visual: bool = True) -> mujoco.MjSpec:
    """Return the edited Cassie MjSpec (PD actuators, height-field floor, foot sensors)."""
    spec = _menagerie_spec()
    spec.option.timestep = 1.0 / config.sim_hz

    _replace_motors_with_pd(spec, config)
    _replace_floor_with_height_field(spec, config.height_field)
    _add_foot_sites_and_sensors(spec)
    for key in spec.keys:
        key.ctrl = NEUTRAL_TARGETS_RAD.copy()
    if not visual:
        spec.discard_visual()
    return spec


def _replace_motors_with_pd(spec: mujoco.MjSpec, config: CassieModelConfig) -> None:
    joints = {j.name: j for j in spec.joints}
    degrees = spec.compiler.degree
    for actuator in spec.actuators:
        leg_index = MOTOR_NAMES.index(actuator.name) % len(LEG_MOTOR_JOINTS)
        gear = float(actuator.gear[0])
        torque_limit = gear * float(actuator.ctrlrange[1])
        joint = joints[actuator.target]
        joint_range = np.array(joint.range, dtype=float)
        if degrees:  # MjSpec keeps the XML's units: convert before using as ctrlrange
            joint_range = np.deg2rad(joint_range)
        actuator.set_to_position(kp=config.kp[leg_index], kv=config.kd[leg_index])
        actuator.gear[0] = 1.0
        actuator.ctrlrange = joint_range + np.array([-1.0, 1.0]) * config.pd_target_margin_rad
        actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        actuator.forcerange = [-torque_limit, torque_limit]
        actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE


def _replace_floor_with_height_field(spec: mujoco.MjSpec, field: HeightFieldConfig) -> None:
    floor = spec.geom("floor")
    material = floor.material
    spec.delete(floor)
    n = field.num_vertices
    spec.add_hfield(
        name=TERRAIN_NAME,
        size=[field.half_extent_m, field.half_extent_m, field.elevation_range_m, 1.0],
        nrow=n,
        ncol=n,
        userdata=[0.0] * (n * n),
    )
    spec.worldbody.add_geom(
        name=TERRAIN_NAME,
        type=mujoco.mjtGeom.mjGEOM_HFIELD,
        hfieldname=TERRAIN_NAME,
        pos=[0.0, 0.0, field.min_height_m],
        contype=0,
        conaffinity=15,
        condim=3,
        material=material,
    )


def _add_foot_sites_and_sensors(spec: mujoco.MjSpec) -> None:
    for side, site_name in zip(SIDES, FOOT_SITE_NAMES):
        body = spec.body(f"{side}-foot")
        capsule = next(g for g in body.geoms if g.type == mujoco.mjtGeom.mjGEOM_CAPSULE)
        # the collision capsule is the sole; its compiled z axis runs heel -> toe (the "to" point
        # of its fromto is the heel), and the site copies that frame
        fromto = np.array(capsule.fromto, dtype=float)
        heel, toe = fromto[3:], fromto[:3]
        site = body.add_site(name=site_name, pos=(heel + toe) / 2, size=[0.01, 0, 0])
        site.alt.type = mujoco.mjtOrientation.mjORIENTATION_ZAXIS
        site.alt.zaxis = toe - heel
        contact = spec.add_sensor(
            name=f"{side}-foot-contact",
            type=mujoco.mjtSensor.mjSENS_CONTACT,
            objtype=mujoco.mjtObj.mjOBJ_BODY,
            objname=f"{side}-foot",
            reftype=mujoco.mjtObj.mjOBJ_GEOM,
            refname=TERRAIN_NAME,
        )
        found_and_force = (1 << int(mujoco.mjtConDataField.mjCONDATA_FOUND)) | (
            1 << int(mujoco.mjtConDataField.mjCONDATA_FORCE)
        )
        netforce = 3  # MuJoCo's contact-sensor reduce mode "netforce"
        contact.intprm = [found_and_force, netforce, 1]
        # the foot body origin (foot-joint pivot): the centre of the height-sample pattern
        spec.add_sensor(
            name=f"{side}-foot-origin",
            type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
            objtype=mujoco.mjtObj.mjOBJ_XBODY,
            objname=f"{side}-foot",
        )
        for kind, sensor_type in (
            ("pos", mujoco.mjtSensor.mjSENS_FRAMEPOS),
            ("linvel", mujoco.mjtSensor.mjSENS_FRAMELINVEL),
            ("axis", mujoco.mjtSensor.mjSENS_FRAMEZAXIS),
        ):
            spec.add_sensor(
                name=f"{side}-foot-{kind}",
                type=sensor_type,
                objtype=mujoco.mjtObj.mjOBJ_SITE,
                objname=site_name,
            )


def _colliding_geom(model: mujoco.MjModel, body: int) -> int:
    geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body and model.geom_contype[g]]
    if len(geoms) != 1:
        raise ValueError(f"body {model.body(body).name!r} has {len(geoms)} colliding geoms, expected exactly one")
    return geoms[0]


@dataclasses.dataclass(frozen=True)
class CassieIndices:
    """Name-based index maps into ``qpos``, ``qvel`` and ``sensordata`` of the compiled model."""

    motor_qpos: np.ndarray
    motor_qvel: np.ndarray
    measured_qpos: np.ndarray
    measured_qvel: np.ndarray
    joint_range_rad: np.ndarray
    """(10, 2) range [rad] of each motor's joint, in ``MOTOR_NAMES`` order."""
    target_range_rad: np.ndarray
    """(10, 2) range [rad] PD targets are clipped to (the actuators' ``ctrlrange``): the joint
    range widened by ``CassieModelConfig.pd_target_margin_rad``."""
    torque_limit_nm: np.ndarray
    sensor: dict[str, slice]
    pelvis_body: int
    foot_bodies: np.ndarray
    foot_geoms: np.ndarray
    """The colliding geom (the sole capsule) of each foot body, L then R."""
    terrain_geom: int
    terrain_hfield: int

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> "CassieIndices":
        """Resolve every index by name; fails loudly if the model lacks one."""
        actuator_joints = [model.actuator(name).trnid[0] for name in MOTOR_NAMES]
        sensor = {}
        for i in range(model.nsensor):
            adr, dim = int(model.sensor_adr[i]), int(model.sensor_dim[i])
            sensor[model.sensor(i).name] = slice(adr, adr + dim)
        return cls(
            motor_qpos=np.array([model.jnt_qposadr[j] for j in actuator_joints]),
            motor_qvel=np.array([model.jnt_dofadr[j] for j in actuator_joints]),
            measured_qpos=np.array([model.joint(n).qposadr[0] for n in MEASURED_JOINT_NAMES]),
            measured_qvel=np.array([model.joint(n).dofadr[0] for n in MEASURED_JOINT_NAMES]),
            joint_range_rad=np.array([model.jnt_range[j] for j in actuator_joints]),
            target_range_rad=np.array([model.actuator(n).ctrlrange for n in MOTOR_NAMES]),
            torque_limit_nm=np.array([model.actuator(n).forcerange[1] for n in MOTOR_NAMES]),
            sensor=sensor,
            pelvis_body=model.body("cassie-pelvis").id,
            foot_bodies=np.array([model.body(f"{s}-foot").id for s in SIDES]),
            foot_geoms=np.array([_colliding_geom(model, model.body(f"{s}-foot").id) for s in SIDES]),
            terrain_geom=model.geom(TERRAIN_NAME).id,
            terrain_hfield=model.hfield(TERRAIN_NAME).id,
        )


class CassieModel:
    """A compiled Cassie model, its index maps and its nominal (un-randomised) parameters."""

    def __init__(self, config: CassieModelConfig | None = None, *, visual: bool = False):
        self.config = config or CassieModelConfig()
        self.spec = build_cassie_spec(self.config, visual=visual)
        self.model = self.spec.compile()
        self.indices = CassieIndices.from_model(self.model)
        # the compiler normalises user elevation data to [0, 1]: write the flat level after it
        self.model.hfield_data[:] = self.config.height_field.data_from_heights(0.0)
        self.home_qpos = self.model.key("home").qpos.copy()
        """Standing pose [m, quaternion, rad] with the feet on flat ground at z = 0."""

    @cached_property
    def home_foot_offsets_m(self) -> np.ndarray:
        """Each foot sole's position minus the pelvis's at the home pose, in the pelvis frame (2, 3) [m],
        left then right: where the feet stand under the hips."""
        return self.foot_offsets_m(self.home_qpos)

    def foot_offsets_m(self, qpos: np.ndarray) -> np.ndarray:
        """Each foot sole's position minus the pelvis's in the pose ``qpos`` [m, quaternion, rad],
        in the pelvis frame (2, 3) [m], left then right (MuJoCo's forward kinematics)."""
        data = mujoco.MjData(self.model)
        data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, data)
        pelvis = self.indices.pelvis_body
        soles = np.stack([data.site(name).xpos for name in FOOT_SITE_NAMES])
        return (soles - data.xpos[pelvis]) @ data.xmat[pelvis].reshape(3, 3)

    @cached_property
    def nominal(self) -> dict[str, np.ndarray]:
        """Copies of the model fields that domain randomisation scales."""
        m = self.model
        return {
            "body_mass": m.body_mass.copy(),
            "body_inertia": m.body_inertia.copy(),
            "dof_damping": m.dof_damping.copy(),
            "geom_friction": m.geom_friction.copy(),
        }

    def copy_model(self) -> mujoco.MjModel:
        """An independent copy of the compiled model (own terrain data and parameters)."""
        return copy.copy(self.model)


def pd_torque(
    target_rad: np.ndarray,
    q_rad: np.ndarray,
    qdot_rad_s: np.ndarray,
    kp: np.ndarray,
    kd: np.ndarray,
    limit_nm: np.ndarray,
) -> np.ndarray:
    """Reference PD law: ``clip(kp·(q* − q) − kd·q̇, ±limit)`` [N·m] (for tests and docs)."""
    return np.clip(kp * (target_rad - q_rad) - kd * qdot_rad_s, -limit_nm, limit_nm)


def per_motor(per_leg: tuple[float, ...]) -> np.ndarray:
    """Repeat a per-leg tuple for both legs, in ``MOTOR_NAMES`` order."""
    return np.array(list(per_leg) * len(SIDES), dtype=float)

