"""The three-mode height noise: statistics against the parameter table, timing, determinism."""

import numpy as np
import pytest
import torch

from perceptive_biped.robot import HeightFieldConfig
from perceptive_biped.sensing.heights import FootHeightSampler
from perceptive_biped.sensing.noise import NOISE_MODES, NOISE_TABLE, HeightNoise, HeightNoiseConfig
from perceptive_biped.terrain import TerrainHeights

N = 256


def setup(config: HeightNoiseConfig, seed: int = 0):
    terrain = TerrainHeights(N, HeightFieldConfig())  # flat: xy noise cannot change heights
    sampler = FootHeightSampler(terrain)
    noise = HeightNoise(config, N, 300, seed, "cpu")
    noise.reset(torch.arange(N))
    foot_xy = torch.tensor([[0.0, 0.13], [0.0, -0.13]]).expand(N, -1, -1)
    return noise, sampler, foot_xy, torch.zeros(N), torch.ones(N)


def test_disabled_or_zero_scale_noise_returns_the_clean_samples_exactly():
    for config in (HeightNoiseConfig(enabled=False), HeightNoiseConfig(scale=0.0)):
        noise, sampler, foot_xy, yaw, pelvis = setup(config)
        assert torch.equal(noise.sample(sampler, foot_xy, yaw, pelvis), sampler.sample(foot_xy, yaw, pelvis))


@pytest.mark.parametrize("mode", NOISE_MODES)
def test_height_noise_statistics_match_the_table(mode):
    point_xy, point_z, foot_xy, foot_z, outlier_std, outlier_p, episode_xy, episode_z = NOISE_TABLE[mode]
    noise, sampler, foot_xy_t, yaw, pelvis = setup(HeightNoiseConfig(forced_mode=mode))
    steps = [noise.sample(sampler, foot_xy_t, yaw, pelvis) + 1.0 for _ in range(20)]  # + pelvis height
    deviation = torch.stack(steps)  # (steps, N, 2, 318), clean terrain is 0
    foot_mean = deviation.mean(-1, keepdim=True)
    within = (deviation - foot_mean).flatten()
    expected_within = np.sqrt(point_z**2 + outlier_p * (outlier_std**2 + 0.0))
    assert within.std().item() == pytest.approx(expected_within, rel=0.1)
    # per-foot level over steps: per-step foot noise around the constant episode offset
    over_steps = foot_mean.squeeze(-1) - noise.episode_offset[None, :, :, 2]
    expected_step = np.sqrt(foot_z**2 + expected_within**2 / 318)
    assert over_steps.std().item() == pytest.approx(expected_step, rel=0.1)
    # episode offsets across envs and feet
    assert noise.episode_offset[..., 2].std().item() == pytest.approx(episode_z, rel=0.15)
    assert noise.episode_offset[..., :2].std().item() == pytest.approx(episode_xy, rel=0.15)


def test_outlier_rate_matches_the_table_in_the_nominal_mode():
    point_z, outlier_std, outlier_p = 0.005, 0.04, 0.03
    noise, sampler, foot_xy, yaw, pelvis = setup(HeightNoiseConfig(forced_mode="nominal"))
    deviation = torch.stack([noise.sample(sampler, foot_xy, yaw, pelvis) + 1.0 for _ in range(20)])
    residual = (deviation - deviation.median(-1, keepdim=True).values).abs()
    threshold = 5 * point_z
    from math import erf, sqrt

    sigma = sqrt(outlier_std**2 + point_z**2)
    expected = outlier_p * (1 - erf(threshold / (sigma * sqrt(2))))
    assert (residual > threshold).float().mean().item() == pytest.approx(expected, rel=0.2)


def test_modes_are_drawn_with_the_configured_probabilities():
    noise, *_ = setup(HeightNoiseConfig())
    counts = np.zeros(3)
    for _ in range(40):
        noise.reset(torch.arange(N))
        counts += np.bincount(noise.mode.numpy(), minlength=3)
    np.testing.assert_allclose(counts / counts.sum(), [0.6, 0.3, 0.1], atol=0.02)


def test_episode_offsets_are_constant_until_the_redraw_step():
    noise, *_ = setup(HeightNoiseConfig())
    first = noise.episode_offset.clone()
    change = noise.change_step.clone()
    assert ((change >= 1) & (change < 300)).all()
    for step in range(1, 300):
        noise.advance(torch.full((N,), step))
        redrawn = change <= step
        assert torch.equal(noise.episode_offset[~redrawn], first[~redrawn])
    assert (noise.episode_offset != first).any(dim=(1, 2)).all()


def test_same_seed_same_noise():
    samples = []
    for _ in range(2):
        noise, sampler, foot_xy, yaw, pelvis = setup(HeightNoiseConfig(), seed=3)
        samples.append(noise.sample(sampler, foot_xy, yaw, pelvis))
    assert torch.equal(samples[0], samples[1])


@pytest.mark.parametrize(
    "kwargs, message",
    [({"mode_probabilities": (0.5, 0.5, 0.5)}, "mode_probabilities"), ({"forced_mode": "foggy"}, "forced_mode"), ({"scale": 2.0}, "scale")],
)
def test_invalid_noise_configs_are_rejected(kwargs, message):
    with pytest.raises(ValueError, match=message):
        HeightNoiseConfig(**kwargs)
