"""Command frequencies and domain-randomisation ranges."""

import numpy as np
import pytest
import torch

from perceptive_biped.env import NUM_ACTIONS, CassieEnv, CommandConfig, DomainRandomizationConfig, EnvConfig
from perceptive_biped.env.commands import sample_commands
from perceptive_biped.env.randomization import effective_friction_factor, sample_parameters


def classify(commands: np.ndarray) -> np.ndarray:
    vx, vy, wz = commands.T
    labels = np.full(len(commands), "random_heading", dtype=object)
    still = (vx == 0) & (vy == 0)
    labels[still & (wz == 0)] = "zero"
    labels[still & (wz != 0)] = "turn_in_place"
    axis = wz == 0
    labels[axis & (vx == 1) & (vy == 0)] = "forward"
    labels[axis & (vx == -1) & (vy == 0)] = "backward"
    labels[axis & (vx == 0) & (vy == 1)] = "left"
    labels[axis & (vx == 0) & (vy == -1)] = "right"
    return labels


def test_command_frequencies_match_the_distribution():
    config = CommandConfig()
    count = 200_000
    labels = classify(sample_commands(np.random.default_rng(0), count, config))
    for name, probability in zip(config.CASES, config.probabilities):
        frequency = np.mean(labels == name)
        sigma = np.sqrt(probability * (1 - probability) / count)
        # the random-heading case lands on an axis with probability 0 (continuous heading)
        assert abs(frequency - probability) < 5 * sigma + 1e-4, name


def test_walking_commands_are_unit_speed_and_yaw_rates_in_the_set():
    commands = sample_commands(np.random.default_rng(1), 20_000, CommandConfig())
    speed = np.linalg.norm(commands[:, :2], axis=1)
    assert set(np.round(speed, 9)) <= {0.0, 1.0}
    assert set(commands[:, 2]) <= {-1.0, 0.0, 1.0}


def test_a_speed_range_draws_uniform_walking_speeds_and_keeps_directions_and_cases():
    config = CommandConfig(min_speed_m_s=0.2, speed_m_s=0.8)
    count = 40_000
    commands = sample_commands(np.random.default_rng(2), count, config)
    speed = np.linalg.norm(commands[:, :2], axis=1)
    walking = speed > 0
    # every case but standing and turning in place walks (1 − 0.15 − 0.05 of the draws)
    assert abs(walking.mean() - 0.80) < 5 * np.sqrt(0.8 * 0.2 / count)
    moving = speed[walking]
    assert moving.min() >= 0.2 and moving.max() <= 0.8
    # uniform on [0.2, 0.8]: mean 0.5, variance 0.6² / 12, and each decile holds a tenth
    assert abs(moving.mean() - 0.5) < 5 * 0.6 / np.sqrt(12 * len(moving))
    assert abs(moving.var() - 0.6**2 / 12) < 0.002
    counts, _ = np.histogram(moving, bins=10, range=(0.2, 0.8))
    assert np.all(np.abs(counts / len(moving) - 0.1) < 0.01)
    # the direction cases are those of unit commands: backward is (−s, 0, 0) with its own speed s
    unit = commands.copy()
    unit[walking, :2] /= speed[walking, None]
    unit[np.abs(unit) < 1e-9] = 0.0
    labels = classify(np.round(unit, 12))
    assert abs(np.mean(labels == "backward") - 0.14) < 5 * np.sqrt(0.14 * 0.86 / count)
    assert set(commands[:, 2]) <= {-1.0, 0.0, 1.0}


def test_a_range_at_the_full_speed_gives_the_paper_commands_and_draws_its_speeds_last():
    rng = np.random.default_rng(3)
    paper = sample_commands(rng, 100, CommandConfig())
    after_paper = rng.random()
    rng = np.random.default_rng(3)
    ranged = sample_commands(rng, 100, CommandConfig(min_speed_m_s=1.0))
    np.testing.assert_allclose(ranged, paper, atol=1e-12)  # cases and headings come from the same draws
    assert rng.random() != after_paper  # the speeds are drawn after them, so the paper's stream is untouched


def test_a_backward_cap_slows_only_the_faster_backward_commands_and_keeps_their_directions():
    rng = np.random.default_rng(4)
    free = sample_commands(rng, 20_000, CommandConfig(min_speed_m_s=0.3))
    after_free = rng.random()
    rng = np.random.default_rng(4)
    capped = sample_commands(rng, 20_000, CommandConfig(min_speed_m_s=0.3, max_backward_speed_m_s=0.5))
    assert rng.random() == after_free  # the cap draws nothing: the random stream is untouched
    fast_backward = free[:, 0] < -0.5
    # the backward case 0.14 × 5/7 (its speeds in [0.3, 1] above 0.5) plus random headings 0.1 × 0.177
    # (P[s cos θ < −0.5] for s ~ U[0.3, 1], θ ~ U[0, 2π)): 0.1177
    assert abs(fast_backward.mean() - 0.1177) < 5 * np.sqrt(0.1177 * 0.8823 / 20_000)
    np.testing.assert_array_equal(capped[~fast_backward], free[~fast_backward])
    np.testing.assert_allclose(capped[fast_backward, 0], -0.5)
    heading_free = np.arctan2(free[fast_backward, 1], free[fast_backward, 0])
    heading_capped = np.arctan2(capped[fast_backward, 1], capped[fast_backward, 0])
    np.testing.assert_allclose(heading_capped, heading_free, atol=1e-12)
    np.testing.assert_array_equal(capped[:, 2], free[:, 2])  # yaw rates untouched
    assert np.any(capped[fast_backward, 1] != 0)  # random headings carry a scaled lateral part


def test_a_difficulty_scaled_backward_cap_interpolates_between_the_easy_and_the_full_difficulty_cap():
    config = CommandConfig(min_speed_m_s=0.3, max_backward_speed_m_s=0.75, backward_speed_at_full_difficulty_m_s=0.3)
    difficulty = np.linspace(0.0, 1.0, 20_000)
    rng = np.random.default_rng(7)
    scaled = sample_commands(rng, 20_000, config, difficulty)
    after_scaled = rng.random()
    rng = np.random.default_rng(7)
    free = sample_commands(rng, 20_000, CommandConfig(min_speed_m_s=0.3))
    assert rng.random() == after_scaled  # the scaled cap draws nothing either
    cap = 0.75 - 0.45 * difficulty  # 0.75 m/s on flat-level ground, 0.3 m/s at full difficulty
    fast_backward = -free[:, 0] > cap
    np.testing.assert_array_equal(scaled[~fast_backward], free[~fast_backward])
    np.testing.assert_allclose(-scaled[fast_backward, 0], cap[fast_backward], atol=1e-12)
    np.testing.assert_allclose(
        np.arctan2(scaled[fast_backward, 1], scaled[fast_backward, 0]), np.arctan2(free[fast_backward, 1], free[fast_backward, 0]), atol=1e-12
    )
    hard, easy = difficulty > 0.9, difficulty < 0.1
    assert (-scaled[hard, 0]).max() <= 0.345 + 1e-12 < (-scaled[easy, 0]).max()
    # at every difficulty 0, the single fixed cap's commands come back exactly
    rng = np.random.default_rng(7)
    at_zero = sample_commands(rng, 500, config, np.zeros(500))
    np.testing.assert_array_equal(at_zero, sample_commands(np.random.default_rng(7), 500, CommandConfig(min_speed_m_s=0.3, max_backward_speed_m_s=0.75)))


def test_a_difficulty_scaled_backward_cap_needs_one_difficulty_in_0_1_per_command():
    config = CommandConfig(backward_speed_at_full_difficulty_m_s=0.4)
    with pytest.raises(ValueError, match="needs each command's terrain difficulty"):
        sample_commands(np.random.default_rng(0), 4, config)
    with pytest.raises(ValueError, match=r"needs 4 terrain difficulties in \[0, 1\], got shape \(3,\)"):
        sample_commands(np.random.default_rng(0), 4, config, np.zeros(3))
    with pytest.raises(ValueError, match=r"got shape \(2,\), from 0.5 to 1.5"):
        sample_commands(np.random.default_rng(0), 2, config, np.array([0.5, 1.5]))
    with pytest.raises(ValueError, match="backward_speed_at_full_difficulty_m_s"):
        CommandConfig(backward_speed_at_full_difficulty_m_s=1.5)


def test_a_lateral_cap_slows_only_the_faster_sideways_commands_and_stacks_with_the_backward_cap():
    config = dict(min_speed_m_s=0.3, max_backward_speed_m_s=0.75)
    rng = np.random.default_rng(6)
    free = sample_commands(rng, 20_000, CommandConfig(**config))
    after_free = rng.random()
    rng = np.random.default_rng(6)
    capped = sample_commands(rng, 20_000, CommandConfig(**config, max_lateral_speed_m_s=0.6))
    assert rng.random() == after_free  # the cap draws nothing: the random stream is untouched
    fast_sideways = np.abs(free[:, 1]) > 0.6
    # left and right 0.07 each × 4/7 (speeds in [0.3, 1] above 0.6) plus random headings 0.1 × P[s |sin θ| > 0.6]
    # for s ~ U[0.3, 1], θ ~ U[0, 2π): P = (1/0.7) ∫_0.6^1 (1 − (2/π) asin(0.6/s)) ds, integrated numerically here
    s = np.linspace(0.6, 1.0, 200_001)
    p_random = np.trapezoid(1 - (2 / np.pi) * np.arcsin(0.6 / s), s) / 0.7
    # the backward cap shortens some random headings first; drawn with it, P stays within 0.002 of the free one
    expected = 2 * 0.07 * 4 / 7 + 0.1 * p_random
    assert abs(fast_sideways.mean() - expected) < 5 * np.sqrt(expected * (1 - expected) / 20_000) + 0.002
    np.testing.assert_array_equal(capped[~fast_sideways], free[~fast_sideways])
    np.testing.assert_allclose(np.abs(capped[fast_sideways, 1]), 0.6)
    heading_free = np.arctan2(free[fast_sideways, 1], free[fast_sideways, 0])
    heading_capped = np.arctan2(capped[fast_sideways, 1], capped[fast_sideways, 0])
    np.testing.assert_allclose(heading_capped, heading_free, atol=1e-12)
    np.testing.assert_array_equal(capped[:, 2], free[:, 2])
    assert capped[:, 0].min() >= -0.75 - 1e-12  # the backward cap still holds after the lateral one
    assert np.abs(capped[:, 1]).max() <= 0.6 + 1e-12


def test_command_kinds_name_the_nearest_axis_of_the_walking_direction():
    import torch

    from perceptive_biped.env.commands import COMMAND_KINDS, command_kind

    degrees = torch.tensor([0.0, 30.0, 44.0, 46.0, 100.0, 134.0, 170.0, -170.0, -100.0, -46.0])
    walking = torch.stack((torch.cos(torch.deg2rad(degrees)), torch.sin(torch.deg2rad(degrees)), torch.zeros(10)), -1)
    standing = torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    kinds = [COMMAND_KINDS[i] for i in command_kind(torch.cat((0.4 * walking, standing))).tolist()]
    assert kinds == ["forward"] * 3 + ["left"] * 3 + ["backward"] * 2 + ["right"] * 2 + ["still", "turn", "turn"]
    # the sampled axis cases get their own kind (yaw rates do not change a walking command's kind)
    commands = sample_commands(np.random.default_rng(5), 2000, CommandConfig())
    labels = classify(commands)
    got = np.array([COMMAND_KINDS[i] for i in command_kind(torch.as_tensor(commands)).tolist()])
    for case, kind in (("zero", "still"), ("turn_in_place", "turn"), ("forward", "forward"), ("backward", "backward"), ("left", "left"), ("right", "right")):
        assert np.all(got[labels == case] == kind), case


def test_command_config_validation():
    with pytest.raises(ValueError, match="sum to 1"):
        CommandConfig(zero=0.5)
    with pytest.raises(ValueError, match="forward"):
        CommandConfig(forward=-0.1, zero=0.71)
    with pytest.raises(ValueError, match=r"min_speed_m_s must lie in \[0.01, 1.0\], got 1.5"):
        CommandConfig(min_speed_m_s=1.5)
    with pytest.raises(ValueError, match="min_speed_m_s"):
        CommandConfig(min_speed_m_s=float("nan"))
    with pytest.raises(ValueError, match=r"max_backward_speed_m_s must lie in \[0.01, 1.0\], got 1.5"):
        CommandConfig(max_backward_speed_m_s=1.5)
    with pytest.raises(ValueError, match="max_backward_speed_m_s"):
        CommandConfig(max_backward_speed_m_s=0.0)
    with pytest.raises(ValueError, match=r"max_lateral_speed_m_s must lie in \[0.01, 1.0\], got 2.0"):
        CommandConfig(max_lateral_speed_m_s=2.0)


def test_randomised_parameters_stay_in_range_with_inertia_scaled_like_mass():
    env = CassieEnv(EnvConfig(num_envs=4, num_threads=1))
    nominal = env.cassie.nominal
    config = DomainRandomizationConfig()
    params = sample_parameters(np.random.default_rng(0), 500, nominal, config)
    assert params.damping_factor.min() >= 0.5 and params.damping_factor.max() <= 3.5
    assert params.mass_factor.min() >= 0.5 and params.mass_factor.max() <= 1.7
    assert params.friction_factor.min() >= 0.5 and params.friction_factor.max() <= 1.1
    massive = nominal["body_mass"] > 0
    ratio_mass = params.fields["body_mass"][:, massive] / nominal["body_mass"][massive]
    ratio_inertia = params.fields["body_inertia"][:, massive] / nominal["body_inertia"][massive]
    np.testing.assert_allclose(ratio_inertia, np.repeat(ratio_mass[:, :, None], 3, axis=2))
    ratio_friction = params.fields["geom_friction"] / nominal["geom_friction"]
    np.testing.assert_allclose(ratio_friction, np.broadcast_to(params.friction_factor[:, None, None], ratio_friction.shape))
    # the envs' own model copies hold the values drawn at their last reset
    masses = env.physics.parameters("body_mass")
    factors = masses[:, massive] / nominal["body_mass"][massive]
    assert factors.min() >= 0.5 and factors.max() <= 1.7
    assert len(np.unique(np.round(masses[:, 1], 9))) == 4


def test_disabled_randomisation_keeps_nominal_parameters():
    env = CassieEnv(EnvConfig(num_envs=2, num_threads=1, randomization=DomainRandomizationConfig(enabled=False)))
    for name in ("body_mass", "dof_damping", "geom_friction"):
        np.testing.assert_array_equal(env.physics.parameters(name), np.stack([env.cassie.nominal[name]] * 2))


@pytest.mark.parametrize("field", ["damping_scale", "mass_scale", "friction_scale"])
def test_randomisation_config_validation(field):
    with pytest.raises(ValueError, match=field):
        DomainRandomizationConfig(**{field: (1.2, 0.8)})


def test_pelvis_mass_scale_moves_the_pelvis_mass_alone():
    """The intervention remaps only the pelvis's draw; every other draw matches the default one."""
    env = CassieEnv(EnvConfig(num_envs=2, num_threads=1))
    nominal, pelvis = env.cassie.nominal, env.cassie.indices.pelvis_body
    default = sample_parameters(np.random.default_rng(7), 200, nominal, DomainRandomizationConfig(), pelvis_body=pelvis)
    pinned = sample_parameters(
        np.random.default_rng(7), 200, nominal, DomainRandomizationConfig(pelvis_mass_scale=(0.6, 0.6)), pelvis_body=pelvis
    )
    np.testing.assert_allclose(pinned.mass_factor[:, pelvis], 0.6)
    np.testing.assert_allclose(pinned.fields["body_mass"][:, pelvis], 0.6 * nominal["body_mass"][pelvis])
    others = np.arange(nominal["body_mass"].shape[0]) != pelvis
    np.testing.assert_array_equal(pinned.mass_factor[:, others], default.mass_factor[:, others])
    np.testing.assert_array_equal(pinned.damping_factor, default.damping_factor)
    np.testing.assert_array_equal(pinned.friction_factor, default.friction_factor)
    # a range keeps each env's place in it: u = (f - 0.5) / 1.2 maps to 1.0 + 0.5 u
    ranged = sample_parameters(
        np.random.default_rng(7), 200, nominal, DomainRandomizationConfig(pelvis_mass_scale=(1.0, 1.5)), pelvis_body=pelvis
    )
    unit = (default.mass_factor[:, pelvis] - 0.5) / 1.2
    np.testing.assert_allclose(ranged.mass_factor[:, pelvis], 1.0 + 0.5 * unit, rtol=1e-12)
    # the default draw is numpy's own uniform draw, so seeded rollouts did not change
    rng = np.random.default_rng(7)
    rng.uniform(0.5, 3.5, size=(200, nominal["dof_damping"].shape[0]))
    np.testing.assert_array_equal(default.mass_factor, rng.uniform(0.5, 1.7, size=(200, nominal["body_mass"].shape[0])))


def test_pelvis_mass_scale_in_the_env_reaches_the_model_and_the_privileged_factors():
    config = EnvConfig(num_envs=3, num_threads=1, randomization=DomainRandomizationConfig(pelvis_mass_scale=(1.5, 1.5)))
    env = CassieEnv(config)
    pelvis = env.cassie.indices.pelvis_body
    np.testing.assert_allclose(env.physics.parameters("body_mass")[:, pelvis], 1.5 * env.cassie.nominal["body_mass"][pelvis])
    np.testing.assert_allclose(env.randomization_factors[:, 2].numpy(), 1.5, rtol=1e-6)


def test_pelvis_mass_scale_rejects_bad_ranges_and_a_missing_pelvis():
    with pytest.raises(ValueError, match="pelvis_mass_scale"):
        DomainRandomizationConfig(pelvis_mass_scale=(1.2, 0.8))
    with pytest.raises(ValueError, match="pelvis_mass_scale"):
        DomainRandomizationConfig(pelvis_mass_scale=(0.0, 1.0))
    nominal = {"dof_damping": np.ones(3), "body_mass": np.ones(4), "body_inertia": np.ones((4, 3)), "geom_friction": np.ones((2, 3))}
    with pytest.raises(ValueError, match="pelvis_body=None"):
        sample_parameters(np.random.default_rng(0), 2, nominal, DomainRandomizationConfig(pelvis_mass_scale=(1.0, 1.0)))


def test_per_geom_friction_draws_every_coefficient_and_reports_the_contact_friction_mujoco_uses():
    """Reference-style friction: each geom's coefficients drawn alone; the privileged factor is the
    mean over both feet of the slide friction in MuJoCo's own foot–terrain contacts."""
    config = EnvConfig(num_envs=3, num_threads=1, randomization=DomainRandomizationConfig(friction_draw="per_geom"))
    env = CassieEnv(config)
    env.reset()
    indices = env.cassie.indices
    terrain, feet = indices.terrain_geom, indices.foot_geoms
    frictions = env.physics.parameters("geom_friction")
    ratio = frictions / env.cassie.nominal["geom_friction"]
    assert ratio.min() >= 0.5 and ratio.max() <= 1.1
    assert len(np.unique(np.round(ratio[0], 9))) > 0.9 * ratio[0].size  # no longer one factor per env
    for _ in range(40):  # let both soles settle on the ground
        env.step(torch.zeros(3, NUM_ACTIONS))
    for i in range(3):
        data = env.physics.get_data(i)
        contact_friction = {}
        for c in data.contact[: data.ncon] if data.ncon else []:
            pair = {int(c.geom1), int(c.geom2)}
            for foot in feet:
                if pair == {terrain, int(foot)}:
                    contact_friction.setdefault(int(foot), set()).add(round(float(c.friction[0]), 12))
        assert set(contact_friction) == set(feet.tolist()), f"env {i}: feet in contact {contact_friction}"
        per_foot = [contact_friction[int(foot)].pop() for foot in feet]
        np.testing.assert_allclose(env.randomization_factors[i, 0].item(), np.mean(per_foot), rtol=1e-6)


def test_per_geom_friction_puts_one_ninth_of_the_contacts_below_0_7():
    """With two independent U(0.5, 1.1) draws per contact pair, P(max < 0.7) = (0.2 / 0.6)² = 1/9
    (one factor per env: 1/3)."""
    env = CassieEnv(EnvConfig(num_envs=1, num_threads=1))
    nominal, indices = env.cassie.nominal, env.cassie.indices
    count = 20000
    drawn = {}
    for draw, expected in (("per_geom", 1 / 9), ("per_env", 1 / 3)):
        params = drawn[draw] = sample_parameters(
            np.random.default_rng(1), count, nominal, DomainRandomizationConfig(friction_draw=draw),
            pelvis_body=indices.pelvis_body, contact_geoms=(indices.terrain_geom, tuple(indices.foot_geoms.tolist())),
        )
        left = effective_friction_factor(params.fields["geom_friction"], nominal["geom_friction"], indices.terrain_geom, (int(indices.foot_geoms[0]),))
        below = np.mean(left < 0.7)
        assert abs(below - expected) < 4 * np.sqrt(expected * (1 - expected) / count), (draw, below)
    # masses and damping are drawn first, so the same seed gives both the same ones
    np.testing.assert_array_equal(drawn["per_geom"].mass_factor, drawn["per_env"].mass_factor)
    np.testing.assert_array_equal(drawn["per_geom"].damping_factor, drawn["per_env"].damping_factor)
    with pytest.raises(ValueError, match="friction_draw must be one of \\('per_env', 'per_geom'\\), got 'per_pair'"):
        DomainRandomizationConfig(friction_draw="per_pair")
    with pytest.raises(ValueError, match="needs contact_geoms"):
        sample_parameters(np.random.default_rng(0), 2, nominal, DomainRandomizationConfig(friction_draw="per_geom"))
