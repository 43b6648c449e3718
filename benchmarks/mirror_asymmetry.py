"""How left–right asymmetric a policy is, and how its mirror image walks.

    python benchmarks/mirror_asymmetry.py --policy resume/flat_teacher_lateral_0.75 --episodes 16

For each command (forward 1 m/s, left and right 0.5 m/s by default) and each policy π, two runs
of the walk check's seeded, domain-randomised flat episodes:

* ``pi``: π walks; alongside, a second copy of π (its own LSTM state) reads the mirrored
  observations. ``mirror_mse`` is the mean over live steps and the 10 actions of
  (π(M_o o) − M_a π(o))² [unit action²]: the recurrent mirror loss (``training.mirror``) on
  on-policy data, 0 for a perfectly symmetric policy.
* ``mirrored``: the mirror image M_a π(M_o ·) walks. It is what π does under the mirrored
  command, reflected, so with exact mirror maps its ``left`` equals π's ``right`` up to the
  randomisation draws and the height-field triangulation (which is not mirror-symmetric); its
  ``forward`` against π's ``forward`` shows the asymmetry in walking terms.

Prints one JSON object: per policy and command, ``no_fall_fraction``, ``mean_speed_m_s`` along the
command and, for ``pi``, ``mirror_mse``.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from perceptive_biped.env.mirror import mirror_actions, mirror_observations
from perceptive_biped.evaluation.episodes import WALK_CHECK_COMMANDS, run_episodes, walk_check_env
from perceptive_biped.evaluation.policies import load_eval_policy


class MirroredPolicy:
    """M_a π(M_o o): the mirror image of an :class:`~perceptive_biped.evaluation.policies.EvalPolicy`."""

    def __init__(self, policy):
        self.policy = policy
        self.groups, self.pd_target_margin_rad = policy.groups, policy.pd_target_margin_rad

    def to(self, device):
        """Move the wrapped policy; returns self."""
        self.policy.to(device)
        return self

    def reset(self, num_envs: int) -> None:
        """Fresh recurrent state."""
        self.policy.reset(num_envs)

    def act(self, obs):
        """Mirrored actions (N, 10) for observations of every env."""
        return mirror_actions(self.policy.act(mirror_observations(obs, self.groups)))


class ShadowedPolicy:
    """π acting, with a second copy of π reading the mirrored observations and the squared
    mirror error of every step recorded."""

    def __init__(self, policy, shadow):
        self.policy, self.shadow = policy, shadow
        self.groups, self.pd_target_margin_rad = policy.groups, policy.pd_target_margin_rad
        self.errors: list[torch.Tensor] = []

    def to(self, device):
        """Move both copies; returns self."""
        self.policy.to(device)
        self.shadow.to(device)
        return self

    def reset(self, num_envs: int) -> None:
        """Fresh recurrent state for both copies and no recorded errors."""
        self.policy.reset(num_envs)
        self.shadow.reset(num_envs)
        self.errors = []

    def act(self, obs):
        """π's actions; records ((π(M o) − M π(o))², mean over actions) per env."""
        actions = self.policy.act(obs)
        mirrored = self.shadow.act(mirror_observations(obs, self.groups))
        self.errors.append((mirrored - mirror_actions(actions)).pow(2).mean(dim=-1))
        return actions


def measure(spec: str, commands: dict[str, tuple[float, float, float]], episodes: int, seed: int) -> dict:
    """The two runs of the module docstring for one policy."""
    result = {}
    for name, command in commands.items():
        unit = tuple(float(np.sign(c)) for c in command)
        row = {}
        for label in ("pi", "mirrored"):
            policy = load_eval_policy(spec)
            actor = ShadowedPolicy(policy, load_eval_policy(spec)) if label == "pi" else MirroredPolicy(policy)
            env = walk_check_env(actor, episodes, seed)
            profile = np.tile(command, (env.max_episode_length, 1))
            outcome = run_episodes(actor, env, command_profile=profile, along=unit, record=True)
            row[label] = {"no_fall_fraction": float(outcome.success.mean()), "mean_speed_m_s": float(outcome.mean_speed.mean())}
            if label == "pi":
                alive = torch.as_tensor(np.stack(outcome.trace["alive"]))
                errors = torch.stack(actor.errors)[: len(alive)]
                row[label]["mirror_mse"] = float(errors[alive].mean())
        result[name] = row
    return result


def main() -> None:
    """Parse options, measure, print JSON."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--policy", action="append", required=True, help="checkpoint or run directory (repeatable)")
    parser.add_argument("--episodes", type=int, default=16)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--speed", type=float, default=0.5, help="sideways and backward speed [m/s]; forward is 1 m/s")
    parser.add_argument("--commands", default="forward,left,right", help=f"comma-separated, from {sorted(WALK_CHECK_COMMANDS)}")
    args = parser.parse_args()
    if args.episodes < 1:
        raise SystemExit(f"--episodes must be >= 1, got {args.episodes}")
    names = args.commands.split(",")
    unknown = [n for n in names if n not in WALK_CHECK_COMMANDS]
    if unknown:
        raise SystemExit(f"unknown commands {unknown}; allowed: {sorted(WALK_CHECK_COMMANDS)}")
    commands = {
        n: tuple((1.0 if n == "forward" else args.speed) * c for c in WALK_CHECK_COMMANDS[n]) for n in names
    }
    torch.set_num_threads(1)
    report = {"episodes": args.episodes, "seed": args.seed, "commands": commands}
    report["policies"] = {spec: measure(spec, commands, args.episodes, args.seed) for spec in args.policy}
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
