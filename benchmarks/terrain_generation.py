"""Cost of terrain generation: per field and type, and per env reset (generation + upload).

    python benchmarks/terrain_generation.py --repeats 20

Prints one JSON object: milliseconds per generated 321 × 321 field for each terrain type, and
milliseconds per reset env when a 64-env batch regenerates its terrain at difficulty 1.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from perceptive_biped.env import CassieEnv, EnvConfig
from perceptive_biped.robot import HeightFieldConfig
from perceptive_biped.terrain.curriculum import TerrainConfig
from perceptive_biped.terrain.generators import TERRAIN_TYPES, generate_terrain


def main() -> None:
    """Time every generator, then whole-batch resets with terrain regeneration."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--num-envs", type=int, default=64)
    args = parser.parse_args()
    torch.set_num_threads(1)
    field, rng = HeightFieldConfig(), np.random.default_rng(0)
    per_type = {}
    for name in TERRAIN_TYPES:
        start = time.perf_counter()
        for _ in range(args.repeats):
            generate_terrain(name, rng, field, 1.0)
        per_type[name] = round(1e3 * (time.perf_counter() - start) / args.repeats, 3)
    env = CassieEnv(
        EnvConfig(num_envs=args.num_envs, num_threads=2, terrain=TerrainConfig(curriculum="fixed", fixed_difficulty=1.0))
    )
    resets = max(1, args.repeats // 4)
    start = time.perf_counter()
    for _ in range(resets):
        env.reset()
    per_reset_env = 1e3 * (time.perf_counter() - start) / (resets * args.num_envs)
    print(
        json.dumps(
            {
                "generate_ms_per_field": per_type,
                "reset_ms_per_env_with_terrain": round(per_reset_env, 3),
                "field_vertices": field.num_vertices,
                "num_envs": args.num_envs,
            }
        )
    )


if __name__ == "__main__":
    main()
