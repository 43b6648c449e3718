"""Recurrent PPO training of the teacher and the blind baseline on rsl_rl's PPO.

The loop is rsl_rl's ``OnPolicyRunner`` loop (rollout with ``PPO.act``/``process_env_step``,
``compute_returns``, ``update``) with what a long run on a small machine needs around it:
schedules in env steps (gait-reward switch, terrain curriculum), a live progress bar, TensorBoard
and CSV logs with per-term rewards, atomic safetensors checkpoints every few minutes, exact resume,
and data-parallel training under ``torchrun`` (gloo on CPU, nccl on GPU).
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import os
import platform
import shutil
import signal
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from perceptive_biped.env.commands import COMMAND_KINDS
from perceptive_biped.env.cassie_env import GROUP_DIMS
from perceptive_biped.env.rsl_rl_env import RslRlCassieEnv
from perceptive_biped.policies.models import (
    LocomotionRNNModel,
    blind_state_from_teacher,
    flat_group_columns,
    widen_actor_state,
    widen_columns,
    widened_input_columns,
)
from perceptive_biped.terrain.curriculum import resize_curriculum_state
from perceptive_biped.training import checkpoint as ckpt
from perceptive_biped.training.config import TrainConfig, eval_condition_key, from_dict, parse_eval_condition, to_dict

EVALUATIONS_FILE = "evaluations.csv"
"""Run-directory CSV with one row per periodic evaluation (:meth:`Trainer.evaluate_now`)."""
ACTOR_CLASS = "perceptive_biped.policies.models:LocomotionRNNModel"
MIRROR_PPO_CLASS = "perceptive_biped.training.mirror:MirrorPPO"


def distributed_context() -> tuple[int, int, int]:
    """(rank, local rank, world size) from torchrun's environment; (0, 0, 1) otherwise."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    return int(os.environ.get("RANK", "0")), int(os.environ.get("LOCAL_RANK", "0")), world


def actor_spec(config: TrainConfig) -> dict:
    """rsl_rl class config of the actor (also stored in checkpoints to rebuild it)."""
    return {
        "class_name": ACTOR_CLASS,
        "obs_normalization": config.obs_normalization,
        "rnn_type": "lstm",
        "rnn_hidden_dim": 256,
        "rnn_num_layers": 2,
        "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": config.ppo.init_std, "std_type": "log"},
    }


def critic_spec(config: TrainConfig) -> dict:
    """rsl_rl class config of the critic."""
    if config.critic == "recurrent":
        return {"class_name": ACTOR_CLASS, "obs_normalization": config.obs_normalization, "rnn_num_layers": 2}
    return {
        "class_name": "MLPModel",
        "hidden_dims": list(config.critic_hidden_dims),
        "activation": "elu",
        "obs_normalization": config.obs_normalization,
    }


def build_actor(spec: dict, obs_groups: dict[str, list[str]], group_dims: dict[str, int]) -> LocomotionRNNModel:
    """Rebuild an actor from its stored spec, for inference without an env."""
    dummy = TensorDict({g: torch.zeros(1, group_dims[g]) for g in obs_groups["actor"]}, batch_size=[1])
    kwargs = {k: v for k, v in spec.items() if k != "class_name"}
    return LocomotionRNNModel(dummy, obs_groups, "actor", 10, **kwargs)


def load_policy(directory: Path) -> tuple[LocomotionRNNModel, dict]:
    """Load a checkpoint's actor (eval mode) and its config; clear errors on any mismatch."""
    data = ckpt.load_checkpoint(directory)
    config = data["config"]
    try:
        actor = build_actor(config["actor"], config["obs_groups"], config["group_dims"])
    except (KeyError, TypeError, ValueError) as err:
        raise ckpt.CheckpointError(f"{directory}/config.json does not describe a policy: {err}") from err
    ckpt.load_module_state(actor, data["policy"], f"{directory}/{ckpt.POLICY_FILE}")
    actor.eval()
    return actor, config


def package_versions() -> dict[str, str]:
    """Versions of the packages a run depends on."""
    versions = {"python": platform.python_version()}
    for name in ("perceptive-biped", "mujoco", "torch", "rsl-rl-lib", "numpy", "tensordict", "gymnasium"):
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def scale_column_updates(optimizer: torch.optim.Optimizer, parameter: torch.Tensor, columns: list[int], scale: float) -> tuple:
    """Multiply every ``optimizer`` step's change of ``parameter[:, columns]`` by ``scale``.

    For an element-wise optimizer without weight decay (Adam, SGD) this is a learning rate of
    ``scale`` times the group's for those columns only, without splitting ``parameter`` into
    separate tensors (which would change the model's state-dict layout). Returns the two hook
    handles (``.remove()`` them to undo).
    """
    saved: dict[str, torch.Tensor] = {}

    def remember(_optimizer, _args, _kwargs) -> None:
        saved["columns"] = parameter.detach()[:, columns].clone()

    def amplify(_optimizer, _args, _kwargs) -> None:
        before = saved.pop("columns")
        with torch.no_grad():
            parameter[:, columns] = before + scale * (parameter[:, columns] - before)

    return optimizer.register_step_pre_hook(remember), optimizer.register_step_post_hook(amplify)


class Trainer:
    """One training run in ``run_dir`` (rank 0 writes logs and checkpoints)."""

    def __init__(
        self,
        config: TrainConfig,
        run_dir: Path,
        *,
        resume: bool = False,
        progress: bool = True,
        init_from: Path | None = None,
        threads: int | None = None,
        fork_from: Path | None = None,
    ):
        """Build env, models and PPO; ``resume`` continues ``run_dir``'s latest checkpoint (its saved
        config wins), ``init_from`` warm-starts a new run from another checkpoint's weights.
        ``fork_from`` continues another run's checkpoint (weights, optimizer, counters, curriculum,
        RNG) in a new ``run_dir`` under *this* ``config``, e.g. to try other PPO hyperparameters
        from the same point. ``threads`` (0 = all cores) overrides the MuJoCo and torch thread
        counts of either config, the saved one included: they change speed, not results."""
        self.rank, self.local_rank, self.world = distributed_context()
        given = [name for name, value in (("resume", resume), ("init_from", init_from is not None), ("fork_from", fork_from is not None)) if value]
        if len(given) > 1:
            raise ValueError(f"give one of resume, init_from and fork_from, not {' and '.join(given)}: each decides where the weights come from")
        if fork_from is not None and ckpt.latest_checkpoint(Path(run_dir)) is not None:
            raise FileExistsError(f"{run_dir} already holds a run; a fork starts a new run directory (or use --resume there)")
        self.run_dir = Path(run_dir)
        self.progress = progress and self.rank == 0
        resume_from = ckpt.latest_checkpoint(self.run_dir) if resume else None
        if resume and resume_from is None:
            raise FileNotFoundError(f"--resume given but {self.run_dir}/checkpoints/latest names no checkpoint")
        if resume_from is not None:  # read once: its config here, its training state in _restore
            resumed = ckpt.load_checkpoint(resume_from, training_state=True)
            config = from_dict(TrainConfig, resumed["config"]["train_config"])
        if threads is not None:
            config = dataclasses.replace(config, torch_threads=threads, env=dataclasses.replace(config.env, num_threads=threads))
        self.config = config
        if self.world > 1 and not torch.distributed.is_initialized():
            backend = "nccl" if torch.device(config.device).type == "cuda" else "gloo"
            torch.distributed.init_process_group(backend=backend)
        device = config.device if self.world == 1 or torch.device(config.device).type == "cpu" else f"cuda:{self.local_rank}"
        self.device = device

        schedule = config.schedule
        terrain = dataclasses.replace(
            config.env.terrain,
            ramp_start_steps=float(schedule.steps("terrain_ramp_start_steps")),
            ramp_end_steps=float(schedule.steps("terrain_ramp_end_steps")),
        )
        groups = tuple(dict.fromkeys(config.actor_groups + config.critic_groups))
        env_config = dataclasses.replace(
            config.env, terrain=terrain, observation_groups=groups, seed=config.env.seed + 1000 * self.rank, device=device
        )
        if config.torch_threads:
            torch.set_num_threads(config.torch_threads)
        torch.manual_seed(config.seed + self.rank)
        self.env = RslRlCassieEnv(env_config)
        self.obs_groups = {"actor": config.actor_groups, "critic": config.critic_groups}
        ppo = config.ppo
        self.rsl_cfg = {
            "num_steps_per_env": ppo.num_steps_per_env,
            "obs_groups": dict(self.obs_groups),
            "multi_gpu": {"global_rank": self.rank, "local_rank": self.local_rank, "world_size": self.world} if self.world > 1 else None,
            "actor": actor_spec(config),
            "critic": critic_spec(config),
            "algorithm": {
                "class_name": "PPO",
                "num_learning_epochs": ppo.num_learning_epochs,
                "num_mini_batches": ppo.num_mini_batches,
                "clip_param": ppo.clip_param,
                "gamma": ppo.gamma,
                "lam": ppo.lam,
                "value_loss_coef": ppo.value_loss_coef,
                "entropy_coef": ppo.entropy_coef,
                "learning_rate": ppo.learning_rate,
                "max_grad_norm": ppo.max_grad_norm,
                "use_clipped_value_loss": ppo.use_clipped_value_loss,
                "schedule": ppo.schedule,
                "desired_kl": ppo.desired_kl,
            },
        }
        if ppo.mirror_loss_coef > 0:
            self.rsl_cfg["algorithm"].update(class_name=MIRROR_PPO_CLASS, mirror_loss_coef=ppo.mirror_loss_coef)
        from rsl_rl.algorithms import PPO

        import contextlib
        import io

        with contextlib.redirect_stdout(io.StringIO()):  # rsl_rl prints the models
            self.alg = PPO.construct_algorithm(self.env.get_observations(), self.env, self.rsl_cfg, device)
        if config.actor_privileged_lr_scale != 1.0:
            columns = flat_group_columns(self.obs_groups["actor"], list(config.actor_privileged), GROUP_DIMS)
            scale_column_updates(self.alg.optimizer, self.alg.actor.rnn.rnn.weight_ih_l0, columns, config.actor_privileged_lr_scale)
        self.iteration = 0
        self.env_steps = 0
        self.wall_s = 0.0
        self.best_score = -1.0
        self.steps_per_iteration = ppo.num_steps_per_env * self.env.num_envs * self.world
        self.init_from: dict | None = None
        self._csv_path = self.run_dir / "progress.csv"
        if resume_from is not None:
            self._restore(resumed)
            self.init_from = resumed["config"].get("init_from")
        elif init_from is not None:
            self.init_from = self._warm_start(Path(init_from))
        elif fork_from is not None:
            self.init_from = self._fork(ckpt.resolve_checkpoint(fork_from))
        if self.world > 1 and resume_from is None:
            self.alg.broadcast_parameters()
        self._writer = None

    # -- schedules ----------------------------------------------------------------------------
    def apply_schedules(self) -> None:
        """Set the gait-reward factor and the terrain curriculum from the env-step count."""
        switched = self.env_steps >= self.config.schedule.steps("gait_switch_steps")
        self.env.env.set_gait_clock_factor(0.0 if switched else 1.0)
        self.env.env.set_env_steps(self.env_steps)

    # -- checkpoints --------------------------------------------------------------------------
    def policy_config(self) -> dict:
        """The JSON half of a checkpoint: how to rebuild the policy and where training stands."""
        return {
            "kind": self.config.policy,
            "actor": actor_spec(self.config),
            "obs_groups": self.obs_groups,
            "group_dims": {g: GROUP_DIMS[g] for g in set(self.obs_groups["actor"]) | set(self.obs_groups["critic"])},
            "iteration": self.iteration,
            "env_steps": self.env_steps,
            "train_config": to_dict(self.config),
            "init_from": self.init_from,
        }

    def save(self, name: str | None = None, mark_latest: bool = True) -> Path:
        """Write a checkpoint (rank 0 only) and, unless told otherwise, point ``latest`` at it."""
        directory = self.run_dir / "checkpoints" / (name or f"iter_{self.iteration:06d}")
        if self.rank != 0:
            return directory
        rng_tensors, env_fields = ckpt.env_training_state(self.env.env)
        training_state = {
            "critic": self.alg.critic.state_dict(),
            "optimizer": self.alg.optimizer.state_dict(),
            "rng_tensors": rng_tensors,
            "json": {
                "iteration": self.iteration,
                "env_steps": self.env_steps,
                "wall_s": self.wall_s,
                "learning_rate": self.alg.learning_rate,
                **env_fields,
                "best_score": self.best_score,
            },
        }
        ckpt.save_checkpoint(directory, self.alg.actor.state_dict(), self.policy_config(), training_state)
        if mark_latest:
            ckpt.mark_latest(self.run_dir, directory)
        return directory

    def evaluate_now(self) -> dict[str, float]:
        """The current actor's success on flat ground and pass rates over the obstacles of
        ``config.eval_conditions``, keyed as in ``evaluations.csv``, and ``score``, their mean."""
        from perceptive_biped.env.cassie_env import CassieEnv
        from perceptive_biped.evaluation.ablation import OBSTACLES
        from perceptive_biped.evaluation.episodes import evaluation_env_config, run_episodes
        from perceptive_biped.evaluation.policies import EvalPolicy

        # a fresh copy (the live actor carries rollout hidden states, which cannot be deep-copied)
        actor = build_actor(actor_spec(self.config), self.obs_groups, {g: GROUP_DIMS[g] for g in self.obs_groups["actor"]})
        actor.load_state_dict(self.alg.actor.state_dict())
        actor.eval()
        policy = EvalPolicy("current", self.config.policy, tuple(self.config.actor_groups), actor)
        margin = self.config.env.model.pd_target_margin_rad
        env = CassieEnv(
            evaluation_env_config(self.config.eval_episodes, self.config.seed, tuple(self.config.actor_groups), randomize=True, pd_target_margin_rad=margin),
            auto_reset=False,
        )
        field = env.config.model.height_field
        scores = {}
        for condition in self.config.eval_conditions:
            name, size_m = parse_eval_condition(condition)
            if size_m is None:
                scores[name] = float(run_episodes(policy, env, np.zeros((field.num_vertices,) * 2)).success.mean())
            else:
                terrain = OBSTACLES[name](size_m, field)
                scores[eval_condition_key(condition)] = float(run_episodes(policy, env, terrain.heights, terrain.far_edge_x_m).passed.mean())
        scores["score"] = float(np.mean(list(scores.values())))
        return scores

    def _warm_start(self, directory: Path) -> dict:
        """Load actor (and, when shapes match, critic) weights of another run's checkpoint; a teacher source
        for a baseline run is folded into a blind actor (:func:`blind_state_from_teacher`).

        The new run's counters, optimizer, schedules and curriculum start from zero; the source
        and its env-step count (and the source's own ``init_from``) are recorded in every checkpoint as ``init_from``.
        """
        data = ckpt.load_checkpoint(directory)
        source_kind = data["config"].get("kind")
        actor_state = data["policy"]
        if source_kind == "teacher" and self.config.policy == "baseline":
            # flat heights carry no terrain information, so a teacher folds into a blind actor
            actor_state = blind_state_from_teacher(actor_state, self.alg.actor.flat_dim)
        elif source_kind != self.config.policy:
            raise ckpt.CheckpointError(
                f"{directory}: --init-from needs a {self.config.policy} checkpoint"
                f"{' (or a teacher, folded into a blind actor)' if self.config.policy == 'baseline' else ''}, got a {source_kind!r} one"
            )
        else:
            actor_state = self._widened(actor_state, self._source_actor_groups(data["config"]), directory)
        ckpt.load_module_state(self.alg.actor, actor_state, f"{directory}/{ckpt.POLICY_FILE}")
        critic_loaded = False
        critic_path = directory / ckpt.STATE_DIR / "critic.safetensors"
        if critic_path.exists():
            critic_tensors = ckpt.load_checkpoint(directory, training_state=True)["critic"]
            expected = self.alg.critic.state_dict()
            if set(critic_tensors) == set(expected) and all(critic_tensors[k].shape == expected[k].shape for k in expected):
                self.alg.critic.load_state_dict(critic_tensors)
                critic_loaded = True
        return {
            "path": str(directory),
            "env_steps": int(data["config"].get("env_steps", 0)),
            "iteration": int(data["config"].get("iteration", 0)),
            "critic_loaded": critic_loaded,
            "init_from": data["config"].get("init_from"),  # the source's own history, for the total step count
        }

    def _fork(self, directory: Path) -> dict:
        """Restore ``directory``'s whole training state under this run's config; the source run's
        progress and evaluation rows up to the fork are copied so the new run's curves start where it began.
        A single-process fork may change ``num_envs`` (larger PPO batches from the same point):
        the per-env curriculum levels are then repeated to the new count. A fork of a flat-ground
        run (``env.terrain.enabled`` False) onto terrain starts this run's curriculum at its own
        start levels (``initial_difficulty``, or the ramp at the source's step count), in any mode."""
        data = ckpt.load_checkpoint(directory, training_state=True)
        source = data["config"]
        if source.get("kind") != self.config.policy:
            raise ckpt.CheckpointError(f"{directory}: --fork-from needs a {self.config.policy} checkpoint, got a {source.get('kind')!r} one")
        saved_envs = source["train_config"]["env"]["num_envs"]
        if self.world > 1 and saved_envs != self.config.env.num_envs:
            raise ckpt.CheckpointError(
                f"{directory}: a data-parallel fork keeps the per-env curriculum, so num_envs must stay {saved_envs}, got {self.config.env.num_envs}"
            )
        copied = ["progress.csv"]
        if tuple(source["train_config"].get("eval_conditions", TrainConfig.eval_conditions)) == self.config.eval_conditions:
            copied.append(EVALUATIONS_FILE)  # another benchmark's scores would share its columns with this one's
        if self.rank == 0:  # _restore drops the copied rows after the checkpoint
            self.run_dir.mkdir(parents=True, exist_ok=True)
            for name in copied:
                if (directory.parent.parent / name).exists():
                    shutil.copyfile(directory.parent.parent / name, self.run_dir / name)
        # a flat-ground source never saw terrain, so its (ramp) levels say nothing about what it can walk on
        onto_terrain = not source["train_config"]["env"]["terrain"].get("enabled", True) and self.config.env.terrain.enabled
        # another env count repeats the saved per-env levels (curriculum.resize_curriculum_state)
        self._restore(data, resize_curriculum=saved_envs != self.config.env.num_envs, fresh_curriculum=onto_terrain)
        self.best_score = -1.0  # checkpoints/best is this run's own
        if self.config.ppo.schedule != "adaptive":  # a fixed schedule runs at its own rate
            self.alg.learning_rate = self.config.ppo.learning_rate
            for group in self.alg.optimizer.param_groups:
                group["lr"] = self.alg.learning_rate
        # a fork's counters go on from the source's, whose own warm start they do not include
        return {"path": str(directory), "env_steps": self.env_steps, "iteration": self.iteration, "forked": True, "init_from": source.get("init_from")}

    def _source_actor_groups(self, source_config: dict) -> list[str]:
        """The observation groups a checkpoint's actor reads, from its ``config.json`` (this run's
        when the checkpoint predates the record)."""
        return list(source_config.get("obs_groups", {}).get("actor", self.obs_groups["actor"]))

    def _widened(self, actor_state: dict[str, torch.Tensor], source_groups: list[str], directory: Path) -> dict[str, torch.Tensor]:
        """``actor_state`` (whose actor read ``source_groups``) widened to this run's actor groups
        when its source read fewer (``TrainConfig.actor_privileged``), unchanged when they match. The
        added inputs' normaliser statistics start from this run's first reset draws."""
        if source_groups == self.obs_groups["actor"]:
            return actor_state
        try:
            widened_input_columns(source_groups, self.obs_groups["actor"], GROUP_DIMS)
        except ValueError as err:
            raise ckpt.CheckpointError(f"{directory}: its actor reads {source_groups}, this run's reads {self.obs_groups['actor']}: {err}") from err
        observations = self.env.env.get_observations()
        added = torch.cat([observations[g] for g in self.obs_groups["actor"] if g not in source_groups], dim=-1).cpu()
        return widen_actor_state(actor_state, source_groups, self.obs_groups["actor"], GROUP_DIMS, added.mean(0), added.std(0, unbiased=False))

    def _widen_optimizer_state(self, optimizer_state: dict, source_groups: list[str]) -> dict:
        """Adam moments of the first LSTM layer's input weights moved to the widened columns (zero for new inputs)."""
        columns, new_flat_dim = widened_input_columns(source_groups, self.obs_groups["actor"], GROUP_DIMS)
        weight_ih = self.alg.actor.rnn.rnn.weight_ih_l0
        params = [p for group in self.alg.optimizer.param_groups for p in group["params"]]
        index = next(k for k, p in enumerate(params) if p is weight_ih)
        moments = optimizer_state["state"].get(index, {})
        latent = [new_flat_dim + k for k in range(weight_ih.shape[1] - new_flat_dim)]
        for name in ("exp_avg", "exp_avg_sq"):
            if name in moments:
                moments[name] = widen_columns(moments[name], columns + latent, weight_ih.shape[1])
        return optimizer_state

    def _restore(self, data: dict, resize_curriculum: bool = False, fresh_curriculum: bool = False) -> None:
        """Load a checkpoint's training state (``data``, read by :func:`ckpt.load_checkpoint` with
        ``training_state=True``); ``fresh_curriculum`` (which wins over ``resize_curriculum``)
        replaces its curriculum with this env's own start state."""
        directory = data["path"]
        if fresh_curriculum:  # this run's own start levels, at the source's step count
            saved_steps = int(data["json"]["curriculum"].get("env_steps", data["json"]["env_steps"]))
            data["json"]["curriculum"] = {**self.env.env.curriculum.state_dict(), "env_steps": saved_steps}
        elif resize_curriculum:
            data["json"]["curriculum"] = resize_curriculum_state(data["json"]["curriculum"], self.env.num_envs)
        source_groups = self._source_actor_groups(data["config"])
        if source_groups != self.obs_groups["actor"]:  # a fork that gives the actor more inputs
            data["policy"] = self._widened(data["policy"], source_groups, directory)
            data["optimizer"] = self._widen_optimizer_state(data["optimizer"], source_groups)
        ckpt.load_module_state(self.alg.actor, data["policy"], f"{directory}/{ckpt.POLICY_FILE}")
        ckpt.load_module_state(self.alg.critic, data["critic"], f"{directory}/{ckpt.STATE_DIR}/critic.safetensors")
        try:
            self.alg.optimizer.load_state_dict(data["optimizer"])
        except (ValueError, KeyError) as err:
            raise ckpt.CheckpointError(f"{directory}: optimizer state does not match this model: {err}") from err
        state = data["json"]
        self.iteration, self.env_steps, self.wall_s = state["iteration"], state["env_steps"], state["wall_s"]
        self.alg.learning_rate = state["learning_rate"]
        for group in self.alg.optimizer.param_groups:
            group["lr"] = self.alg.learning_rate
        env = self.env.env
        ckpt.restore_env_training_state(env, data["rng_tensors"], state)
        self.best_score = state.get("best_score", -1.0)
        if self.rank == 0:  # a killed run may have logged iterations after this checkpoint
            for name in ("progress.csv", EVALUATIONS_FILE):
                ckpt.drop_rows_after(self.run_dir / name, "iteration", self.iteration)
        # episodes restart from fresh resets with the restored curriculum and schedules
        self.apply_schedules()
        env.reset()
        self.alg.actor.reset()
        self.alg.critic.reset()
        if hasattr(self.alg, "reset_mirror_state"):
            self.alg.reset_mirror_state()

    # -- logging ------------------------------------------------------------------------------
    def _start_logs(self) -> None:
        if self.rank != 0:
            return
        self.run_dir.mkdir(parents=True, exist_ok=True)
        ckpt.write_json_atomic(self.run_dir / "config.json", to_dict(self.config))
        ckpt.write_json_atomic(self.run_dir / "versions.json", package_versions())
        from torch.utils.tensorboard import SummaryWriter

        self._writer = SummaryWriter(str(self.run_dir / "tensorboard"), purge_step=self.iteration)

    def _log(self, row: dict[str, float], episode_logs: dict[str, list[float]]) -> None:
        if self.rank != 0:
            return
        for key, value in row.items():
            if key not in ("iteration", "env_steps"):
                self._writer.add_scalar(f"Train/{key}", value, self.env_steps)
        for key, values in episode_logs.items():
            self._writer.add_scalar(key, float(np.mean(values)), self.env_steps)
        episode_columns = ["Episode/return", "Episode/length_steps", "Episode/fall_fraction"] + [
            f"Episode_Reward/{term}" for term in self.config.env.rewards.TERMS
        ] + [f"Command/fall_fraction_{kind}" for kind in COMMAND_KINDS]
        terrain = self.config.env.terrain
        if terrain.enabled:
            names, _ = terrain.probabilities()
            episode_columns += [f"Terrain/fall_fraction_{name}" for name in names]
            for name, level in self.env.env.curriculum.mean_levels().items():
                row[f"level_{name}"] = level
                self._writer.add_scalar(f"Curriculum/level_{name}", level, self.env_steps)
        for key in episode_columns:
            row[key] = float(np.mean(episode_logs[key])) if key in episode_logs else float("nan")
        ckpt.append_progress_row(self._csv_path, row)

    def report_synchronisation(self) -> bool:
        """All-gather a checksum of every process's actor and critic; rank 0 writes distributed.json."""
        values = [t.detach().double().flatten() for m in (self.alg.actor, self.alg.critic) for t in m.state_dict().values()]
        flat = torch.cat(values)
        checksum = torch.stack([flat.sum(), flat.square().sum()]).to(self.device)
        gathered = [torch.zeros_like(checksum) for _ in range(self.world)]
        torch.distributed.all_gather(gathered, checksum)
        synchronised = all(torch.equal(gathered[0], g) for g in gathered)
        if self.rank == 0:
            ckpt.write_json_atomic(
                self.run_dir / "distributed.json",
                {"world_size": self.world, "synchronised": synchronised, "checksums": [g.tolist() for g in gathered]},
            )
        return synchronised

    # -- the loop -----------------------------------------------------------------------------
    def collect_rollout(self, obs: TensorDict) -> tuple[TensorDict, list[dict]]:
        """Act for ``num_steps_per_env`` policy steps into PPO's storage (returns not yet computed);
        gives the last observations and each step's episode log (``extras["log"]``)."""
        step_logs = []
        with torch.inference_mode():
            for _ in range(self.config.ppo.num_steps_per_env):
                actions = self.alg.act(obs)
                obs, rewards, dones, extras = self.env.step(actions.to(self.env.device))
                obs, rewards, dones = obs.to(self.device), rewards.to(self.device), dones.to(self.device)
                self.alg.process_env_step(obs, rewards, dones, extras)
                step_logs.append(extras["log"])
        return obs, step_logs

    def train(self, total_steps: int | None = None, max_seconds: float | None = None) -> Path | None:
        """Train until ``total_steps`` env steps (default: the schedule's total) or ``max_seconds`` of
        wall time, whichever comes first; returns the last checkpoint."""
        total = int(total_steps) if total_steps is not None else self.config.schedule.steps("total_steps")
        self._start_logs()
        from tqdm import tqdm

        bar = tqdm(total=total, initial=min(self.env_steps, total), unit="step", unit_scale=True, disable=not self.progress, dynamic_ncols=True)
        obs = self.env.get_observations().to(self.device)
        self.alg.train_mode()
        last_save = time.monotonic()
        last_checkpoint = None
        eval_every = self.config.eval_every_steps
        next_eval = (self.env_steps // eval_every + 1) * eval_every if eval_every else None
        episode_logs: dict[str, list[float]] = {}
        returns_window: list[float] = []
        lengths_window: list[float] = []
        started = time.monotonic()
        self._stop_requested = False
        previous_handlers = self._install_stop_handlers()
        try:
            while self.env_steps < total and (max_seconds is None or time.monotonic() - started < max_seconds):
                if self._stop_requested:
                    break
                self.apply_schedules()
                start = time.perf_counter()
                obs, step_logs = self.collect_rollout(obs)
                for log in step_logs:
                    for key, value in log.items():
                        episode_logs.setdefault(key, []).append(float(value))
                    if "Episode/return" in log:
                        returns_window.append(log["Episode/return"])
                        lengths_window.append(log["Episode/length_steps"])
                collect_s = time.perf_counter() - start
                with torch.inference_mode():
                    self.alg.compute_returns(obs)
                losses = self.alg.update()
                iteration_s = time.perf_counter() - start
                self.iteration += 1
                self.env_steps += self.steps_per_iteration
                self.wall_s += iteration_s
                returns_window, lengths_window = returns_window[-100:], lengths_window[-100:]
                difficulty = float(self.env.env.curriculum.difficulty.mean())
                if self.iteration % self.config.log_every == 0:
                    row = {
                        "iteration": self.iteration,
                        "env_steps": self.env_steps,
                        "wall_s": round(self.wall_s, 3),
                        "steps_per_s": self.steps_per_iteration / iteration_s,
                        "collect_s": collect_s,
                        "learn_s": iteration_s - collect_s,
                        "mean_return": float(np.mean(returns_window)) if returns_window else float("nan"),
                        "mean_episode_length": float(np.mean(lengths_window)) if lengths_window else float("nan"),
                        "terrain_difficulty": difficulty,
                        "gait_clock_factor": self.env.env.gait_clock_factor,
                        "learning_rate": self.alg.learning_rate,
                        "action_std": float(self.alg.get_policy().output_std.detach().mean()),
                        **{f"loss_{k}": v for k, v in losses.items()},
                    }
                    self._log(row, episode_logs)
                    episode_logs = {}
                    bar.set_postfix(
                        sps=f"{row['steps_per_s']:.0f}",
                        ret=f"{row['mean_return']:.2f}",
                        len=f"{row['mean_episode_length']:.0f}",
                        diff=f"{difficulty:.2f}",
                        refresh=False,
                    )
                scores = None
                if next_eval is not None and self.env_steps >= next_eval and self.rank == 0:
                    next_eval += eval_every
                    try:
                        scores = self.evaluate_now()
                    except Exception as err:  # the benchmark is auxiliary: never lose training to it
                        warnings.warn(f"periodic evaluation at {self.env_steps} env steps failed ({err!r}); training continues", RuntimeWarning, stacklevel=2)
                        scores = None
                if next_eval is not None and scores is not None and self.rank == 0:
                    for key, value in scores.items():
                        self._writer.add_scalar(f"Eval/{key}", value, self.env_steps)
                    if scores["score"] > self.best_score:
                        self.best_score = scores["score"]
                        self.save("best", mark_latest=False)
                    ckpt.write_json_atomic(self.run_dir / "eval_latest.json", {"env_steps": self.env_steps, **scores, "best_score": self.best_score})
                    ckpt.append_progress_row(self.run_dir / EVALUATIONS_FILE, {"iteration": self.iteration, "env_steps": self.env_steps, **scores})
                bar.update(min(self.steps_per_iteration, total - bar.n))
                if time.monotonic() - last_save >= 60 * self.config.checkpoint_minutes:
                    last_checkpoint = self.save()
                    last_save = time.monotonic()
            last_checkpoint = self.save()
            if self.world > 1:
                self.report_synchronisation()
        finally:
            bar.close()
            if self._writer is not None:
                self._writer.close()
            for signum, handler in previous_handlers.items():
                signal.signal(signum, handler)
        return last_checkpoint

    def request_stop(self, *_: object) -> None:
        """Finish the current iteration, write a checkpoint and return from :meth:`train`."""
        self._stop_requested = True

    def _install_stop_handlers(self) -> dict:
        # SIGINT/SIGTERM end training cleanly with a final checkpoint (main thread only)
        if threading.current_thread() is not threading.main_thread():
            return {}
        return {signum: signal.signal(signum, self.request_stop) for signum in (signal.SIGINT, signal.SIGTERM)}
