"""eyehand-fit (docs/fit.md): the estimator's pieces, a key without influence called not determined,
and a cheap recovery of cost.obstacle_weight from synthetic data made by the model itself (N 40)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from eyehand_casadi.config import ConfigError, load_config
from eyehand_casadi.fit import estimate as est
from eyehand_casadi.pipeline.settings import fit_settings

FAST = {"horizon.N": 40, "horizon.tau": 0.075, "search.orders": [["first_gate", "second_gate", "target"]],
        "search.lead_times_s": [1.0], "search.target_delays_s": [-0.15], "search.routes": [["through", "through"]],
        "search.refine_plans": 1, "search.refine_max_solves": 6, "search.include_plain": False, "search.workers": 1,
        "fit.workers": 1, "fit.grid": 5, "fit.max_evaluations": 8, "recordings.bootstrap": 300}


def test_fit_keys_checked():
    cfg = load_config(None)
    fs = fit_settings(cfg, ["model.sigma_c=0.0005:0.005"])
    assert (fs.keys, fs.bounds) == (("model.sigma_c",), ((0.0005, 0.005),))
    assert fs.start == (min(max(cfg["model"]["sigma_c"], 0.0005), 0.005),)
    fs = fit_settings(cfg, ["cost.obstacle_weight"])
    assert fs.bounds == ((pytest.approx(0.005), pytest.approx(0.5)),)
    assert fs.grid == cfg["fit"]["grid"] and fs.statistics == tuple(cfg["fit"]["statistics"])
    for bad, field in (("model.nope", "not a key"), ("model.latency_model", "numeric"), ("model.sigma_c=2:1", "LO < HI"),
                       ("model.sigma_c=-1:1", "sigma_c"), ("model.sigma_b", "not a key")):
        with pytest.raises(ConfigError, match=field):
            fit_settings(cfg, [bad])
    with pytest.raises(ConfigError, match="twice"):
        fit_settings(cfg, ["model.sigma_c", "model.sigma_c=0.001:0.01"])


def test_sandwich_is_the_efficient_covariance_when_weight_is_inverse_covariance():
    rng = np.random.default_rng(1)
    A = rng.standard_normal((6, 6))
    cov = A @ A.T + 6 * np.eye(6)
    G = rng.standard_normal((6, 2))
    L = np.linalg.cholesky(cov)
    V = est.sandwich(G, L, cov)
    np.testing.assert_allclose(V, np.linalg.inv(G.T @ np.linalg.solve(cov, G)), rtol=1e-10)


def test_profile_interval_and_flat_verdict():
    xs = np.linspace(0, 2, 21)
    q = 25 * (xs - 1.0) ** 2  # Q - Q_min = 3.84 at 1 +- 0.392
    iv = est.profile_interval(xs, q, 0.0)
    assert iv[0] == pytest.approx(1 - np.sqrt(est.CHI2_1_95 / 25), abs=0.01)
    assert iv[1] == pytest.approx(1 + np.sqrt(est.CHI2_1_95 / 25), abs=0.01)
    flat = {"k": (xs, 0.5 + 0 * xs)}
    why = est.identifiability(["k"], [(0, 2)], [1.0], [0.1], [[1.0]], flat, 0.5)
    assert why["k"].startswith("not determined: flat profile")
    inside = est.identifiability(["k"], [(0, 2)], [1.0], [0.1], [[1.0]], {"k": (xs, q)}, 0.0)
    assert inside["k"] is None
    q_edge = 25 * (xs - 1.9) ** 2  # within 3.84 of the minimum up to the upper bound
    assert est.profile_interval(xs, q_edge, 0.0) is None
    into = est.identifiability(["k"], [(0, 2)], [1.9], [0.1], [[1.0]], {"k": (xs, q_edge)}, 0.0)
    assert "runs into the bounds" in into["k"]


def test_model_sampling_covariance_of_the_means():
    """The model's statistics are means of its simulated trials: their covariance is the trials'
    over their number, pairwise where a trial lacks a quantity (a gate never fixated)."""
    from eyehand_casadi.pipeline.fit import model_covariance, trials_covariance

    rng = np.random.default_rng(4)
    rows = rng.standard_normal((50, 3)) @ np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]])
    np.testing.assert_allclose(trials_covariance(rows), np.cov(rows, rowvar=False), rtol=1e-12)
    gappy = rows.copy()
    gappy[:10, 2] = np.nan
    C = trials_covariance(gappy)
    assert C[2, 2] == pytest.approx(np.var(rows[10:, 2], ddof=1))
    assert C[0, 0] == pytest.approx(np.var(rows[:, 0], ddof=1))
    keep = np.array([True, False, True])
    row = {"trials": 50, "statistics_covariance": (C / 50).tolist()}
    np.testing.assert_allclose(model_covariance(row, keep), (C / 50)[np.ix_(keep, keep)])
    assert not model_covariance({"trials": 1, "statistics_covariance": None}, keep).any()  # the plan alone


def test_the_weight_recomputes_every_finished_objective(tmp_path):
    """The weight comes from the start point's evaluation: every row's Q is recomputed with it, and
    Q before it is set is NaN (not a number made with another weight)."""
    from eyehand_casadi.fit.runner import Fit, Journal

    j = Journal(tmp_path / "p" / "evaluations.jsonl", resume=False)
    data, keep = np.array([1.0, 2.0]), np.array([True, True])
    fit = Fit(None, None, j, data, keep, None, np.eye(2), lambda m: None)
    row = {"theta": [0.1], "statistics": [0.0, 0.0]}
    assert np.isnan(fit.q(row))
    j.add({**row, "objective": fit.q(row)}, np.zeros((2, 6)))
    fit.set_weight(np.linalg.cholesky(np.diag([1.0, 4.0])))
    assert j.rows[Journal.key([0.1])]["objective"] == pytest.approx(1.0 + 4.0 / 4.0)


@pytest.fixture(scope="module")
def model_data(tmp_path_factory):
    """A synthetic data set made by the model itself at N 40 (closed-loop trials, tracker noise)."""
    from eyehand_casadi.pipeline.fit_synthetic import model_dataset

    cfg = load_config("configs/default.yaml", {**FAST, "world.prior_scale": 0.1})
    out = tmp_path_factory.mktemp("fit") / "synthetic_model"
    model_dataset(cfg, {"cost.obstacle_weight": 0.05}, str(out), subjects=4, trials=8, seed=3)
    return cfg, out


def test_a_key_without_influence_is_called_not_determined(model_data, tmp_path):
    """scene.obstacle_size only draws the obstacles: its profile is flat and no estimate is returned;
    the command exits 1 (written, a parameter not determined)."""
    from eyehand_casadi.cli_fit import fit_main

    cfg, data = model_data
    argv = ["--data", str(data), "--fit", "scene.obstacle_size=0.008:0.016", "--out", str(tmp_path / "fit")]
    for k, v in cfg_overrides(cfg).items():
        argv += ["--set", f"{k}={v}"]
    assert fit_main(argv) == 1
    p = json.loads((tmp_path / "fit" / "fit.json").read_text())["parameters"]["scene.obstacle_size"]
    assert p["estimate"] is None and not p["determined"]
    assert p["message"].startswith("not determined: flat profile")
    for name in ("fit.png", "evaluations.jsonl", "run/solution.npz", "comparison/data_comparison.json"):
        assert (tmp_path / "fit" / name).is_file(), name
    assert not (tmp_path / "fit.partial").exists()


def cfg_overrides(cfg) -> dict:
    out = {}
    for k, v in {**FAST, "world.prior_scale": 0.1}.items():
        out[k] = json.dumps(v).replace('"', "") if isinstance(v, list) else v
    return out


def test_recovery_of_the_obstacle_weight_at_N40(model_data, tmp_path):
    """The model's own data (truth 0.05, not told: the fit's config says 0.1): the fit from 64
    closed-loop trials with the tracker's noise covers it (one seed; scripts/fit_recovery.py's 10 sets
    measure the coverage, docs/fit.md)."""
    from eyehand_casadi.config import apply_overrides
    from eyehand_casadi.pipeline.fit import run_fit

    cfg, data = model_data
    cfg = apply_overrides(cfg, {"fit.trials": 64, "fit.grid": 7, "cost.obstacle_weight": 0.1})
    rep = run_fit(str(data), cfg, ["cost.obstacle_weight=0.01:0.25"], str(tmp_path / "fit"), echo=lambda m: None,
                  run_outputs=False)
    p = rep["parameters"]["cost.obstacle_weight"]
    assert p["determined"], p["message"]
    assert p["interval_95"][0] <= 0.05 <= p["interval_95"][1]
    assert p["interval_95"][1] - p["interval_95"][0] < 0.5 * (0.25 - 0.01)  # the data say something


def test_resume_reuses_the_journal(tmp_path):
    from eyehand_casadi.fit.runner import Journal

    j = Journal(tmp_path / "p" / "evaluations.jsonl", resume=False)
    j.add({"theta": [0.1], "objective": 1.0}, np.zeros((2, 6)))
    with open(j.path, "a") as f:
        f.write('{"theta": [0.2], "obj')  # a line cut by an interruption
    with pytest.raises(ConfigError, match="--resume"):
        Journal(j.path, resume=False)
    again = Journal(j.path, resume=True)
    assert list(again.rows) == [Journal.key([0.1])] and again.plans[Journal.key([0.1])].shape == (2, 6)


def test_the_estimates_do_not_depend_on_the_local_workers(model_data, tmp_path):
    """fit.workers 1 (in this process) and 2 (spawned processes: the grid's points in parallel)
    give the same evaluations and the same estimate, interval and objective."""
    from eyehand_casadi.config import apply_overrides
    from eyehand_casadi.pipeline.fit import run_fit

    cfg, data = model_data
    reports = {}
    for workers in (1, 2):
        c = apply_overrides(cfg, {"fit.grid": 5, "fit.max_evaluations": 6, "fit.workers": workers,
                                  "cost.obstacle_weight": 0.1})
        reports[workers] = run_fit(str(data), c, ["cost.obstacle_weight=0.01:0.25"], str(tmp_path / f"fit{workers}"),
                                   echo=lambda m: None, run_outputs=False)
    one, two = (reports[w]["parameters"]["cost.obstacle_weight"] for w in (1, 2))
    assert reports[1]["evaluations"] == reports[2]["evaluations"]
    assert one["objective_minimum_at"] == two["objective_minimum_at"] and one["interval_95"] == two["interval_95"]
    assert one["estimate"] == two["estimate"] and reports[1]["objective"] == reports[2]["objective"]


def test_searched_evaluations_are_refined_like_eyehand_solve(model_data, tmp_path):
    """fit.search: each evaluation's plan is the search's best refined by horizon.refine_levels (the
    statistics at the finest step; the warm start kept at the config's), and the estimates' run/ is
    eyehand-solve's refined run."""
    from eyehand_casadi.config import apply_overrides
    from eyehand_casadi.pipeline.fit import run_fit

    cfg, data = model_data
    cfg = apply_overrides(cfg, {"fit.search": True, "fit.grid": 3, "fit.max_evaluations": 2,
                                "horizon.refine_levels": 1, "fit.statistics": ["lead", "right_gate"]})
    run_fit(str(data), cfg, ["model.sigma_c=0.0005:0.002"], str(tmp_path / "fit"), echo=lambda m: None)
    rows = [json.loads(line) for line in (tmp_path / "fit" / "evaluations.jsonl").read_text().splitlines()]
    assert rows and all(r["tau"] == pytest.approx(0.0375) for r in rows)
    summary = json.loads((tmp_path / "fit" / "run" / "summary.json").read_text())
    assert (summary["N"], summary["tau"]) == (80, 0.0375)
    assert [lv["N"] for lv in summary["discretisation"]["levels"]] == [40, 80]
