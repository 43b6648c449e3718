"""How much weight an actor gives each flat input group: the first LSTM layer's input columns.

    python benchmarks/input_column_weights.py runs/tfs50/checkpoints/iter_006413 \\
        --group friction --low 0.5 --high 1.1

For every checkpoint directory (``config.json`` + ``policy.safetensors``) prints one JSON object per
line: per flat actor group (``proprioception``, ``friction``...) the mean |w| and the mean and
smallest per-column L2 norm of its columns of ``rnn.rnn.weight_ih_l0``. With ``--group G --low L
--high H`` it adds, for that one-column group, the largest and mean shift of an LSTM gate's
pre-activation when the raw input moves from L to H (both in the input's own unit, e.g. the
friction factor): |w| · (H − L) / σ, σ the observation normaliser's std for that column (1 without a
normaliser). That is how ``docs/measurements/friction_actor_input/`` measured whether the teacher
reads the friction factor.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from safetensors.numpy import load_file

from perceptive_biped.policies.models import HEIGHT_GROUPS, flat_group_columns

INPUT_WEIGHTS = "rnn.rnn.weight_ih_l0"


def column_weights(checkpoint: Path, group: str | None = None, low: float | None = None, high: float | None = None) -> dict:
    """Weight statistics of ``checkpoint``'s actor input columns per flat group (dimensionless).

    Raises ValueError naming the checkpoint when it has no recurrent actor, or when ``group`` is not
    a one-column flat group of its actor.
    """
    config = json.loads((checkpoint / "config.json").read_text())
    tensors = load_file(str(checkpoint / "policy.safetensors"))
    if INPUT_WEIGHTS not in tensors:
        raise ValueError(f"{checkpoint}: no {INPUT_WEIGHTS!r} in policy.safetensors (not a recurrent actor)")
    weights = tensors[INPUT_WEIGHTS]
    groups, dims = config["obs_groups"]["actor"], config["group_dims"]
    flat = [g for g in groups if g not in HEIGHT_GROUPS]
    out: dict = {"checkpoint": str(checkpoint), "groups": {}}
    for name in flat:
        block = weights[:, flat_group_columns(groups, [name], dims)]
        norms = np.linalg.norm(block, axis=0)
        out["groups"][name] = {
            "columns": block.shape[1],
            "mean_abs_weight": float(np.abs(block).mean()),
            "mean_column_l2": float(norms.mean()),
            "min_column_l2": float(norms.min()),
        }
    if group is not None:
        if group not in flat or dims[group] != 1:
            raise ValueError(f"{checkpoint}: --group {group!r} must be a one-column flat group of the actor; its flat groups are {flat}")
        if low is None or high is None:
            raise ValueError("--group needs --low and --high, the raw input range to measure the gate shift over")
        (column,) = flat_group_columns(groups, [group], dims)
        std_key = "obs_normalizer._std"
        std = float(tensors[std_key].reshape(-1)[column]) if std_key in tensors else 1.0
        abs_column = np.abs(weights[:, column])
        span = abs(high - low) / std
        out["gate_shift"] = {
            "group": group, "low": low, "high": high, "normaliser_std": std,
            "max": float(abs_column.max() * span), "mean": float(abs_column.mean() * span),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    """Print one JSON line of column-weight statistics per checkpoint; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoints", nargs="+", type=Path, help="checkpoint directories")
    parser.add_argument("--group", help="a one-column flat group to measure the gate shift of (e.g. friction)")
    parser.add_argument("--low", type=float, help="low end of that input's raw range")
    parser.add_argument("--high", type=float, help="high end of that input's raw range")
    args = parser.parse_args(argv)
    for checkpoint in args.checkpoints:
        try:
            print(json.dumps(column_weights(checkpoint, args.group, args.low, args.high)))
        except (OSError, ValueError, KeyError) as error:
            print(f"error: {error}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
