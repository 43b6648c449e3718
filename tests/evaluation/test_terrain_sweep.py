"""Terrain sweep: the fall classification against hand-made traces, and the sweep's rows."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from perceptive_biped.evaluation.policies import load_eval_policy
from perceptive_biped.evaluation.terrain_sweep import as_table, failure_modes, success_by_factor, terrain_sweep

ROOT = Path(__file__).resolve().parents[2]


def hand_trace():
    """Four episodes over five steps: one survives, one tips over at step 1 (roll 0.8 rad), one
    pitches at step 3 (−0.6 rad), one ends level at step 2 over ground 0.25 m above its lower foot."""
    alive = np.ones((5, 4), dtype=bool)
    alive[2:, 1] = False
    alive[4:, 2] = False
    alive[3:, 3] = False
    roll, pitch = np.zeros((5, 4)), np.zeros((5, 4))
    roll[1, 1] = 0.8
    pitch[3, 2] = -0.6
    roll[2, 3], pitch[2, 3] = 0.3, 0.2  # level enough
    height = np.full((5, 4), 0.8)
    above_feet = np.full((5, 4), 0.8)
    height[2, 3], above_feet[2, 3] = 0.39, 0.64
    height[2, 0], above_feet[2, 0] = 0.1, 0.9  # the survivor's values are never read
    return {"alive": alive, "pelvis_roll_rad": roll, "pelvis_pitch_rad": pitch, "pelvis_height_m": height, "pelvis_above_feet_m": above_feet}


def test_falls_are_split_by_the_attitude_at_the_last_standing_step():
    modes = failure_modes(hand_trace())
    assert modes["fell"] == 3 and modes["tipped"] == 2 and modes["upright"] == 1
    assert modes["fall_steps"] == [1, 3, 2]
    assert modes["rise_under_pelvis_m"] == pytest.approx(0.25)
    # the level episode ended by a time-out (off the field), not a fall
    timed_out = failure_modes(hand_trace(), fell=np.array([False, True, True, False]))
    assert timed_out["fell"] == timed_out["tipped"] == 2 and timed_out["rise_under_pelvis_m"] is None
    with pytest.raises(ValueError, match=r"fell must have one entry per episode \(4\), got shape \(3,\)"):
        failure_modes(hand_trace(), fell=np.array([True, False, True]))
    strict = failure_modes(hand_trace(), tilt_rad=0.25)  # the level fall's 0.3 rad roll now tips
    assert strict["tipped"] == 3 and strict["rise_under_pelvis_m"] is None
    with pytest.raises(ValueError, match="tilt_rad must be a positive angle"):
        failure_modes(hand_trace(), tilt_rad=0.0)


def test_a_trace_without_falls_has_no_fall_modes():
    trace = hand_trace()
    trace["alive"] = np.ones((5, 4), dtype=bool)
    assert failure_modes(trace) == {"fell": 0, "tipped": 0, "upright": 0, "fall_steps": [], "rise_under_pelvis_m": None}


def test_the_sweep_counts_every_fall_and_repeats_with_the_seed():
    policy = load_eval_policy("zero")
    result = terrain_sweep(policy, "squares", (0.5, 1.0), episodes=2, seed=3)
    assert [row["difficulty"] for row in result["rows"]] == [0.5, 1.0]
    for row in result["rows"]:
        assert row["fell"] == row["tipped"] + row["upright"] == round(2 * (1 - row["success_rate"]))
    assert terrain_sweep(policy, "squares", (0.5, 1.0), episodes=2, seed=3)["rows"] == result["rows"]
    assert result["dynamics"] == "randomized"
    nominal = terrain_sweep(policy, "squares", (0.5,), episodes=2, seed=3, dynamics="nominal")
    assert nominal["dynamics"] == "nominal" and nominal["rows"][0]["mean_speed"] != result["rows"][0]["mean_speed"]
    reference = terrain_sweep(policy, "squares", (0.5,), episodes=2, seed=3, dynamics="reference")
    assert reference["dynamics"] == "reference" and reference["friction_draw"] == "per_geom"
    assert reference["rows"][0]["mean_speed"] != result["rows"][0]["mean_speed"]
    # zero actions hold the neutral targets, inside every range
    assert result["pd_target_margin_rad"] == 0.0 and set(result["rows"][0]["clipped_target_fraction"].values()) == {0.0}
    # header, then per difficulty one line, one for the knee targets and one per randomised factor (four); nominal has none
    assert "squares" in as_table(result) and len(as_table(result).splitlines()) == 2 + 2 * (2 + 4)
    assert "friction_factor: " in as_table(result) and len(as_table(nominal).splitlines()) == 4
    assert "knee targets clipped: left 0 %, right 0 %" in as_table(nominal)
    with pytest.raises(ValueError, match="unknown terrain 'ice'"):
        terrain_sweep(policy, "ice", (1.0,), episodes=2)
    with pytest.raises(ValueError, match=r"difficulties must be a non-empty list in \(0, 1\], got \(0.0,\)"):
        terrain_sweep(policy, "squares", (0.0,), episodes=2)
    with pytest.raises(ValueError, match="episodes must be >= 2"):
        terrain_sweep(policy, "squares", (1.0,), episodes=1)
    with pytest.raises(ValueError, match=r"unknown dynamics 'icy'; allowed: \('randomized', 'nominal', 'reference'\)"):
        terrain_sweep(policy, "squares", (1.0,), episodes=2, dynamics="icy")


def test_the_benchmark_script_prints_one_json_object():
    done = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "terrain_sweep.py"), "--policy", "zero", "--difficulty", "1.0", "--episodes", "2", "--dynamics", "nominal"],
        capture_output=True, text=True, check=True,
    )
    result = json.loads(done.stdout)
    assert result["terrain"] == "squares" and len(result["rows"]) == 1 and result["dynamics"] == "nominal"
    assert "tipped" in done.stderr and "nominal dynamics" in done.stderr
    wide = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "terrain_sweep.py"), "--policy", "zero", "--difficulty", "1.0", "--episodes", "2", "--pd-target-margin-rad", "0.5"],
        capture_output=True, text=True, check=True,
    )
    assert json.loads(wide.stdout)["pd_target_margin_rad"] == 0.5
    bad = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "terrain_sweep.py"), "--policy", "zero", "--pd-target-margin-rad", "nan"], capture_output=True, text=True
    )
    assert bad.returncode == 2 and "--pd-target-margin-rad must be a finite angle >= 0 [rad], got nan" in bad.stderr


def test_one_factor_alone_is_drawn_and_the_others_stay_nominal():
    import dataclasses

    from perceptive_biped.env.config import DomainRandomizationConfig
    from perceptive_biped.evaluation.experiments import SimChoice, _env_for

    only_friction = dataclasses.replace(DomainRandomizationConfig(), damping_scale=(1.0, 1.0), mass_scale=(1.0, 1.0))
    env = _env_for(load_eval_policy("zero"), 4, 0, sim=SimChoice(randomization=only_friction))
    env.reset()
    nominal = env.cassie.nominal
    friction = []
    for model in env.physics.models:  # MuJoCo's own per-env models
        np.testing.assert_array_equal(model.body_mass, nominal["body_mass"])
        np.testing.assert_array_equal(model.dof_damping, nominal["dof_damping"])
        ratio = model.geom_friction / nominal["geom_friction"]
        assert np.allclose(ratio, ratio[0, 0]) and 0.5 <= ratio[0, 0] <= 1.1
        friction.append(ratio[0, 0])
    assert len(set(friction)) == 4  # one draw per env
    sweep = terrain_sweep(load_eval_policy("zero"), "squares", (1.0,), episodes=2, only="friction")
    assert sweep["dynamics"] == "friction only"
    assert set(sweep["rows"][0]["success_by_factor"]) == {"friction_factor"}  # the only factor drawn
    with pytest.raises(ValueError, match=r"only must be one of \('damping', 'mass', 'friction'\).*got 'ice'"):
        terrain_sweep(load_eval_policy("zero"), "squares", (1.0,), episodes=2, only="ice")
    with pytest.raises(ValueError, match="with randomised dynamics, got 'mass' \\(dynamics='nominal'\\)"):
        terrain_sweep(load_eval_policy("zero"), "squares", (1.0,), episodes=2, dynamics="nominal", only="mass")
    # one factor alone under the reference code's draws keeps its per-geom friction
    reference_friction = terrain_sweep(load_eval_policy("zero"), "squares", (1.0,), episodes=2, dynamics="reference", only="friction")
    assert reference_friction["dynamics"] == "friction only, reference" and reference_friction["friction_draw"] == "per_geom"


def test_success_by_factor_splits_the_episodes_into_equal_count_groups_of_each_varied_factor():
    success = np.array([False, True, True, False, True, True])
    friction = np.array([0.5, 1.0, 0.9, 0.6, 0.7, 1.1])
    factors = np.ones((6, 4))
    factors[:, 0] = friction
    factors[:, 2] = [1.2, 1.2, 1.2, 1.2, 1.2, 1.3]  # pelvis mass varies; mean mass and damping do not
    groups = success_by_factor(success, factors)
    assert set(groups) == {"friction_factor", "pelvis_mass_factor"}
    # sorted by friction: (0.5 F, 0.6 F), (0.7 T, 0.9 T), (1.0 T, 1.1 T)
    assert [(g["low"], g["high"], g["episodes"], g["success_rate"]) for g in groups["friction_factor"]] == [
        (0.5, 0.6, 2, 0.0), (0.7, 0.9, 2, 1.0), (1.0, 1.1, 2, 1.0)
    ]
    assert sum(g["episodes"] for g in groups["pelvis_mass_factor"]) == 6
    passed = success_by_factor(success, factors, rate_key="pass_rate")  # any per-episode outcome, under its own name
    assert [g["pass_rate"] for g in passed["friction_factor"]] == [0.0, 1.0, 1.0] and "success_rate" not in passed["friction_factor"][0]
    assert success_by_factor(success, np.ones((6, 4))) == {}
    with pytest.raises(ValueError, match=r"factors must be \(6, 4\), got \(6, 3\)"):
        success_by_factor(success, np.ones((6, 3)))
    with pytest.raises(ValueError, match=r"bins must lie in \[1, 6\].*got 7"):
        success_by_factor(success, factors, bins=7)


def test_pelvis_mass_scale_pins_the_pelvis_and_keeps_the_other_draws():
    script = [sys.executable, str(ROOT / "benchmarks" / "terrain_sweep.py"), "--policy", "zero", "--difficulty", "1.0", "--episodes", "3"]
    pinned = json.loads(subprocess.run([*script, "--pelvis-mass-scale", "0.7", "0.7"], capture_output=True, text=True, check=True).stdout)
    free = json.loads(subprocess.run(script, capture_output=True, text=True, check=True).stdout)
    assert pinned["pelvis_mass_scale"] == [0.7, 0.7] and free["pelvis_mass_scale"] is None
    pinned_groups, free_groups = pinned["rows"][0]["success_by_factor"], free["rows"][0]["success_by_factor"]
    assert "pelvis_mass_factor" not in pinned_groups and "pelvis_mass_factor" in free_groups
    bounds = lambda groups: [(g["low"], g["high"]) for g in groups]  # noqa: E731
    assert bounds(pinned_groups["friction_factor"]) == bounds(free_groups["friction_factor"])
    assert bounds(pinned_groups["damping_factor"]) == bounds(free_groups["damping_factor"])
    with pytest.raises(ValueError, match="pelvis_mass_scale needs randomised dynamics"):
        terrain_sweep(load_eval_policy("zero"), "squares", (1.0,), episodes=2, dynamics="nominal", pelvis_mass_scale=(0.7, 0.7))
    only = terrain_sweep(load_eval_policy("zero"), "squares", (1.0,), episodes=2, only="friction", pelvis_mass_scale=(0.7, 0.7))
    assert set(only["rows"][0]["success_by_factor"]) == {"friction_factor"}


def test_clean_height_noise_gives_a_student_the_exact_samples():
    from types import SimpleNamespace

    import torch

    from perceptive_biped.evaluation import experiments

    student_like = SimpleNamespace(groups=("proprioception", "noisy_heights"), pd_target_margin_rad=0.0)
    observations = {}
    for mode in ("clean", "nominal"):
        env = experiments._env_for(student_like, 2, 3, mode=mode, extra_groups=("heights",), sim=experiments.SimChoice(threads=1))
        obs = env.reset()
        observations[mode] = (obs["noisy_heights"], obs["heights"])
    clean_noisy, clean_exact = observations["clean"]
    assert torch.equal(clean_noisy, clean_exact) and clean_exact.abs().min() > 0.5  # the ground, a pelvis height below
    nominal_noisy, nominal_exact = observations["nominal"]
    assert torch.equal(nominal_exact, clean_exact)  # same seed, same terrain: only the noise differs
    assert (nominal_noisy - nominal_exact).abs().max() > 1e-3
    with pytest.raises(ValueError, match=r"unknown height_noise 'foggy'; allowed: \('nominal', 'offset', 'noisy', 'clean'\)"):
        terrain_sweep(load_eval_policy("zero"), "squares", (1.0,), episodes=2, height_noise="foggy")
