"""Student distillation, the paper's method: collect teacher rollouts, then supervised training.

``collect`` rolls the teacher out deterministically with domain randomisation, the height noise
model and the student terrain mix (the five training terrains and flat, difficulty 1 with
probability 0.5, else uniform; gaps only with ``gaps_weight`` > 0), storing proprioception,
noisy and clean heights, teacher actions and episode ends
(:mod:`perceptive_biped.training.dataset`); a separate test split of ``test_fraction`` × the
steps is collected with another seed.

``StudentTrainer`` fits :class:`~perceptive_biped.policies.student.StudentPolicy` on whole-episode
sequences (12 per batch, Adam 1e-3, the paper's preset), loss = action MSE + 0.5 · reconstruction
MSE with padded steps masked, logging the test loss every epoch and checkpointing like the
teacher trainer.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from perceptive_biped.env.cassie_env import PROPRIOCEPTION_DIM, CassieEnv
from perceptive_biped.env.config import EnvConfig
from perceptive_biped.policies.models import LocomotionRNNModel
from perceptive_biped.policies.student import StudentPolicy, StudentState, distillation_loss
from perceptive_biped.terrain.curriculum import TerrainConfig
from perceptive_biped.training import checkpoint as ckpt
from perceptive_biped.training.config import TrainConfig, from_dict, to_dict
from perceptive_biped.training.dataset import DatasetWriter, EpisodeDataset


def student_terrains(
    gaps_weight: float = 0.0,
    weight_overrides: tuple[tuple[str, float], ...] = (),
    full_difficulty_probability: float = 0.5,
) -> TerrainConfig:
    """The student terrain mix: the five training terrains and flat at weight 1 each, and gaps
    (trenches) at ``gaps_weight`` (0, the paper's mix, leaves them out), in ``mixed`` mode.

    ``weight_overrides`` replaces the weight of the named types (say ``(("squares", 3.0),)`` to
    draw squares three times as often as each other type); ``full_difficulty_probability`` is the
    share of resets at difficulty 1, the rest drawing U(0, 1) (the reference's 0.5)."""
    if not (gaps_weight >= 0 and np.isfinite(gaps_weight)):
        raise ValueError(f"gaps_weight must be a finite number >= 0, got {gaps_weight}")
    weights = {"hills": 1.0, "edges": 1.0, "quantized_hills": 1.0, "squares": 1.0, "stairs": 1.0, "flat": 1.0, "gaps": float(gaps_weight)}
    names = [name for name, _ in weight_overrides]
    if len(set(names)) != len(names):
        raise ValueError(f"terrain weight overrides name a terrain twice: {names}")
    if "gaps" in names and gaps_weight != 0:
        raise ValueError(f"gaps weight given twice: gaps_weight={gaps_weight} and a terrain weight override {dict(weight_overrides)['gaps']}; give one")
    for name, weight in weight_overrides:
        if not (np.isfinite(weight) and weight >= 0):
            raise ValueError(f"terrain weight override for {name!r} must be a finite number >= 0, got {weight}")
        weights[name] = float(weight)
    # an unknown name lands in weights, and TerrainConfig refuses it naming the allowed types
    return TerrainConfig(curriculum="mixed", weights=tuple(weights.items()), full_difficulty_probability=float(full_difficulty_probability))


STUDENT_TERRAINS = student_terrains()


def teacher_inputs(actor: LocomotionRNNModel, obs: TensorDict) -> TensorDict:
    """The groups of ``obs`` the teacher ``actor`` reads (proprioception, heights and any privileged group)."""
    groups = [*actor.flat_groups, *([actor.height_group] if actor.height_group else [])]
    return TensorDict({g: obs[g] for g in groups}, batch_size=obs.batch_size)


def teacher_proprio_stats(actor: LocomotionRNNModel) -> tuple[torch.Tensor, torch.Tensor] | None:
    """Mean and std of the teacher's proprioception normaliser (its first flat group, in the
    observations' units), which the student adopts; None when the teacher does not normalise."""
    if not hasattr(actor.obs_normalizer, "_mean"):
        return None
    if actor.flat_groups[0] != "proprioception":
        raise ValueError(f"a teacher's first flat group must be proprioception, got {actor.flat_groups}")
    return actor.obs_normalizer.mean[:PROPRIOCEPTION_DIM], actor.obs_normalizer.std[:PROPRIOCEPTION_DIM]


def collection_env_config(
    teacher_config: dict,
    num_envs: int,
    seed: int,
    num_threads: int = 0,
    sim_backend: str = "mujoco",
    device: str = "cpu",
    terrain: TerrainConfig = STUDENT_TERRAINS,
) -> EnvConfig:
    """The teacher's env with the student terrain mix ``terrain`` (:func:`student_terrains`),
    noise, all three height groups and any privileged group the teacher's actor reads, on
    ``sim_backend`` physics with the env on ``device``."""
    train = from_dict(TrainConfig, teacher_config["train_config"])
    groups = ("proprioception", "heights", "noisy_heights", *teacher_config["obs_groups"]["actor"])
    return dataclasses.replace(
        train.env,
        num_envs=num_envs,
        seed=seed,
        num_threads=num_threads,
        sim_backend=sim_backend,
        device=device,
        terrain=terrain,
        observation_groups=tuple(dict.fromkeys(groups)),
    )


def collect(
    teacher: Path,
    out_dir: Path,
    steps: int,
    num_envs: int = 32,
    shard_steps: int = 300,
    seed: int = 0,
    test_fraction: float = 0.2,
    num_threads: int = 0,
    progress: bool = True,
    sim_backend: str = "mujoco",
    device: str = "cpu",
    gaps_weight: float = 0.0,
) -> dict[str, int]:
    """Collect ``steps`` training and ``test_fraction``·``steps`` test env steps; returns steps per split.

    ``sim_backend``/``device`` choose the physics and where env and teacher run (``warp``/``cuda``
    on a GPU); the dataset is the same either way (float32 arrays on disk). ``gaps_weight`` adds
    trenches to the terrain mix (:func:`student_terrains`)."""
    from tqdm import tqdm

    from perceptive_biped.training.trainer import load_policy

    if steps < 1 or num_envs < 1 or shard_steps < 1:
        raise ValueError(f"steps, num_envs and shard_steps must be >= 1, got {steps}, {num_envs}, {shard_steps}")
    terrain = student_terrains(gaps_weight)  # a bad weight fails before the teacher loads or anything is written
    actor, config = load_policy(Path(teacher))
    if config.get("kind") != "teacher":
        raise ValueError(f"{teacher} is a {config.get('kind')!r} checkpoint; collection needs a teacher")
    stats = teacher_proprio_stats(actor)
    metadata = {
        "teacher": str(teacher),
        "teacher_env_steps": config["env_steps"],
        "proprio_mean": stats[0].tolist() if stats else None,
        "proprio_std": stats[1].tolist() if stats else None,
    }
    written = {}
    for split, split_steps, split_seed in (("train", steps, seed), ("test", int(round(test_fraction * steps)), seed + 1)):
        if split_steps == 0:
            continue
        env_config = collection_env_config(config, num_envs, split_seed, num_threads, sim_backend, device, terrain)
        env = CassieEnv(env_config)
        actor.to(env.device)
        writer = DatasetWriter(Path(out_dir) / split, {**metadata, "env": to_dict(env_config)})
        obs = env.reset()
        actor.reset()
        total = 0
        bar = tqdm(total=split_steps, desc=f"collect {split}", unit="step", unit_scale=True, disable=not progress)
        while total < split_steps:
            length = min(shard_steps, -(-(split_steps - total) // num_envs))
            arrays = {f: [] for f in ("proprioception", "noisy_heights", "heights", "teacher_actions")}
            done_flags = []
            with torch.inference_mode():
                for _ in range(length):
                    actions = actor(teacher_inputs(actor, obs))
                    for group in ("proprioception", "noisy_heights", "heights"):
                        arrays[group].append(obs[group].cpu().numpy())
                    arrays["teacher_actions"].append(actions.cpu().numpy())
                    obs, _, dones, _ = env.step(actions)
                    actor.reset(dones.long())
                    done_flags.append(dones.cpu().numpy())
            writer.add_shard({k: np.stack(v) for k, v in arrays.items()}, np.stack(done_flags))
            total += length * num_envs
            bar.update(length * num_envs)
        bar.close()
        written[split] = total
    return written


@dataclasses.dataclass(frozen=True)
class StudentTrainConfig:
    """Distillation hyperparameters (``paper`` values by default)."""

    epochs: int = 100
    batch_size: int = 12
    learning_rate: float = 1e-3
    reconstruction_weight: float = 0.5
    chunk_steps: int | None = None
    seed: int = 0
    max_grad_norm: float | None = None

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1:
            raise ValueError(f"epochs and batch_size must be >= 1, got {self.epochs}, {self.batch_size}")
        if not self.learning_rate > 0:
            raise ValueError(f"learning_rate must be > 0, got {self.learning_rate}")
        if self.chunk_steps is not None and self.chunk_steps < 1:
            raise ValueError(f"chunk_steps must be >= 1 or None, got {self.chunk_steps}")


def dataset_losses(student: StudentPolicy, dataset: EpisodeDataset, reconstruction_weight: float = 0.5, batch_size: int = 32) -> dict[str, float]:
    """Step-weighted mean distillation losses of ``student`` over ``dataset``, on whole episode
    segments from a zero state (as the student runs when deployed)."""
    sums, steps = {}, 0.0
    with torch.no_grad():
        for batch in dataset.batches(batch_size):
            outputs, _ = student(batch.proprioception, batch.noisy_heights)
            losses = distillation_loss(outputs, batch.teacher_actions, batch.heights, batch.mask, reconstruction_weight)
            weight = float(batch.mask.sum())
            for key, value in losses.items():
                sums[key] = sums.get(key, 0.0) + float(value) * weight
            steps += weight
    return {key: value / steps for key, value in sums.items()}


STUDENT_PRESETS = ("paper", "default")


def student_preset(name: str) -> StudentTrainConfig:
    """Distillation hyperparameters by name.

    * ``paper``: whole-episode sequences, 12 per batch, Adam 1e-3, 100 epochs (the reference's).
    * ``default``: 64-step chunks, 32 per batch, Adam 1e-3, 30 epochs — shorter sequences run the
      recurrent layers over fewer steps per batch and give more updates per epoch; measured with
      the terrain teacher's data it costs 28.6 s against 54.5 s per 150 k-step epoch and reaches
      the same whole-episode test loss per epoch (``benchmarks/distill_presets.py``, README.md).
    """
    if name == "paper":
        return StudentTrainConfig()
    if name == "default":
        return StudentTrainConfig(epochs=30, batch_size=32, chunk_steps=64)
    raise ValueError(f"unknown student preset {name!r}; allowed: {STUDENT_PRESETS}")


class StudentTrainer:
    """Supervised distillation of the student on a collected dataset."""

    def __init__(self, config: StudentTrainConfig, data_dir: Path, run_dir: Path, resume: bool = False):
        """Load the dataset and build the student; ``resume`` continues ``run_dir``'s latest
        checkpoint exactly (weights, optimizer, RNG states, epoch; its saved config wins)."""
        self.run_dir = Path(run_dir)
        resume_from = ckpt.latest_checkpoint(self.run_dir) if resume else None
        if resume and resume_from is None:
            raise FileNotFoundError(f"--resume given but {self.run_dir}/checkpoints/latest names no checkpoint")
        if resume_from is not None:
            config = from_dict(StudentTrainConfig, ckpt.load_checkpoint(resume_from)["config"]["student_config"])
        self.config = config
        self.train_data = EpisodeDataset(Path(data_dir) / "train")
        test_dir = Path(data_dir) / "test"
        self.test_data = EpisodeDataset(test_dir) if (test_dir / "index.json").exists() else None
        torch.manual_seed(config.seed)
        self.rng = np.random.default_rng(config.seed)
        self.student = StudentPolicy()
        metadata = self.train_data.index["metadata"]
        if metadata.get("proprio_mean") is not None:
            self.student.set_normalization(torch.tensor(metadata["proprio_mean"]), torch.tensor(metadata["proprio_std"]))
        self.optimizer = torch.optim.Adam(self.student.parameters(), lr=config.learning_rate)
        self.epoch = 0
        self.wall_s = 0.0
        if resume_from is not None:
            self._restore(resume_from)

    def _restore(self, directory: Path) -> None:
        data = ckpt.load_checkpoint(directory, training_state=True)
        if data["config"].get("kind") != "student" or data["config"].get("epoch") is None:
            raise ckpt.CheckpointError(f"{directory} is not a dataset-mode student checkpoint")
        ckpt.load_module_state(self.student, data["policy"], f"{directory}/{ckpt.POLICY_FILE}")
        try:
            self.optimizer.load_state_dict(data["optimizer"])
        except (ValueError, KeyError) as err:
            raise ckpt.CheckpointError(f"{directory}: optimizer state does not match the student: {err}") from err
        torch.set_rng_state(data["rng_tensors"]["torch"])
        state = data["json"]
        self.epoch, self.wall_s = state["epoch"], state["wall_s"]
        self.rng.bit_generator.state = state["numpy_rng"]
        ckpt.drop_rows_after(self.run_dir / "progress.csv", "epoch", self.epoch)  # rows logged after the checkpoint

    def _losses(self, batch) -> dict[str, torch.Tensor]:
        outputs, _ = self.student(batch.proprioception, batch.noisy_heights)
        return distillation_loss(outputs, batch.teacher_actions, batch.heights, batch.mask, self.config.reconstruction_weight)

    def evaluate(self, dataset: EpisodeDataset) -> dict[str, float]:
        """Step-weighted mean losses over a dataset (see :func:`dataset_losses`)."""
        return dataset_losses(self.student, dataset, self.config.reconstruction_weight)

    def save(self) -> Path:
        """Checkpoint the student (and the optimizer, for resuming)."""
        directory = self.run_dir / "checkpoints" / f"epoch_{self.epoch:04d}"
        config = {
            "kind": "student",
            "epoch": self.epoch,
            "student_config": to_dict(self.config),
            "data": str(self.train_data.directory),
            # the robot the data was collected on, which the student's actions assume (datasets from before the setting: 0)
            "pd_target_margin_rad": self.train_data.index["metadata"].get("env", {}).get("model", {}).get("pd_target_margin_rad", 0.0),
        }
        training_state = {
            "critic": {},
            "optimizer": self.optimizer.state_dict(),
            "rng_tensors": {"torch": torch.get_rng_state()},
            "json": {"epoch": self.epoch, "wall_s": self.wall_s, "numpy_rng": self.rng.bit_generator.state},
        }
        ckpt.save_checkpoint(directory, self.student.state_dict(), config, training_state)
        ckpt.mark_latest(self.run_dir, directory)
        return directory

    def train(self, epochs: int | None = None, progress: bool = True) -> list[dict[str, float]]:
        """Train ``epochs`` more epochs (default: up to the config's total, counting epochs done
        before a resume); returns one log row per epoch trained now."""
        from tqdm import tqdm

        self.run_dir.mkdir(parents=True, exist_ok=True)
        ckpt.write_json_atomic(self.run_dir / "config.json", to_dict(self.config))
        rows = []
        remaining = epochs if epochs is not None else max(0, self.config.epochs - self.epoch)
        for _ in tqdm(range(remaining), desc="distill", unit="epoch", disable=not progress):
            start = time.perf_counter()
            sums, steps = {}, 0.0
            for batch in self.train_data.batches(self.config.batch_size, self.rng, self.config.chunk_steps):
                losses = self._losses(batch)
                self.optimizer.zero_grad()
                losses["loss"].backward()
                if self.config.max_grad_norm:
                    torch.nn.utils.clip_grad_norm_(self.student.parameters(), self.config.max_grad_norm)
                self.optimizer.step()
                weight = float(batch.mask.sum())
                for key, value in losses.items():
                    sums[key] = sums.get(key, 0.0) + float(value.detach()) * weight
                steps += weight
            self.epoch += 1
            self.wall_s += time.perf_counter() - start
            row = {"epoch": self.epoch, "wall_s": round(self.wall_s, 3), **{f"train_{k}": v / steps for k, v in sums.items()}}
            if self.test_data is not None:
                row.update({f"test_{k}": v for k, v in self.evaluate(self.test_data).items()})
            rows.append(row)
            ckpt.append_progress_row(self.run_dir / "progress.csv", row)
            self.save()
        return rows


@dataclasses.dataclass(frozen=True)
class DaggerConfig:
    """Online distillation (beyond the paper): the student acts, the teacher labels every step.

    Losses are those of the dataset method; gradients flow through ``tbptt_steps`` steps before
    each optimizer step (truncated backpropagation through time), then the states are detached.
    Every ``checkpoint_every_steps`` env steps (and at the end) the run writes a checkpoint and
    ends all episodes, so that a run resumed from any checkpoint continues exactly as the
    uninterrupted run did.
    """

    total_steps: int = 1_000_000
    num_envs: int = 32
    tbptt_steps: int = 32
    learning_rate: float = 1e-3
    reconstruction_weight: float = 0.5
    checkpoint_every_steps: int = 100_000
    seed: int = 0
    gaps_weight: float = 0.0
    """Sampling weight of gaps (trenches) beside the six student terrains at 1 each; 0 is the
    dataset method's mix, the teacher trained with 0.5 beside five terrains at 1."""
    terrain_weights: tuple[tuple[str, float], ...] = ()
    """Sampling weights replacing those of the named terrain types in the student mix (each 1,
    gaps ``gaps_weight``), e.g. ``squares 3 hills 2``; empty keeps the mix."""
    full_difficulty_probability: float = 0.5
    """Share of resets at difficulty 1 (the evaluation's); the others draw U(0, 1)."""

    def __post_init__(self) -> None:
        self.terrain()  # a bad weight or probability fails here, before anything loads
        counts = {k: getattr(self, k) for k in ("total_steps", "num_envs", "tbptt_steps", "checkpoint_every_steps")}
        bad = {k: v for k, v in counts.items() if v < 1}
        if bad:
            raise ValueError(f"DaggerConfig: {bad} must be >= 1")
        if not self.learning_rate > 0:
            raise ValueError(f"DaggerConfig: learning_rate must be > 0, got {self.learning_rate}")

    def terrain(self) -> TerrainConfig:
        """The terrain mix this run's envs draw from (:func:`student_terrains`)."""
        return student_terrains(self.gaps_weight, self.terrain_weights, self.full_difficulty_probability)


class DaggerTrainer:
    """DAgger: the student drives the envs, the teacher labels each visited state.

    Started from scratch or, with ``init_from``, from a dataset-distilled student, which then
    learns on the states its own mistakes lead to (the covariate shift the dataset method leaves).
    """

    def __init__(
        self,
        teacher: Path,
        run_dir: Path,
        config: DaggerConfig,
        num_threads: int = 0,
        init_from: Path | None = None,
        resume: bool = False,
    ):
        """Build the envs, the teacher and the student. ``resume`` continues ``run_dir``'s latest
        checkpoint (its saved config wins, except ``total_steps``, taken from ``config``)."""
        from perceptive_biped.training.trainer import load_policy

        self.run_dir = Path(run_dir)
        existing = ckpt.latest_checkpoint(self.run_dir)
        resume_from = existing if resume else None
        if resume and resume_from is None:
            raise FileNotFoundError(f"--resume given but {self.run_dir}/checkpoints/latest names no checkpoint")
        if resume_from is not None and init_from is not None:
            raise ValueError("give --init-from (start a run from a student) or --resume (continue this run), not both")
        if not resume and existing is not None:
            raise FileExistsError(f"{self.run_dir} already holds a DAgger run; pass --resume to continue it or choose a new --run-dir")
        saved = ckpt.load_checkpoint(resume_from, training_state=True) if resume_from is not None else None
        if saved is not None:
            if saved["config"].get("kind") != "student" or "dagger_config" not in saved["config"]:
                raise ckpt.CheckpointError(f"{resume_from} is not a DAgger student checkpoint")
            config = dataclasses.replace(from_dict(DaggerConfig, saved["config"]["dagger_config"]), total_steps=config.total_steps)
        self.config = config
        self.teacher_path = Path(teacher)
        self.actor, teacher_config = load_policy(self.teacher_path)
        if teacher_config.get("kind") != "teacher":
            raise ValueError(f"{teacher} is a {teacher_config.get('kind')!r} checkpoint; DAgger needs a teacher")
        torch.manual_seed(config.seed)
        self.env = CassieEnv(collection_env_config(teacher_config, config.num_envs, config.seed, num_threads, terrain=config.terrain()))
        self.student = StudentPolicy()
        self.init_from = None
        if init_from is not None:
            initial, initial_config = load_student(Path(init_from))
            self.student.load_state_dict(initial.state_dict())
            self.init_from = {"path": str(init_from), "epoch": initial_config.get("epoch"), "env_steps": initial_config.get("env_steps")}
        elif (stats := teacher_proprio_stats(self.actor)) is not None:
            self.student.set_normalization(*stats)
        self.student.train()
        self.optimizer = torch.optim.Adam(self.student.parameters(), lr=config.learning_rate)
        self.env_steps, self.updates, self.wall_s = 0, 0, 0.0
        if saved is not None:
            self._restore(resume_from, saved)

    def _restore(self, directory: Path, data: dict) -> None:
        ckpt.load_module_state(self.student, data["policy"], f"{directory}/{ckpt.POLICY_FILE}")
        try:
            self.optimizer.load_state_dict(data["optimizer"])
        except (ValueError, KeyError) as err:
            raise ckpt.CheckpointError(f"{directory}: optimizer state does not match the student: {err}") from err
        state = data["json"]
        self.env_steps, self.updates, self.wall_s = state["env_steps"], state["updates"], state["wall_s"]
        self.init_from = data["config"].get("init_from")
        ckpt.restore_env_training_state(self.env, data["rng_tensors"], state)
        ckpt.drop_rows_after(self.run_dir / "progress.csv", "env_steps", self.env_steps)  # rows logged after the checkpoint

    def save(self) -> Path:
        """Checkpoint the student, the optimizer and every RNG state as ``steps_<env steps>``."""
        directory = self.run_dir / "checkpoints" / f"steps_{self.env_steps:09d}"
        rng_tensors, env_fields = ckpt.env_training_state(self.env)
        config = {
            "kind": "student",
            "epoch": None,
            "env_steps": self.env_steps,
            "dagger_config": to_dict(self.config),
            "teacher": str(self.teacher_path),
            "init_from": self.init_from,
            "pd_target_margin_rad": self.env.config.model.pd_target_margin_rad,
        }
        training_state = {
            "critic": {},
            "optimizer": self.optimizer.state_dict(),
            "rng_tensors": rng_tensors,
            "json": {
                "env_steps": self.env_steps,
                "updates": self.updates,
                "wall_s": self.wall_s,
                **env_fields,
            },
        }
        ckpt.save_checkpoint(directory, self.student.state_dict(), config, training_state)
        ckpt.mark_latest(self.run_dir, directory)
        return directory

    def train(self, progress: bool = True, max_seconds: float | None = None) -> list[dict]:
        """Run until ``config.total_steps`` env steps (counting those before a resume) or
        ``max_seconds`` of wall time; returns one row per optimizer update made now (env steps,
        wall time in s, losses)."""
        from tqdm import tqdm

        config = self.config
        self.run_dir.mkdir(parents=True, exist_ok=True)
        ckpt.write_json_atomic(self.run_dir / "config.json", to_dict(config))
        rows = []
        start, wall_at_start = time.perf_counter(), self.wall_s
        chunk_steps = config.tbptt_steps * config.num_envs
        next_checkpoint = (self.env_steps // config.checkpoint_every_steps + 1) * config.checkpoint_every_steps
        bar = tqdm(total=config.total_steps, initial=self.env_steps, desc="dagger", unit="step", unit_scale=True, disable=not progress)
        obs, state = self._start_episodes()
        while self.env_steps < config.total_steps and (max_seconds is None or time.perf_counter() - start < max_seconds):
            outputs, targets, clean = [], [], []
            for _ in range(config.tbptt_steps):
                with torch.no_grad():
                    label = self.actor(teacher_inputs(self.actor, obs))
                out, state = self.student(obs["proprioception"], obs["noisy_heights"], state)
                outputs.append(out)
                targets.append(label)
                clean.append(obs["heights"])
                obs, _, dones, _ = self.env.step(out["actions"].detach())
                self.actor.reset(dones.long())
                state = state.reset(dones)
            stacked = {k: torch.stack([o[k] for o in outputs]) for k in ("actions", "reconstruction")}
            mask = torch.ones(config.tbptt_steps, config.num_envs)
            losses = distillation_loss(stacked, torch.stack(targets), torch.stack(clean), mask, config.reconstruction_weight)
            self.optimizer.zero_grad()
            losses["loss"].backward()
            self.optimizer.step()
            state = StudentState(*(t.detach() for t in (state.gru1, state.gru2, state.lstm_h, state.lstm_c)))
            self.env_steps += chunk_steps
            self.updates += 1
            self.wall_s = wall_at_start + time.perf_counter() - start
            bar.update(chunk_steps)
            row = {"env_steps": self.env_steps, "wall_s": round(self.wall_s, 3), **{k: float(v.detach()) for k, v in losses.items()}}
            rows.append(row)
            ckpt.append_progress_row(self.run_dir / "progress.csv", row)  # a resume drops rows logged after its checkpoint
            if self.env_steps >= next_checkpoint and self.env_steps < config.total_steps:
                self.save()
                next_checkpoint += config.checkpoint_every_steps
                obs, state = self._start_episodes()
        bar.close()
        if rows or not ckpt.latest_checkpoint(self.run_dir):
            self.save()
        return rows

    def _start_episodes(self) -> tuple[TensorDict, StudentState]:
        # every checkpoint ends all episodes, so a resumed run starts from the same state
        obs = self.env.reset()
        self.actor.reset()
        return obs, self.student.initial_state(self.config.num_envs)


def train_dagger(
    teacher: Path,
    run_dir: Path,
    config: DaggerConfig,
    num_threads: int = 0,
    progress: bool = True,
    max_seconds: float | None = None,
    init_from: Path | None = None,
    resume: bool = False,
) -> list[dict]:
    """Train a student with DAgger (:class:`DaggerTrainer`); returns one row per update."""
    trainer = DaggerTrainer(teacher, run_dir, config, num_threads=num_threads, init_from=init_from, resume=resume)
    return trainer.train(progress=progress, max_seconds=max_seconds)


def load_student(directory: Path) -> tuple[StudentPolicy, dict]:
    """Load a student checkpoint (eval mode) and its config."""
    data = ckpt.load_checkpoint(Path(directory))
    if data["config"].get("kind") != "student":
        raise ckpt.CheckpointError(f"{directory} is a {data['config'].get('kind')!r} checkpoint, not a student")
    student = StudentPolicy()
    ckpt.load_module_state(student, data["policy"], f"{directory}/{ckpt.POLICY_FILE}")
    return student.eval(), data["config"]
