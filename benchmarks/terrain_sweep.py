"""Success on one training terrain across curriculum difficulties, with how the falls ended.

    python benchmarks/terrain_sweep.py --policy checkpoints/student --terrain squares \
        --difficulty 0.5 0.75 1.0 --episodes 100 --threads 1

The terrain experiment runs c = 1 only; this shows how far below full difficulty a policy's
success holds, and whether its falls are tipping over or the pelvis-height criterion catching a
level pelvis over higher ground (:mod:`perceptive_biped.evaluation.terrain_sweep`).
``--dynamics nominal`` runs the unrandomised robot, as the reference code's benchmark did (our
``evaluate`` draws each episode's masses, damping and friction from the training ranges);
``--dynamics reference`` draws friction per geom, as the reference code trained (a foot–terrain
contact gets the larger of two draws); ``--only damping`` (or ``mass``, ``friction``) draws that
factor alone. On squares,
c = 0.75 has the reference code's tile relief (U(0.1, 0.4) m against the paper's U(0, 0.4) m).
``--pd-target-margin-rad`` runs the policy on a robot whose PD targets may pass the joint limits by
another margin than the one it trained on (``CassieModelConfig.pd_target_margin_rad``).
``--pelvis-mass-scale 0.7 0.7`` pins the pelvis mass factor, every other draw unchanged.
``--height-noise clean`` gives a student the exact height samples (the teacher's) instead of the
noise model's ``nominal`` mode, to show what the noise costs it (``offset``, ``noisy``: those modes).
Prints a table on stderr and one JSON object on stdout.
"""

from __future__ import annotations

import argparse
import json
import sys

import torch

from perceptive_biped.evaluation.experiments import DYNAMICS
from perceptive_biped.evaluation.policies import add_pelvis_mass_scale_option, load_eval_policy, margin_argument
from perceptive_biped.evaluation.terrain_sweep import DEFAULT_TILT_RAD, HEIGHT_NOISE_MODES, RANDOMIZED_FACTORS, as_table, terrain_sweep


def main() -> None:
    """Parse options, run the sweep, print the table and JSON."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--policy", required=True, help="checkpoint directory, or zero / random")
    parser.add_argument("--terrain", default="squares")
    parser.add_argument("--difficulty", type=float, nargs="+", default=[0.5, 0.75, 1.0], help="curriculum difficulties in (0, 1]")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="MuJoCo C threads and torch threads")
    parser.add_argument("--tilt-rad", type=float, default=DEFAULT_TILT_RAD, help="roll or pitch [rad] beyond which a fall is 'tipped'")
    parser.add_argument(
        "--dynamics", choices=DYNAMICS, default="randomized",
        help="randomized: masses, damping and friction drawn per episode (as evaluate); nominal: the reference benchmark's unrandomised robot; "
        "reference: randomized with friction drawn per geom, as the reference code trained",
    )
    parser.add_argument("--only", choices=RANDOMIZED_FACTORS, help="randomise this factor alone (the others nominal)")
    parser.add_argument(
        "--pd-target-margin-rad", type=margin_argument,
        help="run the policy on a robot whose PD targets may pass the joint limits by this much [rad] (default: the one it trained on)",
    )
    parser.add_argument(
        "--height-noise", choices=HEIGHT_NOISE_MODES, default="nominal",
        help="a student's noisy heights: the noise model's nominal mode (as evaluate), offset or noisy, or clean (the exact samples)",
    )
    add_pelvis_mass_scale_option(parser)
    args = parser.parse_args()
    torch.set_num_threads(max(args.threads, 1))
    policy = load_eval_policy(args.policy, seed=args.seed)
    if args.pd_target_margin_rad is not None:
        policy.pd_target_margin_rad = args.pd_target_margin_rad
    result = terrain_sweep(
        policy, args.terrain, tuple(args.difficulty), args.episodes, args.seed, args.threads, args.tilt_rad,
        dynamics=args.dynamics, only=args.only, pelvis_mass_scale=args.pelvis_mass_scale, height_noise=args.height_noise,
    )
    print(as_table(result), file=sys.stderr)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
