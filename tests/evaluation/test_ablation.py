"""Height ablation: the ablated samples, the wrapper that feeds them, and the benchmark script."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from perceptive_biped.env.cassie_env import RANDOMIZATION_FACTOR_NAMES
from perceptive_biped.evaluation.ablation import FLAT_HEIGHT_M, HeightAblatedPolicy, ablate_heights, as_table, heading_change_summary, height_ablation
from perceptive_biped.evaluation.policies import EvalPolicy, load_eval_policy
from perceptive_biped.sensing import HEIGHT_POINTS_PER_FOOT

ROOT = Path(__file__).resolve().parents[2]


def test_median_keeps_each_feet_ground_height_and_flat_is_standing_height():
    left = torch.linspace(-1.2, -0.8, HEIGHT_POINTS_PER_FOOT)
    right = torch.full((HEIGHT_POINTS_PER_FOOT,), -0.9)
    right[:10] = 0.5  # an edge under a few samples does not move the median
    heights = torch.cat([left, right])[None]
    median = ablate_heights(heights, "median").reshape(2, -1)
    torch.testing.assert_close(median[0], torch.full_like(left, float(left.median())))
    torch.testing.assert_close(median[1], torch.full_like(right, -0.9))
    assert torch.all(ablate_heights(heights, "flat") == FLAT_HEIGHT_M) and FLAT_HEIGHT_M == -1.0
    assert ablate_heights(heights, "real") is heights
    with pytest.raises(ValueError, match="unknown height ablation 'mean'"):
        ablate_heights(heights, "mean")


class Recorder(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.seen = []

    def forward(self, obs):
        self.seen.append(obs["heights"].clone())
        return torch.zeros(obs.batch_size[0], 10)

    def reset(self, dones=None):
        pass


def test_the_wrapped_policy_sees_ablated_heights_and_the_env_observation_is_untouched():
    recorder = Recorder()
    policy = HeightAblatedPolicy(EvalPolicy("t", "teacher", ("proprioception", "heights"), recorder), "flat")
    heights = torch.randn(3, 2 * HEIGHT_POINTS_PER_FOOT)
    obs = TensorDict({"proprioception": torch.zeros(3, 44), "heights": heights.clone()}, batch_size=[3])
    assert policy.act(obs).shape == (3, 10) and policy.name == "t:flat"
    assert torch.all(recorder.seen[0] == FLAT_HEIGHT_M)
    torch.testing.assert_close(obs["heights"], heights)
    with pytest.raises(ValueError, match="sees no heights; only the 'real' mode"):
        HeightAblatedPolicy(EvalPolicy("b", "baseline", ("proprioception",), recorder), "flat")
    with pytest.raises(ValueError, match="unknown height ablation"):
        HeightAblatedPolicy(policy, "zero")


def test_real_mode_passes_the_observation_through_and_applies_to_a_blind_policy():
    seen = []

    class Blind(torch.nn.Module):
        def forward(self, obs):
            seen.append(obs)
            return torch.ones(obs.batch_size[0], 10)

        def reset(self, dones=None):
            pass

    policy = HeightAblatedPolicy(EvalPolicy("b", "baseline", ("proprioception",), Blind()), "real")
    obs = TensorDict({"proprioception": torch.zeros(2, 44)}, batch_size=[2])
    assert torch.all(policy.act(obs) == 1.0) and seen[0] is obs and policy.height_group is None


def test_sim_rate_reaches_the_simulated_timestep(tiny_teacher):
    from perceptive_biped.evaluation import experiments

    policy = load_eval_policy(tiny_teacher())
    for sim_hz in (1000.0, 2000.0):
        env = experiments._env_for(policy, 2, 0, sim=experiments.SimChoice(threads=1, sim_hz=sim_hz))
        assert env.cassie.model.opt.timestep == pytest.approx(1.0 / sim_hz)
        assert env.policy_dt_s == pytest.approx(0.025)  # the 40 Hz policy rate does not move with the physics rate
    result = height_ablation(policy, (("step", 0.1),), ("real",), episodes=2, sim_hz=1000.0)
    assert result["sim_hz"] == 1000.0 and result["results"][0]["ablation"] == "real"


def test_ablation_runs_every_mode_on_every_condition(tiny_teacher):
    policy = load_eval_policy(tiny_teacher())
    result = height_ablation(policy, (("step", 0.1),), ("real", "median"), episodes=2)
    assert [(r["ablation"], r["obstacle"], r["size_m"]) for r in result["results"]] == [("real", "step", 0.1), ("median", "step", 0.1)]
    assert all(0.0 <= r["pass_rate"] <= 1.0 and r["episodes"] == 2 for r in result["results"])
    for row in result["results"]:  # every randomised factor splits the two episodes into two groups of one
        assert set(row["pass_by_factor"]) == set(RANDOMIZATION_FACTOR_NAMES)
        for groups in row["pass_by_factor"].values():
            assert [g["episodes"] for g in groups] == [1, 1] and groups[0]["high"] <= groups[1]["low"]
            assert np.mean([g["pass_rate"] for g in groups]) == pytest.approx(row["pass_rate"])
    assert "step 0.10 m" in as_table(result)
    with pytest.raises(ValueError, match="unknown obstacle 'gap'"):
        height_ablation(policy, (("gap", 0.3),), episodes=2)


def test_pelvis_mass_scale_pins_the_pelvis_factor_of_every_episode(tiny_teacher):
    policy = load_eval_policy(tiny_teacher())
    result = height_ablation(policy, (("step", 0.1),), ("real",), episodes=2, pelvis_mass_scale=(0.6, 0.6))
    assert result["pelvis_mass_scale"] == [0.6, 0.6]
    pinned = result["results"][0]["pass_by_factor"]
    assert "pelvis_mass_factor" not in pinned  # a factor that does not vary is not split
    free = height_ablation(policy, (("step", 0.1),), ("real",), episodes=2)["results"][0]["pass_by_factor"]
    assert free["pelvis_mass_factor"][0]["low"] != free["pelvis_mass_factor"][1]["high"]
    # the other factors are the same draws as without the intervention
    bounds = lambda groups: [(g["low"], g["high"]) for g in groups]  # noqa: E731
    assert bounds(pinned["friction_factor"]) == bounds(free["friction_factor"])
    with pytest.raises(ValueError, match="pelvis_mass_scale"):
        height_ablation(policy, (("step", 0.1),), ("real",), episodes=2, pelvis_mass_scale=(1.0, 0.5))


def test_height_ablation_benchmark_prints_json(tiny_teacher):
    result = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "height_ablation.py"), "--policy", str(tiny_teacher()), "--episodes", "2",
         "--condition", "trench:0.1", "--mode", "flat"],
        capture_output=True, text=True, check=True,
    )
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert report["episodes"] == 2 and [r["ablation"] for r in report["results"]] == ["flat"]
    assert "trench 0.10 m" in result.stderr


def _check(policy, rates):
    """A height_ablation.py output with (obstacle, size_m, pass, success) rows, plus a median row to skip."""
    rows = [{"ablation": "real", "obstacle": o, "size_m": s, "pass_rate": p, "success_rate": q} for o, s, p, q in rates]
    rows.append({"ablation": "median", "obstacle": "step", "size_m": 0.3, "pass_rate": 1.0, "success_rate": 1.0})
    return {"policy": policy, "results": rows}


def test_collate_checks_sums_real_pass_rates_and_refuses_mismatched_conditions(tmp_path):
    import csv

    paths = []
    for name, rates in (("iter_a", [("stair_descent", 0.16, 0.72, 0.87), ("step", 0.3, 0.63, 0.65)]),
                        ("iter_b", [("stair_descent", 0.16, 0.94, 0.97), ("step", 0.3, 0.44, 0.57)])):
        paths.append(tmp_path / f"{name}.json")
        paths[-1].write_text(json.dumps(_check(name, rates)))
    out = tmp_path / "checks.csv"
    script = str(ROOT / "benchmarks" / "collate_checks.py")
    result = subprocess.run([sys.executable, script, *map(str, paths), "--out", str(out)], capture_output=True, text=True, check=True)
    with open(out, newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert list(rows[0]) == ["checkpoint", "stair_descent_16cm_pass", "stair_descent_16cm_success", "step_30cm_pass", "step_30cm_success", "pass_sum"]
    assert [r["checkpoint"] for r in rows] == ["iter_a", "iter_b"]
    assert float(rows[0]["pass_sum"]) == pytest.approx(0.72 + 0.63) and float(rows[1]["pass_sum"]) == pytest.approx(0.94 + 0.44)
    assert "highest pass_sum: iter_b (1.38)" in result.stderr
    (tmp_path / "odd.json").write_text(json.dumps(_check("odd", [("trench", 0.4, 0.9, 0.9)])))
    bad = subprocess.run([sys.executable, script, str(paths[0]), str(tmp_path / "odd.json")], capture_output=True, text=True)
    assert bad.returncode != 0 and "'odd' has columns" in bad.stderr


def test_heading_change_summary_is_in_degrees_and_signed_left():
    summary = heading_change_summary(np.radians([10.0, -30.0, 90.0]))
    assert summary["median_abs_heading_change_deg"] == pytest.approx(30.0)
    assert summary["mean_heading_change_deg"] == pytest.approx(70.0 / 3)
