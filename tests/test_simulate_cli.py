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
TRIALS = 80
N = 40
OUTPUTS = {"config.yaml", "solution.npz", "solution_ce.npz", "simulation.json", "trials.npz", "figure2.png", "outcomes.png"}


def _run(*args):
    code = "import sys; from eyehand_casadi.cli import simulate_main; sys.exit(simulate_main())"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, cwd=ROOT, timeout=900)


@pytest.fixture(scope="module")
def cheap_config(tmp_path_factory, cache_dir):
    """The default scene, prior, search and world on a coarse grid (tau = 0.075 s, N = 40: still
    3 s; a single step, not refined: the claims below are of the closed loop at this step, and
    tests/test_refine.py checks the refinement's), the receding-horizon policy every 8 steps (0.6 s)."""
    path = tmp_path_factory.mktemp("simulate-config") / "cheap.yaml"
    path.write_text(yaml.safe_dump({
        "horizon": {"tau": 0.075, "N": N, "refine_levels": 0},
        "solver": {"verbose": 0},
        "simulate": {"trials": TRIALS, "policy": "replan", "replan_every": 8, "workers": 2},
        "world": {"model": "independent", "drift": True},  # the worlds of the planner's prior, as the claims below say
    }))
    return path


@pytest.fixture(scope="module")
def simulated(cheap_config, tmp_path_factory):
    out = tmp_path_factory.mktemp("simulate") / "run"
    proc = _run("--config", str(cheap_config), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    return out, proc


def _arrays(path):
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def test_outputs_read_back(simulated):
    out, proc = simulated
    assert {p.name for p in out.iterdir()} == OUTPUTS  # and no temporary files
    assert "trials (belief):" in proc.stdout and "trials (certainty equivalent):" in proc.stdout
    assert f"trials (belief): {TRIALS}/{TRIALS}" in proc.stdout  # progress while the replanned trials run
    report = json.loads((out / "simulation.json").read_text())
    assert report["settings"]["trials"] == TRIALS and report["settings"]["seed"] == 0
    assert report["settings"]["policy"] == "replan" and report["settings"]["N"] == N
    plans = report["plans"]
    assert plans["belief"]["gaze_travel"] > 0.3
    assert [g for g in plans["belief"]["fixation_order"] if g != "start"] == ["right_gate", "left_gate", "target"]
    # the certainty-equivalent search: every converged start ends at the same still-eye plan
    ce = plans["certainty_equivalent"]
    assert ce["gaze_travel"] < 1e-6 and ce["fixation_order"] == ["start"] and ce["starts_converged"] > 10
    lo, hi = ce["converged_cost_range"]
    assert hi - lo <= 1e-9 * abs(lo) and ce["plain_start_cost"] == pytest.approx(ce["cost"], rel=1e-9)
    arrays = _arrays(out / "trials.npz")
    nx = 17 + 7  # isotropic belief
    for pre, name in (("belief", "belief"), ("ce", "certainty_equivalent")):
        assert arrays[f"{pre}_true_states"].shape == (TRIALS, N + 1, 17)
        assert arrays[f"{pre}_beliefs"].shape == (TRIALS, N + 1, nx)
        assert arrays[f"{pre}_controls"].shape == (TRIALS, N, 6)
        assert arrays[f"{pre}_nees"].shape == (TRIALS, N + 1)
        agg = report["planners"][name]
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


@pytest.mark.xfail(strict=False, reason="issue 21: since each re-solve starts from the feasible rollout of the executed "
                   "policy (the first step no longer raises the cost; the infeasible tracking start raised it in 89% of "
                   "the re-solves) the receding horizon's benefit in these independent, drifting worlds is smaller: "
                   "belief still fails less often but McNemar p = 0.12 at 80 trials (0.001 with the tracking start); "
                   "the default policy gate_feedback carries the benefit (docs/results/closed-loop.md)")
def test_belief_space_plan_fails_less_often_than_certainty_equivalence(simulated):
    """The issue's claim on the default scene, in worlds drawn from the planner's prior: the
    belief-space plan's probability of a collision or a missed gate is lower than the certainty-
    equivalent plan's, in the same 80 worlds with the same noise (receding horizon, every 0.6 s).
    The test: McNemar's exact test on the discordant pairs (two-sided p < 0.05) and Newcombe's
    95% interval of the paired difference below 0."""
    report = json.loads((simulated[0] / "simulation.json").read_text())
    failure = report["paired"]["failure"]
    p_belief = report["planners"]["belief"]["failure"]["p"]
    p_ce = report["planners"]["certainty_equivalent"]["failure"]["p"]
    assert p_belief < p_ce
    assert failure["mcnemar"]["p_two_sided"] < 0.05
    assert failure["difference_ci95"][1] < 0


def test_from_a_run_directory_reuses_its_plans_and_reproduces_its_trials(simulated, cheap_config, tmp_path):
    out, _ = simulated
    again = tmp_path / "again"
    proc = _run("--config", str(cheap_config), "--from", str(out), "--out", str(again), "--trials", "6",
                "--workers", "1", "--no-figures")
    assert proc.returncode == 0, proc.stderr
    assert "read from" in proc.stdout and "search:" not in proc.stdout
    first, repeat = _arrays(out / "trials.npz"), _arrays(again / "trials.npz")
    for key in ("belief_true_states", "belief_controls", "ce_true_states", "ce_nees", "belief_success"):
        np.testing.assert_array_equal(first[key][:6], repeat[key])  # trial i depends on (seed, i) alone


def test_the_table_script_reports_the_run(simulated):
    proc = subprocess.run([sys.executable, "scripts/closed_loop_table.py", str(simulated[0])], capture_output=True,
                          text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 0, proc.stderr
    report = json.loads((simulated[0] / "simulation.json").read_text())
    rows = proc.stdout.strip().splitlines()
    assert len(rows) == 3 and rows[2].startswith(f"| run (N = {N}, tau = 0.075) | replan every 8 | {TRIALS} |")
    assert f"{report['planners']['belief']['failure']['p']:.3f} [" in rows[2]
    assert f"{report['paired']['failure']['difference']:+.3f} [" in rows[2]


@pytest.fixture(scope="module")
def feedback_run(simulated, cheap_config, tmp_path_factory):
    out = tmp_path_factory.mktemp("feedback") / "run"
    proc = _run("--config", str(cheap_config), "--from", str(simulated[0]), "--out", str(out), "--policy", "feedback",
                "--trials", "400", "--no-figures")
    assert proc.returncode == 0, proc.stderr
    return out


def test_other_policies_run_in_the_same_worlds(simulated, feedback_run):
    report = json.loads((feedback_run / "simulation.json").read_text())
    assert report["settings"]["policy"] == "feedback" and report["planners"]["belief"]["trials"] == 400
    first, other = _arrays(simulated[0] / "trials.npz"), _arrays(feedback_run / "trials.npz")
    np.testing.assert_array_equal(first["x0_true"], other["x0_true"][:TRIALS])


@pytest.mark.xfail(strict=True, reason="DDP's local feedback policy u = U + K (b - B) does not carry the belief-space "
                   "plan's benefit into worlds drawn from the prior (README, Closed loop): the worlds deviate from the "
                   "plan by ~0.03, ten obstacle sizes (the cost's sqrt(obstacle_variance)), and the gains on the covariance "
                   "parameters reach ~1e3")
def test_the_benefit_holds_with_the_feedback_policy_too(feedback_run):
    report = json.loads((feedback_run / "simulation.json").read_text())
    failure = report["paired"]["failure"]
    assert failure["difference_ci95"][1] < 0 and failure["mcnemar"]["p_two_sided"] < 0.05


@pytest.fixture(scope="module")
def scheduler():
    """The address of a LocalCluster of 2 worker processes (as `dask scheduler` + `dask worker`)."""
    from distributed import Client

    from eyehand_casadi.sweep.runner import local_cluster

    with local_cluster(2) as cluster, Client(cluster, set_as_default=False) as client:
        yield cluster.scheduler_address, client


@pytest.mark.parametrize("policy", ["replan", "feedback"])
def test_trials_on_a_dask_cluster_equal_the_local_ones(simulated, feedback_run, cheap_config, scheduler, tmp_path,
                                                       policy):
    """simulate.executor dask: slices of trials as tasks of the cluster, each worker building the
    engine once and drawing its slice's worlds itself; trials.npz equals the local run's trials."""
    address, client = scheduler
    out = tmp_path / "dask"
    proc = _run("--config", str(cheap_config), "--from", str(simulated[0]), "--out", str(out), "--policy", policy,
                "--trials", "12", "--no-figures", "--set", "simulate.executor=dask", "--scheduler", address)
    assert proc.returncode == 0, proc.stderr
    assert "trials (belief): 12/12" in proc.stdout and "trials (certainty equivalent): 12/12" in proc.stdout
    report = json.loads((out / "simulation.json").read_text())
    assert report["settings"]["executor"] == "dask" and report["settings"]["policy"] == policy
    assert report["settings"]["scheduler"] == address
    local = _arrays((simulated[0] if policy == "replan" else feedback_run) / "trials.npz")
    remote = _arrays(out / "trials.npz")
    for pre in ("belief", "ce"):
        for name in ("true_states", "beliefs", "controls", "nees", "success", "collision"):
            np.testing.assert_array_equal(remote[f"{pre}_{name}"], local[f"{pre}_{name}"][:12], err_msg=f"{pre}_{name}")
    built = client.run(lambda dask_worker: [k for k in getattr(dask_worker, "eyehand_built", {}) if "WorkerTrials" in k])
    assert sum(len(v) for v in built.values()) >= 2  # the trials ran on the workers (both planners' engines)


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
    (["--set", "simulate.executor=dask"], ["simulate.executor dask", "--scheduler", "EYEHAND_SCHEDULER"]),
    (["--set", "simulate.executor=dask", "--scheduler", "tcp://127.0.0.1:9"], ["scheduler", "cannot reach"]),
    (["--set", "simulate.scheduler=tcp://127.0.0.1:9"], ["simulate.scheduler", "no longer a config key", "--scheduler"]),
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
    assert set(cfg["simulate"]) == {"trials", "policy", "replan_every", "workers", "executor"}
    assert cfg["simulate"]["executor"] == "local"
    assert set(cfg["world"]) == {"model", "prior_scale", "scene", "drift"} and cfg["world"]["scene"] is None
    fixed = load_config(None, ["world.scene={target: [0.5, 0.9], gates: {left: [[0.42, 0.7], [0.46, 0.7]], "
                               "right: [[0.63, 0.4], [0.67, 0.4]]}}"])
    assert fixed["world"]["scene"]["gates"]["right"] == [[0.63, 0.4], [0.67, 0.4]]
