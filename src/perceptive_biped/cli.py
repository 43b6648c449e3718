"""``perceptive-biped``: one entry point with subcommands (typed configs via tyro).

Subcommands:
    demo   the best shipped policy walking over every terrain type (MP4s + summary.json);
           ``--policy random`` is a random-action rollout of the bare env.
    info   the observation/action contract: group sizes and the proprioception layout.
    terrain-preview  one PNG per terrain type and one of the height-noise modes.
    train  teacher|baseline: recurrent PPO training with checkpoints and resume; student: distillation.
    export a checkpoint to ONNX + metadata.json.
    release  ship a checkpoint (weights without training state, ONNX, curves, release.json).
    walk-check  flat-ground walking check of a policy (N seeded episodes, 1 m/s forward, or any
                of the command mix's directions).
    collect  teacher rollouts for student distillation; `train student` distils from them.
    evaluate  the paper's experiments (JSON, CSV, figures, report.md).
    play   render a policy over a terrain to MP4 / filmstrip, or steer it interactively.
    curves plot a training run's progress.csv.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal

import tyro

if TYPE_CHECKING:  # imported lazily at run time (tyro resolves them from this module's globals)
    from perceptive_biped.training.config import TrainConfig
    from perceptive_biped.training.distill import DaggerConfig, StudentTrainConfig


@dataclasses.dataclass
class DemoArgs:
    """Walk a policy over every terrain type (MP4s + summary), or roll out random actions."""

    policy: str = "shipped"
    """``shipped`` (the best policy in checkpoints/: student, else teacher, else flat_teacher), a
    checkpoint directory, or ``random`` for a random-action rollout of the bare environment."""
    out: Path = Path("demo")
    """Directory for the per-terrain MP4s and summary.json (policy demo)."""
    difficulty: float = 0.4
    """Curriculum difficulty in [0, 1] of the policy demo's terrains: 0.4 is about where the shipped
    policies' training curricula stopped; the evaluation's terrain experiment uses 1."""

    num_envs: int = 8
    """Parallel environments."""
    steps: int = 200
    """Policy steps (40 Hz: 200 steps = 5 s of simulated time)."""
    action_std: float = 0.2
    """Standard deviation of the random actions (normalised PD-target units)."""
    seed: int = 0
    """Seed of the env and the random actions."""
    sim_hz: float = 2000.0
    """Physics / PD rate [Hz]."""
    threads: int = 0
    """MuJoCo C threads (0 = all cores)."""
    video: Path | None = None
    """Write an MP4 of env 0 here (needs an OpenGL backend: EGL or OSMesa when headless)."""
    json_out: Path | None = None
    """Also write the summary as JSON here."""


def run_policy_demo(args: DemoArgs) -> dict:
    """Walk ``args.policy`` forward over each terrain type, one MP4 each, and summarise."""
    from tqdm import tqdm

    from perceptive_biped.evaluation.experiments import TERRAINS
    from perceptive_biped.evaluation.play import play
    from perceptive_biped.evaluation.policies import shipped_policy

    policy = shipped_policy() if args.policy == "shipped" else Path(args.policy)
    print(f"demo: {policy} walking forward at 1 m/s for {args.steps} steps on each terrain at difficulty {args.difficulty}")
    args.out.mkdir(parents=True, exist_ok=True)
    rows = {}
    for terrain in tqdm(TERRAINS, desc="demo", unit="terrain", leave=False):
        result = play(str(policy), terrain, video=args.out / f"{terrain}.mp4", steps=args.steps, seed=args.seed, width=480, height=360, difficulty=args.difficulty, frame_every=2)
        rows[terrain] = {"success": not result["fell"], "mean_speed_m_s": result["mean_speed_m_s"], "video": f"{terrain}.mp4"}
    summary = {"policy": str(policy), "steps": args.steps, "difficulty": args.difficulty, "terrains": rows}
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(f"{'terrain':>16} | success | speed [m/s]")
    for terrain, row in rows.items():
        print(f"{terrain:>16} | {'yes' if row['success'] else 'no':>7} | {row['mean_speed_m_s']:.2f}")
    print(f"videos and summary.json in {args.out}")
    return summary


def run_demo(args: DemoArgs) -> dict:
    """Run the policy demo, or the random-action rollout for ``--policy random``; returns the summary."""
    if args.policy != "random":
        return run_policy_demo(args)
    import numpy as np
    import torch
    from tqdm import tqdm

    from perceptive_biped.env import CassieEnv, EnvConfig
    from perceptive_biped.robot import CassieModelConfig

    config = EnvConfig(
        num_envs=args.num_envs, seed=args.seed, num_threads=args.threads, model=CassieModelConfig(sim_hz=args.sim_hz)
    )
    env = CassieEnv(config)
    generator = torch.Generator().manual_seed(args.seed)
    renderer, frames = None, []
    if args.video is not None:
        from perceptive_biped.env.render import EnvRenderer

        renderer = EnvRenderer(env, 0, width=640, height=480)
    episodes = falls = time_outs = 0
    returns, lengths = [], []
    start = time.perf_counter()
    for _ in tqdm(range(args.steps), desc="demo", unit="step", leave=False):
        actions = torch.randn(env.num_envs, env.num_actions, generator=generator) * args.action_std
        _, _, dones, extras = env.step(actions)
        finished = int(dones.sum())
        if finished:
            log = extras["log"]
            episodes += finished
            falls += int(round(log["Episode/fall_fraction"] * finished))
            time_outs += int(extras["time_outs"].sum())
            returns.append(log["Episode/return"])
            lengths.append(log["Episode/length_steps"])
        if renderer is not None:
            frames.append(renderer.render())
    elapsed = time.perf_counter() - start
    summary = {
        "policy": "random actions",
        "num_envs": args.num_envs,
        "policy_steps": args.steps,
        "simulated_s": args.steps * config.model.policy_dt_s,
        "env_steps_per_s": args.steps * args.num_envs / elapsed,
        "episodes_finished": episodes,
        "falls": falls,
        "time_outs": time_outs,
        "mean_episode_return": float(np.mean(returns)) if returns else None,
        "mean_episode_length_steps": float(np.mean(lengths)) if lengths else None,
        "diverged_simulations": env.diverged_total,
    }
    if renderer is not None:
        import imageio.v2 as imageio

        args.video.parent.mkdir(parents=True, exist_ok=True)
        imageio.mimwrite(args.video, frames, fps=int(config.model.policy_hz), codec="libx264", macro_block_size=1)
        renderer.close()
        summary["video"] = str(args.video)
    print(f"Random-action rollout: {args.num_envs} Cassies x {args.steps} steps ({summary['simulated_s']:.1f} s simulated)")
    print(f"  {summary['env_steps_per_s']:.0f} env steps/s at {args.sim_hz:.0f} Hz physics")
    print(f"  episodes finished: {episodes} (falls {falls}, time-outs {time_outs}); diverged sims: {env.diverged_total}")
    if returns:
        print(f"  mean return {summary['mean_episode_return']:.2f}, mean length {summary['mean_episode_length_steps']:.1f} steps")
    if args.json_out is not None:
        args.json_out.parent.mkdir(parents=True, exist_ok=True)
        args.json_out.write_text(json.dumps(summary, indent=2))
    return summary


@dataclasses.dataclass
class InfoArgs:
    """Print the environment's observation and action contract."""

    json: bool = False
    """Print as JSON."""


def run_info(args: InfoArgs) -> dict:
    """Print observation groups, their sizes and the proprioception layout."""
    from perceptive_biped.env import GROUP_DIMS, NUM_ACTIONS, PRIVILEGED_LAYOUT, PROPRIOCEPTION_LAYOUT
    from perceptive_biped.robot import ACTION_SCALE_RAD, MOTOR_NAMES, NEUTRAL_TARGETS_RAD

    info = {
        "observation_groups": GROUP_DIMS,
        "proprioception": [{"name": n, "size": s, "meaning": m} for n, s, m in PROPRIOCEPTION_LAYOUT],
        "privileged": [{"name": n, "size": s, "meaning": m} for n, s, m in PRIVILEGED_LAYOUT],
        "actions": NUM_ACTIONS,
        "motors": list(MOTOR_NAMES),
        "action_scale_rad": ACTION_SCALE_RAD.tolist(),
        "neutral_targets_rad": NEUTRAL_TARGETS_RAD.tolist(),
    }
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        for group, size in GROUP_DIMS.items():
            print(f"{group:>15}: {size}")
        offset = 0
        for name, size, meaning in PROPRIOCEPTION_LAYOUT:
            print(f"  proprioception[{offset}:{offset + size}] {name}: {meaning}")
            offset += size
    return info


@dataclasses.dataclass
class TerrainPreviewArgs:
    """Write one PNG per terrain type (height map + shaded 3-D view with the foot patterns) and the noise modes."""

    out: Path = Path("terrain_preview")
    """Output directory."""
    difficulty: float = 1.0
    """Curriculum difficulty in [0, 1]."""
    seed: int = 0
    """Seed of the generators and the noise."""


def run_terrain_preview(args: TerrainPreviewArgs) -> list[Path]:
    """Write the previews and print their paths."""
    from perceptive_biped.terrain.preview import write_previews

    paths = write_previews(args.out, difficulty=args.difficulty, seed=args.seed)
    for path in paths:
        print(path)
    return paths


@dataclasses.dataclass
class TrainCommand:
    """Train a teacher or a blind baseline with recurrent PPO (rsl_rl)."""

    run_dir: Path
    """Run directory: config, versions, progress.csv, TensorBoard logs, checkpoints/."""
    config: "TrainConfig"
    """The training configuration (defaults come from --preset)."""
    total_steps: int | None = None
    """Stop after this many env steps (default: the schedule's total)."""
    resume: bool = False
    """Continue the run in --run-dir from its latest checkpoint (its saved config wins)."""
    init_from: Path | None = None
    """Start a new run from this checkpoint's actor (and matching critic) weights, e.g. a flat-ground teacher."""
    fork_from: Path | None = None
    """Continue this checkpoint's (or run directory's latest checkpoint's) whole training state (weights,
    optimizer, counters, curriculum) in a new --run-dir. Its saved config is the default that --config.*
    options change, e.g. to A/B PPO settings."""
    max_minutes: float | None = None
    """Stop (with a checkpoint) after this much wall time."""
    threads: int | None = None
    """MuJoCo and torch threads for this process; unlike --config.*-threads it also applies on --resume
    (thread counts change speed, not results), e.g. to resume on a machine with fewer cores."""
    no_progress: bool = False
    """Disable the progress bar."""


@dataclasses.dataclass
class StudentCommand:
    """Distil the student from a collected dataset (the paper's method)."""

    data: Path | None = None
    """Dataset directory written by `perceptive-biped collect` (with train/ and test/); dataset mode."""
    run_dir: Path = Path("runs/student")
    """Run directory: config, progress.csv, checkpoints/."""
    mode: str = "dataset"
    """``dataset`` (the paper's offline distillation) or ``dagger`` (student rollouts, teacher labels)."""
    teacher: Path | None = None
    """Teacher checkpoint; dagger mode."""
    init_from: Path | None = None
    """Dagger mode: start from this student checkpoint (e.g. a dataset-distilled one) instead of from scratch."""
    config: "StudentTrainConfig" = None  # type: ignore[assignment]
    """Dataset-mode hyperparameters."""
    dagger: "DaggerConfig" = None  # type: ignore[assignment]
    """DAgger-mode hyperparameters."""
    resume: bool = False
    """Continue --run-dir from its latest checkpoint (its saved config wins; in dagger mode but for --dagger.total-steps)."""
    threads: int | None = None
    """MuJoCo (dagger mode) and torch threads for this process (0 = all cores)."""
    max_minutes: float | None = None
    """Dagger mode: stop (with a checkpoint) after this much wall time."""
    no_progress: bool = False
    """Disable the progress bar."""


@dataclasses.dataclass
class CollectArgs:
    """Roll a teacher out deterministically and store student training data (train + 20 % test)."""

    teacher: Path
    """Teacher checkpoint directory."""
    out: Path
    """New dataset directory."""
    steps: int = 1_000_000
    """Training env steps (the test split adds test_fraction × steps)."""
    num_envs: int = 32
    """Parallel envs."""
    seed: int = 0
    """Env seed (the test split uses seed + 1)."""
    test_fraction: float = 0.2
    """Size of the test split relative to steps."""
    threads: int = 0
    """MuJoCo C threads and torch threads (0 = all cores)."""
    sim_backend: str = "mujoco"
    """Physics: mujoco (C, CPU threads) or warp (MuJoCo Warp; with --device cuda)."""
    device: str = "cpu"
    """Torch device of the envs and the teacher."""
    gaps_weight: float = 0.0
    """Sampling weight of gaps (trenches) beside the six student terrains at 1 each (0 = the paper's mix)."""


def run_collect(args: CollectArgs) -> dict:
    """Collect and print the steps written per split."""
    from perceptive_biped.training.distill import collect

    limit_torch_threads(args.threads)
    written = collect(
        args.teacher,
        args.out,
        args.steps,
        num_envs=args.num_envs,
        seed=args.seed,
        test_fraction=args.test_fraction,
        num_threads=args.threads,
        sim_backend=args.sim_backend,
        device=args.device,
        gaps_weight=args.gaps_weight,
    )
    print(json.dumps(written))
    return written


def pop_preset(argv: list[str], allowed: tuple[str, ...], default: str = "default") -> tuple[str, list[str]]:
    """Take ``--preset NAME`` out of ``argv`` (its defaults are needed before tyro parses the rest)."""
    rest = list(argv)
    if "--preset" not in rest:
        return default, rest
    index = rest.index("--preset")
    if index + 1 >= len(rest) or rest[index + 1] not in allowed:
        raise SystemExit(f"--preset must be one of {allowed}")
    name = rest[index + 1]
    del rest[index : index + 2]
    return name, rest


def fork_source_config(argv: list[str]) -> tuple[Path, dict] | None:
    """The checkpoint after ``--fork-from`` in ``argv`` (a checkpoint or run directory) and its
    saved train config; None without the option."""
    from perceptive_biped.training.checkpoint import CONFIG_FILE, CheckpointError, resolve_checkpoint

    values = [arg.split("=", 1)[1] for arg in argv if arg.startswith("--fork-from=")]
    if "--fork-from" in argv:
        index = argv.index("--fork-from")
        values.append(argv[index + 1] if index + 1 < len(argv) else "")
    if not values:
        return None
    try:
        checkpoint = resolve_checkpoint(Path(values[-1]))
    except CheckpointError as err:
        raise SystemExit(f"--fork-from: {err}") from None
    try:
        return checkpoint, json.loads((checkpoint / CONFIG_FILE).read_text())["train_config"]
    except (json.JSONDecodeError, KeyError) as err:
        raise CheckpointError(f"{checkpoint / CONFIG_FILE}: not a training checkpoint's config ({err})") from err


def limit_torch_threads(threads: int | None) -> None:
    """Cap torch's intra-op threads at this process's ``--threads`` (None or 0 keeps torch's default,
    all cores). Without the cap, two processes run side by side with ``--threads 1`` each still start
    torch's default of one OpenMP thread per core, which spin against the other process: measured on
    the 2-core machine, an evaluation beside a DAgger run spent 54 % of its time in libgomp."""
    if threads:
        import torch

        torch.set_num_threads(threads)


def check_run_limits(max_minutes: float | None, threads: int | None) -> None:
    """Exit with a clear message for a non-positive ``--max-minutes`` or a negative ``--threads``."""
    if max_minutes is not None and not max_minutes > 0:
        raise SystemExit(f"--max-minutes must be > 0, got {max_minutes}")
    if threads is not None and threads < 0:
        raise SystemExit(f"--threads must be >= 0 (0 = all cores), got {threads}")


def run_train_student(argv: list[str]):
    """``perceptive-biped train student --data DIR --run-dir DIR [--preset default|paper] [--config.epochs N ...]``."""
    from perceptive_biped.training.distill import STUDENT_PRESETS, DaggerConfig, StudentTrainConfig, StudentTrainer, student_preset, train_dagger

    globals()["StudentTrainConfig"], globals()["DaggerConfig"] = StudentTrainConfig, DaggerConfig
    preset_name, argv = pop_preset(argv, STUDENT_PRESETS)
    command = tyro.cli(
        StudentCommand,
        args=argv,
        prog="perceptive-biped train student",
        default=StudentCommand(config=student_preset(preset_name), dagger=DaggerConfig()),
    )
    if command.mode not in ("dataset", "dagger"):
        raise SystemExit(f"--mode must be 'dataset' or 'dagger', got {command.mode!r}")
    check_run_limits(command.max_minutes, command.threads)
    limit_torch_threads(command.threads)
    if command.mode == "dagger":
        if command.teacher is None:
            raise SystemExit("--mode dagger needs --teacher CKPT")
        rows = train_dagger(
            command.teacher,
            command.run_dir,
            command.dagger,
            num_threads=command.threads or 0,
            progress=not command.no_progress,
            max_seconds=None if command.max_minutes is None else 60 * command.max_minutes,
            init_from=command.init_from,
            resume=command.resume,
        )
        print(json.dumps(rows[-1] if rows else {"env_steps": command.dagger.total_steps, "note": "already trained"}))
        return rows
    if command.init_from is not None or command.max_minutes is not None:
        raise SystemExit("--init-from and --max-minutes apply to --mode dagger only")
    if command.data is None:
        raise SystemExit("dataset mode needs --data DIR (from perceptive-biped collect)")
    trainer = StudentTrainer(command.config, command.data, command.run_dir, resume=command.resume)
    rows = trainer.train(progress=not command.no_progress)
    print(json.dumps(rows[-1]))
    return rows


def run_train(argv: list[str]) -> Path | None:
    """``perceptive-biped train teacher|baseline --run-dir DIR [--preset P] [...overrides]``."""
    from perceptive_biped.training.config import PRESETS, TrainConfig, from_dict, preset
    from perceptive_biped.training.trainer import Trainer

    if argv and argv[0] == "student":
        run_train_student(argv[1:])
        return None
    if not argv or argv[0] not in ("teacher", "baseline"):
        raise SystemExit(
            "usage: perceptive-biped train teacher|baseline --run-dir DIR [--preset default|paper|flat|terrain] [options]\n"
            "       perceptive-biped train student --data DIR --run-dir DIR [options]"
        )
    policy = argv[0]
    preset_name, rest = pop_preset(argv[1:], PRESETS)
    globals()["TrainConfig"] = TrainConfig  # resolves the forward reference for tyro
    defaults = preset(preset_name, policy)
    fork = fork_source_config(rest)
    if fork is not None:
        if "--preset" in argv:
            raise SystemExit("--fork-from takes its defaults from the checkpoint's saved config; drop --preset")
        defaults = from_dict(TrainConfig, fork[1])
    command = tyro.cli(
        TrainCommand,
        args=rest,
        prog=f"perceptive-biped train {policy}",
        default=TrainCommand(run_dir=Path("runs") / policy, config=defaults),
    )
    check_run_limits(command.max_minutes, command.threads)
    trainer = Trainer(
        command.config,
        command.run_dir,
        resume=command.resume,
        progress=not command.no_progress,
        init_from=command.init_from,
        threads=command.threads,
        fork_from=None if fork is None else fork[0],
    )
    import torch

    try:
        final = trainer.train(command.total_steps, max_seconds=None if command.max_minutes is None else 60 * command.max_minutes)
    finally:
        # gloo's worker threads otherwise outlive the interpreter and abort it at exit (SIGABRT)
        if torch.distributed.is_available() and torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()
    if trainer.rank == 0:
        print(f"trained {trainer.env_steps} env steps in {trainer.wall_s / 60:.1f} min; checkpoint: {final}")
    return final


@dataclasses.dataclass
class ExportArgs:
    """Export a policy checkpoint to ONNX (with LSTM state inputs/outputs) plus metadata.json."""

    checkpoint: Path
    """Checkpoint directory (policy.safetensors + config.json)."""
    out: Path = Path("policy.onnx")
    """ONNX file to write; metadata.json is written beside it."""


def run_export(args: ExportArgs) -> tuple[Path, Path]:
    """Export and print the written paths."""
    from perceptive_biped.policies.export import export_checkpoint

    onnx_path, metadata_path = export_checkpoint(args.checkpoint, args.out)
    print(onnx_path)
    print(metadata_path)
    return onnx_path, metadata_path


@dataclasses.dataclass
class ReleaseArgs:
    """Ship a checkpoint: float32 weights without training state, ONNX + metadata, curves, release.json."""

    checkpoint: Path
    """Checkpoint directory to release."""
    out: Path
    """Release directory to write (e.g. checkpoints/teacher); replaced atomically if it exists."""
    run_dir: Path | None = None
    """The run the checkpoint came from: its progress.csv up to the checkpoint becomes the curve."""
    chain_from: tuple[Path, ...] = ()
    """release.json files of earlier releases of the same run (e.g. checkpoints/teacher/release.json):
    their warm-start chains fill in fork sources whose config.json is no longer on disk."""


def run_release(args: ReleaseArgs) -> Path:
    """Release and print the directory."""
    from perceptive_biped.training.release import release

    for path in args.chain_from:
        if not Path(path).is_file():
            raise SystemExit(f"--chain-from {path}: no such release.json")
    out = release(args.checkpoint, args.out, args.run_dir, args.chain_from)
    print(out)
    return out


@dataclasses.dataclass
class WalkCheckArgs:
    """Flat-ground walking check: a constant command (1 m/s forward unless --direction and --speed say
    otherwise), exactly N seeded, domain-randomised episodes at 2 kHz."""

    policy: Path
    """Policy checkpoint directory."""
    direction: Literal["forward", "backward", "left", "right", "turn_left", "turn_right", "all"] = "forward"
    """Command: walk forward, backward, left or right, turn in place left or right, or ``all`` of them."""
    speed: float = 1.0
    """Command magnitude: walking speed [m/s], or yaw rate [rad/s] for the turns."""
    episodes: int = 50
    """Episodes (one per env, run in parallel)."""
    seed: int = 0
    """Env seed."""
    min_speed: float | None = None
    """Velocity along the command [m/s, rad/s for turns] an episode must average, without falling, to
    count as walking (default 0.7 × --speed)."""
    json_out: Path | None = None
    """Also write the result here."""
    trace_dir: Path | None = None
    """Also write per-step means over the standing episodes (velocity along the command, pelvis
    height and pitch, feet relative to the pelvis) to DIR/walk_check_trace_<direction>.csv."""


def run_walk_check(args: WalkCheckArgs) -> dict:
    """Run the check and print JSON."""
    from perceptive_biped.evaluation.episodes import flat_walk_check

    result = flat_walk_check(
        args.policy,
        episodes=args.episodes,
        seed=args.seed,
        min_speed_m_s=args.min_speed,
        direction=args.direction,
        speed=args.speed,
        trace_dir=args.trace_dir,
    )
    text = json.dumps(result, indent=2)
    print(text)
    if args.json_out is not None:
        args.json_out.parent.mkdir(parents=True, exist_ok=True)
        args.json_out.write_text(text)
    return result


@dataclasses.dataclass
class RecordGaitArgs:
    """Record a policy's flat-ground gait (mean motor positions per gait-clock step) as a gait
    reference for the ``reference_motion`` reward term, optionally played backward in time or
    mirrored left to right."""

    policy: Path
    """Policy checkpoint directory."""
    out: Path
    """Where to write the reference (JSON)."""
    direction: Literal["forward", "backward", "left", "right"] = "forward"
    """The constant walking command's direction."""
    speed: float = 1.0
    """The command's speed [m/s]."""
    episodes: int = 50
    """Seeded, domain-randomised episodes to average over (one per env)."""
    seed: int = 0
    """Env seed."""
    settle_steps: int = 56
    """Policy steps left out at each episode's start (56 = 1.4 s, two gait periods)."""
    time_reversed: bool = False
    """Write the gait played backward in time, under the negated command (a forward gait becomes a
    backward one)."""
    mirrored: bool = False
    """Write the gait mirrored left to right, under the command (v_x, −v_y, −ω_z) (a sidestep to
    the right becomes one to the left); with --time-reversed, both."""


def run_record_gait(args: RecordGaitArgs) -> dict:
    """Record, write and print a summary as JSON."""
    from perceptive_biped.evaluation.gait_reference import record_gait_reference

    reference, summary = record_gait_reference(
        args.policy, direction=args.direction, speed_m_s=args.speed, episodes=args.episodes, seed=args.seed, settle_steps=args.settle_steps
    )
    if args.time_reversed:
        reference = reference.time_reversed()
    if args.mirrored:
        reference = reference.mirrored()
    reference.save(args.out)
    result = {"out": str(args.out), "command": list(reference.command), "period_steps": reference.period_steps, "source": reference.source, **summary}
    print(json.dumps(result, indent=2))
    return result


@dataclasses.dataclass
class EvaluateArgs:
    """Run the paper's experiments on one or more policies and write JSON, CSV, figures (and a report)."""

    policy: Annotated[tuple[str, ...], tyro.conf.UseAppendAction] = ()
    """Checkpoint directory, or random / zero; repeat --policy for several (default: random)."""
    experiment: str = "all"
    """terrain, step, trench, stair_descent, command, denoise, all, or a comma-separated list
    (split the suite over processes with --threads, then assemble with `perceptive-biped report`)."""
    episodes: int = 100
    """Episodes per condition (exactly this many, one per env)."""
    seed: int = 0
    """Seed of terrains and domain randomisation."""
    out: Path = Path("evaluation")
    """Output directory."""
    sim_backend: str = "mujoco"
    """Physics: mujoco (C, CPU threads) or warp (MuJoCo Warp; with --device cuda)."""
    device: str = "cpu"
    """Torch device of the envs and policies (cuda for the warp backend on a GPU)."""
    threads: int = 0
    """MuJoCo C threads and torch threads (0 = all cores; cores / processes when evaluations run side by side)."""
    dynamics: str = "randomized"
    """randomized: each episode's masses, damping and friction drawn from the training ranges;
    nominal: the unrandomised robot, the reference code's benchmark protocol; reference: the
    training ranges with friction drawn per geom, as the reference code trained."""


def run_evaluate(args: EvaluateArgs) -> dict:
    """Validate everything first, then run the experiments."""
    from perceptive_biped.evaluation.experiments import DYNAMICS, EXPERIMENTS, parse_experiments, run_experiment, write_outputs
    from perceptive_biped.evaluation.policies import load_eval_policy
    from perceptive_biped.evaluation.report import write_report

    try:
        names = parse_experiments(args.experiment)
    except ValueError as err:
        raise SystemExit(str(err)) from None
    if args.episodes < 2:
        raise SystemExit(f"--episodes must be >= 2, got {args.episodes}")
    if args.threads < 0:
        raise SystemExit(f"--threads must be >= 0 (0 = all cores), got {args.threads}")
    if args.dynamics not in DYNAMICS:
        raise SystemExit(f"--dynamics must be one of {DYNAMICS}, got {args.dynamics!r}")
    limit_torch_threads(args.threads)
    policies = [load_eval_policy(spec, seed=args.seed) for spec in (args.policy or ("random",))]  # fails before simulating
    results = {}
    for name in names:
        results[name] = run_experiment(name, policies, args.episodes, args.seed, args.sim_backend, args.device, args.threads, dynamics=args.dynamics)
        for path in write_outputs(results[name], args.out):
            print(path)
    if names == EXPERIMENTS:
        print(write_report(results, args.out))
    return results


@dataclasses.dataclass
class ReportArgs:
    """Assemble report.md from `evaluate` outputs: one directory, or several (say, one process per
    policy or per experiment) merged into --out with every policy side by side."""

    from_: Annotated[tuple[Path, ...], tyro.conf.UseAppendAction, tyro.conf.arg(name="from")] = ()
    """Directory with <experiment>.json files from `evaluate`; repeat for several."""
    tag: Annotated[tuple[str, ...], tyro.conf.UseAppendAction] = ()
    """Label per --from directory (give one for each, in order), appended to its policy names so
    that evaluations of the same policies at two training stages sit side by side."""
    rename: Annotated[tuple[str, ...], tyro.conf.UseAppendAction] = ()
    """``OLD=NEW``: rename policy OLD (named after its checkpoint directory, e.g. ``steps_001205248``)
    to NEW in every --from directory before merging; repeatable."""
    replace: Annotated[tuple[str, ...], tyro.conf.UseAppendAction] = ()
    """Policy name (after tagging and renaming) whose rows, per experiment, come from the last
    --from directory that holds it in that experiment, replacing those in earlier ones: splice a
    re-evaluated policy into an old report; repeatable."""
    out: Path = Path("evaluation")
    """Report directory (merged JSON, CSV and figures are rewritten here when merging)."""


def run_report(args: ReportArgs) -> Path:
    """Write ``out/report.md`` from the experiments found in the ``--from`` directories."""
    from perceptive_biped.evaluation.experiments import (
        load_results,
        merge_results,
        policies_in,
        rename_policies,
        replace_policies,
        tag_policies,
        write_outputs,
    )
    from perceptive_biped.evaluation.report import write_report

    sources = args.from_ or (args.out,)
    if args.tag and len(args.tag) != len(sources):
        raise SystemExit(f"--tag was given {len(args.tag)} time(s) for {len(sources)} --from director(ies); give one tag per --from, in order")
    resolved_sources, resolved_out = [Path(s).resolve() for s in sources], Path(args.out).resolve()
    if args.tag and resolved_out in resolved_sources:
        raise SystemExit(f"--out {args.out} is also a --from directory; with --tag, write the tagged report to a new directory")
    try:
        parts = []
        for k, source in enumerate(sources):
            found = load_results(source)
            if not found:
                raise SystemExit(f"{source}: no <experiment>.json files found; run `perceptive-biped evaluate --out {source}` first")
            parts.append(tag_policies(found, args.tag[k]) if args.tag else found)

        def held() -> set[str]:
            return set().union(*(policies_in(part) for part in parts))

        if args.rename:
            pairs = [entry.split("=") for entry in args.rename]
            if bad := [entry for entry, pair in zip(args.rename, pairs) if len(pair) != 2 or not all(name.strip() for name in pair)]:
                raise ValueError(f"--rename {bad}: give OLD=NEW, e.g. steps_001205248=student")
            names = dict(pairs)
            if missing := sorted(set(names) - held()):
                raise ValueError(f"--rename {missing}: no --from directory holds that policy")
            parts = [rename_policies(part, names) for part in parts]
        if args.replace:
            if missing := sorted(set(args.replace) - held()):
                raise ValueError(f"--replace {missing}: no --from directory holds that policy; they hold {sorted(held())}")
            parts = replace_policies(parts, set(args.replace))
        results = merge_results(parts)
    except ValueError as err:
        raise SystemExit(str(err)) from None
    if resolved_sources != [resolved_out]:
        for result in results.values():
            write_outputs(result, args.out)
    path = write_report(results, args.out)
    print(path)
    return path


@dataclasses.dataclass
class PlayArgs:
    """Render a policy walking forward at 1 m/s over a terrain (offscreen: MP4 and/or filmstrip), or
    steer it in MuJoCo's window with --interactive (w/s, a/d, q/e or the arrow/page keys; space stops)."""

    policy: str = "zero"
    """Checkpoint directory, or random / zero."""
    terrain: str = "flat"
    """A training terrain (difficulty 1) or step / trench / stair_descent."""
    video: Path | None = None
    """MP4 to write."""
    filmstrip: Path | None = None
    """PNG with a row of six frames."""
    steps: int = 300
    """Policy steps (40 Hz)."""
    show_heights: bool = False
    """Draw the height samples (coloured by their noise for a student)."""
    size: float | None = None
    """Benchmark terrain size [m]: step height, trench width or stair rise."""
    difficulty: float = 1.0
    """Curriculum difficulty in [0, 1] of a training terrain."""
    seed: int = 0
    """Seed of the terrain."""
    interactive: bool = False
    """Open MuJoCo's viewer (needs a display) and steer with the keyboard instead of rendering offscreen."""


def run_play(args: PlayArgs) -> dict:
    """Render (or open the interactive viewer) and print a summary."""
    from perceptive_biped.evaluation.play import play

    if args.interactive:
        from perceptive_biped.evaluation.viewer import interactive

        stats = dataclasses.asdict(interactive(args.policy, args.terrain, args.seed, args.size))
        print(json.dumps(stats))
        return stats
    if args.video is None and args.filmstrip is None:
        raise SystemExit("give --video out.mp4 and/or --filmstrip out.png, or --interactive for the keyboard viewer")
    result = play(args.policy, args.terrain, args.video, args.filmstrip, args.steps, args.show_heights, args.seed, args.size, difficulty=args.difficulty)
    print(json.dumps(result))
    return result


@dataclasses.dataclass
class CurvesArgs:
    """Plot a training run's curves (return, episode length, velocity reward, falls, difficulty, std)."""

    run_dir: Path
    """Run directory with progress.csv."""
    out: Path | None = None
    """PNG to write (default: RUN_DIR/training_curves.png)."""


def run_curves(args: CurvesArgs) -> Path:
    """Plot and print the path."""
    from perceptive_biped.training.curves import plot_curves

    path = plot_curves(args.run_dir, args.out)
    print(path)
    return path


def main() -> None:
    """Console entry point."""
    import sys

    if len(sys.argv) > 1 and sys.argv[1] == "train":
        run_train(sys.argv[2:])
        return
    args = tyro.extras.subcommand_cli_from_dict(
        {"demo": DemoArgs, "info": InfoArgs, "terrain-preview": TerrainPreviewArgs, "export": ExportArgs, "release": ReleaseArgs, "walk-check": WalkCheckArgs, "record-gait": RecordGaitArgs, "collect": CollectArgs, "evaluate": EvaluateArgs, "report": ReportArgs, "play": PlayArgs, "curves": CurvesArgs},
        prog="perceptive-biped",
        description="Perceptive bipedal locomotion for Cassie. Training: `perceptive-biped train teacher|baseline|student --help`.",
    )
    handlers = {DemoArgs: run_demo, InfoArgs: run_info, TerrainPreviewArgs: run_terrain_preview, ExportArgs: run_export, ReleaseArgs: run_release, WalkCheckArgs: run_walk_check, RecordGaitArgs: run_record_gait, CollectArgs: run_collect, EvaluateArgs: run_evaluate, ReportArgs: run_report, PlayArgs: run_play, CurvesArgs: run_curves}
    from perceptive_biped.training.checkpoint import CheckpointError

    try:
        handlers[type(args)](args)
    except (CheckpointError, FileNotFoundError, FileExistsError, ValueError) as err:
        raise SystemExit(f"error: {err}") from None


if __name__ == "__main__":
    main()
