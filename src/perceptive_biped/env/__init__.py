"""The batched Cassie locomotion environment and its rsl_rl and gymnasium adapters."""

from perceptive_biped.env.cassie_env import (
    GROUP_DIMS,
    HEIGHTS_DIM,
    NUM_ACTIONS,
    PRIVILEGED_DIM,
    PRIVILEGED_LAYOUT,
    PROPRIOCEPTION_DIM,
    PROPRIOCEPTION_LAYOUT,
    CassieEnv,
)
from perceptive_biped.env.config import (
    OBSERVATION_GROUPS,
    CommandConfig,
    DomainRandomizationConfig,
    EnvConfig,
    RewardConfig,
)

__all__ = [
    "GROUP_DIMS",
    "HEIGHTS_DIM",
    "NUM_ACTIONS",
    "OBSERVATION_GROUPS",
    "PRIVILEGED_DIM",
    "PRIVILEGED_LAYOUT",
    "PROPRIOCEPTION_DIM",
    "PROPRIOCEPTION_LAYOUT",
    "CassieEnv",
    "CommandConfig",
    "DomainRandomizationConfig",
    "EnvConfig",
    "RewardConfig",
]
