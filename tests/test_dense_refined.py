"""scripts/check_dense_refined.py (issue 22's dense check at the refined step) on one cheap scene:
N 30 at tau 0.1 s, the numpy DDP reference, one halving (refine_levels 1), 3 random starts (~1 min).
What is checked is the script's logic, not the figures (those are docs/convergence.md's): the
dense plans are refined to the reported plan's own step and N, they are the dense search's best
plans, and the verdict fails a reported cost worse than the dense-refined best by more than 0.5%.
"""
from __future__ import annotations

import copy
import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIG = str(ROOT / "configs" / "default.yaml")
# tests/test_refine.py's cheap problem (one order, one route, two lead times), one halving; the
# dense search's timing refinement cut to 2 solves per plan
SETS = ["horizon.N=30", "horizon.tau=0.1", "codegen.enabled=false", "solver.verbose=0", "search.workers=1",
        "search.include_plain=false", "search.orders=[[first_gate, second_gate, target]]",
        "search.lead_times_s=[1.0, 0.7]", "search.target_delays_s=[0.0]", "search.routes=[[through, through]]",
        "search.refine_plans=0", "horizon.refine_levels=1", "search.refine_max_solves=2"]


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location("check_dense_refined", ROOT / "scripts" / "check_dense_refined.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def row(script, tmp_path_factory):
    return script.check_scene(CONFIG, SETS, 3, tmp_path_factory.mktemp("dense") / "run")


def test_the_dense_plans_are_solved_at_the_reported_step(row):
    rep, dense = row["reported"], row["dense"]
    assert rep["tau"] == pytest.approx(0.05) and rep["N"] == 60  # the reported plan: one halving of N 30, tau 0.1
    assert dense["search_step"], "no converged dense plan at the search's step"
    assert all(p["N"] == 30 and p["tau"] == pytest.approx(0.1) for p in dense["search_step"])
    assert dense["refined"] and all(p["N"] == rep["N"] and p["tau"] == pytest.approx(rep["tau"]) for p in dense["refined"])
    assert dense["best"]["N"] == rep["N"]
    # the refined plans are the dense search's distinct best ones (one per order and routes), the best first
    kinds = [(tuple(p["fixation_order"] or []), tuple(p["routes"])) for p in dense["search_step"]]
    assert len(set(p["start"] for p in dense["search_step"])) == len(kinds)
    assert {p["start"] for p in dense["refined"]} <= {p["start"] for p in dense["search_step"]}
    assert dense["best"]["cost"] == min(p["cost"] for p in dense["refined"] if p["converged"])


def test_the_verdict_compares_the_reported_cost_with_the_dense_refined_best(script, row):
    best = row["dense"]["best"]["cost"]
    assert row["rel_diff"] == pytest.approx((row["reported"]["cost_refined"] - best) / abs(best))
    assert row["ok"] == (row["rel_diff"] <= 0.005)
    assert script.verdict(best, best) == {"rel_diff": 0.0, "ok": True}
    assert script.verdict(best * 1.004, best)["ok"]
    worse = script.verdict(best * 1.01, best)
    assert not worse["ok"] and worse["rel_diff"] == pytest.approx(0.01)
    assert script.verdict(best * 0.9, best)["ok"]  # cheaper than the dense check passes


def test_the_exit_code_and_the_files_follow_the_verdicts(script, row, tmp_path, monkeypatch, capsys):
    bad = copy.deepcopy(row)
    bad["reported"]["cost_refined"] = row["dense"]["best"]["cost"] * 1.02
    bad.update(script.verdict(bad["reported"]["cost_refined"], row["dense"]["best"]["cost"]))
    good = copy.deepcopy(row)
    good["reported"]["cost_refined"] = row["dense"]["best"]["cost"]
    good.update(script.verdict(good["reported"]["cost_refined"], row["dense"]["best"]["cost"]))
    for fed, code in (([good], 0), ([good, bad], 1)):
        queue = list(fed)
        monkeypatch.setattr(script, "check_scene", lambda *a: queue.pop(0))
        js, md = tmp_path / "d.json", tmp_path / "d.md"
        assert script.main([CONFIG] * len(fed) + ["--json", str(js), "--markdown", str(md)]) == code
        assert [r["ok"] for r in json.loads(js.read_text())] == [r["ok"] for r in fed]
        assert md.read_text().count("**no**") >= (code == 1)
    assert "+2.000%" in capsys.readouterr().out


def test_bad_input_is_one_line_and_exit_2(script, tmp_path, capsys):
    assert script.main([str(tmp_path / "missing.yaml")]) == 2
    assert script.main([CONFIG, "--set", "horizon.N=many"]) == 2
    assert script.main([CONFIG, "--starts", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("check_dense_refined: ") for line in err)
    assert script.halvings(0.02, 0.005) == 2 and script.halvings(0.02, 0.02) == 0
    with pytest.raises(ValueError):
        script.halvings(0.02, 0.003)
