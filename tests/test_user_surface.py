"""The user surface (issue 13): exit codes, unreadable configs, --set merging, value ranges, --out,
whole-run publishing, codegen fallbacks, warm starts, messages, solver bounds, the Python API, docs.

Most cases run the CLI entry in-process (cheap settings, a session-wide codegen cache); a few run
it as a subprocess where the process boundary is the point (a hang, --help).
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from eyehand_casadi import cli, pipeline
from eyehand_casadi.config import ConfigError, load_config

ROOT = Path(__file__).resolve().parent.parent
CHEAP = ["--set", "horizon.N=40", "--set", "horizon.tau=0.075", "--set", "search.enabled=false", "--no-figures",
         "--quiet"]
ONE_LINE_ERROR = re.compile(r"^error: [^\n:][^\n]*?: [^\n]+$")


def run_cli(capsys, *args, main=cli.solve_main):
    try:
        code = main(["--config", "configs/default.yaml", *args])
    except SystemExit as e:  # argparse
        code = e.code
    out, err = capsys.readouterr()
    return code, out, err


def assert_usage_error(code, err, needle=""):
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and ONE_LINE_ERROR.match(lines[0]), err
    assert needle in lines[0], lines[0]
    assert "Traceback" not in err


@pytest.fixture(autouse=True)
def _in_root(monkeypatch):
    monkeypatch.chdir(ROOT)


@pytest.fixture
def cheap(tmp_path, cache_dir):
    return list(CHEAP)


@pytest.fixture(scope="module")
def solved(tmp_path_factory, cache_dir):
    """One cheap run (DDP from the plain guess) to warm start from and to load."""
    out = tmp_path_factory.mktemp("solved") / "run"
    code = cli.solve_main(["--config", "configs/default.yaml", *CHEAP,
                           "--out", str(out)])
    assert code == 0
    return out


# 1. every solver bounded -------------------------------------------------------------------------
def test_wall_bound_kills_a_call_that_never_returns():
    from eyehand_casadi.solvers.bounded import BoundExceeded, call_with_wall_bound

    t0 = time.monotonic()
    with pytest.raises(BoundExceeded):
        call_with_wall_bound(lambda: time.sleep(60), 1.0)
    assert time.monotonic() - t0 < 10
    assert call_with_wall_bound(lambda: np.arange(3), 10.0).tolist() == [0, 1, 2]
    with pytest.raises(RuntimeError, match="ZeroDivisionError"):
        call_with_wall_bound(lambda: 1 / 0, 10.0)


def test_ipopt_gets_the_wall_time_bound(default_cfg):
    from eyehand_casadi.solvers.nlp import _nlpsol_options

    cfg = load_config(None, ["nlp.max_wall_s=7.5"])
    opts = pipeline.nlp_options(cfg)
    assert opts.max_wall_s == 7.5
    assert _nlpsol_options(None, "ipopt", opts, False, True, None)["ipopt"]["max_wall_time"] == 7.5


def test_ddp_ends_at_its_wall_bound(cache_dir):
    from eyehand_casadi.guesses import plain_guess

    cfg = load_config(None, ["horizon.N=40", "horizon.tau=0.075", "solver.max_wall_s=1e-9"])
    problem, _ = pipeline.build(pipeline.run_settings(cfg), lambda m: None)
    solver = pipeline.ddp_solver(pipeline.run_settings(cfg), problem, echo=lambda m: None)
    assert solver.options.max_wall_s == 1e-9
    res = solver.solve(plain_guess(problem.scene, problem.N, problem.params.tau))
    assert res.status == "max_wall_time" and res.iterations <= 1 and not res.converged


def test_fatrop_that_hangs_ends_at_its_wall_bound(tmp_path, cache_dir):
    # On the cheap default fatrop meets a NaN in its Hessian and never returned (issue 13, item 1).
    out = tmp_path / "run"
    t0 = time.monotonic()
    res = subprocess.run([sys.executable, "-m", "eyehand_casadi.cli", "--config", "configs/default.yaml", *CHEAP,
                          "--solver", "fatrop", "--set", "nlp.max_wall_s=4",
                          "--out", str(out)], capture_output=True, text=True, cwd=ROOT, timeout=240)
    assert time.monotonic() - t0 < 200
    assert res.returncode in (0, 1), res.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] in ("max_wall_time", "Solve_Succeeded") or summary["status"].startswith("fatrop_return_flag")
    if summary["status"] == "max_wall_time":
        assert res.returncode == 1


# 2. internal errors ------------------------------------------------------------------------------
def test_internal_error_exits_3_with_one_line_and_the_traceback_in_the_run(capsys, cheap, tmp_path, monkeypatch):
    def boom(*a, **k):
        raise RuntimeError("boom\nsecond line")

    monkeypatch.setattr(pipeline.solve, "solve_plan", boom)  # the name the solve workflow calls
    out = tmp_path / "run"
    code, _, err = run_cli(capsys, *cheap, "--out", str(out))
    assert code == 3
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("internal error: RuntimeError: boom (traceback in ")
    tb = (out / "traceback.txt").read_text()
    assert "Traceback" in tb and "boom" in tb
    assert (out / "config.yaml").is_file() and not (out / "summary.json").exists()

    code, _, err = run_cli(capsys, *cheap, "--out", str(tmp_path / "run2"), "--debug")
    assert code == 3 and "Traceback (most recent call last)" in err and "RuntimeError: boom" in err


def test_help_lists_the_exit_codes():
    res = subprocess.run([sys.executable, "-m", "eyehand_casadi.cli", "--help"], capture_output=True, text=True,
                         cwd=ROOT)
    assert res.returncode == 0
    for code in ("0  success", "1  the solver did not converge", "2  a mistake", "3  internal error"):
        assert code in res.stdout


# 3. unreadable configs ---------------------------------------------------------------------------
def _bad_configs(tmp_path: Path) -> dict[str, Path]:
    files = {
        "latin1": b"model:\n  sigma_h: 0.01  # caf\xe9\n",
        "utf16": "model: {}\n".encode("utf-16"),
        "binary": bytes(range(256)) * 4,
        "deep": ("a: " + "[" * 3000 + "]" * 3000 + "\n").encode(),
        "bigint": ("seed: " + "9" * 5000 + "\n").encode(),
        "nul": b"model:\x00\n",
    }
    paths = {}
    for name, data in files.items():
        paths[name] = tmp_path / f"{name}.yaml"
        paths[name].write_bytes(data)
    (tmp_path / "loop_a.yaml").symlink_to(tmp_path / "loop_b.yaml")
    (tmp_path / "loop_b.yaml").symlink_to(tmp_path / "loop_a.yaml")
    paths["symlink_loop"] = tmp_path / "loop_a.yaml"
    paths["directory"] = tmp_path
    paths["device"] = Path("/dev/zero")
    return paths


@pytest.mark.parametrize("kind", ["latin1", "utf16", "binary", "deep", "bigint", "nul", "symlink_loop", "directory",
                                  "device"])
def test_unreadable_config_is_one_line_exit_2(capsys, tmp_path, kind):
    path = _bad_configs(tmp_path)[kind]
    code = cli.solve_main(["--config", str(path), *CHEAP, "--out", str(tmp_path / "out")])
    assert_usage_error(code, capsys.readouterr().err, "config file")
    assert not (tmp_path / "out").exists()


# 4. --set section={...} merges -------------------------------------------------------------------
def test_a_section_given_to_set_is_merged_not_replaced():
    default = load_config(None)
    cfg = load_config(None, ["horizon={N: 40}"])
    assert cfg["horizon"] == {**default["horizon"], "N": 40}
    assert load_config(None, ["model={}"]) == default
    merged = load_config(None, ["scene.gates={left: [[0.40, 0.7], [0.44, 0.7]]}"])
    assert merged["scene"]["gates"]["right"] == default["scene"]["gates"]["right"]
    with pytest.raises(ConfigError, match=r"^horizon.N: expected an integer"):
        load_config(None, ["horizon={N: x}"])
    with pytest.raises(ConfigError, match=r"^model.sigma_hh: unknown key"):
        load_config(None, ["model={sigma_hh: 1}"])


def test_written_config_reproduces_a_run_with_an_empty_section(capsys, cheap, tmp_path):
    out = tmp_path / "run"
    code, _, _ = run_cli(capsys, *cheap, "--set", "model={}", "--out", str(out))
    assert code == 0
    written = yaml.safe_load((out / "config.yaml").read_text())
    default = load_config(None)
    assert written["model"] == default["model"]  # not `model: {}`
    again = load_config(out / "config.yaml")
    assert again["model"] == default["model"] and again["horizon"] == {**default["horizon"], "tau": 0.075, "N": 40}


# 5. values that pass validation but crash later -----------------------------------------------
@pytest.mark.parametrize("override, key", [
    ("model.sigma_h=1e300", "model.sigma_h"),
    ("model.l_k=5e-324", "model.l_k"),
    ("search.lead_times_s=[.nan]", "search.lead_times_s"),
    ("search.target_delays_s=[1e400]", "search.target_delays_s"),
    ("solver.tol_cost=1e300", "solver.tol_cost"),
    ("cost.eye_action_weight=1e300", "cost.eye_action_weight"),
    ("horizon.N=" + "9" * 30, "horizon.N"),
    ("seed=-1", "seed"),
    ("scene.target=[.nan, 0.5]", "scene.target"),
])
def test_values_outside_their_physical_range_are_config_errors(override, key):
    with pytest.raises(ConfigError) as e:
        load_config(None, [override])
    assert str(e.value).startswith(f"{key}: expected ") and "\n" not in str(e.value)


def test_non_finite_initial_rollout_names_the_changed_keys(default_cfg, monkeypatch, cache_dir):
    cfg = load_config(None, ["horizon.N=40", "horizon.tau=0.075"])
    problem, _ = pipeline.build(pipeline.run_settings(cfg), lambda m: None)
    monkeypatch.setattr(problem.ocp, "rollout", lambda U: (np.full((41, problem.ocp.nx), np.nan), np.nan))
    with pytest.raises(ConfigError) as e:
        pipeline.check_initial_rollout(pipeline.run_settings(cfg), problem)
    msg = str(e.value)
    assert msg.startswith("horizon.tau, horizon.N: expected ") and "not finite" in msg and "codegen" not in msg


# 6. bad --out, checked before solving ------------------------------------------------------------
@pytest.mark.parametrize("where", ["a_file", "below_a_file", "unwritable"])
def test_bad_out_is_exit_2_before_any_solve(capsys, cheap, tmp_path, monkeypatch, where):
    monkeypatch.setattr(pipeline.solve, "build", lambda *a, **k: pytest.fail("built before --out was checked"))
    afile = tmp_path / "afile"
    afile.write_text("x")
    out = {"a_file": afile, "below_a_file": afile / "run", "unwritable": Path("/proc/eyehand-run")}[where]
    code, _, err = run_cli(capsys, *cheap, "--out", str(out))
    assert_usage_error(code, err, "--out: ")


# 7. a run directory holds one run ----------------------------------------------------------------
def test_existing_run_is_refused_then_replaced_whole_with_overwrite(capsys, cheap, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    for old in ("plane.png", "movie.gif", "comparison.json", "summary.json"):
        (out / old).write_text("old run")
    code, _, err = run_cli(capsys, *cheap, "--out", str(out))
    assert_usage_error(code, err, "not empty")
    code, _, _ = run_cli(capsys, *cheap, "--out", str(out), "--overwrite")
    assert code == 0
    assert sorted(p.name for p in out.iterdir()) == ["config.yaml", "solution.npz", "summary.json"]
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # no staging or old directory left beside it


def test_an_interrupted_run_leaves_the_previous_one_untouched(capsys, cheap, tmp_path, monkeypatch, solved):
    out = tmp_path / "run"
    assert run_cli(capsys, *cheap, "--out", str(out))[0] == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def killed(cfg, config_path, echo=None, write_dir=None):
        (Path(write_dir) / "solution.npz").write_bytes(b"half")
        raise KeyboardInterrupt

    monkeypatch.setattr(pipeline, "run_solve", killed)
    code, _, _ = run_cli(capsys, *cheap, "--out", str(out), "--overwrite")
    assert code == 130
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["run"]


def test_stale_leftovers_of_dead_processes_are_removed(tmp_path):
    from eyehand_casadi.io import RunDirectory, remove_stale

    dead = _dead_pid()
    (tmp_path / f".run.staging-{dead}-abc").mkdir()
    (tmp_path / f".run.staging-{os.getpid()}-live").mkdir()
    (tmp_path / f"lib-build-{dead}-xyz").mkdir()
    (tmp_path / f".summary.json.tmp{dead}.q.json").write_text("{")
    RunDirectory(tmp_path / "run").stage()
    names = sorted(p.name for p in tmp_path.iterdir())
    assert f".run.staging-{dead}-abc" not in names and f".run.staging-{os.getpid()}-live" in names
    removed = remove_stale(tmp_path, ("*-build-*", ".*.tmp*"))
    assert sorted(p.name for p in removed) == sorted([f"lib-build-{dead}-xyz", f".summary.json.tmp{dead}.q.json"])


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


# 8. codegen failures fall back cleanly; toolchain settings from the environment, checked --------
def test_codegen_failure_falls_back_and_caches_nothing_broken(capsys, tmp_path, monkeypatch):
    # a compiler that "succeeds" without building a library (the user's own EYEHAND_CC)
    cache = tmp_path / "cache"
    monkeypatch.setenv("EYEHAND_CC", "/bin/true")
    monkeypatch.setenv("EYEHAND_CACHE_DIR", str(cache))
    for i in range(2):  # the second run must not meet a broken cache entry either
        code, out, err = run_cli(capsys, *CHEAP, "--out", str(tmp_path / f"run{i}"))
        assert code == 0, err
        assert "code generation: off" in out and "Traceback" not in err
        assert "warning: " in err and "Traceback" not in err
    assert not list(cache.glob("*.so"))


@pytest.mark.parametrize("name, value, expected", [
    ("EYEHAND_CFLAGS", "-E", "EYEHAND_CFLAGS: expected flags among"),
    ("EYEHAND_CFLAGS", "-O2 \"-g", "EYEHAND_CFLAGS: expected flags among"),
    ("EYEHAND_CC", "cc \"", "EYEHAND_CC: expected one program"),
    ("EYEHAND_NLP_CFLAGS", "-ffast-math", "EYEHAND_NLP_CFLAGS: expected flags among"),
    ("EYEHAND_CACHE_DIR", "AFILE", "code cache"),
])
def test_a_refused_toolchain_setting_is_one_line_exit_2(capsys, tmp_path, monkeypatch, name, value, expected):
    afile = tmp_path / "afile"
    afile.write_text("x")
    monkeypatch.setenv(name, value.replace("AFILE", str(afile)))
    code, out, err = run_cli(capsys, *CHEAP, "--out", str(tmp_path / "r"))
    assert code == 2 and err.startswith(f"error: {expected}") and err.count("\n") == 1, err
    assert not (tmp_path / "r").exists()


def test_refused_settings_reaching_compile_functions_raise(default_cfg, tmp_path):
    from eyehand_casadi.codegen import compile_functions
    from eyehand_casadi.pipeline.settings import model_parameters, scene
    from eyehand_casadi.problem import build_problem
    from eyehand_casadi.trust import TrustError

    prob = build_problem(model_parameters(default_cfg), scene(default_cfg), 5, "isotropic")
    for kwargs in ({"flags": '-O2 "'}, {"compiler": 'cc "'}, {"flags": "-wrapper /bin/sh,-c,x"}, {"compiler": "cc;id"}):
        with pytest.raises(TrustError):
            compile_functions({"f": prob.ocp.functions["f"]}, "quotes", cache_dir=tmp_path, log=lambda m: None, **kwargs)


def test_no_compiler_warning_printed_once(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("EYEHAND_CC", "no-such-cc-xyz")
    code, out, err = run_cli(capsys, *CHEAP, "--out", str(tmp_path / "r"))
    assert code == 0
    assert (out + err).count("no-such-cc-xyz") == 1


# 9. warm starts ----------------------------------------------------------------------------------
def _warm_files(tmp_path: Path, solved: Path) -> dict[str, Path]:
    sol = np.load(solved / "solution.npz")
    X, U = sol["belief"], sol["controls"]
    files = {}

    def npz(name, **arrays):
        files[name] = tmp_path / f"{name}.npz"
        np.savez(files[name], **arrays)

    (tmp_path / "empty.npz").write_bytes(b"")
    files["empty"] = tmp_path / "empty.npz"
    np.save(tmp_path / "plain.npy", U)
    files["npy"] = tmp_path / "plain.npy"
    npz("object", belief=np.array([object()] * 3), controls=U)
    npz("wrong_shape", belief=X[:10], controls=U)
    npz("transposed", belief=X, controls=U.T)
    npz("nan", belief=X, controls=np.where(np.arange(U.size).reshape(U.shape) == 7, np.nan, U))
    npz("no_controls", belief=X)
    npz("strings", belief=X.astype(str), controls=U)
    npz("bad_costates", belief=X, controls=U, costates=np.zeros((3, 3)))
    files["missing"] = tmp_path / "does-not-exist.npz"
    return files


@pytest.mark.parametrize("kind", ["empty", "npy", "object", "wrong_shape", "transposed", "nan", "no_controls",
                                  "strings", "bad_costates", "missing"])
def test_bad_warm_start_is_one_line_exit_2(capsys, cheap, tmp_path, solved, kind):
    path = _warm_files(tmp_path, solved)[kind]
    code, _, err = run_cli(capsys, *cheap, "--solver", "ipopt", "--set", f"nlp.warm_start={path}",
                           "--out", str(tmp_path / "out"))
    assert_usage_error(code, err, "nlp.warm_start: ")
    assert not (tmp_path / "out").exists()


def test_good_warm_start_is_used(capsys, cheap, tmp_path, solved):
    out = tmp_path / "out"
    code, stdout, _ = run_cli(capsys, *cheap, "--solver", "ipopt", "--set", f"nlp.warm_start={solved / 'solution.npz'}",
                              "--out", str(out))
    assert code == 0 and "warm start from" in stdout
    assert json.loads((out / "summary.json").read_text())["warm_start"] == str(solved / "solution.npz")


def test_compare_rejects_a_warm_start(capsys, cheap, tmp_path, monkeypatch):
    monkeypatch.setattr(pipeline.compare, "build", lambda *a, **k: pytest.fail("built despite the rejected warm start"))
    args = [a for a in cheap if a != "--no-figures"]
    code, _, err = run_cli(capsys, *args, "--set", "nlp.warm_start=/nonexistent.npz",
                           "--out", str(tmp_path / "out"), main=cli.compare_main)
    assert_usage_error(code, err, "nlp.warm_start: expected null for eyehand-compare")
    assert not (tmp_path / "out").exists()


# 10. messages ------------------------------------------------------------------------------------
@pytest.mark.parametrize("args, needle", [
    (["--solver", "nope"], "error: --solver: invalid choice"),
    (["--bogus"], "error: --bogus: unrecognized argument"),
    (["--set", ".=1"], "error: --set '.=1': expected dotted.key=value"),
    (["--set", "horizon..N=1"], "error: --set 'horizon..N=1': expected dotted.key=value"),
    (["--set", "hori\nzon.N=1"], "error: --set 'hori\\nzon.N=1': expected"),
    (["--set", "scene.target=[0.5,\n 2]"], "error: scene.target: expected a point"),
    (["--set", "horizon.N=[\n"], "error: --set horizon.N: value '[\\n' is not valid YAML"),
])
def test_messages_are_one_line(capsys, tmp_path, args, needle):
    code, _, err = run_cli(capsys, *args, "--out", str(tmp_path / "out"))
    assert_usage_error(code, err)
    assert err.startswith(needle), err


def test_config_required_is_one_line():
    res = subprocess.run([sys.executable, "-m", "eyehand_casadi.cli"], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 2 and res.stderr.strip() == "error: --config: required"


# The Python API ----------------------------------------------------------------------------------
def test_readme_python_example_runs(tmp_path, monkeypatch, cache_dir):
    """The README's Python API example, executed as written (in a scratch directory)."""
    readme = (ROOT / "README.md").read_text()
    block = re.search(r"<!-- api-example:begin -->\s*```python\n(.*?)```", readme, re.S)
    assert block, "README has no api-example block"
    monkeypatch.chdir(tmp_path)
    (tmp_path / "configs").symlink_to(ROOT / "configs")
    (tmp_path / "xdg").mkdir()
    (tmp_path / "xdg" / "eyehand-casadi").symlink_to(cache_dir)  # the session's compiled libraries
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    namespace: dict = {}
    exec(compile(block.group(1), "README.md", "exec"), namespace)
    run, again = namespace["run"], namespace["again"]
    assert run.mean.shape == (41, 17) and run.controls.shape == (40, 6)
    assert again.summary == run.summary and np.array_equal(again.mean, run.mean)
    assert Path("plane.png").is_file()


def test_api_solve_in_memory_and_load(tmp_path, cache_dir):
    import eyehand_casadi as eh

    over = {"horizon.N": 40, "horizon.tau": 0.075, "search.enabled": False, "solver.verbose": 0,
            }
    mem = eh.solve("configs/default.yaml", overrides=over, write=False, echo=lambda m: None)
    assert mem.out_dir is None and mem.converged and mem.t.shape == (41,)
    assert mem.metrics["fixation_order"] == mem.summary["fixation_order"]
    assert not list(tmp_path.iterdir())
    run = eh.solve(mem.config, out=tmp_path / "run", echo=lambda m: None)
    assert run.cost == pytest.approx(mem.cost, rel=1e-12)
    loaded = eh.load(tmp_path / "run")
    assert loaded.config == run.config and loaded.state_names[:2] == ["hand1_x", "hand1_y"]
    with pytest.raises(ConfigError, match=r"^horizon.N: "):
        eh.solve(None, overrides={"horizon.N": 1}, write=False)
    with pytest.raises(ConfigError, match="not a run directory"):
        eh.load(tmp_path)


# Docs that ship ----------------------------------------------------------------------------------
def test_docs_ship_with_the_repository():
    readme = (ROOT / "README.md").read_text()
    assert "../shared" not in readme and "](docs/model.md)" in readme
    model = (ROOT / "docs" / "model.md").read_text()
    for eq in ("eq. 2", "eq. 4", "eq. 5", "eq. 6", "eq. 7", "eq. 8", "eq. 9"):
        assert eq in model
    default = (ROOT / "eyehand_casadi" / "data" / "default.yaml").read_text()
    assert "MODEL.md" not in default and "docs/model.md" in default
    for src in (ROOT / "eyehand_casadi").rglob("*.py"):  # docstrings cite the shipped page, not one outside
        assert "MODEL.md" not in src.read_text(), src


def test_pyproject_license_is_an_spdx_string():
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["license"] == "MIT"
    assert any(dep.startswith("hypothesis") for dep in project["optional-dependencies"]["test"])
