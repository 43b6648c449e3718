"""Does a perceptive policy use its heights? Pass rates with real, median-flattened and flat heights.

    python benchmarks/height_ablation.py --policy checkpoints/teacher --episodes 50 --threads 1

Runs each obstacle condition (default: 15 and 20 cm steps, a 12 cm stair descent, a 30 cm
trench) with the policy's own heights, with each foot's samples replaced by their median (terrain
shape removed, ground height kept) and with flat-ground samples
(:mod:`perceptive_biped.evaluation.ablation`). Prints a table on stderr and one JSON object on
stdout; each of its rows gives the pass rate per tercile of every randomisation factor
(``pass_by_factor``). ``--mode real --sim-hz 1000`` against the default 2000 checks how much a policy trained at
1 kHz loses at the evaluation's 2 kHz physics; a blind policy runs in ``real`` mode only.
``--pd-target-margin-rad`` runs the policy on a robot whose PD targets may pass the joint limits by
another margin than the one it trained on (``CassieModelConfig.pd_target_margin_rad``).
``--pelvis-mass-scale 0.6 0.6`` pins the pelvis mass factor (every other draw, terrain and noise
unchanged for the same seed): an intervention on the pelvis mass alone.
"""

from __future__ import annotations

import argparse
import json
import sys

import torch

from perceptive_biped.evaluation.ablation import ABLATIONS, DEFAULT_CONDITIONS, as_table, height_ablation
from perceptive_biped.evaluation.policies import add_pelvis_mass_scale_option, load_eval_policy, margin_argument


def parse_condition(text: str) -> tuple[str, float]:
    """``step:0.2`` → ("step", 0.2)."""
    name, _, size = text.partition(":")
    try:
        return name, float(size)
    except ValueError:
        raise argparse.ArgumentTypeError(f"condition {text!r} must be OBSTACLE:SIZE_M, e.g. step:0.2") from None


def main() -> None:
    """Parse options, run the ablation, print the table and JSON."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--policy", required=True, help="teacher or student checkpoint directory")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="MuJoCo C threads and torch threads")
    parser.add_argument("--condition", type=parse_condition, action="append", help="OBSTACLE:SIZE_M, repeatable")
    parser.add_argument("--mode", choices=ABLATIONS, action="append", help="ablation modes (default: all; a blind policy: real)")
    parser.add_argument("--sim-hz", type=float, default=2000.0, help="physics rate [Hz]; the evaluation's is 2000")
    parser.add_argument(
        "--pd-target-margin-rad", type=margin_argument,
        help="run the policy on a robot whose PD targets may pass the joint limits by this much [rad] (default: the one it trained on)",
    )
    add_pelvis_mass_scale_option(parser)
    args = parser.parse_args()
    torch.set_num_threads(max(args.threads, 1))
    policy = load_eval_policy(args.policy, seed=args.seed)
    if args.pd_target_margin_rad is not None:
        policy.pd_target_margin_rad = args.pd_target_margin_rad
    result = height_ablation(
        policy, tuple(args.condition or DEFAULT_CONDITIONS), tuple(args.mode or ABLATIONS), args.episodes, args.seed, args.threads, args.sim_hz,
        args.pelvis_mass_scale,
    )
    print(as_table(result), file=sys.stderr)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
