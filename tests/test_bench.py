"""scripts/bench.py in its quick mode (small N, one repeat): it runs and writes valid JSON with
every field the benchmark promises."""
from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "bench.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_script", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_quick_benchmark_writes_every_field(bench, cache_dir, tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert bench.main(["--quick", "--cache-dir", str(cache_dir), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    for word in ("ddp", "ilqr", "ipopt", "fatrop", "floor", "search", "scaling", "targets", "peak memory", "closed loop", "replan every"):
        assert word in text
    r = json.loads(out.read_text())  # valid JSON (no NaN: allow_nan=False when written)

    def number(v, positive=True):
        assert isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v), v
        if positive:
            assert v > 0, v

    assert r["problem"]["N"] == 20
    # the solvers, side by side from the same start
    assert set(r["solvers"]) == {"ddp", "ddp-numpy", "ilqr", "ipopt", "fatrop"}
    for name, s in r["solvers"].items():
        for key in ("wall_time_s", "time_per_iteration_s", "ratio_to_ddp", "cost"):
            number(s[key])
        assert isinstance(s["iterations"], int) and s["iterations"] > 0
        assert isinstance(s["status"], str) and s["status"]
        assert len(s["wall_time_samples_s"]) == 1  # one repeat in quick mode
    t_ddp = r["solvers"]["ddp"]["wall_time_s"]
    for name, s in r["solvers"].items():
        assert s["ratio_to_ddp"] == pytest.approx(s["wall_time_s"] / t_ddp, rel=1e-12), name
    assert r["targets"]["ipopt_over_ddp"]["value"] == r["solvers"]["ipopt"]["ratio_to_ddp"]
    assert r["solvers"]["ddp"]["backend"] == "compiled" and r["solvers"]["ddp-numpy"]["backend"] == "numpy"
    # same optimum (the iteration counts may differ by the last steps: at convergence the stopping
    # tests compare cost changes at the rounding level)
    assert r["solvers"]["ddp"]["cost"] == pytest.approx(r["solvers"]["ddp-numpy"]["cost"], rel=1e-9)
    assert r["start"]["name"] and isinstance(r["start"]["index"], int)
    # one-off costs, apart from the solves
    o = r["one_off"]
    for key in ("model_build_s", "codegen_build_s", "ipopt_build_s", "fatrop_build_s"):
        number(o[key], positive=False)
    for m in ("ddp", "ilqr"):
        number(o[f"{m}_iteration"]["build_time_s"], positive=False)
        assert isinstance(o[f"{m}_iteration"]["cached"], bool)
    # floor, search, scaling, targets, memory
    f = r["floor"]
    for key in ("floor_s", "ddp_per_iteration_s", "ddp_per_iteration_over_floor", "kernel_linearize_s",
                "kernel_sweep_s", "kernel_rollout_s"):
        number(f[key])
    number(r["search"]["total_s"])
    assert len(r["search"]["starts"]) >= 2
    srch = r["search"]
    converged = [s["cost"] for s in srch["starts"] if s["status"] == "converged"]
    assert srch["best_start"]["cost"] == min(converged or [s["cost"] for s in srch["starts"]])
    assert srch["starts"][srch["best_start"]["index"]]["name"] == srch["best_start"]["name"]
    rows = r["scaling"]["rows"]
    assert [row["N"] for row in rows] == [10, 20]
    for row in rows:
        number(row["per_iteration_s"])
        number(row["total_s"])
    number(r["scaling"]["exponents"]["isotropic"]["per_iteration"], positive=False)
    assert set(r["targets"]) == {"ddp_per_iteration_over_floor", "ipopt_over_ddp", "fatrop_over_ddp", "search_total_s",
                                 "closed_loop_feedback_s", "closed_loop_replan_s"}
    fb = r["closed_loop"]["feedback"]
    assert fb["trials"] == 40 and fb["N"] == 20
    for key in ("generated_s", "generated_1_s", "numpy_s", "numpy_over_generated", "generated_per_trial_step_us"):
        number(fb[key])
    assert fb["numpy_over_generated"] == pytest.approx(fb["numpy_s"] / fb["generated_s"], rel=1e-12)
    assert fb["max_abs_difference"] < 1e-10  # the generated loop and the numpy loop ran the same trials
    rp = r["closed_loop"]["replan"]
    assert rp["trials"] == 2 and rp["solves"] == 2 * 3  # replans at steps 5, 10, 15 of N = 20
    assert r["targets"]["closed_loop_replan_s"]["value"] == rp["wall_s"]
    for t in r["targets"].values():
        number(t["value"])
        assert isinstance(t["met"], bool) and t["target"]
    number(r["peak_memory"]["self_mb"])
