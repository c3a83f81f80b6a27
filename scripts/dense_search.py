#!/usr/bin/env python3
"""Check the search against a dense random one: a thin wrapper over eyehand-sweep (job `dense`).

    python scripts/dense_search.py [--config FILE ...] [--shipped] [--random K --seed S]
                                   [--starts 200] [--set KEY=VALUE ...] [--out DIR] [--markdown FILE]

Writes a sweep spec like sweeps/dense.yaml for the scenes asked for (`--config` files,
`--shipped`: the 12 scenes configs/scenes/NN_*.yaml, `--random K`: scenes of
`eyehand_casadi.scenes.random_scenes(S, K)`; default --shipped), runs it with
`eyehand-sweep SPEC --out DIR --resume` and writes its report (`eyehand-sweep report DIR`:
dense.md, dense.csv; studies/dense.py says what is checked).  Exit 0 when every
scene passes.
"""
import argparse
import shutil
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sweep_wrapper import ROOT, run_spec  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", action="append", default=[])
    ap.add_argument("--shipped", action="store_true")
    ap.add_argument("--random", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--starts", type=int, default=200)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--out", default="runs/dense")
    ap.add_argument("--markdown", default=None, help="also copy the report's markdown here")
    args = ap.parse_args(argv)
    if not (args.config or args.shipped or args.random):
        args.shipped = True
    configs = [str(Path(c).resolve()) for c in args.config]
    if args.shipped:
        configs.append(str(ROOT / "configs" / "scenes" / "[0-9][0-9]_*.yaml"))
    spec = {"job": "dense", "options": {"starts": args.starts}, "set": args.overrides, "report": "dense"}
    if configs:
        spec["configs"] = configs
    if args.random:
        spec["random_scenes"] = {"seed": args.seed, "count": args.random}
    code = run_spec(spec, "dense", args.out)
    if code in (0, 1) and args.markdown:
        shutil.copyfile(Path(args.out) / "dense.md", args.markdown)
    return code


if __name__ == "__main__":
    sys.exit(main())
