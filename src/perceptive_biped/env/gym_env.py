"""Gymnasium adapter: one Cassie as ``PerceptiveCassie-v0``.

``gymnasium.make("PerceptiveCassie-v0")`` works after ``import perceptive_biped`` (or use
``"perceptive_biped:PerceptiveCassie-v0"``). Observations are a Dict with ``proprioception``
(44,), ``heights`` (2, 318), ``noisy_heights`` (2, 318) and ``privileged`` (26,); the action
is the 10 normalised PD-target offsets (target = action × scale + neutral, clipped to the joint
ranges). Episodes end with ``terminated`` on a fall and ``truncated`` at the 300-step limit.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from perceptive_biped.env.cassie_env import GROUP_DIMS, NUM_ACTIONS, PRIVILEGED_DIM, PROPRIOCEPTION_DIM, CassieEnv
from perceptive_biped.env.config import OBSERVATION_GROUPS, EnvConfig
from perceptive_biped.sensing import HEIGHT_POINTS_PER_FOOT

ENV_ID = "PerceptiveCassie-v0"
ACTION_BOUND = 5.0
"""Actions beyond ±5 only push targets further past the joint ranges, where they are clipped."""


class PerceptiveCassieEnv(gym.Env):
    """A single-env gymnasium view of :class:`CassieEnv` (``render_mode="rgb_array"`` supported)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 40}

    def __init__(self, config: EnvConfig | None = None, render_mode: str | None = None, **overrides: Any):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        base = config or EnvConfig(num_threads=1)
        config = dataclasses.replace(base, num_envs=1, observation_groups=OBSERVATION_GROUPS, **overrides)
        self.env = CassieEnv(config, auto_reset=False)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": int(round(config.model.policy_hz))}
        self._renderer = None
        box = lambda shape: gym.spaces.Box(-np.inf, np.inf, shape=shape, dtype=np.float32)  # noqa: E731
        self.observation_space = gym.spaces.Dict(
            {
                "proprioception": box((PROPRIOCEPTION_DIM,)),
                "heights": box((2, HEIGHT_POINTS_PER_FOOT)),
                "noisy_heights": box((2, HEIGHT_POINTS_PER_FOOT)),
                "privileged": box((PRIVILEGED_DIM,)),
                "friction": box((GROUP_DIMS["friction"],)),
            }
        )
        self.action_space = gym.spaces.Box(-ACTION_BOUND, ACTION_BOUND, shape=(NUM_ACTIONS,), dtype=np.float32)

    def _convert(self, observations) -> dict[str, np.ndarray]:
        out = {}
        for key, space in self.observation_space.spaces.items():
            out[key] = observations[key][0].cpu().numpy().astype(np.float32).reshape(space.shape)
        return out

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start a new episode; ``seed`` re-seeds the env's random draws."""
        super().reset(seed=seed)
        if seed is not None:
            self.env.seed(seed)
        observations = self.env.reset_envs(np.array([0]))
        return self._convert(observations), {}

    def step(self, action):
        """Apply one action (10,); returns obs, reward, terminated, truncated, info."""
        action = np.asarray(action, dtype=np.float32)
        if action.shape != (NUM_ACTIONS,):
            raise ValueError(f"action must have shape ({NUM_ACTIONS},), got {action.shape}")
        observations, reward, _, extras = self.env.step(torch.from_numpy(action)[None])
        info = {key: value for key, value in extras["log"].items()}
        return (
            self._convert(observations),
            float(reward[0]),
            bool(extras["terminated"][0]),
            bool(extras["time_outs"][0]),
            info,
        )

    def render(self):
        """An RGB frame (H, W, 3) when ``render_mode="rgb_array"``, else None."""
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            from perceptive_biped.env.render import EnvRenderer

            self._renderer = EnvRenderer(self.env, 0, width=480, height=360)
        return self._renderer.render()

    def close(self):
        """Release the renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def register_envs() -> None:
    """Register ``PerceptiveCassie-v0`` with gymnasium (idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="perceptive_biped.env.gym_env:PerceptiveCassieEnv", max_episode_steps=None)
