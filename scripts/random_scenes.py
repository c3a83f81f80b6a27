#!/usr/bin/env python3
"""Write scenes generated at random as config files (the default config with another scene).

    python scripts/random_scenes.py --seed S --count K [--out DIR]

Each file DIR/random_<seed>_<i>.yaml holds the `scene` section of one scene from
`eyehand_casadi.scenes.random_scene` (hands at the bottom, target at the top, two gates at
different heights near the hands' straight paths) and is validated by loading it.  Solve one with
`eyehand-solve --config DIR/random_0_00.yaml`; check the search on them with
`python scripts/dense_search.py --random K --seed S` (a wrapper over `eyehand-sweep`, job `dense`).
"""
import argparse
import sys
from pathlib import Path

import yaml

from eyehand_casadi.config import ConfigError, load_config
from eyehand_casadi.io import write_bytes_atomic
from eyehand_casadi.scenes import random_scenes


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--count", type=int, default=10)
    ap.add_argument("--out", default="configs/random")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for i, scene in enumerate(random_scenes(args.seed, args.count)):
        path = out / f"random_{args.seed}_{i:02d}.yaml"
        text = f"# Random scene {i} of seed {args.seed} (scripts/random_scenes.py)\n" + yaml.safe_dump({"scene": scene}, sort_keys=False, default_flow_style=None)
        write_bytes_atomic(path, text.encode())
        try:
            load_config(path)
        except ConfigError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
