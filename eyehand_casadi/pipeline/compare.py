"""eyehand-compare's workflow: DDP against the NLP solvers on the same problem, from the same guess."""
from __future__ import annotations

from pathlib import Path

from .. import runs
from ..choices import NLP_SOLVERS
from ..errors import ConfigError
from ..solvers.compare import compare_solutions, format_comparison
from .build import build, nlp_solver
from .context import log, open_run
from .plan import solve_plan
from .settings import as_compare_config, check_compare_config

COLD_FIELDS = ("nlp", "cost_rel_diff", "max_abs_du", "max_abs_dx", "agree", "note")


def check_compare_solvers(solvers, key: str = "solvers") -> tuple[str, ...]:
    """The NLP solvers of a compare (eyehand-compare's --solvers, a sweep job's options.solvers, the
    API's solvers=): a non-empty list of distinct names of NLP_SOLVERS; ConfigError naming `key`."""
    if isinstance(solvers, str) or not isinstance(solvers, (list, tuple)) or not solvers:
        raise ConfigError(f"{key}: expected a non-empty list of {', '.join(NLP_SOLVERS)}, got {solvers!r:.60}")
    bad = [s for s in solvers if s not in NLP_SOLVERS]
    if bad or len(set(solvers)) != len(solvers):
        what = f"unknown solver {bad[0]!r:.40}" if bad else "a solver named twice"
        raise ConfigError(f"{key}: expected a list of distinct solvers of {', '.join(NLP_SOLVERS)}, got {what}")
    return tuple(solvers)


def _against(s, problem, ddp, plan, solver: str, cold: bool, echo) -> dict:
    """One NLP solver's entry: its cold solve from DDP's start (when `cold`), then its polish
    warm started at the DDP solution with DDP's costates as multipliers."""
    tol, entry = s.compare_tolerances, {}
    nlp = nlp_solver(s, problem, solver, warm_start=not cold)
    if cold:
        echo(f"{solver}: cold start from the same initial guess as DDP ({plan.start.name}) ...")
        res = nlp.solve(plan.start.U0)
        echo(f"{solver}: cold {res.status}, cost {res.cost:.9g}, {res.iterations} iterations, {res.wall_time_s:.1f} s")
        rep = compare_solutions(problem.ocp, ddp, res, tol)
        entry["cold_start"] = {k: rep.get(k) for k in COLD_FIELDS}
        echo(f"{solver}: cold start: {rep.get('note')}")
    echo(f"{solver}: polish, warm started at the DDP solution with its costates as multipliers ...")
    rep = compare_solutions(problem.ocp, ddp, nlp.solve(ddp.U, ddp.X, costates_init=ddp.costates), tol)
    entry.update(rep)
    echo("")
    echo(format_comparison(rep))
    echo("")
    return entry


def run_compare(cfg: dict, config_path: str | None, solvers=("ipopt",), cold: bool = True, echo=log,
                write_dir: Path | None = None) -> dict:
    """DDP against NLP solvers on the same problem and from the same initial guess (the best DDP start).

    1. DDP through the search (or from the plain guess); 2. each NLP solver cold from the same
    guess (unless cold=False); 3. the NLP's KKT residuals at the DDP solution with the DDP costates
    as multipliers; 4. each NLP solver warm started at the DDP solution with those multipliers (the
    polish).  The verdict `agree` compares DDP with the polished solution of the first solver (and
    requires every polished solver to agree); cold solves are reported beside it, and a different
    local minimum is said plainly with both costs.  `cfg` itself is not changed.
    """
    check_compare_config(cfg)
    run = open_run(as_compare_config(cfg), config_path, echo, write_dir, "-compare")
    s, echo = run.settings, run.echo
    echo(f"eyehand-compare: belief {s.belief}, N = {s.N}, tau = {s.tau} s, DDP against {', '.join(solvers)}")
    problem, info = build(s, echo, run.warn)
    plan = solve_plan(s, problem, echo, run.warn)
    reports = {solver: _against(s, problem, plan.result, plan, solver, cold, echo) for solver in solvers}
    report = dict(reports[solvers[0]])
    report["agree"] = all(r["agree"] for r in reports.values())
    report["solvers"] = reports
    report["initial_guess"] = plan.start.name
    report["config"] = {"belief": s.belief, "N": s.N, "tau": s.tau}
    runs.write_compare(run.write_dir, s.config, report)
    echo(f"agree: {'true' if report['agree'] else 'false'}  (DDP against the polished {', '.join(solvers)})")
    echo(f"wrote {run.out_dir}/{runs.COMPARISON}")
    return report
