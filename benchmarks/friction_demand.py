"""How much friction a policy's gait asks of each terrain: |F_t| / F_n at its stance contacts.

    python benchmarks/friction_demand.py --policy checkpoints/student --terrain flat hills squares \
        --episodes 16 --threads 1

Runs the nominal robot by default (μ = 1 at every foot–terrain contact), so the ratios are what
the gait uses when nothing slides; the share above μ = 0.5 … 0.9 is the share of stance contacts
that would need more friction than our friction factor × μ leaves them
(:mod:`perceptive_biped.evaluation.contact_friction`). Beside them it reports what the
``friction_demand`` reward term sees at the same steps: its ratio percentiles and its charge per
step at weight 1. Prints a table on stderr and one JSON object (a list of per-terrain results) on
stdout.
"""

from __future__ import annotations

import argparse
import json
import sys

import torch

from perceptive_biped.evaluation.contact_friction import DEFAULT_FRICTION_LEVELS, friction_demand
from perceptive_biped.evaluation.experiments import DYNAMICS
from perceptive_biped.evaluation.policies import load_eval_policy


def main() -> None:
    """Parse options, measure each terrain, print the table and JSON."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--policy", required=True, help="checkpoint directory, or zero / random")
    parser.add_argument("--terrain", nargs="+", default=["flat", "hills"])
    parser.add_argument("--difficulty", type=float, default=1.0, help="curriculum difficulty in [0, 1]")
    parser.add_argument("--episodes", type=int, default=16)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="MuJoCo C threads and torch threads")
    parser.add_argument("--dynamics", choices=DYNAMICS, default="nominal", help="evaluation dynamics (default: the nominal robot, μ = 1)")
    parser.add_argument("--min-normal-n", type=float, default=50.0, help="normal force [N] from which a contact counts as stance")
    args = parser.parse_args()
    torch.set_num_threads(max(args.threads, 1))
    policy = load_eval_policy(args.policy, seed=args.seed)
    results = [
        friction_demand(policy, terrain, args.difficulty, args.episodes, args.seed, args.threads, args.dynamics, args.min_normal_n)
        for terrain in args.terrain
    ]
    levels = [f"{mu:g}" for mu in DEFAULT_FRICTION_LEVELS]
    print(f"{policy.name}, {args.dynamics} dynamics, c = {args.difficulty:g}; share of stance contacts with |F_t|/F_n above μ", file=sys.stderr)
    print(f"{'terrain':>16} samples success median   p90  " + " ".join(f"{mu:>5}" for mu in levels) + "  reward: median   p90 charge/step", file=sys.stderr)
    for result in results:
        percentiles = result["ratio_percentiles"] or {"50": float("nan"), "90": float("nan")}
        shares = " ".join(f"{100 * (result['share_above'][mu] or 0.0):4.1f}%" for mu in levels)
        estimate = result["reward_estimate"]
        estimated = estimate["ratio_percentiles"] or {"50": float("nan"), "90": float("nan")}
        charge = float("nan") if estimate["charge_per_step"] is None else estimate["charge_per_step"]
        print(
            f"{result['terrain']:>16} {result['stance_samples']:7d} {100 * result['success_rate']:6.0f}% "
            f"{percentiles['50']:6.3f} {percentiles['90']:5.3f}  {shares}  {estimated['50']:14.3f} {estimated['90']:5.3f} {charge:11.3f}",
            file=sys.stderr,
        )
    print(json.dumps(results))


if __name__ == "__main__":
    main()
