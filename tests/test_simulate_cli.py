"""eyehand-simulate as a user runs it: a cheap config (tau = 0.04 s, N = 75, a small search), its
outputs read back, --from, and the one-line errors of bad input."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from eyehand_casadi.config import load_config

ROOT = Path(__file__).resolve().parent.parent
TRIALS = 150
OUTPUTS = {"config.yaml", "solution.npz", "solution_ce.npz", "simulation.json", "trials.npz", "figure2.png", "outcomes.png"}


def _run(*args):
    code = "import sys; from eyehand_casadi.cli import simulate_main; sys.exit(simulate_main())"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, cwd=ROOT, timeout=900)


@pytest.fixture(scope="module")
def cheap_config(tmp_path_factory, cache_dir):
    """The default scene on test_search's grid (its derivatives are compiled once per session), a
    search of two schedules, one route and no timing stage."""
    path = tmp_path_factory.mktemp("simulate-config") / "cheap.yaml"
    path.write_text(yaml.safe_dump({
        "horizon": {"tau": 0.04, "N": 75},
        "solver": {"verbose": 0, "backend": "numpy"},  # no compiled DDP iteration to build for a few solves
        "search": {"orders": [["first_gate", "second_gate", "target"]], "lead_times_s": [1.0],
                   "target_delays_s": [-0.15], "routes": [["through", "through"]], "refine_plans": 0},
        "simulate": {"trials": TRIALS, "policy": "feedback", "workers": 2},
        "codegen": {"cache_dir": str(cache_dir)},
    }))
    return path


@pytest.fixture(scope="module")
def simulated(cheap_config, tmp_path_factory):
    out = tmp_path_factory.mktemp("simulate") / "run"
    proc = _run("--config", str(cheap_config), "--out", str(out), "--seed", "3")
    assert proc.returncode == 0, proc.stderr
    return out, proc


def test_outputs_read_back(simulated, cheap_config):
    out, proc = simulated
    assert {p.name for p in out.iterdir()} == OUTPUTS  # and no temporary files
    assert "trials (belief):" in proc.stdout and "trials (certainty equivalent):" in proc.stdout
    assert "  timing of " not in proc.stdout  # search.refine_plans: 0 runs no timing stage
    report = json.loads((out / "simulation.json").read_text())
    assert report["settings"]["trials"] == TRIALS and report["settings"]["seed"] == 3
    assert report["settings"]["policy"] == "feedback" and report["settings"]["N"] == 75
    plans = report["plans"]
    assert plans["belief"]["gaze_travel"] > 0.3
    assert [g for g in plans["belief"]["fixation_order"] if g != "start"] == ["right_gate", "left_gate", "target"]
    # the certainty-equivalent search: every converged start ends at the same still-eye plan
    ce = plans["certainty_equivalent"]
    assert ce["gaze_travel"] < 1e-6 and ce["fixation_order"] == ["start"]
    lo, hi = ce["converged_cost_range"]
    assert hi - lo <= 1e-9 * abs(lo) and ce["plain_start_cost"] == pytest.approx(ce["cost"], rel=1e-9)
    with np.load(out / "trials.npz") as z:
        arrays = {k: z[k] for k in z.files}
    nx = 17 + 7  # isotropic belief
    for pre in ("belief", "ce"):
        assert arrays[f"{pre}_true_states"].shape == (TRIALS, 76, 17)
        assert arrays[f"{pre}_beliefs"].shape == (TRIALS, 76, nx)
        assert arrays[f"{pre}_controls"].shape == (TRIALS, 75, 6)
        assert arrays[f"{pre}_nees"].shape == (TRIALS, 76)
        agg = report["planners"]["belief" if pre == "belief" else "certainty_equivalent"]
        assert agg["failure"]["count"] == int((~arrays[f"{pre}_success"]).sum())
        assert agg["collision"]["count"] == int(arrays[f"{pre}_collision"].sum())
        lo, hi = agg["failure"]["ci95"]
        assert lo <= agg["failure"]["p"] <= hi
    # the same worlds for both planners: the same true initial states
    np.testing.assert_array_equal(arrays["belief_true_states"][:, 0], arrays["ce_true_states"][:, 0])
    np.testing.assert_array_equal(arrays["x0_true"], arrays["belief_true_states"][:, 0])
    table = report["paired"]["failure"]["table"]
    assert sum(table.values()) == TRIALS
    assert table["first_only"] == int((~arrays["belief_success"] & arrays["ce_success"]).sum())


def test_from_a_run_directory_reuses_its_plans_and_reproduces_the_trials(simulated, cheap_config, tmp_path):
    out, _ = simulated
    again = tmp_path / "again"
    proc = _run("--config", str(cheap_config), "--from", str(out), "--out", str(again), "--seed", "3",
                "--workers", "1", "--no-figures")
    assert proc.returncode == 0, proc.stderr
    assert "read from" in proc.stdout and "search:" not in proc.stdout
    with np.load(out / "trials.npz") as a, np.load(again / "trials.npz") as b:
        for key in ("belief_true_states", "ce_controls", "belief_success", "ce_nees"):
            np.testing.assert_array_equal(a[key], b[key])
    other_seed = tmp_path / "seed4"
    assert _run("--config", str(cheap_config), "--from", str(out), "--out", str(other_seed), "--seed", "4",
                "--trials", "20", "--policy", "open_loop", "--no-figures").returncode == 0
    report = json.loads((other_seed / "simulation.json").read_text())
    assert report["settings"]["policy"] == "open_loop" and report["planners"]["belief"]["trials"] == 20
    with np.load(out / "trials.npz") as a, np.load(other_seed / "trials.npz") as b:
        assert not np.array_equal(a["x0_true"][:20], b["x0_true"])


def _one_line_error(proc, *words):
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    assert "Traceback" not in proc.stderr
    for w in words:
        assert w in lines[0], lines[0]


@pytest.mark.parametrize("args, words", [
    (["--trials", "0"], ["--trials", "expected an integer >= 1"]),
    (["--trials", "many"], ["--trials"]),
    (["--policy", "greedy"], ["--policy", "open_loop"]),
    (["--set", "simulate.replan_every=0"], ["simulate.replan_every", "from 1"]),
    (["--set", "world.prior_scale=0"], ["world.prior_scale"]),
    (["--set", "world.scene={target: [0.5, 0.9]}"], ["world.scene", "gates"]),
    (["--set", "world.scene={target: [0.5, 1.9], gates: {left: [[0.42, 0.7], [0.46, 0.7]], "
              "right: [[0.63, 0.4], [0.67, 0.4]]}}"], ["world.scene.target"]),
    (["--set", "solver.name=ipopt"], ["simulate.policy", "gains"]),
])
def test_bad_input_is_one_line_and_exit_2(cheap_config, tmp_path, args, words):
    out = tmp_path / "out"
    proc = _run("--config", str(cheap_config), "--out", str(out), *args)
    _one_line_error(proc, *words)
    assert not out.exists()


def test_a_from_directory_must_hold_a_plan_of_the_same_config(simulated, cheap_config, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    _one_line_error(_run("--config", str(cheap_config), "--from", str(empty), "--out", str(tmp_path / "a")),
                    "--from", "solution.npz")
    _one_line_error(_run("--config", str(cheap_config), "--from", str(tmp_path / "nowhere"), "--out", str(tmp_path / "b")),
                    "--from", "not a directory")
    out, _ = simulated
    _one_line_error(_run("--config", str(cheap_config), "--from", str(out), "--set", "horizon.N=60",
                         "--set", "horizon.tau=0.05", "--out", str(tmp_path / "c")), "--from", "another config", "horizon.N")
    _one_line_error(_run("--config", str(cheap_config), "--from", str(out), "--set", "model.sigma_c=0.002",
                         "--out", str(tmp_path / "d")), "model.sigma_c")
    assert not any((tmp_path / n).exists() for n in "abcd")


def test_the_config_sections_have_their_defaults_in_the_packaged_yaml():
    cfg = load_config(None)
    assert set(cfg["simulate"]) == {"trials", "policy", "replan_every", "workers"}
    assert set(cfg["world"]) == {"prior_scale", "scene"} and cfg["world"]["scene"] is None
    fixed = load_config(None, ["world.scene={target: [0.5, 0.9], gates: {left: [[0.42, 0.7], [0.46, 0.7]], "
                               "right: [[0.63, 0.4], [0.67, 0.4]]}}"])
    assert fixed["world"]["scene"]["gates"]["right"] == [[0.63, 0.4], [0.67, 0.4]]
