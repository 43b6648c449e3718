"""Recording a policy's gait reference, against an independent per-step recording."""

import json
from pathlib import Path

import numpy as np
import pytest

from perceptive_biped.evaluation.episodes import run_episodes, walk_check_env
from perceptive_biped.evaluation.gait_reference import record_gait_reference
from perceptive_biped.evaluation.policies import load_eval_policy

SHIPPED = Path(__file__).resolve().parents[2] / "checkpoints" / "flat_teacher"


def test_the_reference_is_the_mean_motor_position_of_the_standing_episodes_at_each_clock_step():
    reference, summary = record_gait_reference(SHIPPED, direction="forward", speed_m_s=1.0, episodes=3, seed=4, settle_steps=100)

    # the same seeded episodes, every step's motor positions kept, averaged by a plain loop
    policy = load_eval_policy(SHIPPED)
    env = walk_check_env(policy, 3, 4)
    kept: list[tuple[int, np.ndarray]] = []
    step = [0]

    def keep(env, standing):
        for env_id in standing:
            kept.append((step[0], env.state.motor_pos[env_id].numpy().copy()))
        step[0] += 1

    run_episodes(policy, env, command_profile=np.tile((1.0, 0.0, 0.0), (env.max_episode_length, 1)), on_step=keep)
    period = env.config.gait_period_steps
    for phase in range(period):
        rows = [q for t, q in kept if t >= 100 and t % period == phase]
        assert summary["samples_per_clock_step"][phase] == len(rows)
        np.testing.assert_allclose(reference.motor_pos_rad[phase], np.mean(rows, axis=0), atol=1e-6)
    assert summary["success_rate"] == 1.0  # the shipped flat teacher walks: all 3 × 200 steps count
    assert sum(summary["samples_per_clock_step"]) == 3 * 200
    assert reference.command == (1.0, 0.0, 0.0) and reference.stance_steps == 17


def test_bad_recording_requests_are_rejected():
    with pytest.raises(ValueError, match="direction 'turn_left'"):
        record_gait_reference(SHIPPED, direction="turn_left")
    with pytest.raises(ValueError, match="speed"):
        record_gait_reference(SHIPPED, speed_m_s=0.0)
    with pytest.raises(ValueError, match="leaves nothing"):
        record_gait_reference(SHIPPED, episodes=1, settle_steps=300)
    with pytest.raises(ValueError, match="every episode fell"):
        record_gait_reference("random", episodes=2, settle_steps=250)


def test_record_gait_cli_writes_the_time_reversed_reference(tmp_path, capsys):
    from perceptive_biped.cli import RecordGaitArgs, run_record_gait
    from perceptive_biped.env.reference import load_reference

    out = tmp_path / "back.json"
    run_record_gait(RecordGaitArgs(policy=SHIPPED, out=out, speed=1.0, episodes=1, settle_steps=244, time_reversed=True))
    printed = json.loads(capsys.readouterr().out)
    reference = load_reference(str(out))
    assert printed["command"] == [-1.0, -0.0, -0.0] == list(reference.command)
    assert reference.source.startswith("time-reversed") and printed["period_steps"] == 28

    mirrored = tmp_path / "back_mirrored.json"
    run_record_gait(RecordGaitArgs(policy=SHIPPED, out=mirrored, speed=1.0, episodes=1, settle_steps=244, time_reversed=True, mirrored=True))
    printed = json.loads(capsys.readouterr().out)
    assert printed["command"] == [-1.0, 0.0, 0.0]
    np.testing.assert_allclose(load_reference(str(mirrored)).motor_pos_rad, reference.mirrored().motor_pos_rad, atol=1e-6)
