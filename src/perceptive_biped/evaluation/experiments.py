"""The paper's experiments: terrain, step, trench, stair descent, command following, denoising.

Each experiment runs exactly N episodes per condition (one per env, in parallel), forward at
1 m/s unless stated, at 2 kHz physics; episodes differ by their domain randomisation (seeded), and
students see the nominal noise mode. Results are rows with ``policy``, ``condition``, ``episodes``,
``success_rate``/``success_sem``, ``pass_rate``/``pass_sem`` (None where there is no obstacle),
``mean_speed``/``speed_sem`` [m/s] and ``mean_abs_torque``/``torque_sem`` [N·m].
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import json
import time
import warnings
from pathlib import Path

import numpy as np

from perceptive_biped.env.cassie_env import CassieEnv
from perceptive_biped.env.config import DomainRandomizationConfig
from perceptive_biped.evaluation.episodes import evaluation_env_config, run_episodes
from perceptive_biped.evaluation.policies import EvalPolicy
from perceptive_biped.sensing.noise import NOISE_MODES, HeightNoiseConfig
from perceptive_biped.terrain.benchmark import stair_descent_terrain, step_terrain, trench_terrain
from perceptive_biped.terrain.generators import generate_terrain

EXPERIMENTS = ("terrain", "step", "trench", "stair_descent", "command", "denoise")
TERRAINS = ("hills", "edges", "quantized_hills", "squares", "stairs", "flat")
STEP_HEIGHTS_M = tuple(round(0.05 * k, 2) for k in range(1, 11))
TRENCH_WIDTHS_M = tuple(round(0.05 * k, 2) for k in range(1, 11))
STAIR_RISES_M = tuple(round(0.06 + 0.02 * k, 2) for k in range(8))
COMMAND_AXES = ("v_x", "v_y", "omega_z")
DYNAMICS = ("randomized", "nominal", "reference")
"""Robot dynamics of an evaluation: masses, damping and friction drawn per episode from the
training ranges; the nominal robot; or the training ranges with the reference code's per-geom
friction draws (see :func:`run_experiment`)."""


def randomization_for(dynamics: str) -> tuple[bool, DomainRandomizationConfig | None]:
    """(randomise?, ranges or None for the training ones) of evaluation ``dynamics``."""
    if dynamics not in DYNAMICS:
        raise ValueError(f"unknown dynamics {dynamics!r}; allowed: {DYNAMICS}")
    if dynamics == "reference":
        return True, DomainRandomizationConfig(friction_draw="per_geom")
    return dynamics == "randomized", None


@dataclasses.dataclass(frozen=True)
class SimChoice:
    """Physics an experiment runs on: backend (``mujoco``/``warp``), torch device, MuJoCo C
    threads (0 = all cores; give cores / processes when several evaluations share a machine) and
    physics rate [Hz] (the paper's 2 kHz; other rates only for sensitivity checks) and dynamics."""

    backend: str = "mujoco"
    device: str = "cpu"
    threads: int = 0
    sim_hz: float = 2000.0
    randomize: bool = True
    """Draw each episode's masses, damping and friction from the training ranges (``randomized``
    dynamics, the default); False runs the nominal robot, as the reference code's benchmark did."""
    randomization: DomainRandomizationConfig | None = None
    """Other ranges to draw from when ``randomize`` is on (None: the training ranges)."""


def parse_experiments(spec: str) -> tuple[str, ...]:
    """``all``, one experiment name or a comma-separated list → experiment names in suite order.

    Raises ValueError naming the unknown entries and the allowed names.
    """
    names = [part.strip() for part in spec.split(",") if part.strip()]
    if names == ["all"]:
        return EXPERIMENTS
    unknown = [n for n in names if n not in EXPERIMENTS]
    if unknown or not names:
        raise ValueError(f"unknown experiment(s) {unknown or [spec]}; allowed: {EXPERIMENTS + ('all',)} or a comma-separated list")
    return tuple(n for n in EXPERIMENTS if n in names)


def dynamics_of(result: dict) -> str:
    """The dynamics an experiment result ran under; results written before the option existed
    ran ``randomized``."""
    return result.get("dynamics", "randomized")


def merge_results(parts: list[dict[str, dict]]) -> dict[str, dict]:
    """Merge experiment results of separate ``evaluate`` runs (e.g. one process per policy or per
    experiment) into one result per experiment with every policy's rows side by side.

    Runs of the same experiment must share ``episodes``, ``seed`` and dynamics and hold different
    policies (a ValueError names the clash); ``wall_s`` is summed.
    """
    merged: dict[str, dict] = {}
    for part in parts:
        for name, result in part.items():
            if name not in merged:
                merged[name] = copy.deepcopy(result)
                continue
            into = merged[name]
            for key, ours, theirs in (
                ("episodes", into.get("episodes"), result.get("episodes")),
                ("seed", into.get("seed"), result.get("seed")),
                ("dynamics", dynamics_of(into), dynamics_of(result)),
            ):
                if ours != theirs:
                    raise ValueError(f"cannot merge {name} results with {key} {ours} and {theirs}")
            policies = {r["policy"] for r in into["results"]} | set(into.get("denoise", {}))
            clash = policies & ({r["policy"] for r in result["results"]} | set(result.get("denoise", {})))
            if clash:
                raise ValueError(f"cannot merge {name} results: policy {sorted(clash)} appears in more than one run")
            into["results"] += result["results"]
            if result.get("denoise"):
                into.setdefault("denoise", {}).update(result["denoise"])
            into["wall_s"] = round(into["wall_s"] + result["wall_s"], 1)
    return {name: merged[name] for name in EXPERIMENTS if name in merged}


def replace_policies(parts: list[dict[str, dict]], policies: set[str]) -> list[dict[str, dict]]:
    """Copies of ``parts`` (results of separate ``evaluate`` runs, in order) in which each policy
    in ``policies`` keeps, per experiment, only the rows of the last part holding it in that
    experiment: a re-evaluated policy, split over runs by experiment, replaces its old rows."""
    replaced = []
    for k, part in enumerate(parts):
        kept = {}
        for name, result in part.items():
            later = set().union(*(policies_in({name: other[name]}) for other in parts[k + 1 :] if name in other))
            kept.update(drop_policies({name: result}, set(policies) & policies_in({name: result}) & later))
        replaced.append(kept)
    return replaced


def rename_policies(results: dict[str, dict], names: dict[str, str]) -> dict[str, dict]:
    """A copy of ``results`` with each policy in ``names`` renamed to its value (rows and denoise
    entries); other policies keep their names."""
    renamed = copy.deepcopy(results)
    for result in renamed.values():
        for row in result["results"]:
            row["policy"] = names.get(row["policy"], row["policy"])
        if result.get("denoise"):
            result["denoise"] = {names.get(policy, policy): data for policy, data in result["denoise"].items()}
    return renamed


def tag_policies(results: dict[str, dict], tag: str) -> dict[str, dict]:
    """A copy of ``results`` with every policy renamed ``"<policy> <tag>"`` (rows and denoise
    entries), so that two evaluations of the same policy names — say two training stages — can be
    merged side by side. Raises ValueError for an empty or blank tag."""
    if not tag.strip():
        raise ValueError(f"tag {tag!r} is empty; give a short label such as '2.44M'")
    return rename_policies(results, {policy: f"{policy} {tag}" for policy in policies_in(results)})


def policies_in(results: dict[str, dict]) -> set[str]:
    """Policy names with rows or denoise entries in ``results``."""
    names = {row["policy"] for result in results.values() for row in result["results"]}
    return names | {policy for result in results.values() for policy in result.get("denoise", {})}


def drop_policies(results: dict[str, dict], policies: set[str]) -> dict[str, dict]:
    """A copy of ``results`` without the rows and denoise entries of ``policies``, so that a
    re-evaluated policy can replace its old rows in a merged report; experiments left with no
    rows are left out. Raises ValueError naming a policy that no experiment holds."""
    present = policies_in(results)
    missing = sorted(set(policies) - present)
    if missing:
        raise ValueError(f"cannot drop {missing}: not in these results, which hold {sorted(present)}")
    kept = {}
    for name, result in results.items():
        result = copy.deepcopy(result)
        result["results"] = [row for row in result["results"] if row["policy"] not in policies]
        if result.get("denoise"):
            result["denoise"] = {p: data for p, data in result["denoise"].items() if p not in policies}
        if result["results"] or result.get("denoise"):
            kept[name] = result
    return kept


def load_results(out_dir: Path) -> dict[str, dict]:
    """Experiment results written by :func:`write_outputs` in ``out_dir`` (``<experiment>.json``),
    in suite order; experiments without a file are skipped."""
    results = {}
    for name in EXPERIMENTS:
        path = Path(out_dir) / f"{name}.json"
        if path.exists():
            try:
                results[name] = json.loads(path.read_text())
            except json.JSONDecodeError as err:
                raise ValueError(f"{path} is not valid JSON: {err}") from err
    return results


def command_profile(axis: str, steps: int = 300) -> np.ndarray:
    """The paper's profiles (T, 3): v_x and v_y +1 for steps 50–179 and −1 for 180–249;
    ω_z +1 for 50–149 and −1 for 150–249; zero otherwise."""
    profile = np.zeros((steps, 3))
    column = COMMAND_AXES.index(axis)
    if axis == "omega_z":
        profile[50:150, column], profile[150:250, column] = 1.0, -1.0
    else:
        profile[50:180, column], profile[180:250, column] = 1.0, -1.0
    return profile


def _env_for(
    policy: EvalPolicy,
    episodes: int,
    seed: int,
    mode: str = "nominal",
    extra_groups: tuple[str, ...] = (),
    sim: SimChoice = SimChoice(),
) -> CassieEnv:
    groups = tuple(dict.fromkeys(policy.groups + ("proprioception",) + extra_groups))
    # the robot the policy trained on: how far its PD targets may pass the joint limits
    config = evaluation_env_config(
        episodes, seed, groups, sim_hz=sim.sim_hz, randomize=sim.randomize, sim_backend=sim.backend, device=sim.device, num_threads=sim.threads,
        pd_target_margin_rad=policy.pd_target_margin_rad,
    )
    if sim.randomize and sim.randomization is not None:
        config = dataclasses.replace(config, randomization=dataclasses.replace(sim.randomization, enabled=True))
    if "noisy_heights" in groups:
        # "clean": the student reads the exact samples, to tell what the noise model costs it
        noise = HeightNoiseConfig(enabled=False) if mode == "clean" else HeightNoiseConfig(forced_mode=mode, redraw_during_episode=False)
        config = dataclasses.replace(config, height_noise=noise)
    return CassieEnv(config, auto_reset=False)


def _row(policy: EvalPolicy, condition, results) -> dict:
    summary = results.summary()
    return {
        "policy": policy.name,
        "kind": policy.kind,
        "condition": condition,
        "pd_target_margin_rad": policy.pd_target_margin_rad,
        "pass_rate": None,
        "pass_sem": None,
        **summary,
    }


def run_experiment(
    name: str,
    policies: list[EvalPolicy],
    episodes: int = 100,
    seed: int = 0,
    sim_backend: str = "mujoco",
    device: str = "cpu",
    threads: int = 0,
    progress: bool = True,
    dynamics: str = "randomized",
) -> dict:
    """Run experiment ``name`` for every policy on ``sim_backend`` physics (``threads`` MuJoCo C
    threads, 0 = all cores) with env and policy on ``device``; returns ``{"results": rows, ...}``.
    ``dynamics`` is one of ``DYNAMICS``: ``randomized`` draws each episode's masses, damping and
    friction from the training ranges, ``nominal`` runs the unrandomised robot (the reference
    benchmark's protocol; a deterministic policy's episodes on one obstacle then differ by
    floating-point rounding only, a student's also by its height noise), ``reference`` draws from
    the training ranges with friction per geom, as the reference code trained (the foot–terrain
    contact gets the larger of two draws). ``progress`` shows a bar over (policy, condition)
    pairs on stderr."""
    from tqdm import tqdm

    randomize, ranges = randomization_for(dynamics)
    sim = SimChoice(sim_backend, device, threads, randomize=randomize, randomization=ranges)
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; allowed: {EXPERIMENTS + ('all',)}")
    if episodes < 2:
        raise ValueError(f"episodes must be >= 2 (standard errors need two), got {episodes}")
    start = time.perf_counter()
    rows, extra = [], {}
    obstacles = {"step": (step_terrain, STEP_HEIGHTS_M), "trench": (trench_terrain, TRENCH_WIDTHS_M), "stair_descent": (stair_descent_terrain, STAIR_RISES_M)}
    conditions = {"terrain": TERRAINS, "command": COMMAND_AXES, **{key: values for key, (_, values) in obstacles.items()}}
    runs = len(policies) * len(conditions[name]) if name in conditions else sum(p.kind == "student" for p in policies)
    bar = tqdm(total=runs, desc=name, unit="condition", disable=not progress, leave=False)
    for policy in policies:
        if name == "denoise":
            if policy.kind != "student":
                continue
            extra.setdefault("denoise", {})[policy.name] = _denoise(policy, episodes, seed, sim)
            bar.update()
            continue
        env = _env_for(policy, episodes, seed, sim=sim)
        field = env.config.model.height_field
        if name == "terrain":
            for terrain in TERRAINS:
                heights = np.stack([generate_terrain(terrain, np.random.default_rng([seed, i]), field, 1.0) for i in range(episodes)])
                rows.append(_row(policy, terrain, run_episodes(policy, env, heights)))
                bar.update()
        elif name in obstacles:
            build, values = obstacles[name]
            for value in values:
                obstacle = build(value, field)
                rows.append(_row(policy, value, run_episodes(policy, env, obstacle.heights, obstacle.far_edge_x_m)))
                bar.update()
        elif name == "command":
            heights = np.stack([generate_terrain("squares", np.random.default_rng([seed, i]), field, 1.0) for i in range(episodes)])
            for axis in COMMAND_AXES:
                results = run_episodes(policy, env, heights, command_profile=command_profile(axis, env.max_episode_length), record=True)
                trace = results.trace
                column = COMMAND_AXES.index(axis)
                alive = trace["alive"]
                actual = np.where(alive, trace["actual"][..., column], np.nan)
                row = _row(policy, axis, results)
                row["time_s"] = (np.arange(len(alive)) * env.policy_dt_s).tolist()
                row["commanded"] = trace["commanded"][:, 0, column].tolist()
                with warnings.catch_warnings():  # steps after every episode ended have no data
                    warnings.simplefilter("ignore", RuntimeWarning)
                    mean, std = np.nanmean(actual, axis=1), np.nanstd(actual, axis=1)
                row["actual_mean"] = [None if np.isnan(v) else float(v) for v in mean]
                row["actual_std"] = [None if np.isnan(v) else float(v) for v in std]
                rows.append(row)
                bar.update()
    bar.close()
    return {"experiment": name, "episodes": episodes, "seed": seed, "dynamics": dynamics, "wall_s": round(time.perf_counter() - start, 1), "results": rows, **extra}


def _denoise(policy: EvalPolicy, episodes: int, seed: int, sim: SimChoice = SimChoice()) -> dict:
    """Noisy vs reconstructed vs clean heights along a stair descent, and the error per noise mode."""
    out = {"error_per_mode_m": {}}
    for mode in NOISE_MODES:
        env = _env_for(policy, episodes, seed, mode, extra_groups=("heights",), sim=sim)
        policy.to(env.device)
        terrain = stair_descent_terrain(0.12, env.config.model.height_field)
        env.set_terrain(np.arange(episodes), np.repeat(terrain.heights[None], episodes, 0))
        obs = env.reset()
        policy.reset(episodes)
        errors, series = [], {"noisy": [], "reconstruction": [], "clean": []}
        alive = np.ones(episodes, bool)
        for _ in range(env.max_episode_length):
            actions = policy.act(obs)
            reconstruction = policy.last_outputs["reconstruction"].cpu().numpy()
            clean = obs["heights"].cpu().numpy()
            errors.append(np.sqrt(((reconstruction - clean) ** 2).mean(-1))[alive])
            if mode == "nominal":
                point = 2  # the left foot's inner-ring sample straight ahead
                series["noisy"].append(float(obs["noisy_heights"][0, point]))
                series["reconstruction"].append(float(reconstruction[0, point]))
                series["clean"].append(float(clean[0, point]))
            obs, _, dones, _ = env.step(actions)
            alive &= ~dones.cpu().numpy()
            if not alive.any():
                break
        out["error_per_mode_m"][mode] = float(np.concatenate(errors).mean())
        if mode == "nominal":
            out["trace_left_foot_forward_point"] = series
    return out


def write_outputs(result: dict, out_dir: Path) -> list[Path]:
    """Write ``<experiment>.json``, ``.csv`` and figures (PNG and SVG); returns the paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    name = result["experiment"]
    paths = [out_dir / f"{name}.json"]
    paths[0].write_text(json.dumps(result, indent=2))
    scalar_keys = ["policy", "kind", "condition", "episodes", "success_rate", "success_sem", "pass_rate", "pass_sem", "mean_speed", "speed_sem", "mean_abs_torque", "torque_sem", "mean_length_steps"]
    csv_path = out_dir / f"{name}.csv"
    with open(csv_path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=scalar_keys, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(result["results"])
    paths.append(csv_path)
    from perceptive_biped.evaluation.figures import plot_experiment

    paths += plot_experiment(result, out_dir)
    return paths
