"""DDP against the multiple-shooting NLP on the eye-hand problem (issue: the NLP cross-check)."""
import copy
import json

import pytest

from eyehand_casadi.pipeline.settings import run_settings, search_options
from eyehand_casadi.guesses import plain_guess
from eyehand_casadi.pipeline import build, ddp_options, run_compare
from eyehand_casadi.solvers.compare import compare_solutions
from eyehand_casadi.solvers.ddp import solve_ddp


@pytest.fixture(scope="module")
def coarse_cfg(default_cfg, cache_dir, tmp_path_factory):
    # The default problem on a coarser grid (tau = 0.04 s, N = 75: still 3 s), to keep CI short.
    cfg = copy.deepcopy(default_cfg)
    cfg["horizon"].update(tau=0.04, N=75)
    cfg["solver"]["verbose"] = 0
    cfg["output"]["dir"] = str(tmp_path_factory.mktemp("compare"))
    return cfg


@pytest.fixture(scope="module")
def report(coarse_cfg):
    return run_compare(copy.deepcopy(coarse_cfg), None, solvers=("ipopt", "fatrop"), cold=False, echo=lambda m: None)


def test_ddp_solution_is_a_kkt_point_of_the_nlp(report, coarse_cfg):
    kkt = report["kkt_at_ddp"]
    assert kkt["primal"] <= coarse_cfg["compare"]["kkt_primal"]
    assert kkt["dual"] <= coarse_cfg["compare"]["kkt_dual"]
    assert report["ddp_certificate_min_eig_quu"] > 0


@pytest.mark.parametrize("solver", ["ipopt", "fatrop"])
def test_polished_nlp_agrees_with_ddp(report, coarse_cfg, solver):
    rep = report["solvers"][solver]
    tol = coarse_cfg["compare"]
    assert rep["agree"], rep["reasons"]
    assert rep["cost_rel_diff"] <= tol["cost_rel"]
    assert rep["max_abs_du"] <= tol["controls"] and rep["max_abs_dx"] <= tol["states"]
    assert report["agree"]


def test_report_written_as_json(report, coarse_cfg):
    from pathlib import Path

    data = json.loads((Path(coarse_cfg["output"]["dir"]) / "comparison.json").read_text())
    assert data["agree"] is True and set(data["solvers"]) == {"ipopt", "fatrop"}
    for solver, rep in data["solvers"].items():
        # the relative difference is that of the two costs in the file, and both solved
        a, b = rep["ddp"]["cost"], rep["nlp"]["cost"]
        assert rep["cost_rel_diff"] == pytest.approx(abs(a - b) / max(1.0, abs(a)), rel=1e-9, abs=1e-18)
        assert rep["ddp"]["converged"] and rep["nlp"]["converged"] and rep["nlp"]["solver"] == solver
        assert a == pytest.approx(report["solvers"][solver]["ddp"]["cost"], rel=1e-15)


def test_verdict_is_false_for_a_different_local_minimum(coarse_cfg):
    """The still-eye plan (the trap) against the saccadic one: both converged, both KKT points,
    different costs: the verdict must say they disagree and name both costs."""
    cfg = copy.deepcopy(coarse_cfg)
    problem, _ = build(run_settings(cfg), lambda m: None)
    plain = solve_ddp(problem.ocp, U0=plain_guess(problem.scene, problem.N, problem.params.tau),
                      options=ddp_options(cfg))
    from eyehand_casadi.search import build_starts

    saccadic = solve_ddp(problem.ocp, U0=build_starts(problem, search_options(cfg))[1].U0, options=ddp_options(cfg))
    rep = compare_solutions(problem.ocp, saccadic, plain, cfg["compare"])
    assert not rep["agree"]
    assert any("cost" in r for r in rep["reasons"])
    assert f"{saccadic.cost:.6g}"[:5] in rep["note"] and f"{plain.cost:.6g}"[:5] in rep["note"]


def test_nlp_solver_warm_started_from_a_saved_solution(coarse_cfg, tmp_path):
    """eyehand-solve --solver ipopt with nlp.warm_start: the output contract with the NLP's own
    status and infeasibilities, starting from a saved DDP solution.npz and its costates."""
    from eyehand_casadi.pipeline import run_solve

    cfg = copy.deepcopy(coarse_cfg)
    cfg["horizon"]["refine_levels"] = 0  # the warm start needs the solution at the config's own step
    cfg["output"].update(dir=str(tmp_path / "ddp"), figures=False)
    ddp_run = run_solve(cfg, None, echo=lambda m: None)
    cfg = copy.deepcopy(coarse_cfg)
    cfg["solver"]["name"] = "ipopt"
    cfg["nlp"]["warm_start"] = str(tmp_path / "ddp" / "solution.npz")
    cfg["output"].update(dir=str(tmp_path / "ipopt"), figures=False)
    run = run_solve(cfg, None, echo=lambda m: None)
    s = run.summary
    assert s["solver"] == "ipopt" and s["status"] == "Solve_Succeeded"
    assert s["iterations"] <= 3  # started at the optimum, multipliers included
    assert abs(s["cost"] - ddp_run.summary["cost"]) <= 1e-6 * abs(ddp_run.summary["cost"])
    assert s["primal_infeasibility"] <= 1e-8 and s["dual_infeasibility"] is not None


def test_warm_start_of_the_wrong_shape_is_a_config_error(coarse_cfg, tmp_path):
    import numpy as np

    from eyehand_casadi.config import ConfigError
    from eyehand_casadi.pipeline import run_solve

    bad = tmp_path / "bad.npz"
    np.savez(bad, belief=np.zeros((10, 24)), controls=np.zeros((9, 6)))
    cfg = copy.deepcopy(coarse_cfg)
    cfg["solver"]["name"] = "ipopt"
    cfg["nlp"]["warm_start"] = str(bad)
    cfg["output"].update(dir=str(tmp_path / "out"), figures=False)
    with pytest.raises(ConfigError, match=r"nlp.warm_start: .* expected belief of shape \(76, 24\) .*, got \(10, 24\)"):
        run_solve(cfg, None, echo=lambda m: None)
