"""Cassie robot model: Menagerie's agility_cassie with in-engine PD, a height-field floor and foot sensors."""

from perceptive_biped.robot.cassie import (
    ACTION_SCALE_RAD,
    MEASURED_JOINT_NAMES,
    MOTOR_NAMES,
    NEUTRAL_TARGETS_RAD,
    CassieIndices,
    CassieModel,
    CassieModelConfig,
    HeightFieldConfig,
    build_cassie_spec,
    pd_torque,
    per_motor,
)

__all__ = [
    "ACTION_SCALE_RAD",
    "CassieIndices",
    "CassieModel",
    "CassieModelConfig",
    "HeightFieldConfig",
    "MEASURED_JOINT_NAMES",
    "MOTOR_NAMES",
    "NEUTRAL_TARGETS_RAD",
    "build_cassie_spec",
    "pd_torque",
    "per_motor",
]
