"""rsl_rl adapter: :class:`CassieEnv` as an ``rsl_rl.env.VecEnv``.

Observation groups are the env's TensorDict groups (2-D, heights flattened to 636); the runner
routes them with ``obs_groups`` (e.g. ``{"actor": ["proprioception", "heights"], "critic":
["proprioception", "heights", "privileged"]}``). ``extras["time_outs"]`` marks bootstrappable
ends and ``extras["log"]`` carries per-term episode rewards for TensorBoard.
"""

from __future__ import annotations

import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from perceptive_biped.env.cassie_env import CassieEnv
from perceptive_biped.env.config import EnvConfig


class RslRlCassieEnv(VecEnv):
    """The batched Cassie env behind rsl_rl's narrow environment contract."""

    def __init__(self, config: EnvConfig | CassieEnv):
        self.env = config if isinstance(config, CassieEnv) else CassieEnv(config)
        self.cfg = self.env.config
        self.num_envs = self.env.num_envs
        self.num_actions = self.env.num_actions
        self.max_episode_length = self.env.max_episode_length
        self.device = self.env.device

    @property
    def episode_length_buf(self) -> torch.Tensor:
        """Steps taken in each env's current episode (N,)."""
        return self.env.episode_length_buf

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        # rsl_rl may randomise episode phases at start; keep the env's buffer authoritative
        self.env.episode_length_buf[:] = value

    def get_observations(self) -> TensorDict:
        """Current observation groups."""
        return self.env.get_observations()

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        """One policy step; dones are returned as long (rsl_rl's convention)."""
        obs, rewards, dones, extras = self.env.step(actions)
        return obs, rewards, dones.long(), extras

    def reset(self) -> TensorDict:
        """Reset every env."""
        return self.env.reset()
