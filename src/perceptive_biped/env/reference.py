"""Gait references: a gait's mean motor positions at each step of the gait clock.

The ``reference_motion`` reward term (weight 0 by default) pays a policy for matching such a
reference while it is commanded along the reference's own direction. A reference is recorded
from a walking policy (``perceptive-biped record-gait``) and may be played backward in time
(:meth:`GaitReference.time_reversed`): a forward gait reversed is, kinematically, a backward one.
Each foot then touches down behind the hip and its stance carries it forward under the pelvis,
which is the step our policies have not found by themselves
(docs/measurements/command_mix/, sessions 21–26 and 53). A gait may also be mirrored left to
right (:meth:`GaitReference.mirrored`): a sidestep to the right becomes one to the left.

References are small JSON files. Those shipped with the package live in ``data/gait_references``
and are named without their suffix.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from perceptive_biped.robot.cassie import MOTOR_NAMES

REFERENCE_DIR = Path(__file__).resolve().parent.parent / "data" / "gait_references"
"""Where the package's own gait references live (``<name>.json``)."""
FORMAT_VERSION = 1
MIRROR_SIGNS_PER_LEG = np.array([-1.0, -1.0, 1.0, 1.0, 1.0])
"""Sign of each leg motor (hip roll, hip yaw, hip pitch, knee, foot) under the robot's left-right
mirror: the hip roll and yaw joints of the two legs turn about axes mirrored through the sagittal
plane, so a mirrored pose negates them; pitch, knee and foot axes are normal to that plane."""


@dataclasses.dataclass(frozen=True)
class GaitReference:
    """Mean motor positions per gait-clock step, and the command they were walked under.

    Attributes:
        motor_pos_rad: (period, 10) motor positions [rad], ``MOTOR_NAMES`` order, one row per policy
            step of the clock: row φ is the mean over the recorded steps at phase φ = t mod period
            (phase 0 starts the left foot's stance).
        command: the heading-frame command (v_x [m/s], v_y [m/s], ω_z [rad/s]) the gait follows.
        stance_steps: steps of each foot's stance per period (the env's round(stance_ratio · period)).
        source: where the reference came from (policy, command, episodes), for the record.
    """

    motor_pos_rad: np.ndarray
    command: tuple[float, float, float]
    stance_steps: int
    source: str = ""

    def __post_init__(self) -> None:
        positions = np.asarray(self.motor_pos_rad, dtype=np.float64)
        if positions.ndim != 2 or positions.shape[1] != len(MOTOR_NAMES) or positions.shape[0] < 2:
            raise ValueError(f"GaitReference.motor_pos_rad must have shape (period ≥ 2, {len(MOTOR_NAMES)}), got {positions.shape}")
        if not np.isfinite(positions).all():
            raise ValueError("GaitReference.motor_pos_rad must be finite")
        command = tuple(float(c) for c in self.command)
        if len(command) != 3 or not all(math.isfinite(c) for c in command) or math.hypot(command[0], command[1]) == 0.0:
            raise ValueError(f"GaitReference.command must be 3 finite numbers with a non-zero (v_x, v_y), got {self.command!r}")
        if not 0 < int(self.stance_steps) < positions.shape[0]:
            raise ValueError(f"GaitReference.stance_steps must lie in (0, {positions.shape[0]}), got {self.stance_steps!r}")
        object.__setattr__(self, "motor_pos_rad", positions)
        object.__setattr__(self, "command", command)
        object.__setattr__(self, "stance_steps", int(self.stance_steps))

    @property
    def period_steps(self) -> int:
        """Gait-clock period [policy steps]."""
        return int(self.motor_pos_rad.shape[0])

    @property
    def direction(self) -> tuple[float, float]:
        """Unit heading-frame direction of the command's (v_x, v_y)."""
        norm = math.hypot(self.command[0], self.command[1])
        return self.command[0] / norm, self.command[1] / norm

    def time_reversed(self) -> GaitReference:
        """The same gait played backward in time, on the same clock, under the negated command.

        Row φ becomes row (stance_steps − 1 − φ) mod period. That map sends each foot's stance
        window onto itself (the left foot's [0, stance_steps), the right foot's half a period
        later) run backward, so the clock still times the same foot in stance.
        """
        period = self.period_steps
        rows = (self.stance_steps - 1 - np.arange(period)) % period
        return GaitReference(
            motor_pos_rad=self.motor_pos_rad[rows],
            command=tuple(-c for c in self.command),
            stance_steps=self.stance_steps,
            source=f"time-reversed: {self.source}",
        )

    def mirrored(self) -> GaitReference:
        """The same gait mirrored through the sagittal plane, on the same clock, under the mirrored
        command (v_x, −v_y, −ω_z).

        Each leg takes the other leg's motor positions, hip roll and yaw negated
        (``MIRROR_SIGNS_PER_LEG``), half a period shifted: the right foot's stance starts
        ``period // 2`` steps after the left's, so the new left leg at phase φ does what the old
        right leg did at φ + period // 2, and the new right leg what the old left did at
        φ − period // 2. Mirroring twice gives the gait back.
        """
        period, half, leg = self.period_steps, self.period_steps // 2, len(MIRROR_SIGNS_PER_LEG)
        phases = np.arange(period)
        left, right = self.motor_pos_rad[:, :leg], self.motor_pos_rad[:, leg:]
        positions = np.concatenate(
            [MIRROR_SIGNS_PER_LEG * right[(phases + half) % period], MIRROR_SIGNS_PER_LEG * left[(phases - half) % period]], axis=1
        )
        v_x, v_y, yaw_rate = self.command
        return GaitReference(
            motor_pos_rad=positions,
            command=(v_x, -v_y, -yaw_rate),
            stance_steps=self.stance_steps,
            source=f"mirrored: {self.source}",
        )

    def to_json(self) -> dict:
        """The reference as a JSON-ready mapping (what :meth:`save` writes)."""
        return {
            "format_version": FORMAT_VERSION,
            "motor_names": list(MOTOR_NAMES),
            "command": list(self.command),
            "stance_steps": self.stance_steps,
            "source": self.source,
            "motor_pos_rad": self.motor_pos_rad.round(6).tolist(),
        }

    def save(self, path: Path) -> None:
        """Write the reference to ``path`` as JSON (atomically: temp file and rename)."""
        from perceptive_biped.training.checkpoint import write_json_atomic

        Path(path).parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(Path(path), self.to_json())

    @classmethod
    def from_json(cls, data: dict) -> GaitReference:
        """Rebuild a reference from :meth:`to_json` output, checking its format and motor order."""
        if not isinstance(data, dict) or data.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"not a gait reference of format {FORMAT_VERSION}: format_version {data.get('format_version') if isinstance(data, dict) else None!r}")
        if data.get("motor_names") != list(MOTOR_NAMES):
            raise ValueError(f"gait reference motor_names {data.get('motor_names')!r} differ from {list(MOTOR_NAMES)}")
        return cls(
            motor_pos_rad=np.asarray(data["motor_pos_rad"], dtype=np.float64),
            command=tuple(data["command"]),
            stance_steps=data["stance_steps"],
            source=str(data.get("source", "")),
        )


def shipped_references() -> list[str]:
    """Names of the gait references that ship with the package."""
    return sorted(p.stem for p in REFERENCE_DIR.glob("*.json"))


def resolve_reference(spec: str) -> Path:
    """The file of a gait reference named ``spec`` (a shipped name, or a path to a JSON file)."""
    shipped = REFERENCE_DIR / f"{spec}.json"
    if "/" not in spec and not spec.endswith(".json") and shipped.is_file():
        return shipped
    path = Path(spec).expanduser()
    if not path.is_file():
        raise ValueError(f"gait reference {spec!r} is neither a shipped reference {shipped_references()} nor an existing file")
    return path


def load_reference(spec: str) -> GaitReference:
    """Load a gait reference by shipped name or path (:func:`resolve_reference`)."""
    path = resolve_reference(spec)
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise ValueError(f"cannot read gait reference {str(path)!r}: {error}") from error
    try:
        return GaitReference.from_json(data)
    except (KeyError, TypeError, ValueError) as error:
        raise ValueError(f"gait reference {str(path)!r} is invalid: {error}") from error
