"""`eyehand-data`: human (or synthetic) trials beside the model (docs/data.md).

  eyehand-data check DATA                       validate a data set, report its gaps
  eyehand-data compare --data DATA --run RUN    the three criteria and figure 2, model against data
  eyehand-data synthesize --out DIR ...         a synthetic human-like data set (not the model)

Exit codes: 0 success, 2 a mistake in the data, the config or the command line (one line
`error: <file or option>: ...`), 3 an internal error.
"""
from __future__ import annotations

import argparse
import sys

from .cli import EXIT_OK, _Parser, _run
from .config import apply_overrides, load_config
from .errors import ConfigError

HELP = __doc__.split("\n\n", 1)[1]


def _config(args) -> dict:
    return apply_overrides(load_config(args.config), args.overrides)


def _check(args) -> int:
    from .pipeline.data import run_check
    from .recordings.check import summary_lines

    print("\n".join(summary_lines(run_check(args.data, _config(args)))))
    return EXIT_OK


def _compare(args) -> int:
    from .pipeline.data import COMPARISON_JSON, COMPARISON_TABLE, run_compare
    from .recordings.table import comparison_table

    report = run_compare(args.data, args.run, args.out, _config(args), simulate=args.simulate, overwrite=args.overwrite)
    print(comparison_table(report))
    print(f"written: {args.out}/{COMPARISON_JSON}, {COMPARISON_TABLE}, " + ", ".join(f for v in report["figures"].values() for f in v))
    return EXIT_OK


def _scene_files(items: list[str] | None) -> dict[str, str]:
    """--scene NAME=CONFIG (repeatable) as {name: config file}."""
    scenes = {}
    for item in items or ["default=configs/default.yaml"]:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise ConfigError(f"--scene: expected NAME=CONFIG, got {item!r}")
        scenes[name] = path
    return scenes


def _synthesize(args) -> int:
    from .pipeline.data import SYNTHETIC_TRUTH, run_synthesize
    from .recordings.format import METADATA_NAME

    scenes = _scene_files(args.scene)
    written = run_synthesize(args.out, scenes, args.subjects, args.trials, args.rate, args.seed, args.format,
                             args.overwrite)
    print(f"written: {args.out}/{METADATA_NAME}, {written['samples']} ({written['rows']} samples, {args.subjects} subjects x "
          f"{args.trials} trials x {len(scenes)} scenes, synthetic), {SYNTHETIC_TRUTH}")
    return EXIT_OK


def _parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="eyehand-data", description="Human (or synthetic) eye and hand trials beside the model.",
                 epilog=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)
    common = _Parser(add_help=False)
    common.add_argument("--config", default=None, help="config whose `recordings` section is used (default: the packaged defaults)")
    common.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help="override a config key")
    common.add_argument("--debug", action="store_true", help="on an internal error, print the traceback")
    p = sub.add_parser("check", parents=[common], help="validate a data set and report its gaps")
    p.add_argument("data", help="the data set: its directory (with metadata.yaml) or its metadata file")
    p = sub.add_parser("compare", parents=[common], help="the model against a data set on the paper's three criteria")
    p.add_argument("--data", required=True, help="the data set")
    p.add_argument("--run", required=True, action="append", help="an eyehand-solve run directory (repeatable: one per scene)")
    p.add_argument("--simulate", default=None, help="an eyehand-simulate run directory of one of the scenes")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--overwrite", action="store_true", help="replace an existing non-empty --out")
    p = sub.add_parser("synthesize", parents=[common], help="write a synthetic human-like data set")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--overwrite", action="store_true", help="replace an existing non-empty --out")
    p.add_argument("--scene", action="append", metavar="NAME=CONFIG", help="a scene (repeatable; default: default=configs/default.yaml)")
    p.add_argument("--subjects", type=int, default=4, help="synthetic subjects")
    p.add_argument("--trials", type=int, default=5, help="trials per subject and scene")
    p.add_argument("--rate", type=float, default=500.0, help="sampling rate (Hz)")
    p.add_argument("--seed", type=int, default=0, help="seed of the generator")
    p.add_argument("--format", choices=("parquet", "csv"), default="parquet")
    return ap


def data_main(argv=None) -> int:
    args = _parser().parse_args(argv)
    body = {"check": _check, "compare": _compare, "synthesize": _synthesize}[args.command]
    return _run(args, lambda: body(args))


if __name__ == "__main__":
    sys.exit(data_main())
