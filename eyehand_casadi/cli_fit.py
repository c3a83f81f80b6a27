"""`eyehand-fit`: the model's parameters from the three criteria's statistics of a data set (docs/fit.md).

  eyehand-fit --data DATA --config CONFIG --fit KEY[=LO:HI] ... --out DIR [--resume]

Exit codes: 0 every parameter determined, 1 the fit was written but a parameter is not determined
(fit.json says why), 2 a mistake in the data, the config or the command line (one line), 3 an
internal error.
"""
from __future__ import annotations

import argparse
import sys

from .cli import EXIT_NOT_CONVERGED, EXIT_OK, _Parser, _run
from .config import apply_overrides, load_config

HELP = __doc__.split("\n\n", 1)[1]


def _parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="eyehand-fit", description="Fit the model's parameters to trials (docs/fit.md).",
                 epilog=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="the data set (a directory with metadata.yaml)")
    ap.add_argument("--config", default=None, help="the model's config (its scene must be one of the data's)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help="override a config key")
    ap.add_argument("--fit", required=True, action="append", metavar="KEY[=LO:HI]",
                    help="a numeric config key to fit, with its bounds (default: a tenth to ten times its value)")
    ap.add_argument("--out", required=True, help="output directory (written whole at the end)")
    ap.add_argument("--resume", action="store_true", help="reuse the finished evaluations of an interrupted fit")
    ap.add_argument("--overwrite", action="store_true", help="replace an existing non-empty --out")
    ap.add_argument("--debug", action="store_true", help="on an internal error, print the traceback")
    return ap


def fit_main(argv=None) -> int:
    args = _parser().parse_args(argv)

    def body():
        from .pipeline.fit import run_fit

        cfg = apply_overrides(load_config(args.config), args.overrides)
        report = run_fit(args.data, cfg, args.fit, args.out, resume=args.resume, overwrite=args.overwrite,
                         echo=lambda m: print(m, flush=True))
        print(f"written: {args.out}/fit.json, fit.png, evaluations.jsonl, run/, comparison/")
        return EXIT_OK if all(p["determined"] for p in report["parameters"].values()) else EXIT_NOT_CONVERGED

    return _run(args, body)


if __name__ == "__main__":
    sys.exit(fit_main())
