"""Gait references: validation, time reversal on the gait clock, files."""

import json

import numpy as np
import pytest

from perceptive_biped.env import gait
from perceptive_biped.env.config import EnvConfig
from perceptive_biped.env.reference import GaitReference, load_reference, resolve_reference, shipped_references
from perceptive_biped.robot import MOTOR_NAMES

PERIOD, STANCE = 28, 17


def phase_coded(period: int = PERIOD, stance: int = STANCE) -> GaitReference:
    """A reference whose row φ holds φ in every motor, so rows can be traced through a reversal."""
    return GaitReference(np.repeat(np.arange(period, dtype=float)[:, None], len(MOTOR_NAMES), axis=1), (0.5, 0.0, 0.1), stance, "test")


def test_time_reversal_plays_the_rows_backward_and_keeps_each_feet_stance_on_the_clock():
    forward = phase_coded()
    backward = forward.time_reversed()
    rows = backward.motor_pos_rad[:, 0].astype(int)
    # consecutive steps walk the forward rows backward, one step at a time
    np.testing.assert_array_equal((rows[1:] - rows[:-1]) % PERIOD, np.full(PERIOD - 1, PERIOD - 1))
    # the env's force clock says which steps are stance (≈0) for each foot: a stance step of the
    # reversed gait must come from a stance step of the forward one, for both feet
    clock = gait.foot_force_clock(PERIOD, STANCE / PERIOD)
    for foot in range(2):
        stance_steps = np.flatnonzero(clock[foot] > -0.5)
        assert len(stance_steps) == STANCE
        assert set(rows[stance_steps]) == set(stance_steps)
    assert backward.command == (-0.5, -0.0, -0.1)
    assert backward.direction == pytest.approx((-1.0, 0.0))
    np.testing.assert_array_equal(backward.time_reversed().motor_pos_rad, forward.motor_pos_rad)
    assert backward.source.startswith("time-reversed")


@pytest.mark.parametrize(
    "positions, command, stance, message",
    [
        (np.zeros((28, 9)), (1.0, 0.0, 0.0), 17, "shape"),
        (np.zeros((1, 10)), (1.0, 0.0, 0.0), 0, "shape"),
        (np.full((28, 10), np.nan), (1.0, 0.0, 0.0), 17, "finite"),
        (np.zeros((28, 10)), (0.0, 0.0, 1.0), 17, "non-zero"),
        (np.zeros((28, 10)), (1.0, 0.0), 17, "3 finite numbers"),
        (np.zeros((28, 10)), (1.0, 0.0, 0.0), 28, "stance_steps"),
    ],
)
def test_invalid_references_are_rejected(positions, command, stance, message):
    with pytest.raises(ValueError, match=message):
        GaitReference(positions, command, stance)


def test_a_saved_reference_loads_back_and_bad_files_are_named(tmp_path):
    reference = phase_coded().time_reversed()
    path = tmp_path / "gaits" / "back.json"
    reference.save(path)
    loaded = load_reference(str(path))
    np.testing.assert_allclose(loaded.motor_pos_rad, reference.motor_pos_rad)
    assert (loaded.command, loaded.stance_steps, loaded.source) == (reference.command, reference.stance_steps, reference.source)
    assert [p.name for p in path.parent.iterdir()] == ["back.json"]  # no temp file left behind

    broken = tmp_path / "broken.json"
    broken.write_text(path.read_text()[:100])
    with pytest.raises(ValueError, match="cannot read gait reference .*broken.json"):
        load_reference(str(broken))
    data = json.loads(path.read_text())
    renamed = tmp_path / "renamed.json"
    renamed.write_text(json.dumps(data | {"motor_names": list(reversed(MOTOR_NAMES))}))
    with pytest.raises(ValueError, match="motor_names"):
        load_reference(str(renamed))
    with pytest.raises(ValueError, match="neither a shipped reference"):
        resolve_reference(str(tmp_path / "missing.json"))


def test_the_shipped_backward_reference_fits_the_default_gait_clock():
    assert "backward_reversed_0.5" in shipped_references()
    reference = load_reference("backward_reversed_0.5")
    config = EnvConfig()
    assert reference.period_steps == config.gait_period_steps
    assert reference.stance_steps == round(config.stance_ratio * config.gait_period_steps)
    assert reference.command[0] == pytest.approx(-0.5) and reference.direction == pytest.approx((-1.0, 0.0))
