"""The command line as a user runs it: eyehand-solve and eyehand-compare as subprocesses on a cheap
config (N = 40, tau = 0.075 s, no search: the still-gaze start), their exit codes, the output
contract, and that every --solver value runs the method it reports."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from eyehand_casadi.pipeline.settings import run_settings
from eyehand_casadi.config import load_config

ROOT = Path(__file__).resolve().parent.parent
CONTRACT = ("summary.json", "solution.npz", "config.yaml")


@pytest.fixture(scope="module")
def cheap(tmp_path_factory):
    """--set arguments of the cheap config (the session's code cache, from the environment)."""
    sets = ["horizon.N=40", "horizon.tau=0.075", "search.enabled=false", "output.figures=false"]
    return [a for s in sets for a in ("--set", s)]


def _run(entry, *args):
    code = f"import sys; from eyehand_casadi.cli import {entry}; sys.exit({entry}())"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, cwd=ROOT, timeout=600)


def solve(out, cheap, *args):
    return _run("solve_main", "--config", "configs/default.yaml", *cheap, "--out", str(out), "--quiet", *args)


def compare(out, cheap, *args):
    return _run("compare_main", "--config", "configs/default.yaml", *cheap, "--out", str(out), "--quiet", *args)


def _contract(out):
    assert sorted(p.name for p in out.iterdir()) == sorted(CONTRACT)  # and no temporary files
    summary = json.loads((out / "summary.json").read_text())
    with np.load(out / "solution.npz") as z:
        sol = {k: z[k] for k in z.files}
    return summary, sol


CONVEX_SETS = ["cost.obstacle_weight=0", "cost.gate_weight=0"]  # no obstacles: one minimum from the still gaze
CONVEX = [a for s in CONVEX_SETS for a in ("--set", s)]


@pytest.fixture(scope="module")
def reference():
    """The same problems solved in this process on the numpy DDP reference (no generated code), per
    method, from the same still-gaze start: the default's and its convex variant."""
    from eyehand_casadi.guesses import plain_guess
    from eyehand_casadi.pipeline import build, ddp_options
    from eyehand_casadi.solvers.ddp import solve_ddp

    out = {}
    for variant, extra in (("default", []), ("convex", CONVEX_SETS)):
        cfg = load_config(None, ["horizon.N=40", "horizon.tau=0.075", "search.enabled=false", "codegen.enabled=false",
                                 "solver.backend=numpy", *extra])
        problem, _ = build(run_settings(cfg), lambda m: None)
        U0 = plain_guess(problem.scene, problem.N, problem.params.tau)
        runs = {m: solve_ddp(problem.ocp, U0, options=ddp_options(cfg, m), backend="numpy") for m in ("ddp", "ilqr")}
        out[variant] = (problem, runs)
    return out


def test_converged_solve_exits_0_with_the_output_contract(tmp_path, cheap, reference):
    out = tmp_path / "run"
    res = solve(out, cheap)
    assert res.returncode == 0, res.stderr
    summary, sol = _contract(out)
    problem, runs = reference["default"]
    assert summary["status"] == "converged" and summary["solver"] == "ddp"
    assert summary["N"] == 40 and summary["tau"] == 0.075 and summary["belief"] == "isotropic"
    assert sol["t"].shape == (41,) and np.isclose(sol["t"][-1], 3.0)
    assert sol["mean"].shape == (41, 17) and sol["variance"].shape == (41, 14) and sol["controls"].shape == (40, 6)
    assert sol["gains"].shape == (40, 6, problem.ocp.nx) and sol["costates"].shape == (41, problem.ocp.nx)
    # the saved plan is the one whose cost is reported: roll its controls out again
    X, J = problem.ocp.rollout(sol["controls"])
    assert summary["cost"] == pytest.approx(J, rel=1e-9)
    np.testing.assert_allclose(sol["belief"], X, rtol=0, atol=1e-9)
    np.testing.assert_allclose(sol["mean"], X[:, :17], rtol=0, atol=1e-9)
    np.testing.assert_allclose(sol["variance"], problem.split(X)[1], rtol=1e-9, atol=0)
    assert summary["cost"] == pytest.approx(runs["ddp"].cost, rel=1e-9)
    resolved = yaml.safe_load((out / "config.yaml").read_text())
    assert resolved["horizon"] == {**load_config(None)["horizon"], "tau": 0.075, "N": 40}  # no search: no refinement
    assert resolved["search"]["enabled"] is False
    assert load_config(out / "config.yaml") == load_config(None, ["horizon.N=40", "horizon.tau=0.075",
                                                                   "search.enabled=false",
                                                                   "output.figures=false", "solver.verbose=0",
                                                                   f"output.dir={out}"])
    assert set(resolved["codegen"]) == {"enabled", "compile_full"}  # no compiler, flags or cache in a config


def test_unconverged_solve_exits_1_and_still_writes_everything(tmp_path, cheap):
    out = tmp_path / "run"
    res = solve(out, cheap, "--set", "solver.max_iterations=1")
    assert res.returncode == 1, res.stderr
    assert "Traceback" not in res.stderr
    summary, sol = _contract(out)
    assert summary["status"] == "max_iterations" and summary["iterations"] == 1
    assert sol["controls"].shape == (40, 6) and np.all(np.isfinite(sol["mean"]))


@pytest.mark.parametrize("method", ["ddp", "ilqr"])
def test_ddp_and_ilqr_run_the_method_they_report(tmp_path, cheap, reference, method):
    """--solver ilqr must run iLQR (not DDP under another name): same iterations and cost as the
    numpy reference of that method, which differ between the two methods."""
    _, runs = reference["default"]
    assert runs["ddp"].iterations != runs["ilqr"].iterations  # the check below can tell them apart
    out = tmp_path / method
    res = solve(out, cheap, "--solver", method)
    assert res.returncode == 0, res.stderr
    summary, _ = _contract(out)
    assert summary["solver"] == method and summary["status"] == "converged"
    assert summary["iterations"] == runs[method].iterations
    assert summary["cost"] == pytest.approx(runs[method].cost, rel=1e-9)
    # the config key does the same as the flag
    out2 = tmp_path / f"{method}-key"
    res = solve(out2, cheap, "--set", f"solver.name={method}")
    assert res.returncode == 0, res.stderr
    s2, _ = _contract(out2)
    assert (s2["solver"], s2["iterations"]) == (method, runs[method].iterations)


@pytest.mark.parametrize("solver", ["ipopt", "fatrop"])
def test_nlp_solvers_run_and_report_failure_honestly(tmp_path, cheap, reference, solver):
    """On the convex variant (fatrop needs minutes from the still gaze among the obstacles)."""
    _, runs = reference["convex"]
    out = tmp_path / solver
    res = solve(out, cheap, *CONVEX, "--solver", solver)
    assert res.returncode == 0, res.stderr
    summary, sol = _contract(out)
    assert summary["solver"] == solver and summary["status"] == "Solve_Succeeded"
    assert summary["primal_infeasibility"] <= 1e-8
    assert summary["cost"] == pytest.approx(runs["ddp"].cost, rel=1e-6)  # the same minimum as DDP
    # one iteration cannot solve it: the solver's failure is a failure (exit 1, its own status)
    out = tmp_path / f"{solver}-1"
    res = solve(out, cheap, *CONVEX, "--solver", solver, "--set", "nlp.max_iter=1")
    assert res.returncode == 1, res.stderr
    summary, _ = _contract(out)
    assert summary["solver"] == solver and summary["status"] not in ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def test_config_error_exits_2_before_anything_is_written(tmp_path, cheap):
    for args in (["--set", "horizon.N=1"], ["--solver", "ilqr", "--set", "solver.regularization=lm"]):
        out = tmp_path / "never"
        res = solve(out, cheap, *args)
        assert res.returncode == 2 and res.stderr.startswith("error: ") and len(res.stderr.strip().splitlines()) == 1
        assert not out.exists()


@pytest.fixture(scope="module")
def compared(tmp_path_factory, cheap):
    out = tmp_path_factory.mktemp("compare")
    res = compare(out, cheap, *CONVEX, "--solvers", "ipopt", "fatrop")
    return out, res


def test_compare_agrees_exits_0_and_cold_ipopt_reaches_the_ddp_minimum(compared):
    """The cold cross-check, on the convex variant: from the same still-gaze start, Ipopt and fatrop
    without any help from DDP reach DDP's minimum; polished from DDP's solution they agree with it.
    (With the obstacles, cold Ipopt from this start finds another local minimum, 0.2% cheaper.)"""
    out, res = compared
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr
    rep = json.loads((out / "comparison.json").read_text())
    assert rep["agree"] is True
    for solver in ("ipopt", "fatrop"):
        entry = rep["solvers"][solver]
        cold = entry["cold_start"]
        assert cold["nlp"]["converged"], cold
        assert cold["cost_rel_diff"] <= 1e-6 and cold["max_abs_du"] <= 1e-4 and cold["agree"], cold
        assert entry["kkt_at_ddp"]["dual"] <= rep["solvers"][solver]["tolerances"]["kkt_dual"]


def test_compare_exits_1_when_a_tolerance_cannot_be_met(tmp_path, cheap):
    out = tmp_path / "strict"
    res = compare(out, cheap, "--no-cold", "--set", "compare.kkt_dual=1e-12")  # the DDP solution has ~1e-10
    assert res.returncode == 1, res.stderr
    rep = json.loads((out / "comparison.json").read_text())
    assert rep["agree"] is False and any("kkt_dual" in r for r in rep["reasons"]) and rep["kkt_at_ddp"]["dual"] > 1e-12


def test_compare_config_error_exits_2(tmp_path, cheap):
    out = tmp_path / "never"
    res = compare(out, cheap, "--set", "compare.cost_rel=-1")
    assert res.returncode == 2 and res.stderr.startswith("error: compare.cost_rel")
    assert not out.exists()


# one saccadic start (the first order, one lead time), so that the eye moves and the latency matters
ONE_START = ["search.enabled=true", "search.include_plain=false", "search.orders=[[first_gate, second_gate, target]]",
             "search.lead_times_s=[1.0]", "search.target_delays_s=[0.0]", "solver.max_iterations=3",
             "horizon.refine_levels=0"]


def _sets(items):
    return [a for v in items for a in ("--set", v)]


@pytest.fixture(scope="module")
def isotropic_3(tmp_path_factory, cheap):
    """Three DDP iterations of the default (isotropic belief) from one saccadic start: the reference
    of the variants below."""
    out = tmp_path_factory.mktemp("iso3")
    res = solve(out, cheap, *_sets(ONE_START))
    assert res.returncode == 1, res.stderr
    return _contract(out)


def _latency_ref(k, a_e, p):
    speed = np.hypot(a_e[:, 0], a_e[:, 1])
    if p.latency_model == "gaussian":
        return p.tau + k * np.exp(-p.latency_rate * speed ** 2 / (p.latency_speed ** 2 * p.tau))
    measure = np.sqrt(speed ** 2 + p.norm_eps ** 2) - (p.norm_eps if p.latency_norm == "shifted" else 0.0)
    return p.tau + k / (1 + p.alpha_k * measure)


@pytest.mark.parametrize("variant", [
    ["belief=diagonal"],  # (the full belief takes 1.5 min here; test_model.py checks it against the isotropic one)
    ["model.latency_model=paper"], ["model.latency_model=paper", "model.latency_norm=paper"],
    ["model.proprioceptive_cap=none"]], ids=lambda v: "+".join(v))
def test_model_variants_run_end_to_end(tmp_path, cheap, isotropic_3, variant):
    """Each variant through the whole program (three DDP iterations from one saccadic start): the
    saved plan's cost, recomputed in this process from the written config.yaml, is the reported
    one, and its latency follows the variant's eq. 5; the exact belief forms give the isotropic
    run's iterates."""
    from eyehand_casadi.pipeline.settings import model_parameters
    from eyehand_casadi.pipeline import build

    out = tmp_path / "run"
    res = solve(out, cheap, *_sets(ONE_START + variant))
    assert res.returncode == 1, res.stderr  # three iterations do not converge
    summary, sol = _contract(out)
    assert summary["status"] == "max_iterations" and summary["iterations"] == 3
    cfg = load_config(out / "config.yaml", ["codegen.enabled=false", "solver.backend=numpy"])
    for v in variant:
        key, value = v.split("=")
        section, _, name = key.partition(".")
        assert (cfg[section][name] if name else cfg[section]) == value
    problem, _ = build(run_settings(cfg), lambda m: None)
    X, J = problem.ocp.rollout(sol["controls"])
    assert summary["cost"] == pytest.approx(J, rel=1e-9)
    np.testing.assert_allclose(sol["variance"], problem.split(X)[1], rtol=1e-9, atol=0)
    p = model_parameters(cfg)
    k, a_e = sol["mean"][:, 6], sol["controls"][:, 4:6]
    np.testing.assert_allclose(k[1:], _latency_ref(k[:-1], a_e, p), rtol=1e-9, atol=0)
    assert k.min() < 0.5 * k.max()  # the plan has saccades: the latency was reset
    iso_summary, iso = isotropic_3
    if variant[0].startswith("belief="):
        assert summary["belief"] == variant[0].split("=")[1]
        assert summary["cost"] == pytest.approx(iso_summary["cost"], rel=1e-10)
        np.testing.assert_allclose(sol["controls"], iso["controls"], rtol=0, atol=1e-10)
        np.testing.assert_allclose(sol["variance"], iso["variance"], rtol=1e-9, atol=0)
    else:
        assert abs(summary["cost"] / iso_summary["cost"] - 1) > 1e-4  # the variant changed the plan
