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


def assert_fits_the_default_gait_clock(reference: GaitReference) -> None:
    """A shipped reference must have the default config's gait period and stance steps."""
    config = EnvConfig()
    assert (reference.period_steps, reference.stance_steps) == (config.gait_period_steps, round(config.stance_ratio * config.gait_period_steps))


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
    assert_fits_the_default_gait_clock(reference)
    assert reference.command[0] == pytest.approx(-0.5) and reference.direction == pytest.approx((-1.0, 0.0))


def test_mirroring_swaps_the_legs_half_a_period_apart_and_negates_hip_roll_and_yaw():
    # row φ, motor j holds 100 j + φ, so every entry says which row and motor it came from
    coded = np.arange(PERIOD, dtype=float)[:, None] + 100.0 * np.arange(len(MOTOR_NAMES))[None, :]
    original = GaitReference(coded, (0.4, -0.3, 0.2), STANCE, "test")
    mirrored = original.mirrored()
    half = PERIOD // 2
    for phase in range(PERIOD):
        for joint, sign in enumerate((-1, -1, 1, 1, 1)):
            assert mirrored.motor_pos_rad[phase, joint] == sign * (100 * (5 + joint) + (phase + half) % PERIOD)
            assert mirrored.motor_pos_rad[phase, 5 + joint] == sign * (100 * joint + (phase - half) % PERIOD)
    assert mirrored.command == (0.4, 0.3, -0.2) and mirrored.source.startswith("mirrored")
    np.testing.assert_array_equal(mirrored.mirrored().motor_pos_rad, coded)
    # an odd period as well: the legs' half-period shifts differ by one step, and twice is still the identity
    odd = GaitReference(coded[:27], (1.0, 0.0, 0.0), STANCE, "test")
    np.testing.assert_array_equal(odd.mirrored().mirrored().motor_pos_rad, coded[:27])


def feet_with_motors_at(cassie, motor_pos) -> np.ndarray:
    """MuJoCo's sole positions (left, right) relative to the pelvis, in its frame [m], for the home
    pose with the motor joints at ``motor_pos`` [rad]."""
    qpos = cassie.home_qpos.copy()
    qpos[cassie.indices.motor_qpos] = motor_pos
    return cassie.foot_offsets_m(qpos)


def test_a_mirrored_gait_puts_mujocos_feet_where_the_mirror_image_of_the_original_puts_them():
    from perceptive_biped.robot import CassieModel

    cassie = CassieModel()
    original = load_reference("right_0.5")
    mirrored = original.mirrored()
    half = original.period_steps // 2
    wrong_signs = []
    for phase in range(original.period_steps):
        feet = feet_with_motors_at(cassie, original.motor_pos_rad[(phase + half) % original.period_steps])
        mirrored_feet = feet_with_motors_at(cassie, mirrored.motor_pos_rad[phase])
        # the mirrored left sole is the original right sole reflected through the sagittal plane (y → −y)
        np.testing.assert_allclose(mirrored_feet[0], feet[1] * [1, -1, 1], atol=1e-9)
        # and with every sign +1 (no negated roll and yaw) it would not be
        unsigned = np.concatenate([original.motor_pos_rad[(phase + half) % original.period_steps, 5:], mirrored.motor_pos_rad[phase, 5:]])
        wrong = feet_with_motors_at(cassie, unsigned)
        wrong_signs.append(np.abs(wrong[0] - feet[1] * [1, -1, 1]).max())
    assert np.median(wrong_signs) > 0.02  # the gait's hip roll and yaw are large enough for the signs to matter


def test_the_shipped_lateral_references_are_mirror_images_on_the_default_clock():
    right, left = load_reference("right_0.5"), load_reference("left_mirrored_0.5")
    for reference in (right, left):
        assert_fits_the_default_gait_clock(reference)
    assert right.direction == pytest.approx((0.0, -1.0)) and left.direction == pytest.approx((0.0, 1.0))
    np.testing.assert_allclose(left.motor_pos_rad, right.mirrored().motor_pos_rad, atol=1e-6)


@pytest.mark.parametrize("name", shipped_references())
def test_every_shipped_reference_fits_the_default_gait_clock_and_names_its_source(name):
    reference = load_reference(name)
    assert_fits_the_default_gait_clock(reference)
    assert np.isfinite(reference.motor_pos_rad).all() and reference.source
    # a reference is paid by direction: the name's direction word must be the command's
    expected = {"backward": (-1.0, 0.0), "right": (0.0, -1.0), "left": (0.0, 1.0), "forward": (1.0, 0.0)}[name.split("_")[0]]
    assert reference.direction == pytest.approx(expected)


def test_the_faster_left_reference_is_a_mirrored_right_sidestep_from_the_lateral_mix_state():
    left = load_reference("left_mirrored_0.46")
    assert left.source.startswith("mirrored: resume/flat_teacher_mix_lateral/")
    # mirroring back gives a right sidestep under the right command
    right = left.mirrored()
    assert right.direction == pytest.approx((0.0, -1.0))
    assert not np.allclose(right.motor_pos_rad, load_reference("right_0.5").motor_pos_rad, atol=1e-3)
