"""eyehand-sweep on a LocalCluster of 2 workers at cheap settings (tau 0.075, N 40, no search):
rows equal to the cells run one by one, a worker killed mid-sweep, --resume after an
interruption, a failing cell, the dask executor of the search, and bad input."""
from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest
import yaml

from eyehand_casadi.pipeline.settings import run_settings, search_options
from eyehand_casadi.cli import sweep_main
from eyehand_casadi.executors import DaskExecutor, LocalExecutor
from eyehand_casadi.sweep import expand, parse_spec, run_cell, run_sweep
from eyehand_casadi.sweep.table import read_table

CHEAP = ["horizon.tau=0.075", "horizon.N=40", "search.enabled=false"]
VOLATILE = ("time_s", "host", "pid")  # where and how long: the only fields that differ between runs


@pytest.fixture(scope="module")
def cheap(cache_dir):
    """The cheap settings with the session's codegen cache (the workers compile nothing twice)."""
    return list(CHEAP)


@pytest.fixture(scope="module")
def client(cheap):
    from distributed import Client

    from eyehand_casadi.pipeline import build
    from eyehand_casadi.config import load_config
    from eyehand_casadi.sweep.runner import local_cluster

    build(run_settings(load_config(None, cheap)), echo=lambda m: None)  # the libraries once, before the workers start
    with local_cluster(2) as cluster, Client(cluster, set_as_default=False) as c:
        yield c


def cells_of(raw: dict):
    return expand(parse_spec(raw))


def grid(cheap, targets=((0.5, 0.9), (0.45, 0.92)), iterations=(4, 300)):
    return {"job": "solve", "set": cheap,
            "axes": {"scene.target": [list(t) for t in targets], "solver.max_iterations": list(iterations)}}


def stable(row: dict) -> dict:
    return {k: v for k, v in row.items() if k not in VOLATILE}


def test_a_grid_gives_the_rows_of_its_cells_run_one_by_one(client, cheap, tmp_path):
    cells = cells_of(grid(cheap))
    assert len(cells) == 4
    res = run_sweep(cells, tmp_path / "sweep", client=client, progress=False)
    alone = [run_cell(c).row for c in cells]
    assert [stable(r) for r in res.rows] == [stable(r) for r in alone]
    assert {r["status"] for r in res.rows} == {"converged", "max_iterations"}  # the axis mattered
    table = read_table(tmp_path / "sweep")
    assert list(table["cell"]) == [0, 1, 2, 3]
    assert list(table["solver.max_iterations"]) == [4, 300, 4, 300]
    np.testing.assert_array_equal(table["cost"].to_numpy(), [r["cost"] for r in alone])
    for c in cells:  # a run directory per cell, the usual files
        d = tmp_path / "sweep" / "cells" / c.dir_name
        assert {"summary.json", "solution.npz", "config.yaml", "cell.json"} <= {p.name for p in d.iterdir()}


def test_a_worker_killed_mid_sweep_still_leaves_every_row_complete(client, cheap, tmp_path):
    cells = cells_of(grid(cheap, targets=((0.5, 0.9), (0.45, 0.92), (0.55, 0.88)), iterations=(300, 301)))
    pids = client.run(os.getpid)
    killed, lost = [], []

    def kill_a_busy_worker(cell, row):
        if killed:
            return
        busy = {w: keys for w, keys in client.processing().items() if keys and w in pids}
        if busy:
            worker, keys = next(iter(busy.items()))
            killed.append(pids[worker])
            lost.extend(int(str(k).split("-")[1]) for k in keys)  # task keys are cell-<index>-<hash>
            os.kill(pids[worker], signal.SIGKILL)

    res = run_sweep(cells, tmp_path / "sweep", client=client, progress=False, on_result=kill_a_busy_worker)
    assert killed, "no worker was busy after the first cell"
    assert [r["status"] for r in res.rows] == ["converged"] * 6
    assert lost and all(res.rows[i]["pid"] != killed[0] for i in lost)  # rerun elsewhere
    assert killed[0] not in client.run(os.getpid).values()  # the nanny started a new process
    assert sorted(res.computed) == list(range(6))


def test_resume_after_an_interruption_computes_only_the_missing_cells(client, cheap, tmp_path):
    cells = cells_of(grid(cheap))
    first = []

    def interrupt_after_two(cell, row):
        first.append(cell.index)
        if len(first) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(cells, tmp_path / "sweep", client=client, progress=False, on_result=interrupt_after_two)
    table = read_table(tmp_path / "sweep")
    assert sorted(table["status"] == "pending") == [False, False, True, True]
    again = run_sweep(cells, tmp_path / "sweep", client=client, progress=False, resume=True)
    assert sorted(again.skipped) == sorted(first)
    assert sorted(again.computed) == sorted(set(range(4)) - set(first))
    assert all(r["status"] in ("converged", "max_iterations") for r in again.rows)
    third = run_sweep(cells, tmp_path / "sweep", client=client, progress=False, resume=True)
    assert third.computed == [] and [stable(r) for r in third.rows] == [stable(r) for r in again.rows]


def test_a_failing_cell_is_a_row_with_its_error_and_the_rest_go_on(client, cheap, tmp_path):
    raw = {"job": "solve", "set": cheap, "combine": "zip",
           "axes": {"solver.name": ["ddp", "ipopt", "ddp"],
                    "nlp.warm_start": [None, str(tmp_path / "missing.npz"), None],
                    "scene.target": [[0.5, 0.9], [0.5, 0.9], [0.45, 0.92]]}}
    res = run_sweep(cells_of(raw), tmp_path / "sweep", client=client, progress=False)
    assert [r["status"] for r in res.rows] == ["converged", "error", "converged"]
    assert res.rows[1]["error"].startswith("nlp.warm_start:") and "not found" in res.rows[1]["error"]
    assert res.failed == [1]
    failed_dir = tmp_path / "sweep" / "cells" / cells_of(raw)[1].dir_name
    assert (failed_dir / "traceback.txt").is_file()


def test_the_dask_executor_keeps_order_and_the_search_gives_the_local_result(client, cheap):
    from eyehand_casadi.config import load_config
    from eyehand_casadi.pipeline import WorkerSolve, build, local_solver
    from eyehand_casadi.search import run_search

    ex = DaskExecutor(client=client)
    done = []
    assert ex.map(abs, [-3, 2, -1, 0], done.append) == [3, 2, 1, 0]
    assert sorted(done) == [0, 1, 2, 3]  # on_done once per item, as it arrives
    for workers in (1, 2):
        with LocalExecutor(workers) as local:
            done = []
            assert local.map(abs, [-3, 2, -1, 0], done.append) == [3, 2, 1, 0]
            assert sorted(done) == [0, 1, 2, 3]
    cfg = load_config(None, cheap + ["search.enabled=true", "search.lead_times_s=[1.0]", "search.target_delays_s=[0.0]",
                                     "search.routes=[[through, through]]", "search.refine_plans=0"])
    problem, _ = build(run_settings(cfg), echo=lambda m: None)
    local = run_search(problem, search_options(cfg), local_solver(run_settings(cfg), problem), 1, echo=lambda m: None)
    remote = run_search(problem, search_options(cfg), WorkerSolve(run_settings(cfg), "ddp"), echo=lambda m: None, executor=ex)
    assert [s.name for s in remote.starts] == [s.name for s in local.starts]
    assert [r.cost for r in remote.results] == [r.cost for r in local.results]


def test_a_config_entry_s_own_set_applies_to_its_cells_only_before_the_spec_s_set():
    raw = {"configs": [{"name": "wide", "set": ["scene.gates.left=[[0.39, 0.7], [0.49, 0.7]]", "horizon.N=50"]},
                       {"name": "plain"}],
           "set": ["horizon.N=60"], "axes": {"seed": [1, 2]}}
    cells = cells_of(raw)
    assert [c.label for c in cells] == ["wide,seed=1", "wide,seed=2", "plain,seed=1", "plain,seed=2"]
    assert [c.values["config"] for c in cells] == ["wide", "wide", "plain", "plain"]
    from eyehand_casadi.config import load_config

    default_left = load_config(None)["scene"]["gates"]["left"]
    assert default_left != [[0.39, 0.7], [0.49, 0.7]]
    assert [c.config["scene"]["gates"]["left"] for c in cells[1:3]] == [[[0.39, 0.7], [0.49, 0.7]], default_left]
    assert {c.config["horizon"]["N"] for c in cells} == {60}  # the spec's set comes after the entry's
    assert len({c.key for c in cells}) == 4


def run_cli(argv, capsys) -> tuple[int, str]:
    code = sweep_main(argv)
    return code, capsys.readouterr().err


@pytest.mark.parametrize("raw, message", [
    ({"axes": {"model.sigma_q": [0.1]}}, "error: axes.model.sigma_q: unknown key"),
    ({"axes": {"horizon.N": []}}, "error: axes.horizon.N: expected a non-empty list of values"),
    ({"axes": {"horizon.N": [40, -3]}}, "error: axes.horizon.N: expected an integer"),
    (["horizon.N=40"], "error: spec: expected a mapping"),
    ({"job": "dance"}, "error: job: expected one of"),
    ({"shape": "grid"}, "error: shape: unknown key of a sweep spec"),
    ({"job": "compare", "options": {"solver": ["ipopt"]}}, "error: options.solver: unknown option of the job compare"),
    ({"combine": "zip", "axes": {"horizon.N": [40, 50], "seed": [1]}}, "error: combine: zip needs axes of one length"),
    ({"configs": [{"name": "a", "set": ["model.sigma_q=1"]}]}, "error: configs: a: model.sigma_q: unknown key"),
    ({"configs": [{"name": "a", "set": 3}]}, "error: configs[0].set: expected a list of KEY=VALUE texts"),
])
def test_bad_specs_are_one_line_errors_with_exit_2(raw, message, tmp_path, capsys):
    spec = tmp_path / "spec.yaml"
    spec.write_text(yaml.safe_dump(raw))
    code, err = run_cli([str(spec), "--out", str(tmp_path / "out")], capsys)
    assert code == 2 and err.startswith(message) and err.count("\n") == 1, err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("sets, message", [
    (["horizon.N=-3"], "error: set: horizon.N: expected an integer"),  # after the spec's horizon.N=40
    (["horizon.N"], "error: --set 'horizon.N': expected dotted.key=value"),
])
def test_the_command_line_s_set_comes_after_the_spec_s_and_is_checked_first(sets, message, tmp_path, capsys):
    spec = tmp_path / "spec.yaml"
    spec.write_text(yaml.safe_dump({"set": CHEAP}))
    code, err = run_cli([str(spec), "--out", str(tmp_path / "out")] + [a for t in sets for a in ("--set", t)], capsys)
    assert code == 2 and err.startswith(message) and err.count("\n") == 1, err
    assert not (tmp_path / "out").exists()


def test_an_unreachable_scheduler_is_a_one_line_error_within_seconds(tmp_path, capsys):
    spec = tmp_path / "spec.yaml"
    spec.write_text(yaml.safe_dump({"set": CHEAP}))
    t0 = time.perf_counter()
    code, err = run_cli([str(spec), "--scheduler", "tcp://127.0.0.1:9", "--out", str(tmp_path / "out")], capsys)
    assert time.perf_counter() - t0 < 15
    assert code == 2 and err.startswith("error: --scheduler: cannot reach the dask scheduler") and err.count("\n") == 1


def test_an_earlier_sweep_is_not_overwritten_without_resume(tmp_path, capsys):
    spec = tmp_path / "spec.yaml"
    spec.write_text(yaml.safe_dump({"set": CHEAP}))
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "table.csv").write_text("x\n")
    code, err = run_cli([str(spec), "--out", str(tmp_path / "out")], capsys)
    assert code == 2 and err.startswith("error: --out:") and "--resume" in err


def test_the_scenes_report_has_a_row_per_cell_and_refuses_an_incomplete_sweep(client, cheap, tmp_path, capsys):
    from pathlib import Path

    from eyehand_casadi.sweep.reporting import write_report

    scenes = Path(__file__).resolve().parent.parent / "configs" / "scenes"
    raw = {"job": "solve", "set": cheap, "report": "scenes",
           "configs": [str(scenes / "01_right_first_low_centre.yaml"), str(scenes / "07_left_first_low_centre.yaml")]}
    cells = cells_of(raw)
    out = tmp_path / "sweep"
    run_sweep(cells, out, client=client, progress=False, spec={"report": "scenes"})
    write_report(out)
    lines = (out / "scenes.md").read_text().splitlines()
    assert [line.split(" | ")[0:2] for line in lines[2:4]] == [["| 01_right_first_low_centre", "R>L>T"],
                                                               ["| 07_left_first_low_centre", "L>R>T"]]
    assert (out / "scenes.png").stat().st_size > 0 and (out / "scenes.csv").is_file()
    for c in cells:  # neither complete: rerun, interrupted after the first
        (out / "cells" / c.dir_name / "cell.json").unlink()
    with pytest.raises(KeyboardInterrupt):
        run_sweep(cells, out, client=client, progress=False, resume=True,
                  on_result=lambda c, r: (_ for _ in ()).throw(KeyboardInterrupt()))
    code, err = run_cli(["report", str(out)], capsys)
    assert code == 2 and err.startswith("error: dir:") and "pending" in err


def test_the_simulate_job_gives_the_rows_of_its_cells_run_alone(client, cheap, tmp_path):
    raw = {"job": "simulate", "set": cheap + ["simulate.trials=20", "simulate.policy=feedback"], "seeds": [0, 1]}
    cells = cells_of(raw)
    res = run_sweep(cells, tmp_path / "sweep", client=client, progress=False)
    assert [stable(r) for r in res.rows] == [stable(run_cell(c).row) for c in cells]
    assert all(0 <= r["failure_belief"] <= 1 and r["status"] == "converged" for r in res.rows)
    assert (tmp_path / "sweep" / res.rows[0]["run"] / "simulation.json").is_file()


def test_the_correlated_report_s_rows_are_what_its_cells_files_say(client, cheap, tmp_path):
    """Two cases (config entries with their own set) at the cheap settings, a 3-start search: each
    row's cost, order, leads, fixation places and stds as the cell's summary.json, solution.npz and
    config say; the markdown, a figure per case, and with docs the block of docs/results/correlated.md
    and docs/figures/."""
    import json

    from eyehand_casadi.config import load_config
    from eyehand_casadi.model import layout
    from eyehand_casadi.sweep.reporting import write_report

    wide = ["scene.gates.left=[[0.39, 0.7], [0.49, 0.7]]", "scene.gates.right=[[0.60, 0.4], [0.70, 0.4]]"]
    search = ["search.enabled=true", "search.lead_times_s=[1.0]", "search.target_delays_s=[0.0]",
              "search.routes=[[through, through]]", "search.refine_plans=0", "horizon.refine_levels=0"]  # 3 starts: the gates fixated
    raw = {"job": "solve", "set": cheap + search, "report": "correlated",
           "configs": [{"name": "narrow"}, {"name": "wide", "set": wide}]}
    out = tmp_path / "sweep"
    run_sweep(cells_of(raw), out, client=client, progress=False, spec={"report": "correlated"})
    readme = tmp_path / "README.md"
    page = tmp_path / "docs" / "results" / "correlated.md"
    page.parent.mkdir(parents=True)
    page.write_text("x\n<!-- correlated-table:begin -->\nold\n<!-- correlated-table:end -->\ny\n")
    write_report(out, docs=True, readme=readme)
    rows = json.loads((out / "correlated.json").read_text())
    assert [r["case"] for r in rows] == ["narrow", "wide"]
    table = read_table(out)
    var = list(layout.VARIANCE_NAMES)
    gate_fixations = 0
    for r, run in zip(rows, table["run"]):
        summary = json.loads((out / run / "summary.json").read_text())
        cfg = load_config(out / run / "config.yaml")
        arrays = np.load(out / run / "solution.npz")
        assert r["cost"] == summary["cost"] and r["saccades"] == summary["saccades"]
        assert r["order"] == " > ".join(summary["fixation_order"])
        for gate, obstacles in (("left", ("obstacle1", "obstacle2")), ("right", ("obstacle3", "obstacle4"))):
            assert r[f"{gate}_lead_s"] == summary["gaze_lead_s"][gate]["lead_s"]
            on_gate = [f for f in summary["fixations"] if f["label"] == f"{gate}_gate"]
            if not on_gate:
                assert f"{gate}_from_midpoint" not in r
                continue
            gate_fixations += 1
            f = max(on_gate, key=lambda f: f["duration_s"])
            ends = np.array(cfg["scene"]["gates"][gate])
            place = np.array([f["x"], f["y"]])
            assert r[f"{gate}_from_midpoint"] == pytest.approx(np.linalg.norm(place - ends.mean(axis=0)), abs=1e-12)
            assert r[f"{gate}_from_nearer_obstacle"] == pytest.approx(np.linalg.norm(place - ends, axis=1).min(), abs=1e-12)
            after = arrays["variance"][f["end_index"]]
            assert r[f"{gate}_obstacle_std_after"] == [
                pytest.approx(np.sqrt(max(after[var.index(f"var_{o}_x")], after[var.index(f"var_{o}_y")])), rel=1e-12)
                for o in obstacles]
            assert r[f"{gate}_target_std_after"] == pytest.approx(
                np.sqrt(max(after[var.index("var_target_x")], after[var.index("var_target_y")])), rel=1e-12)
    assert gate_fixations >= 2  # the places and stds were compared, not skipped
    md = (out / "correlated.md").read_text()
    assert [line.split(" | ")[0] for line in md.splitlines()[2:4]] == ["| narrow", "| wide"]
    assert md.splitlines()[4:] == ["", "The time steps: tau = 0.075 s, N = 40."]  # refine_levels 0: the cells' own step
    assert page.read_text() == f"x\n<!-- correlated-table:begin -->\n{md}<!-- correlated-table:end -->\ny\n"
    for d in (out, tmp_path / "docs" / "figures"):
        assert all((d / f"correlated_{c}.png").stat().st_size > 0 for c in ("narrow", "wide"))
