"""The three-mode exteroceptive noise model (Miki et al. 2022, as the reference parametrises it).

For foot f and sample point i, every step:

    x_i = pattern_x_i + foot_x + ε_point,x + ε_foot,x + E_f,x     (y alike, own draws)
    z_i = h(x_i, y_i) + ε_point,z + ε_foot,z + E_f,z + [outlier] ε_outlier

ε_point are per point and step, ε_foot one per foot and step, E_f per foot and episode, and each
point independently becomes an outlier with probability p. The mode (nominal / offset / noisy,
probabilities 0.6 / 0.3 / 0.1) and the episode offsets E are drawn at reset and again at one
uniformly random step of each episode. All entries are standard deviations in metres
(belief_and_noise.md §2.3, the reference's column). Output heights are relative to the pelvis
height, never to the noise-free terrain under the pelvis (the reference's privileged leak).

``scale`` is a Miki-style noise curriculum factor multiplying every σ and outlier probability.
"""

from __future__ import annotations

import dataclasses
import math

import torch

from perceptive_biped.sensing.heights import FootHeightSampler

NOISE_MODES = ("nominal", "offset", "noisy")
NOISE_PARAMETERS = ("point_xy", "point_z", "foot_xy", "foot_z", "outlier_std", "outlier_prob", "episode_xy", "episode_z")
NOISE_TABLE = {
    #            point_xy point_z foot_xy foot_z outlier σ outlier p episode_xy episode_z
    "nominal": (0.004, 0.005, 0.0, 0.01, 0.04, 0.03, 0.05, 0.1),
    "offset": (0.004, 0.005, 0.0, 0.1, 0.1, 0.1, 0.2, 0.1),
    "noisy": (0.004, 0.1, 0.0, 0.1, 0.3, 0.3, 0.3, 0.1),
}
"""Per-mode parameters [m, except the outlier probability], reference_code_facts.md §3."""


@dataclasses.dataclass(frozen=True)
class HeightNoiseConfig:
    """How ``noisy_heights`` are made.

    Attributes:
        enabled: False returns the clean samples exactly.
        mode_probabilities: nominal / offset / noisy draw probabilities.
        forced_mode: always use this mode (evaluation uses "nominal"); None draws.
        scale: noise curriculum factor on every σ and outlier probability, in [0, 1].
        redraw_during_episode: redraw mode and episode offsets once at a random step.
    """

    enabled: bool = True
    mode_probabilities: tuple[float, float, float] = (0.6, 0.3, 0.1)
    forced_mode: str | None = None
    scale: float = 1.0
    redraw_during_episode: bool = True

    def __post_init__(self) -> None:
        probabilities = self.mode_probabilities
        if len(probabilities) != 3 or any(not (0 <= p <= 1) for p in probabilities) or abs(sum(probabilities) - 1) > 1e-6:
            raise ValueError(f"HeightNoiseConfig.mode_probabilities must be 3 probabilities summing to 1, got {probabilities!r}")
        if self.forced_mode is not None and self.forced_mode not in NOISE_MODES:
            raise ValueError(f"HeightNoiseConfig.forced_mode must be one of {NOISE_MODES} or None, got {self.forced_mode!r}")
        if not (math.isfinite(self.scale) and 0.0 <= self.scale <= 1.0):
            raise ValueError(f"HeightNoiseConfig.scale must lie in [0, 1], got {self.scale!r}")


class HeightNoise:
    """Per-env noise state (mode, episode offsets, redraw step) and the noisy sampler."""

    def __init__(self, config: HeightNoiseConfig, num_envs: int, episode_length: int, seed: int, device: torch.device | str):
        self.config = config
        self.device = torch.device(device)
        self.episode_length = episode_length
        self.generator = torch.Generator(device=self.device).manual_seed(int(seed))
        self.table = torch.tensor([NOISE_TABLE[m] for m in NOISE_MODES], dtype=torch.float32, device=self.device)
        self.mode = torch.zeros(num_envs, dtype=torch.long, device=self.device)
        self.episode_offset = torch.zeros(num_envs, 2, 3, device=self.device)
        self.change_step = torch.full((num_envs,), -1, dtype=torch.long, device=self.device)
        self._probabilities = torch.tensor(config.mode_probabilities, dtype=torch.float32, device=self.device)

    def _normal(self, *shape: int) -> torch.Tensor:
        return torch.randn(*shape, generator=self.generator, device=self.device)

    def _draw(self, env_ids: torch.Tensor) -> None:
        count = len(env_ids)
        if self.config.forced_mode is not None:
            mode = torch.full((count,), NOISE_MODES.index(self.config.forced_mode), dtype=torch.long, device=self.device)
        else:
            mode = torch.multinomial(self._probabilities, count, replacement=True, generator=self.generator)
        self.mode[env_ids] = mode
        params = self.parameters(env_ids)
        sigma = torch.stack([params[:, 6], params[:, 6], params[:, 7]], dim=-1)[:, None, :]
        self.episode_offset[env_ids] = self._normal(count, 2, 3) * sigma

    def reset(self, env_ids: torch.Tensor) -> None:
        """New mode, episode offsets and redraw step for ``env_ids``."""
        env_ids = env_ids.to(self.device)
        self._draw(env_ids)
        step = torch.randint(1, self.episode_length, (len(env_ids),), generator=self.generator, device=self.device)
        self.change_step[env_ids] = step if self.config.redraw_during_episode else -1

    def advance(self, episode_step: torch.Tensor) -> None:
        """Redraw mode and offsets of envs whose episode reached their redraw step."""
        due = torch.nonzero(episode_step == self.change_step).flatten()
        if len(due):
            self._draw(due)

    def parameters(self, env_ids: torch.Tensor | None = None) -> torch.Tensor:
        """Each env's noise parameters (E, 8) in ``NOISE_PARAMETERS`` order, scaled by ``scale``."""
        mode = self.mode if env_ids is None else self.mode[env_ids]
        return self.table[mode] * self.config.scale

    def sample(self, sampler: FootHeightSampler, foot_xy: torch.Tensor, yaw: torch.Tensor, pelvis_z: torch.Tensor) -> torch.Tensor:
        """Noisy terrain height minus pelvis height [m], (N, 2, 318); clean when disabled."""
        if not self.config.enabled:
            return sampler.sample(foot_xy, yaw, pelvis_z)
        n, points = foot_xy.shape[0], sampler.pattern.shape[0]
        p = self.parameters()[:, :, None, None]  # (N, 8, 1, 1) broadcast over feet and points
        foot_shift = self._normal(n, 2, 2) * p[:, 2, :, :1] + self.episode_offset[..., :2]
        xy = sampler.points_world(foot_xy + foot_shift, yaw)
        xy = xy + self._normal(n, 2, points, 2) * p[:, 0, :, :, None]
        z = sampler.terrain.height_at(xy.reshape(n, -1, 2)).reshape(n, 2, points)
        z = z + self._normal(n, 2, points) * p[:, 1]
        z = z + self._normal(n, 2, 1) * p[:, 3] + self.episode_offset[..., 2:3]
        outlier = torch.rand(n, 2, points, generator=self.generator, device=self.device) < p[:, 5]
        z = z + outlier * self._normal(n, 2, points) * p[:, 4]
        return z - pelvis_z[:, None, None]
