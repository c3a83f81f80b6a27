"""Command-line entry points: `eyehand-solve`, `eyehand-compare` and `eyehand-simulate`, built on
eyehand_casadi.api.

Exit codes (also in --help and the README):
  0  success (solve: converged; compare: the solvers agree; simulate: both plans converged)
  1  the solver did not converge / the solvers do not agree / a plan of simulate did not converge
  2  a mistake in the config, the command line or --out: one line `error: <key>: <what was expected>`
  3  an internal error (a bug): one line `internal error: ...`; the traceback goes to traceback.txt
     of the run directory, or to stderr with --debug
"""
from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile
import traceback

from .config import ConfigError
from .io import OutputError, error_summary, one_line
from .choices import NLP_SOLVERS, POLICIES, SOLVERS

EXIT_OK = 0
EXIT_NOT_CONVERGED = 1
EXIT_USAGE = 2
EXIT_INTERNAL = 3
EXIT_INTERRUPTED = 130

EXIT_CODES_HELP = """exit codes:
  0  success (eyehand-solve: converged; eyehand-compare: the solvers agree; eyehand-simulate: both
     plans converged)
  1  the solver did not converge (eyehand-compare: the solvers do not agree; eyehand-simulate: a
     plan did not converge, its trials are still written)
  2  a mistake in the config, the command line, --out, --scheduler or the environment's EYEHAND_*
     settings: one line "error: <key>: <what was expected>"
  3  internal error (a bug): one line "internal error: ..."; the traceback is in traceback.txt of the
     run directory (or on stderr with --debug)

output directory: a run is written into a fresh sibling of --out and renamed into place when
complete; an existing non-empty --out is refused unless --overwrite replaces it."""


class _Parser(argparse.ArgumentParser):
    """argparse whose errors are one line `error: <argument>: <what>` and exit 2."""

    def error(self, message):
        message = one_line(message)
        if message.startswith("argument "):
            message = message[len("argument "):]
            arg, _, what = message.partition(": ")
            message = f"{arg}: {what}"
        elif message.startswith("the following arguments are required: "):
            message = f"{message.split(': ', 1)[1]}: required"
        elif message.startswith("unrecognized arguments: "):
            message = f"{message.split(': ', 1)[1]}: unrecognized argument"
        else:
            message = f"command line: {message}"
        print(f"error: {message}", file=sys.stderr)
        sys.exit(EXIT_USAGE)


def _common_parser(prog: str, description: str) -> argparse.ArgumentParser:
    ap = _Parser(prog=prog, description=description, epilog=EXIT_CODES_HELP,
                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", required=True, help="YAML config file (see configs/default.yaml)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config key, e.g. --set horizon.N=100 (repeatable); a mapping for a "
                         "section is merged into it: --set 'horizon={N: 100}'")
    ap.add_argument("--out", default=None, help="output directory (default: runs/<config name>-<timestamp>)")
    ap.add_argument("--overwrite", action="store_true", help="replace an existing non-empty --out")
    ap.add_argument("--quiet", action="store_true", help="no iteration table")
    ap.add_argument("--debug", action="store_true", help="on an internal error, print the traceback")
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="the dask scheduler of search.executor / simulate.executor dask, tcp:// or tls://HOST:PORT "
                         "(default: $EYEHAND_SCHEDULER; a config cannot name one, docs/security.md)")
    return ap


def _overrides(args) -> list[str]:
    overrides = list(args.overrides)
    if getattr(args, "solver", None):
        overrides.append(f"solver.name={args.solver}")
    if getattr(args, "quiet", False):
        overrides.append("solver.verbose=0")
    return overrides


def _internal_error(e: BaseException, debug: bool) -> int:
    """One line on stderr; the traceback in the failed run's directory (api.solve puts it there and
    sets e.run_dir), else in a temporary file, or on stderr with --debug."""
    text = "".join(traceback.format_exception(type(e), e, e.__traceback__))
    summary = error_summary(e)
    if debug:
        print(text, file=sys.stderr, end="")
        where = "traceback above"
    else:
        path = getattr(e, "traceback_file", None)
        if path is None:
            with tempfile.NamedTemporaryFile("w", prefix="eyehand-traceback-", suffix=".txt", delete=False) as fh:
                fh.write(text)
                path = fh.name
        where = f"traceback in {path}; --debug prints it"
    print(f"internal error: {summary} ({where})", file=sys.stderr)
    return EXIT_INTERNAL


@contextlib.contextmanager
def _scheduler_from(args):
    """--scheduler as $EYEHAND_SCHEDULER while the command runs (where the pipeline looks for it),
    restored after (the entry points also run in-process, from tests and scripts)."""
    from .trust import ENV_SCHEDULER

    given, before = getattr(args, "scheduler", None), os.environ.get(ENV_SCHEDULER)
    if given:
        os.environ[ENV_SCHEDULER] = given
    try:
        yield
    finally:
        if given and before is None:
            os.environ.pop(ENV_SCHEDULER, None)
        elif given:
            os.environ[ENV_SCHEDULER] = before


def _run(args, body) -> int:
    """body() -> exit code, with the user-error / internal-error / interrupt policy of the CLI."""
    try:
        with _scheduler_from(args) if hasattr(args, "config") else contextlib.nullcontext():
            return body()
    except (ConfigError, OutputError) as e:
        print(f"error: {one_line(e)}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as e:  # a bug: say so in one line, keep the traceback
        return _internal_error(e, args.debug)


def solve_main(argv=None) -> int:
    ap = _common_parser("eyehand-solve", "Solve the eye-hand belief-space problem of a config and write the results.")
    ap.add_argument("--solver", choices=SOLVERS, default=None,
                    help="solver (default: the config's solver.name)")
    ap.add_argument("--animate", action="store_true", help="also write the animation (GIF, or MP4 with ffmpeg)")
    ap.add_argument("--no-figures", action="store_true", help="skip the figures")
    args = ap.parse_args(argv)

    def body():
        from . import api

        run = api.solve(args.config, overrides=_overrides(args), out=args.out, overwrite=args.overwrite,
                        figures=False if args.no_figures else None, animate=True if args.animate else None)
        print(f"wrote {run.out_dir}/summary.json, solution.npz, config.yaml")
        return EXIT_OK if run.converged else EXIT_NOT_CONVERGED

    return _run(args, body)


def compare_main(argv=None) -> int:
    ap = _common_parser("eyehand-compare", "Solve with DDP and with Ipopt from the same start and compare the solutions.")
    ap.add_argument("--solvers", nargs="+", choices=NLP_SOLVERS, default=["ipopt"],
                    help="NLP solvers to compare with (default: ipopt)")
    ap.add_argument("--no-cold", action="store_true", help="skip the cold NLP solves; only KKT check and polish")
    args = ap.parse_args(argv)

    def body():
        from . import api

        report = api.compare(args.config, overrides=_overrides(args), out=args.out, overwrite=args.overwrite,
                             solvers=tuple(args.solvers), cold=not args.no_cold)
        return EXIT_OK if report.get("agree") else EXIT_NOT_CONVERGED

    return _run(args, body)


def _positive_int(text: str) -> int:
    """argparse type: an integer >= 1 (the message becomes `error: --trials: expected ...`)."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1 or str(value) != text.strip().lstrip("+"):
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return value


def simulate_main(argv=None) -> int:
    ap = _common_parser("eyehand-simulate", "Execute the belief-space plan and the certainty-equivalent plan of a "
                        "config in sampled true worlds (the same worlds for both) and compare what they achieve.")
    ap.add_argument("--from", dest="from_dir", default=None, metavar="RUN_DIR",
                    help="use the plans of this run directory (eyehand-solve's solution.npz; eyehand-simulate's "
                         "also solution_ce.npz) instead of solving; it must be of the same config")
    ap.add_argument("--trials", type=_positive_int, default=None, help="trials per planner (default: simulate.trials)")
    ap.add_argument("--policy", choices=POLICIES, default=None, help="default: simulate.policy")
    ap.add_argument("--seed", type=int, default=None, help="seed of the sampled worlds (default: the config's seed)")
    ap.add_argument("--workers", type=int, default=None, help="threads / processes for the trials, 0: all cores "
                                                              "(default: simulate.workers)")
    ap.add_argument("--no-figures", action="store_true", help="skip figure2.png and outcomes.png")
    args = ap.parse_args(argv)

    def body():
        from . import api

        overrides = _overrides(args)
        for key, value in (("simulate.trials", args.trials), ("simulate.policy", args.policy), ("seed", args.seed),
                           ("simulate.workers", args.workers)):
            if value is not None:
                overrides.append(f"{key}={value}")
        run = api.simulate(args.config, overrides=overrides, out=args.out, overwrite=args.overwrite,
                           from_dir=args.from_dir, figures=False if args.no_figures else None)
        print(f"wrote {run.out_dir}/simulation.json, trials.npz, solution.npz, solution_ce.npz, config.yaml")
        return EXIT_OK if run.converged else EXIT_NOT_CONVERGED

    return _run(args, body)


SWEEP_HELP = """exit codes:
  0  every cell succeeded (solve: converged; compare: the solvers agree)
  1  some cell failed (its row has status error and the message) or did not converge
  2  a mistake in the spec, the command line, --out or --scheduler: one line "error: <key>: <what>"
  3  internal error (a bug): one line "internal error: ..."

outputs (--out, default runs/<spec name>): cells/<label>-<hash>/ (one run directory per cell, written
whole), table.csv and table.parquet (one row per cell), sweep.json (the spec)."""


def _sweep_report_main(argv) -> int:
    ap = _Parser(prog="eyehand-sweep report", description="Write a sweep's report (the tables and galleries of docs/results/).")
    ap.add_argument("dir", help="the sweep's output directory")
    ap.add_argument("--docs", action="store_true",
                    help="also write docs/figures/ and the table of its docs/results/ page (between its markers)")
    ap.add_argument("--readme", default="README.md", help="the README beside the docs/ to update with --docs (default README.md)")
    ap.add_argument("--debug", action="store_true", help="on an internal error, print the traceback")
    args = ap.parse_args(argv)

    def body():
        from .sweep.reporting import write_report

        for line in write_report(args.dir, docs=args.docs, readme=args.readme):
            print(line)
        return EXIT_OK

    return _run(args, body)


def sweep_main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["report"]:
        return _sweep_report_main(argv[1:])
    ap = _Parser(prog="eyehand-sweep", description="Run a sweep of solves (a grid or zip of config overrides, config "
                 "files, seeds) on dask.distributed; `eyehand-sweep report DIR` writes its report.",
                 epilog=SWEEP_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("spec", help="the sweep's spec (YAML; see sweeps/ and the README)")
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="an existing dask scheduler, tcp:// or tls://HOST:PORT (default: $EYEHAND_SCHEDULER, else an "
                         "embedded LocalCluster)")
    ap.add_argument("--workers", type=int, default=None, metavar="K",
                    help="worker processes of the embedded LocalCluster (default: one per core)")
    ap.add_argument("--out", default=None, help="output directory (default: runs/<spec name>)")
    ap.add_argument("--resume", action="store_true", help="continue a sweep in --out: skip the cells already complete")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override of every cell, after the spec's set (repeatable)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    ap.add_argument("--debug", action="store_true", help="on an internal error, print the traceback")
    args = ap.parse_args(argv)

    def body():
        import dataclasses
        from pathlib import Path

        from .config import parse_override
        from .sweep import expand, read_spec
        from .sweep.runner import check_out, sweep_client, run_sweep

        from .trust import ENV_SCHEDULER, scheduler_address

        address = scheduler_address(args.scheduler)
        if args.workers is not None and (args.workers < 1 or address):
            raise ConfigError("--workers: expected an integer >= 1, and no --scheduler or $EYEHAND_SCHEDULER "
                              "(the cluster has its workers)")
        spec = read_spec(args.spec)
        spec = dataclasses.replace(spec, overrides=spec.overrides + [parse_override(t) for t in args.set])
        cells = expand(spec)
        out = Path(args.out) if args.out else Path("runs") / Path(args.spec).stem
        check_out(out, args.resume)
        with sweep_client(address, args.workers, "--scheduler" if args.scheduler else ENV_SCHEDULER, len(cells)) as client:
            res = run_sweep(cells, out, client=client, resume=args.resume, progress=not args.quiet,
                            spec={"spec": str(Path(args.spec).resolve()), "report": spec.report, "job": spec.job,
                                  "set": args.set})
        bad = [r for r in res.rows if not r.get("ok")]
        print(f"{len(cells)} cells: {len(res.computed)} computed, {len(res.skipped)} complete already, "
              f"{len(res.failed)} failed; wrote {out}/table.csv, table.parquet, cells/ ({res.wall_time_s:.1f} s)")
        for r in res.rows:
            if r.get("status") == "error":
                print(f"  cell {r['cell']} ({r['label']}): {r['error']}", file=sys.stderr)
        return EXIT_OK if not bad else EXIT_NOT_CONVERGED

    return _run(args, body)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(solve_main())
