import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from perceptive_biped.env.config import DomainRandomizationConfig
from perceptive_biped.evaluation.contact_friction import foot_contact_forces, friction_demand
from perceptive_biped.evaluation.experiments import SimChoice, _env_for
from perceptive_biped.evaluation.policies import load_eval_policy

ROOT = Path(__file__).resolve().parents[2]


def walked_env(steps: int, randomization: DomainRandomizationConfig | None = None, episodes: int = 3):
    """An evaluation env after ``steps`` policy steps of the zero policy (neutral targets: the
    robot sinks, slides and falls, so its contacts sit at several points of the cone)."""
    policy = load_eval_policy("zero")
    env = _env_for(policy, episodes, 0, sim=SimChoice(randomize=randomization is not None, randomization=randomization))
    obs = env.reset()
    policy.reset(episodes)
    for _ in range(steps):
        obs, *_ = env.step(policy.act(obs))
    return env


def test_the_contact_forces_sum_to_mujocos_own_foot_sensor():
    env = walked_env(12)
    indices = env.cassie.indices
    touched = 0
    for env_id in range(env.num_envs):
        contacts = foot_contact_forces(env, env_id)
        data = env.physics.get_data(env_id)
        for side, name in enumerate(("left", "right")):
            # MuJoCo's contact sensor (netforce reduce, world frame) reports the force on the terrain
            sensor = data.sensordata[indices.sensor[f"{name}-foot-contact"]]
            mine = contacts["world_force_n"][contacts["foot"] == side].sum(axis=0)
            np.testing.assert_allclose(mine, -sensor[1:4], rtol=1e-6, atol=1e-6)
            touched += int(sensor[0] > 0)
        # normal and friction parts are the world force's components in each contact's frame
        np.testing.assert_allclose(np.hypot(contacts["normal_n"], contacts["tangential_n"]), np.linalg.norm(contacts["world_force_n"], axis=1), rtol=1e-9)
        assert (contacts["normal_n"] >= 0).all()
    assert touched >= env.num_envs  # the check compared real contacts, not empty sums


def test_no_contact_asks_for_more_than_the_models_friction_cone_and_sliding_ones_sit_on_it():
    # every geom's friction × 0.2 in every env: MuJoCo's cone caps |F_t| at 0.2 F_n, and by the
    # 20th step the sinking robot's feet slide, so their contacts reach that cap
    slippery = DomainRandomizationConfig(damping_scale=(1.0, 1.0), mass_scale=(1.0, 1.0), friction_scale=(0.2, 0.2))
    for steps in (4, 12, 20):
        env = walked_env(steps, slippery, episodes=2)
        indices = env.cassie.indices
        largest = 0.0
        for env_id in range(env.num_envs):
            model = env.physics.models[env_id]
            contacts = foot_contact_forces(env, env_id)
            for side, geom in enumerate(indices.foot_geoms):
                mu = max(model.geom_friction[geom, 0], model.geom_friction[indices.terrain_geom, 0])
                assert mu == pytest.approx(0.2)
                loaded = (contacts["foot"] == side) & (contacts["normal_n"] > 1.0)
                ratio = contacts["tangential_n"][loaded] / contacts["normal_n"][loaded]
                assert (ratio <= mu * (1 + 1e-6)).all()
                largest = max(largest, float(ratio.max(initial=0.0)))
        if steps == 20:
            assert largest == pytest.approx(0.2, rel=1e-3)


def test_friction_demand_repeats_with_the_seed_and_counts_shares_consistently():
    policy = load_eval_policy("zero")
    first = friction_demand(policy, "flat", 1.0, episodes=2, seed=1)
    again = friction_demand(policy, "flat", 1.0, episodes=2, seed=1)
    assert {k: v for k, v in again.items() if k != "wall_s"} == {k: v for k, v in first.items() if k != "wall_s"}
    assert first["stance_samples"] > 0 and first["dynamics"] == "nominal"
    shares = [first["share_above"][mu] for mu in ("0.5", "0.6", "0.7", "0.8", "0.9")]
    assert shares == sorted(shares, reverse=True)  # more friction, fewer contacts asking for more
    assert 0.0 <= first["force_weighted_mean_ratio"] <= 1.0 + 1e-6  # nominal μ = 1 caps every ratio
    assert first["ratio_percentiles"]["50"] <= first["ratio_percentiles"]["90"] <= first["ratio_percentiles"]["99"] <= 1.0 + 1e-6
    # the reward's estimate: each foot's net force about the flat field's normal, the same normal as
    # MuJoCo's contacts there, so |ΣF_t| / ΣF_n ≤ max over the contacts of |F_t| / F_n ≤ μ = 1
    estimate = first["reward_estimate"]
    assert estimate["loaded_foot_samples"] > 0 and estimate["friction_demand_free"] == 0.35
    assert estimate["ratio_percentiles"]["50"] <= estimate["ratio_percentiles"]["99"] <= 1.0 + 1e-6
    assert 0.0 <= estimate["charge_per_step"] <= 2 * (1.0 - 0.35)
    with pytest.raises(ValueError, match="unknown terrain 'ice'"):
        friction_demand(policy, "ice", 1.0)
    with pytest.raises(ValueError, match=r"difficulty must lie in \[0, 1\], got 1.5"):
        friction_demand(policy, "hills", 1.5)
    with pytest.raises(ValueError, match="min_normal_n must be a positive force"):
        friction_demand(policy, "hills", 1.0, min_normal_n=0.0)
    with pytest.raises(ValueError, match="unknown dynamics 'icy'"):
        friction_demand(policy, "hills", 1.0, episodes=1, dynamics="icy")


def test_the_benchmark_script_prints_one_json_list():
    done = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "friction_demand.py"), "--policy", "zero", "--terrain", "flat", "hills", "--episodes", "1"],
        capture_output=True, text=True, check=True,
    )
    results = json.loads(done.stdout)
    assert [result["terrain"] for result in results] == ["flat", "hills"]
    assert "share of stance contacts" in done.stderr and "hills" in done.stderr and "charge/step" in done.stderr
    assert results[1]["reward_estimate"]["charge_per_step"] >= 0.0
