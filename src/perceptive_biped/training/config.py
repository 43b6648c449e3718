"""Typed training configuration, presets, and JSON round trips of nested dataclass configs.

Presets:
* ``paper`` — the paper's PPO (≈ 50 k-step rollouts: 64 envs × 782 steps, lr 1e-4 fixed, 5 epochs,
  8 sequences per minibatch, γ 0.99, λ 0.95, clip 0.2, no entropy bonus, recurrent critic, 2 kHz
  physics) and schedules (gait switch 10 M, terrain ramp 12 M → 40 M, 60 M total).
* ``default`` — tuned for a 2-core machine: 64 envs × 48 steps per iteration, adaptive lr from
  3e-4 (KL target 0.01), entropy 0.002, initial action std 0.5, observation normalisation, an
  asymmetric MLP critic on proprioception + privileged + heights (its update is cheaper, and it
  reached each mean return from 10 to 18 sooner in wall-clock time than the recurrent critic in a
  side-by-side flat-ground run: README.md, docs/measurements/critic_choice.json), 1 kHz physics (twice the physics
  throughput of 2 kHz; evaluation always runs at 2 kHz), and the paper's schedules.
* ``flat`` — ``default`` on flat ground with forward 1 m/s commands and the clock-based gait reward
  throughout: the recipe check that the teacher walks before terrain is introduced.
* ``terrain`` — ``flat``'s commands and gait reward on the full terrain mix with the adaptive
  per-env curriculum (levels rise when an env covers half its commanded distance, fall when it
  falls) instead of the linear ramp: meant to continue a walking flat teacher
  (``--init-from checkpoints/flat_teacher``), so the terrain gets harder as fast as the policy
  copes rather than on a fixed step schedule.

All schedule step counts are environment steps summed over every env and process, and
``ScheduleConfig.scale`` stretches or shrinks them together.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any

from perceptive_biped.env.config import CommandConfig, EnvConfig
from perceptive_biped.robot.cassie import CassieModelConfig
from perceptive_biped.terrain.curriculum import TerrainConfig

POLICY_KINDS = ("teacher", "baseline")
CRITIC_KINDS = ("recurrent", "asymmetric")
ACTOR_PRIVILEGED_GROUPS = ("friction",)
"""Privileged groups a teacher actor may read beside proprioception and heights (``actor_privileged``)."""


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """PPO hyperparameters (rsl_rl's ``PPO``)."""

    num_steps_per_env: int = 48
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    learning_rate: float = 3e-4
    schedule: str = "adaptive"
    desired_kl: float = 0.01
    gamma: float = 0.99
    lam: float = 0.95
    clip_param: float = 0.2
    entropy_coef: float = 0.002
    value_loss_coef: float = 1.0
    max_grad_norm: float = 1.0
    use_clipped_value_loss: bool = True
    init_std: float = 0.5
    mirror_loss_coef: float = 0.0
    """Weight of the left–right mirror loss on the actor (``training.mirror``); 0 = plain PPO."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mirror_loss_coef) and self.mirror_loss_coef >= 0):
            raise ValueError(f"PPOConfig.mirror_loss_coef must be a finite number >= 0, got {self.mirror_loss_coef}")
        for name in ("num_steps_per_env", "num_learning_epochs", "num_mini_batches"):
            if getattr(self, name) < 1:
                raise ValueError(f"PPOConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.schedule not in ("adaptive", "fixed"):
            raise ValueError(f"PPOConfig.schedule must be 'adaptive' or 'fixed', got {self.schedule!r}")
        for name in ("learning_rate", "init_std", "max_grad_norm"):
            if not getattr(self, name) > 0:
                raise ValueError(f"PPOConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("gamma", "lam", "clip_param"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"PPOConfig.{name} must lie in (0, 1], got {getattr(self, name)}")


@dataclasses.dataclass(frozen=True)
class ScheduleConfig:
    """Training schedules in environment steps (all multiplied by ``scale``)."""

    total_steps: float = 60e6
    gait_switch_steps: float = 10e6
    terrain_ramp_start_steps: float = 12e6
    terrain_ramp_end_steps: float = 40e6
    scale: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"ScheduleConfig.scale must be > 0, got {self.scale}")
        if not self.total_steps > 0:
            raise ValueError(f"ScheduleConfig.total_steps must be > 0, got {self.total_steps}")
        if not 0 <= self.terrain_ramp_start_steps < self.terrain_ramp_end_steps:
            raise ValueError("ScheduleConfig: need 0 <= terrain_ramp_start_steps < terrain_ramp_end_steps")

    def steps(self, name: str) -> int:
        """A schedule point after scaling, in env steps."""
        return int(round(getattr(self, name) * self.scale))


EVAL_OBSTACLES = ("step", "trench", "stair_descent")
"""Obstacles the periodic benchmark can run (the evaluation's grid-exact benchmark terrains)."""
RELEASE_CHECK_CONDITIONS = ("stair_descent:0.16", "step:0.3", "trench:0.4", "trench:0.2")
"""The obstacle check that picked the 22.9 M release candidates (docs/measurements/release_candidates/)."""


def parse_eval_condition(text: str) -> tuple[str, float | None]:
    """``"flat"`` → ("flat", None); ``"step:0.3"`` → ("step", 0.3): an obstacle and its size [m]
    (step height, trench width or stair rise). Raises ValueError naming the bad condition."""
    if text == "flat":
        return "flat", None
    name, _, size_text = text.partition(":")
    try:
        size_m = float(size_text)
    except ValueError:
        size_m = math.nan
    if name not in EVAL_OBSTACLES or not size_m > 0:
        raise ValueError(f"benchmark condition {text!r} must be 'flat' or OBSTACLE:SIZE_M with OBSTACLE in {EVAL_OBSTACLES} and SIZE_M > 0, e.g. 'step:0.3'")
    return name, size_m


def eval_condition_key(text: str) -> str:
    """Column name of a benchmark condition in ``evaluations.csv``: ``flat``, ``step_0.30``, ..."""
    name, size_m = parse_eval_condition(text)
    return name if size_m is None else f"{name}_{size_m:.2f}"


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Everything a training run needs; saved as ``config.json`` in the run directory.

    Attributes:
        policy: ``teacher`` (proprioception + heights) or ``baseline`` (proprioception only).
        actor_privileged: privileged groups a teacher actor also reads, from
            ``ACTOR_PRIVILEGED_GROUPS`` (``("friction",)``: the foot–terrain friction factor). The
            student never sees them and must infer them from what it does see; a baseline stays
            blind. ``--fork-from`` a teacher without them widens its actor with zero weights, so
            the fork starts acting exactly as its source.
        actor_privileged_lr_scale: learning-rate multiplier for the first LSTM layer's input
            weights of the ``actor_privileged`` columns (1 = the rest of the actor's rate). Adam
            moves every weight by about the learning rate per step whatever its gradient, so an
            input added at zero weight to a policy trained at a small fixed rate needs thousands of
            iterations to matter; a multiplier lets it learn at its own pace while every other
            weight keeps the line's recipe.
        critic: ``recurrent`` (the paper's 2 × 256 LSTM on the actor's inputs) or ``asymmetric``
            (MLP on proprioception, privileged and heights).
        checkpoint_minutes: wall-clock interval between checkpoints.
        log_every: iterations between TensorBoard/CSV rows.
        eval_every_steps: run a short benchmark (``eval_conditions`` at 2 kHz) every this many env
            steps and keep the best-scoring checkpoint as ``checkpoints/best``; 0 disables it (the
            paper evaluated every 5 M steps from 40 M).
        eval_episodes: episodes per benchmark condition.
        eval_conditions: the benchmark: ``flat`` (success walking on flat ground) and
            ``OBSTACLE:SIZE_M`` conditions (pass rates over a step, trench or stair descent of that
            size [m]); the score is their mean. The default (flat, 20 cm step, 12 cm descent) is
            saturated for a policy trained on terrain; ``RELEASE_CHECK_CONDITIONS`` (16 cm descent,
            30 cm step, 40 and 20 cm trenches) is the release check, so ``checkpoints/best`` is
            picked the way the releases are.
        torch_threads: intra-op threads of the PPO update (0 = torch's default). On a machine
            shared with another training process keep the total at or below the core count:
            oversubscribed OpenMP threads spin and slow updates by up to ~100×.
    """

    preset: str = "default"
    policy: str = "teacher"
    actor_privileged: tuple[str, ...] = ()
    actor_privileged_lr_scale: float = 1.0
    critic: str = "asymmetric"
    env: EnvConfig = dataclasses.field(default_factory=lambda: EnvConfig(model=CassieModelConfig(sim_hz=1000.0)))
    ppo: PPOConfig = dataclasses.field(default_factory=PPOConfig)
    schedule: ScheduleConfig = dataclasses.field(default_factory=ScheduleConfig)
    obs_normalization: bool = True
    critic_hidden_dims: tuple[int, ...] = (512, 256, 128)
    seed: int = 0
    device: str = "cpu"
    checkpoint_minutes: float = 10.0
    log_every: int = 1
    torch_threads: int = 0
    eval_every_steps: float = 0.0
    eval_episodes: int = 16
    eval_conditions: tuple[str, ...] = ("flat", "step:0.2", "stair_descent:0.12")

    def __post_init__(self) -> None:
        if self.policy not in POLICY_KINDS:
            raise ValueError(f"TrainConfig.policy must be one of {POLICY_KINDS}, got {self.policy!r}")
        unknown = [g for g in self.actor_privileged if g not in ACTOR_PRIVILEGED_GROUPS]
        if unknown or len(set(self.actor_privileged)) != len(self.actor_privileged):
            raise ValueError(f"TrainConfig.actor_privileged: {list(self.actor_privileged)} must be distinct groups from {ACTOR_PRIVILEGED_GROUPS}")
        if self.actor_privileged and self.policy != "teacher":
            raise ValueError(f"TrainConfig.actor_privileged={list(self.actor_privileged)} is for a teacher; a {self.policy!r} actor stays blind")
        if not (math.isfinite(self.actor_privileged_lr_scale) and self.actor_privileged_lr_scale > 0):
            raise ValueError(f"TrainConfig.actor_privileged_lr_scale must be a finite number > 0, got {self.actor_privileged_lr_scale}")
        if self.actor_privileged_lr_scale != 1.0 and not self.actor_privileged:
            raise ValueError(
                f"TrainConfig.actor_privileged_lr_scale={self.actor_privileged_lr_scale} scales the actor_privileged inputs' "
                "learning rate, but actor_privileged is empty; give e.g. --config.actor-privileged friction"
            )
        if self.critic not in CRITIC_KINDS:
            raise ValueError(f"TrainConfig.critic must be one of {CRITIC_KINDS}, got {self.critic!r}")
        if not self.checkpoint_minutes > 0:
            raise ValueError(f"TrainConfig.checkpoint_minutes must be > 0, got {self.checkpoint_minutes}")
        if self.eval_every_steps < 0 or self.eval_episodes < 2:
            raise ValueError(f"TrainConfig: eval_every_steps must be >= 0 and eval_episodes >= 2, got {self.eval_every_steps}, {self.eval_episodes}")
        if not self.eval_conditions:
            raise ValueError("TrainConfig.eval_conditions must name at least one condition, e.g. ('flat', 'step:0.3')")
        for condition in self.eval_conditions:
            parse_eval_condition(condition)
        if len({eval_condition_key(c) for c in self.eval_conditions}) != len(self.eval_conditions):
            raise ValueError(f"TrainConfig.eval_conditions has a duplicate: {self.eval_conditions}")
        if self.torch_threads < 0:
            raise ValueError(f"TrainConfig.torch_threads must be >= 0, got {self.torch_threads}")
        if self.log_every < 1:
            raise ValueError(f"TrainConfig.log_every must be >= 1, got {self.log_every}")

    @property
    def actor_groups(self) -> list[str]:
        """Observation groups the actor reads."""
        return ["proprioception", *self.actor_privileged, "heights"] if self.policy == "teacher" else ["proprioception"]

    @property
    def critic_groups(self) -> list[str]:
        """Observation groups the critic reads."""
        if self.critic == "recurrent":
            return self.actor_groups
        return ["proprioception", "privileged", "heights"]


def preset(name: str, policy: str = "teacher") -> TrainConfig:
    """The named preset (``paper``, ``default``, ``flat``) for ``policy``."""
    if name == "default":
        return TrainConfig(preset=name, policy=policy)
    if name == "paper":
        return TrainConfig(
            preset=name,
            policy=policy,
            critic="recurrent",
            env=EnvConfig(model=CassieModelConfig(sim_hz=2000.0)),
            ppo=PPOConfig(
                num_steps_per_env=782,
                num_learning_epochs=5,
                num_mini_batches=8,
                learning_rate=1e-4,
                schedule="fixed",
                entropy_coef=0.0,
                value_loss_coef=0.5,
                max_grad_norm=0.5,
                use_clipped_value_loss=False,
                init_std=1.0,
            ),
            obs_normalization=False,
        )
    if name == "flat":
        forward = CommandConfig(zero=0.0, turn_in_place=0.0, forward=1.0, backward=0.0, left=0.0, right=0.0, random_heading=0.0)
        return TrainConfig(
            preset=name,
            policy=policy,
            env=EnvConfig(model=CassieModelConfig(sim_hz=1000.0), commands=forward, terrain=TerrainConfig(enabled=False)),
            schedule=ScheduleConfig(total_steps=15e6, gait_switch_steps=1e12, terrain_ramp_start_steps=1e12, terrain_ramp_end_steps=2e12),
        )
    if name == "terrain":
        flat = preset("flat", policy)
        return dataclasses.replace(
            flat,
            preset=name,
            env=dataclasses.replace(flat.env, terrain=TerrainConfig(curriculum="adaptive")),
            schedule=dataclasses.replace(flat.schedule, total_steps=30e6),
        )
    raise ValueError(f"unknown preset {name!r}; allowed: {PRESETS}")


PRESETS = ("default", "paper", "flat", "terrain")


def to_dict(config: Any) -> Any:
    """A dataclass config as JSON-able nested dicts and lists."""
    return json_ready(dataclasses.asdict(config))


def json_ready(value: Any) -> Any:
    """Tuples → lists recursively (JSON has no tuples)."""
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    return value


def from_dict(cls: type, data: dict) -> Any:
    """Rebuild a (nested) frozen dataclass config from :func:`to_dict` output, validating it.

    A class with a ``migrate_dict`` static method first rewrites keys that older versions saved."""
    if not isinstance(data, dict):
        raise ValueError(f"expected a mapping for {cls.__name__}, got {type(data).__name__}")
    migrate = getattr(cls, "migrate_dict", None)
    if migrate is not None:
        data = migrate(data)
    hints = typing.get_type_hints(cls)
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - fields
    if unknown:
        raise ValueError(f"unknown {cls.__name__} fields {sorted(unknown)}")
    kwargs = {name: _convert(hints[name], value) for name, value in data.items()}
    return cls(**kwargs)


def _convert(hint: Any, value: Any) -> Any:
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint):
        return from_dict(hint, value)
    if origin in (typing.Union, types.UnionType):
        if value is None:
            return None
        inner = [a for a in typing.get_args(hint) if a is not type(None)]
        return _convert(inner[0], value) if len(inner) == 1 else value
    if origin is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v) for v in value)
        return tuple(_convert(a, v) for a, v in zip(args, value))
    return value
