"""Deliberate single-line bugs, one at a time, each against the tests that should catch it.

Each mutation replaces one line (or a part of it) of the package in a temporary copy of the repo
(never in this checkout), runs the test files mapped to it (`pytest -x`), and records whether a
test failed.  The table at the end names the bugs no test catches; the exit code is 0 only when
every bug was caught.  Not part of CI: a full run takes about 10 minutes on 2 cores.

    .venv/bin/python scripts/mutation_check.py              # all mutations
    .venv/bin/python scripts/mutation_check.py --list       # the list and its test mapping
    .venv/bin/python scripts/mutation_check.py --check      # does every mutation still apply?
    .venv/bin/python scripts/mutation_check.py --only cli-unconverged-exit-0 search-converged-rule

Before the mutations, the mapped test files run once on the unmodified copy: a failure there
stops the check (a mutation can only be said caught if the tests pass without it).
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Mutation:
    id: str
    area: str
    file: str  # relative to the repo root
    old: str  # text on one line of `file` (must occur exactly `occurrence` times or more)
    new: str
    tests: tuple[str, ...]
    what: str  # what a user would see
    occurrence: int | None = None  # which occurrence of `old` (1-based); None: it must occur once


M = Mutation
TERMS = ("tests/test_model_terms.py",)
MUTATIONS = [
    # ---- model: layout, dynamics, observation
    M("layout-hands-swapped", "model", "eyehand_casadi/model/layout.py",
      "HAND1, HAND2, GAZE, K, TARGET = 0, 2, 4, 6, 7", "HAND1, HAND2, GAZE, K, TARGET = 2, 0, 4, 6, 7", TERMS,
      "hand1 and hand2 swapped in the layout: each hand gets the other's noise and obstacle costs"),
    M("process-noise-swapped", "model", "eyehand_casadi/model/dynamics.py",
      "q = [p.sigma_h**2] * 4 + [p.sigma_c**2] * 10", "q = [p.sigma_c**2] * 4 + [p.sigma_h**2] * 10", TERMS,
      "sigma_h and sigma_c swapped in the process noise"),
    M("latency-gaussian-rate", "model", "eyehand_casadi/model/dynamics.py",
      "return p.tau + k * ca.exp(-exponent)", "return p.tau + k * ca.exp(-0.5 * exponent)", TERMS,
      "the gaussian latency reset at the wrong eye speed"),
    M("latency-rate-ignored", "model", "eyehand_casadi/model/dynamics.py",
      "exponent = p.latency_rate * ca.dot(a_e, a_e)", "exponent = ca.dot(a_e, a_e)", TERMS,
      "model.latency_rate has no effect"),
    M("latency-paper-no-tau", "model", "eyehand_casadi/model/dynamics.py",
      "return p.tau + k / (1 + p.alpha_k * gaze_speed_measure(a_e, p))",
      "return k / (1 + p.alpha_k * gaze_speed_measure(a_e, p))", TERMS,
      "eq. 5 (latency_model paper): k no longer grows by tau per step"),
    M("latency-norm-not-shifted", "model", "eyehand_casadi/model/dynamics.py",
      "return n - p.norm_eps", "return n", TERMS,
      "latency_norm shifted behaves as paper: k settles instead of growing at rest"),
    M("mean-step-gaze-static", "model", "eyehand_casadi/model/dynamics.py",
      "return ca.vertcat(s[0:6] + a, k_next, s[layout.TARGET:])",
      "return ca.vertcat(s[0:4] + a[0:4], s[4:6], k_next, s[layout.TARGET:])", TERMS,
      "the gaze does not move with its control"),
    M("delay-sigmoid-sign", "model", "eyehand_casadi/model/observation.py",
      "sigmoid((p.mu - k) / p.l_k)", "sigmoid((k - p.mu) / p.l_k)", TERMS,
      "post-saccadic term reversed: blind long after a saccade, sharp right after it"),
    M("fovea-radius", "model", "eyehand_casadi/model/observation.py",
      "return p.sigma_o * sigmoid((d - p.eta) / p.l_d)", "return p.sigma_o * sigmoid((d - 2 * p.eta) / p.l_d)", TERMS,
      "the fovea twice as large as eta"),
    M("fusion-wrong", "model", "eyehand_casadi/model/observation.py",
      "vision = 1 / (1 / p.sigma_p + 1 / vision)", "vision = 1 / (1 / p.sigma_p + 0.5 / vision)", TERMS,
      "the hands' fusion of vision with proprioception weighs vision half"),
    M("observation-not-per-tau", "model", "eyehand_casadi/model/observation.py",
      "for _ in range(2)]) / p.tau", "for _ in range(2)])", TERMS,
      "observation variance not scaled by the step: plans depend on tau"),
    M("expected-noise-local-curvature", "model", "eyehand_casadi/model/observation.py",
      "return value + ca.dot(grad, d) + 0.5 * ca.mtimes([d.T, hess, d])",
      "return value + ca.dot(grad, d) + ca.mtimes([d.T, hess, d])", ("tests/test_local_models.py",),
      "the solvers' Hessian of the belief dynamics with E_b[W] twice the closed form's curvature"),
    M("dynamics-local-point-not-set", "ocp", "eyehand_casadi/local_models.py",
      "at_point = ca.substitute([J] if H is None else [J, H], [x_bar, u_bar], [x, u])",
      "at_point = ca.substitute([J] if H is None else [J, H], [x_bar, u_bar], [0 * x, 0 * u])",
      ("tests/test_local_models.py",), "f's derivatives with E_b[W] taken about the origin instead of the point"),
    # ---- costs
    M("obstacle-variance-scaled", "costs", "eyehand_casadi/model/costs.py",
      "S = S_pair + p.obstacle_variance * ca.DM.eye(2)", "S = S_pair + 2 * p.obstacle_variance * ca.DM.eye(2)",
      TERMS, "the obstacle density's size variance doubled"),
    M("terminal-trace-dropped", "costs", "eyehand_casadi/model/costs.py",
      "total = total + ca.dot(d, d) + ca.trace(S)", "total = total + ca.dot(d, d)", TERMS,
      "the terminal cost forgets the uncertainty of hands and target"),
    M("eye-weight-on-hands", "costs", "eyehand_casadi/model/parameters.py",
      "np.array([1.0, 1.0, 1.0, 1.0, e, e])", "np.array([e, e, 1.0, 1.0, 1.0, 1.0])", TERMS,
      "M of eq. 9 weighs hand 1 like the eye"),
    M("action-cost-tau", "costs", "eyehand_casadi/model/costs.py",
      "return ca.dot(ca.DM(p.action_weights()), a * a) / p.tau",
      "return ca.dot(ca.DM(p.action_weights()), a * a) * p.tau", TERMS,
      "the action cost scaled by tau^2 the wrong way"),
    M("substep-hand2-uses-hand1-step", "costs", "eyehand_casadi/model/costs.py",
      "(layout.HAND1, layout.HAND2), (0, 2)):", "(layout.HAND1, layout.HAND2), (0, 0)):", TERMS,
      "the obstacle substeps move hand 2 along hand 1's step"),
    M("gate-cost-one-tail", "costs", "eyehand_casadi/model/costs.py",
      "pieces.append((mass, x1 / s1, x2 / s2, rho))",
      "pieces.append((mass, x1 / s1, 40.0, rho))", TERMS,
      "the gate cost forgets the far side of the gate"),
    M("orthant-local-curvature", "costs", "eyehand_casadi/model/costs.py",
      "+ 0.5 * ca.mtimes([d.T, hess, d])", "+ ca.mtimes([d.T, hess, d])", ("tests/test_local_models.py",),
      "the solvers' Hessian of the gate cost twice the orthant's curvature"),
    M("local-model-point-not-set", "ocp", "eyehand_casadi/local_models.py",
      "H, g = ca.substitute([H, g], [x_bar, u_bar], [x, u])", "H, g = ca.substitute([H, g], [x_bar, u_bar], [0 * x, 0 * u])",
      ("tests/test_local_models.py",), "the cost's derivatives taken about the origin instead of the point"),
    M("gate-cost-wrong-obstacles", "costs", "eyehand_casadi/model/costs.py",
      "(0, 2), layout.GATES):", "(0, 2), layout.GATES[::-1]):", TERMS,
      "each hand is charged for the other hand's gate"),
    M("density-log-det", "costs", "eyehand_casadi/model/costs.py",
      "- 0.5 * ca.log(det))", "- ca.log(det))", TERMS,
      "the collision density's normaliser wrong"),
    # ---- belief forms
    M("diagonal-process-noise-dropped", "belief", "eyehand_casadi/model/belief.py",
      "H = Fd**2 * P + Q", "H = Fd**2 * P", TERMS,
      "the diagonal belief ignores the process noise"),
    M("posterior-scalar", "belief", "eyehand_casadi/model/belief.py",
      "return h * w / (h + w)", "return h * w / (h + 2 * w)", TERMS,
      "the compact beliefs' Kalman update wrong"),
    M("pair-covariance-sign", "belief", "eyehand_casadi/model/belief.py",
      "return Saa + Sbb - Sab - Sab.T", "return Saa + Sbb + Sab + Sab.T", TERMS,
      "the full belief's hand-obstacle covariance adds the cross terms"),
    M("joseph-term-dropped", "belief", "eyehand_casadi/model/belief.py",
      "new = ca.mtimes([IK, H, IK.T]) + ca.mtimes([K, Wm, K.T])", "new = ca.mtimes([IK, H, IK.T])",
      TERMS + ("tests/test_model.py",), "the full belief's Joseph form without its K W K^T term"),
    # ---- solvers
    M("no-lambda-rise-line-search", "solvers", "eyehand_casadi/solvers/ddp_loop.py",
      "self.lam.increase()", "pass", ("tests/test_regularization.py",),
      "no lambda increase after a failed line search", occurrence=2),
    M("no-lambda-rise-factorisation", "solvers", "eyehand_casadi/solvers/ddp_loop.py",
      "self.lam.increase()", "pass", ("tests/test_regularization.py",),
      "no lambda increase after a failed factorisation (a solve that loops forever)", occurrence=1),
    M("line-search-accepts-increase", "solvers", "eyehand_casadi/solvers/ddp_loop.py",
      "accepted = True if self.infeasible_start else ratio > o.min_decrease_ratio", "accepted = True",
      ("tests/test_regularization.py", "tests/test_ddp.py"), "DDP accepts steps that raise the cost"),
    M("ilqr-runs-ddp-kernels", "solvers", "eyehand_casadi/solvers/ddp.py",
      "build_compiled_iteration(problem, self.options.method, self.options.regularization,",
      "build_compiled_iteration(problem, \"ddp\", self.options.regularization,", ("tests/test_cli_matrix.py",),
      "solver.name=ilqr runs the DDP iteration and reports ilqr"),
    M("ilqr-runs-ddp-pipeline", "solvers", "eyehand_casadi/pipeline/build.py",
      "functools.partial(ddp_solver(s, problem, name, echo, warn).solve",
      "functools.partial(ddp_solver(s, problem, \"ddp\", echo, warn).solve",
      ("tests/test_cli_matrix.py",), "--solver ilqr runs DDP"),
    M("fatrop-flag-success", "solvers", "eyehand_casadi/solvers/nlp.py",
      "status = \"Solve_Succeeded\" if flag == 0 else f\"fatrop_return_flag_{flag}\"",
      "status = \"Solve_Succeeded\"", ("tests/test_cli_matrix.py",),
      "a fatrop failure flag reported as Solve_Succeeded"),
    M("max-iter-counts-as-converged", "solvers", "eyehand_casadi/solvers/result.py",
      "CONVERGED_STATUSES = (\"converged\", \"Solve_Succeeded\", \"Solved_To_Acceptable_Level\")",
      "CONVERGED_STATUSES = (\"converged\", \"Solve_Succeeded\", \"Solved_To_Acceptable_Level\", \"max_iterations\")",
      ("tests/test_cli_matrix.py",), "an unconverged DDP solve counts as converged"),
    M("verdict-ignores-kkt-dual", "solvers", "eyehand_casadi/solvers/compare.py",
      "if not (kkt[\"dual\"] <= tol[\"kkt_dual\"]):", "if False:", ("tests/test_cli_matrix.py",),
      "eyehand-compare ignores the dual KKT tolerance"),
    # ---- search
    M("search-converged-rule", "search", "eyehand_casadi/search/stages.py",
      "return (not np.isfinite(res.cost), not res.converged, res.cost)",
      "return (not np.isfinite(res.cost), res.cost)", ("tests/test_search_rules.py",),
      "a cheaper unconverged start beats a converged one"),
    M("search-nan-wins", "search", "eyehand_casadi/search/stages.py",
      "return (not np.isfinite(res.cost), not res.converged, res.cost)",
      "return (not res.converged, res.cost)", ("tests/test_search_rules.py",),
      "a NaN cost can win the search"),
    M("search-duplicates", "search", "eyehand_casadi/search/starts.py",
      "if s.key not in seen:", "if True:", ("tests/test_search_rules.py",),
      "identical starts are solved again"),
    M("search-parallel-order", "search", "eyehand_casadi/executors.py",
      "done[i] = res", "done[len(items) - 1 - i] = res", ("tests/test_search_rules.py",),
      "with several workers the results land on the wrong starts"),
    M("search-gate-order", "search", "eyehand_casadi/search/starts.py",
      "first, second = sorted(crossing, key=crossing.get)", "second, first = sorted(crossing, key=crossing.get)",
      ("tests/test_search.py",), "first_gate means the gate reached second"),
    # ---- config
    M("config-merge-replaces-section", "config", "eyehand_casadi/config/load.py",
      "res[k] = _merge(res[k], v)", "res[k] = copy.deepcopy(v)",
      ("tests/test_config_roundtrip.py", "tests/test_config_cli.py"),
      "a config file's section drops the defaults it does not repeat"),
    M("config-gates-swapped", "config", "eyehand_casadi/pipeline/settings.py",
      "obstacles=tuple(tuple(p) for p in gates[\"left\"] + gates[\"right\"]),",
      "obstacles=tuple(tuple(p) for p in gates[\"right\"] + gates[\"left\"]),", ("tests/test_config_roundtrip.py",),
      "the left gate's obstacles become obstacles 3, 4 (the right hand's)"),
    M("config-sigma-h-unchecked", "config", "eyehand_casadi/config/schema.py",
      "\"sigma_h\": NOISE_STD,", "\"sigma_h\": Field(\"float\"),", ("tests/test_config_cli.py",),
      "a negative sigma_h accepted"),
    M("config-override-ignored", "config", "eyehand_casadi/config/load.py",
      "            node[part] = value", "            pass", ("tests/test_config_roundtrip.py",),
      "--set is silently ignored"),
    # ---- CLI and pipeline
    M("cli-unconverged-exit-0", "cli", "eyehand_casadi/cli.py",
      "return EXIT_OK if run.converged else EXIT_NOT_CONVERGED", "return EXIT_OK", ("tests/test_cli_matrix.py",),
      "eyehand-solve exits 0 on an unconverged solve", occurrence=1),
    M("compare-exit-0", "cli", "eyehand_casadi/cli.py",
      "return EXIT_OK if report.get(\"agree\") else EXIT_NOT_CONVERGED", "return EXIT_OK", ("tests/test_cli_matrix.py",),
      "eyehand-compare exits 0 when the solvers disagree"),
    M("cli-solver-flag-ignored", "cli", "eyehand_casadi/cli.py",
      "overrides.append(f\"solver.name={args.solver}\")", "overrides.append(\"solver.name=ddp\")",
      ("tests/test_cli_matrix.py",), "--solver runs DDP whatever is asked"),
    M("cli-usage-exit-1", "cli", "eyehand_casadi/cli.py",
      "EXIT_USAGE = 2", "EXIT_USAGE = 1", ("tests/test_config_cli.py",),
      "a config error exits 1, like an unconverged solve"),
    M("summary-status-fixed", "cli", "eyehand_casadi/pipeline/solve.py",
      "\"status\": result.status,", "\"status\": \"converged\",", ("tests/test_cli_matrix.py",),
      "summary.json says converged whatever the solver said"),
    M("solution-controls-reversed", "cli", "eyehand_casadi/pipeline/plan.py",
      "\"controls\": np.asarray(result.U),", "\"controls\": np.asarray(result.U)[::-1],",
      ("tests/test_cli_matrix.py",), "solution.npz holds controls that are not the plan's"),
    # ---- analysis
    M("fixation-threshold", "analysis", "eyehand_casadi/analysis/fixations.py",
      "DEFAULT_VELOCITY_THRESHOLD = 0.6", "DEFAULT_VELOCITY_THRESHOLD = 1.2", ("tests/test_analysis.py",),
      "the fixation threshold doubled: the model's saccades counted as fixations"),
    M("plot-hands-swapped", "analysis", "eyehand_casadi/analysis/plots.py",
      "((\"hand1\", layout.HAND1, \"left\"), (\"hand2\", layout.HAND2, \"right\"))",
      "((\"hand1\", layout.HAND2, \"left\"), (\"hand2\", layout.HAND1, \"right\"))", ("tests/test_analysis.py",),
      "figure 1(b) draws each hand's path in the other's colour and name", occurrence=1),
    M("plot-markers-transposed", "analysis", "eyehand_casadi/analysis/plots.py",
      "sc = ax.scatter([f[\"x\"] for f in fix], [f[\"y\"] for f in fix],",
      "sc = ax.scatter([f[\"y\"] for f in fix], [f[\"x\"] for f in fix],", ("tests/test_analysis.py",),
      "fixation markers drawn at (y, x)"),
    M("plot-time-bars-shifted", "analysis", "eyehand_casadi/analysis/plots.py",
      "[f[\"end_s\"] for f in fix], colors=colours,", "[f[\"end_s\"] + 0.1 for f in fix], colors=colours,",
      ("tests/test_analysis.py",), "figure 1(c) fixation bars longer than the fixations"),
    M("gate-passed-anywhere", "analysis", "eyehand_casadi/analysis/metrics.py",
      "passed = bool(tc is not None and min(xa, xb) < xc < max(xa, xb))", "passed = bool(tc is not None)",
      ("tests/test_analysis.py",), "a hand going around its gate counts as passing it"),
    M("gaze-lead-sign", "analysis", "eyehand_casadi/analysis/metrics.py",
      "lead = tp - leaves if", "lead = leaves - tp if", ("tests/test_analysis.py",),
      "the gaze lead's sign reversed"),
]


def _copy_repo(dest: Path) -> None:
    """The checkout's tracked and untracked-but-not-ignored files (no .venv, runs, caches)."""
    out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT, capture_output=True,
                         check=True).stdout.decode()
    for rel in filter(None, out.split("\0")):
        src = ROOT / rel
        if src.is_file() or src.is_symlink():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel, follow_symlinks=False)


def _count(path: Path, old: str) -> int:
    return path.read_text().count(old)


def _apply(copy: Path, m: Mutation) -> str:
    """Apply m in the copy; returns the original text of the file."""
    path = copy / m.file
    text = path.read_text()
    starts = [i for i in range(len(text)) if text.startswith(m.old, i)]
    if m.occurrence is None and len(starts) != 1:
        raise SystemExit(f"mutation {m.id}: {m.old!r} occurs {len(starts)} times in {m.file}, not once "
                         "(the code changed: update the mutation, or give its occurrence)")
    k = m.occurrence or 1
    if len(starts) < k:
        raise SystemExit(f"mutation {m.id}: {m.old!r} occurs {len(starts)} times in {m.file}, occurrence {k} asked")
    i = starts[k - 1]
    line_start, line_end = text.rfind("\n", 0, i) + 1, text.find("\n", i)
    line = text[line_start:line_end]
    offset = i - line_start
    mutated = line[:offset] + m.new + line[offset + len(m.old):]
    path.write_text(text[:line_start] + mutated + text[line_end:])
    return text


def _pytest(copy: Path, tests, timeout: float) -> tuple[str, float, str]:
    """('passed' | 'failed' | 'timeout', seconds, first failing test or note)."""
    env = dict(os.environ, PYTHONPATH=str(copy), PYTHONDONTWRITEBYTECODE="1")
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests],
                            cwd=copy, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        return "timeout", time.perf_counter() - t0, f"no result within {timeout:.0f} s"
    finally:
        if proc.poll() is None:  # timed out or interrupted: end the test run and its children
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    res = subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)
    dt = time.perf_counter() - t0
    if res.returncode == 0:
        return "passed", dt, ""
    found = re.search(r"^(FAILED|ERROR) (\S+)", res.stdout, re.M)
    return "failed", dt, found.group(2) if found else (res.stdout + res.stderr).strip().splitlines()[-1][:80]


def _check_import(copy: Path) -> None:
    env = dict(os.environ, PYTHONPATH=str(copy))
    out = subprocess.run([sys.executable, "-c", "import eyehand_casadi; print(eyehand_casadi.__file__)"], cwd=copy,
                         env=env, capture_output=True, text=True, check=True).stdout.strip()
    if not Path(out).resolve().is_relative_to(copy.resolve()):
        raise SystemExit(f"the tests would import {out}, not the temporary copy {copy}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", metavar="ID", help="run only these mutations")
    ap.add_argument("--list", action="store_true", help="print the mutations and their tests, run nothing")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per test run (a timeout counts as caught)")
    ap.add_argument("--check", action="store_true", help="only check that every mutation still applies to the code")
    ap.add_argument("--no-baseline", action="store_true", help="skip the run of the tests on the unmodified copy")
    args = ap.parse_args(argv)
    # SIGTERM unwinds like Ctrl-C, so the temporary copy is removed and the test run ended
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    ids = [m.id for m in MUTATIONS]
    assert len(ids) == len(set(ids)), "duplicate mutation ids"
    chosen = MUTATIONS if not args.only else [m for m in MUTATIONS if m.id in args.only]
    unknown = set(args.only or ()) - set(ids)
    if unknown:
        print(f"error: unknown mutation(s) {', '.join(sorted(unknown))}", file=sys.stderr)
        return 2
    if args.list:
        for m in chosen:
            print(f"{m.id:34s} {m.area:9s} {m.file:40s} {' '.join(Path(t).name for t in m.tests)}\n    {m.what}")
        print(f"{len(chosen)} mutations")
        return 0
    if args.check:
        stale = [m.id for m in chosen if _count(ROOT / m.file, m.old) != 1 and m.occurrence is None
                 or m.occurrence and _count(ROOT / m.file, m.old) < m.occurrence]
        print(f"{len(chosen) - len(stale)} of {len(chosen)} mutations apply" + (f"; stale: {', '.join(stale)}" if stale else ""))
        return 1 if stale else 0
    rows = []
    with tempfile.TemporaryDirectory(prefix="eyehand-mutation-") as tmp:
        copy = Path(tmp) / "repo"
        _copy_repo(copy)
        _check_import(copy)
        for m in chosen:  # every mutation applies (the code it names is still there)
            (copy / m.file).write_text(_apply(copy, m))
        if not args.no_baseline:
            tests = sorted({t for m in chosen for t in m.tests})
            print(f"baseline: {len(tests)} test files on the unmodified copy ...", flush=True)
            status, dt, note = _pytest(copy, tests, args.timeout * 2)
            if status != "passed":
                print(f"baseline {status} ({note}) after {dt:.0f} s: fix the tests first", file=sys.stderr)
                return 1
            print(f"baseline: passed in {dt:.0f} s", flush=True)
        for n, m in enumerate(chosen, 1):
            original = _apply(copy, m)
            try:
                status, dt, note = _pytest(copy, m.tests, args.timeout)
            finally:
                (copy / m.file).write_text(original)
            caught = status != "passed"
            rows.append((m, "caught" if status == "failed" else ("caught (timeout)" if caught else "MISSED"), dt, note))
            print(f"[{n:2d}/{len(chosen)}] {m.id:34s} {rows[-1][1]:16s} {dt:6.1f} s  {note}", flush=True)
    print()
    print(f"| mutation | area | what a user would see | tests | result | s | caught by |")
    print("|---|---|---|---|---|---|---|")
    for m, result, dt, note in rows:
        print(f"| {m.id} | {m.area} | {m.what} | {', '.join(Path(t).name for t in m.tests)} | {result} | {dt:.0f} | {note} |")
    missed = [m.id for m, result, _, _ in rows if result == "MISSED"]
    print()
    print(f"{len(rows) - len(missed)} of {len(rows)} mutations caught" + (f"; not caught: {', '.join(missed)}" if missed else ""))
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
