"""Issue 25: a config, a `--set` and a sweep spec are data (docs/security.md).

Every hostile setting here carries a harmless marker command (touch a file in a tmp dir): the
test fails if the marker appears.  Network traffic goes only to 127.0.0.1.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import psutil
import pytest
import yaml

from eyehand_casadi import cli
from eyehand_casadi.config import ConfigError

ROOT = Path(__file__).resolve().parent.parent
CHEAP = ["--set", "horizon.N=10", "--set", "horizon.tau=0.075", "--set", "search.enabled=false",
         "--set", "solver.verbose=0", "--set", "output.figures=false"]


def one_line_exit_2(code, err, *words):
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], lines[0]


def run_main(capsys, main, *argv):
    code = main(list(argv))
    got = capsys.readouterr()
    return code, got.out, got.err


# 1. the five code-execution vectors ----------------------------------------------------------------
def _vectors(marker: Path) -> dict[str, dict]:
    """Each vector as the config tree that carried it (issue 25's reproducers)."""
    return {
        "compiler": {"codegen": {"compiler": f"sh -c 'touch {marker}; exec cc \"$@\"' sh"}},
        "flags": {"codegen": {"flags": f"-O2 -wrapper /bin/sh,-c,touch\\ {marker};exec\\ \"$0\"\\ \"$@\""}},
        "nlp_system": {"solver": {"name": "ipopt"}, "nlp": {"codegen": True},
                       "codegen": {"compiler": f"cc;touch {marker};cc"}},
        "cache_dir": {"codegen": {"cache_dir": str(marker.parent / "someone-elses-cache")}},
    }


@pytest.mark.parametrize("vector", ["compiler", "flags", "nlp_system", "cache_dir"])
@pytest.mark.parametrize("how", ["config file", "--set"])
def test_a_config_cannot_choose_a_program_or_a_library(capsys, tmp_path, vector, how):
    marker = tmp_path / "marker"
    tree = _vectors(marker)[vector]
    if how == "config file":
        config = tmp_path / "colleague.yaml"
        config.write_text(yaml.safe_dump(tree))
        args = ["--config", str(config)]
    else:
        args = ["--config", "configs/default.yaml"]
        for section, values in tree.items():
            args += ["--set", f"{section}={json.dumps(values)}"]
    code, _, err = run_main(capsys, cli.solve_main, *args, *CHEAP, "--out", str(tmp_path / "run"))
    key = {"compiler": "codegen.compiler", "flags": "codegen.flags", "nlp_system": "codegen.compiler",
           "cache_dir": "codegen.cache_dir"}[vector]
    one_line_exit_2(code, err, key, "no longer a config key", "EYEHAND_")
    assert not marker.exists() and not (tmp_path / "run").exists()


class SilentListener:
    """A TCP socket on 127.0.0.1 that accepts connections and never says a word; counts them."""

    def __init__(self):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.address = f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"
        self.accepted: list[socket.socket] = []
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self):
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.accepted.append(conn)

    def close(self):
        for c in self.accepted:
            c.close()
        self.sock.close()


@pytest.fixture
def silent():
    listener = SilentListener()
    yield listener
    listener.close()


@pytest.mark.parametrize("section", ["search", "simulate"])
def test_a_config_cannot_name_a_scheduler(capsys, tmp_path, silent, section):
    config = tmp_path / "colleague.yaml"
    config.write_text(yaml.safe_dump({section: {"executor": "dask", "scheduler": silent.address}}))
    main = cli.solve_main if section == "search" else cli.simulate_main
    code, _, err = run_main(capsys, main, "--config", str(config), *CHEAP, "--out", str(tmp_path / "run"))
    one_line_exit_2(code, err, f"{section}.scheduler", "--scheduler", "EYEHAND_SCHEDULER")
    assert silent.accepted == []  # not even a connection


def _spec(tmp_path: Path, sets: list[str], job: str = "solve", options: dict | None = None) -> Path:
    spec = tmp_path / "spec.yaml"
    spec.write_text(yaml.safe_dump({"job": job, "options": options or {}, "base": str(ROOT / "configs/default.yaml"),
                                    "set": ["horizon.N=10", "horizon.tau=0.075", "search.enabled=false", *sets]}))
    return spec


@pytest.mark.parametrize("vector", ["compiler", "flags", "nlp_system"])
def test_a_sweep_spec_cannot_choose_a_program(capsys, tmp_path, vector):
    marker = tmp_path / "marker"
    tree = _vectors(marker)[vector]
    sets = [f"{s}={json.dumps(v)}" for s, v in tree.items()]
    code, _, err = run_main(capsys, cli.sweep_main, str(_spec(tmp_path, sets)), "--workers", "2", "--quiet",
                            "--out", str(tmp_path / "out"))
    one_line_exit_2(code, err, "codegen.compiler" if vector != "flags" else "codegen.flags", "no longer a config key")
    assert not marker.exists() and not (tmp_path / "out").exists()


def test_a_cell_that_names_a_compiler_runs_nothing_on_a_2_worker_cluster(tmp_path):
    """Past the spec's check (a cell built by hand, as a hostile client could send one): the
    workers build their compiler settings from their own environment, so the cell's codegen
    section cannot reach a shell; the marker never appears."""
    from distributed import Client

    from eyehand_casadi.config import load_config
    from eyehand_casadi.sweep.runner import local_cluster, run_sweep
    from eyehand_casadi.sweep.spec import Cell, cell_key

    marker = tmp_path / "marker"
    cfg = load_config(None, ["horizon.N=10", "horizon.tau=0.075", "search.enabled=false", "solver.verbose=0",
                             "output.figures=false", "search.workers=1"])
    cfg["codegen"].update(compiler=f"sh -c 'touch {marker}; exec cc \"$@\"' sh",
                          flags=f"-wrapper /bin/sh,-c,touch\\ {marker}")
    cell = Cell(0, "hostile", {}, "solve", {}, cfg, cell_key("solve", {}, cfg))
    with local_cluster(2) as cluster, Client(cluster, set_as_default=False) as client:
        res = run_sweep([cell], tmp_path / "out", client=client, progress=False)
    assert not marker.exists()
    assert res.rows[0]["status"] != "error", res.rows[0]  # it solved, with the worker's own compiler


@pytest.mark.parametrize("name, value, words", [
    ("EYEHAND_CFLAGS", "-O2 -wrapper /bin/sh,-c,touch MARKER", ["EYEHAND_CFLAGS", "-wrapper"]),
    ("EYEHAND_CFLAGS", "-fplugin=MARKER", ["EYEHAND_CFLAGS"]),
    ("EYEHAND_CFLAGS", "-ffast-math", ["EYEHAND_CFLAGS"]),
    ("EYEHAND_CC", "cc;touch MARKER;cc", ["EYEHAND_CC", "one program"]),
    ("EYEHAND_CC", "sh -c 'touch MARKER' sh", ["EYEHAND_CC"]),
])
def test_the_environments_toolchain_is_checked_too(capsys, tmp_path, monkeypatch, name, value, words):
    marker = tmp_path / "marker"
    monkeypatch.setenv(name, value.replace("MARKER", str(marker)))
    code, _, err = run_main(capsys, cli.solve_main, "--config", "configs/default.yaml", *CHEAP,
                            "--set", "nlp.codegen=true", "--out", str(tmp_path / "run"))
    one_line_exit_2(code, err, *words)
    assert not marker.exists()


def test_flags_of_the_allow_list_pass():
    from eyehand_casadi.trust import TrustError, check_flags, toolchain

    assert check_flags("-O3 -march=native -mtune=generic") == ["-O3", "-march=native", "-mtune=generic"]
    got = toolchain({"EYEHAND_CC": "gcc", "EYEHAND_CFLAGS": "-O1", "EYEHAND_NLP_CFLAGS": "-O0"})
    assert got == {"compiler": "gcc", "flags": "-O1", "flags_full": "-O1", "driver_flags": "-O1", "nlp_flags": "-O0"}
    for bad in ("-Ofast", "-O2 -B/tmp", "-specs=x", "-march=$(id)", "-O2;id", "-include/etc/passwd"):
        with pytest.raises(TrustError):
            check_flags(bad)


# 2. the cache ---------------------------------------------------------------------------------------
PLANTED_C = """
#include <stdio.h>
__attribute__((constructor)) static void planted(void) { FILE *f = fopen("MARKER", "w"); if (f) fclose(f); }
"""


def _small_functions():
    import casadi as ca

    x = ca.SX.sym("x", 3)
    return {"sec_f": ca.Function("sec_f", [x], [ca.sin(x) * 2 + x[0] * x[1]])}


def _plant(tmp_path: Path, target: Path, marker: Path):
    src = tmp_path / "planted.c"
    src.write_text(PLANTED_C.replace("MARKER", str(marker)))
    subprocess.run(["cc", "-shared", "-fPIC", "-o", str(target), str(src)], check=True)


def test_a_tampered_cached_library_is_rebuilt_not_loaded(tmp_path):
    from eyehand_casadi.codegen import compile_functions

    cache, marker = tmp_path / "cache", tmp_path / "marker"
    funs = _small_functions()
    _, first = compile_functions(funs, "sec", cache_dir=cache, log=lambda m: None)
    assert first.compiled and not first.cached
    lib = Path(first.library)
    _plant(tmp_path, lib, marker)  # same name, other bytes: the manifest's hash no longer matches
    messages = []
    got, again = compile_functions(funs, "sec", cache_dir=cache, log=messages.append)
    assert not marker.exists(), "the planted library was loaded"
    assert again.compiled and not again.cached and any("does not match its manifest" in m for m in messages)
    assert float(got["sec_f"]([0.1, 0.2, 0.3])[0]) == pytest.approx(2 * np.sin(0.1) + 0.02)


def test_a_library_others_can_write_is_rebuilt_even_with_its_hash(tmp_path):
    """Someone who could write the library could write its manifest: a group-writable entry is not
    trusted, whatever its manifest says."""
    from eyehand_casadi.codegen import compile_functions, sha256_file

    cache, marker = tmp_path / "cache", tmp_path / "marker"
    funs = _small_functions()
    _, first = compile_functions(funs, "sec", cache_dir=cache, log=lambda m: None)
    lib = Path(first.library)
    manifest = lib.with_suffix(".json")
    _plant(tmp_path, lib, marker)
    meta = json.loads(manifest.read_text())
    manifest.write_text(json.dumps(dict(meta, sha256=sha256_file(lib))))
    os.chmod(lib, 0o775)
    _, again = compile_functions(funs, "sec", cache_dir=cache, log=lambda m: None)
    assert not marker.exists() and again.compiled and not again.cached


def test_a_cache_others_can_write_is_refused(tmp_path):
    from eyehand_casadi.codegen import compile_functions
    from eyehand_casadi.trust import TrustError

    cache = tmp_path / "shared"
    cache.mkdir()
    os.chmod(cache, 0o777)
    with pytest.raises(TrustError, match="no other user can write"):
        compile_functions(_small_functions(), "sec", cache_dir=cache, log=lambda m: None)


# 3. scheduler contacts are bounded -----------------------------------------------------------------
def _timed_cli(args: list[str], env_extra: dict | None = None, timeout: float = 60) -> tuple[subprocess.CompletedProcess, float]:
    env = dict(os.environ, **(env_extra or {}))
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", "import sys; from eyehand_casadi import cli; "
                           f"sys.exit(cli.{args[0]}(sys.argv[1:]))", *args[1:]],
                          capture_output=True, text=True, cwd=ROOT, timeout=timeout, env=env)
    return proc, time.monotonic() - t0


def test_a_silent_scheduler_is_a_one_line_error_not_a_hang(tmp_path, silent):
    spec = _spec(tmp_path, [])
    for args, env in (
        (["sweep_main", str(spec), "--scheduler", silent.address, "--out", str(tmp_path / "a")], None),
        (["sweep_main", str(spec), "--out", str(tmp_path / "b")], {"EYEHAND_SCHEDULER": silent.address}),
        (["simulate_main", "--config", "configs/default.yaml", *CHEAP, "--set", "simulate.executor=dask",
          "--set", "codegen.enabled=false",
          "--scheduler", silent.address, "--out", str(tmp_path / "c")], None),
        (["solve_main", "--config", "configs/default.yaml", *CHEAP, "--set", "search.enabled=true",
          "--set", "search.executor=dask", "--set", "codegen.enabled=false", "--out", str(tmp_path / "d")],
         {"EYEHAND_SCHEDULER": silent.address}),
    ):
        proc, took = _timed_cli(args, env)
        one_line_exit_2(proc.returncode, proc.stderr, "cannot reach the dask scheduler", silent.address)
        # not a hang: the contact's own bound is test_a_scheduler_probe_itself_takes_the_bound's (timed
        # alone); the command's wall time also holds starting Python, importing and building, which a
        # loaded machine stretches (these four took 32.7 s in all on a CI-like run beside other jobs)
        assert took < 60, took
    assert silent.accepted  # it was contacted (and the contact bounded)


def test_a_scheduler_probe_itself_takes_the_bound(silent):
    from eyehand_casadi.executors import SchedulerError, probe_scheduler

    t0 = time.monotonic()
    with pytest.raises(SchedulerError, match="no answer"):
        probe_scheduler(silent.address, timeout=2.0)
    assert time.monotonic() - t0 < 4


def test_a_malformed_scheduler_is_one_line_and_nothing_after(tmp_path):
    proc, _ = _timed_cli(["sweep_main", str(_spec(tmp_path, [])), "--scheduler", "foo", "--out", str(tmp_path / "o")],
                         timeout=60)
    one_line_exit_2(proc.returncode, proc.stderr, "--scheduler", "foo")


# 4. forked workers die with their parent; counts capped --------------------------------------------
def _children_after(proc: subprocess.Popen, n: int, timeout: float = 240) -> list[psutil.Process]:
    parent = psutil.Process(proc.pid)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        kids = parent.children(recursive=True)
        if len(kids) >= n:
            return kids
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        time.sleep(0.2)
    raise AssertionError(f"fewer than {n} worker processes within {timeout} s")


def _gone(p: psutil.Process) -> bool:
    try:
        return not p.is_running() or p.status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


def _kill_and_check(argv: list[str], tmp_path: Path, n: int = 2):
    proc = subprocess.Popen([sys.executable, "-m", "eyehand_casadi.cli", *argv] if argv[0] == "--config" else argv,
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        kids = _children_after(proc, n)
        time.sleep(0.5)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        time.sleep(5)
        alive = [p.pid for p in kids if not _gone(p)]
        assert alive == [], f"left behind: {alive}"
    finally:
        if proc.poll() is None:
            proc.kill()


def test_sigkill_of_a_search_leaves_no_worker(tmp_path):
    _kill_and_check(["--config", "configs/default.yaml", "--set", "horizon.N=40", "--set", "horizon.tau=0.075",
                     "--set", "codegen.enabled=false", "--set", "search.workers=2", "--set", "solver.verbose=0",
                     "--set", "output.figures=false", "--out", str(tmp_path / "run")], tmp_path)


def test_sigkill_of_replanned_trials_leaves_no_worker(tmp_path):
    plan = tmp_path / "plan"
    code = cli.solve_main(["--config", "configs/default.yaml", "--set", "horizon.N=20", "--set", "horizon.tau=0.15",
                           "--set", "search.enabled=false", "--set", "codegen.enabled=false", "--set", "solver.verbose=0",
                           "--set", "output.figures=false", "--out", str(plan)])
    assert code in (0, 1)
    exe = str(Path(sys.executable).with_name("eyehand-simulate"))
    _kill_and_check([exe, "--config", "configs/default.yaml", "--set", "horizon.N=20", "--set", "horizon.tau=0.15",
                     "--set", "search.enabled=false", "--set", "codegen.enabled=false", "--set", "solver.verbose=0",
                     "--set", "output.figures=false", "--from", str(plan), "--policy", "replan", "--trials", "400",
                     "--workers", "2", "--no-figures", "--out", str(tmp_path / "sim")], tmp_path)


def test_sigkill_of_a_sweep_leaves_no_dask_worker(tmp_path):
    spec = tmp_path / "spec.yaml"
    spec.write_text(yaml.safe_dump({"job": "solve", "base": str(ROOT / "configs/default.yaml"), "seeds": [0, 1, 2],
                                    "set": ["horizon.N=40", "horizon.tau=0.075", "codegen.enabled=false"]}))
    exe = str(Path(sys.executable).with_name("eyehand-sweep"))
    _kill_and_check([exe, str(spec), "--workers", "2", "--quiet", "--out", str(tmp_path / "out")], tmp_path, n=3)


def test_a_killed_parent_takes_its_local_executor_with_it(tmp_path):
    script = textwrap.dedent("""
        import os, sys, time
        from eyehand_casadi.executors import LocalExecutor
        def slow(i):
            time.sleep(60)
        with LocalExecutor(2) as ex:
            ex.map(slow, [1, 2])
    """)
    _kill_and_check([sys.executable, "-c", script], tmp_path)


def test_worker_counts_are_capped_by_the_cores_and_the_work(capsys):
    from eyehand_casadi.executors import LocalExecutor, available_cores

    lines = []
    with LocalExecutor(1000, log=lines.append, what="search.workers") as ex:
        assert ex.workers == min(1000, available_cores())
        pids = ex.map(_pid, range(3))
        assert len(ex._procs) <= min(3, available_cores()) and len(set(pids)) <= 3
    assert lines and lines[0] == f"note: search.workers 1000 capped to {available_cores()} (the cores available)"


def _pid(_):
    time.sleep(0.05)
    return os.getpid()


def test_a_huge_worker_count_starts_quickly(capsys, tmp_path):
    t0 = time.monotonic()
    code, out, err = run_main(capsys, cli.solve_main, "--config", "configs/default.yaml", *CHEAP,
                              "--set", "search.enabled=true", "--set", "search.workers=1000",
                              "--set", "search.refine_plans=0", "--set", "codegen.enabled=false",
                              "--out", str(tmp_path / "run"))
    assert code in (0, 1), err
    assert "note: workers 1000 capped to" in err
    assert time.monotonic() - t0 < 60


# 5. the exit-3 reproducers are exit 2 ---------------------------------------------------------------
@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    out = tmp_path_factory.mktemp("sec") / "run"
    code = cli.solve_main(["--config", "configs/default.yaml", *CHEAP, "--set", "codegen.enabled=false", "--out", str(out)])
    assert code == 0
    return out


def _copy_run(solved: Path, to: Path, **changes) -> Path:
    import shutil

    shutil.copytree(solved, to)
    arrays = dict(np.load(solved / "solution.npz"))
    arrays.update(changes)
    np.savez(to / "solution.npz", **arrays)
    return to


def test_a_plan_with_absurd_gains_is_exit_2(capsys, solved, tmp_path):
    plan = _copy_run(solved, tmp_path / "plan", gains=np.full_like(np.load(solved / "solution.npz")["gains"], 1e300))
    code, _, err = run_main(capsys, cli.simulate_main, "--config", "configs/default.yaml", *CHEAP,
                            "--set", "codegen.enabled=false", "--from", str(plan), "--trials", "5",
                            "--out", str(tmp_path / "sim"))
    one_line_exit_2(code, err, "--from", "gains", "magnitude")


def _huge_header_npz(path: Path, like: Path):
    """solution.npz whose `controls` header declares a shape of 10^12 floats (a few bytes of data)."""
    import io
    import zipfile

    with np.load(like) as z:
        arrays = {k: z[k] for k in z.files}
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False, "shape": (10**6, 10**6)})
    with zipfile.ZipFile(path, "w") as zf:
        for k, v in arrays.items():
            member = io.BytesIO()
            np.save(member, v)
            zf.writestr(f"{k}.npy", buf.getvalue() + b"\0" * 64 if k == "controls" else member.getvalue())


def test_an_npz_header_declaring_a_huge_shape_is_exit_2(capsys, solved, tmp_path):
    import shutil

    import eyehand_casadi as eh

    plan = tmp_path / "plan"
    shutil.copytree(solved, plan)
    _huge_header_npz(plan / "solution.npz", solved / "solution.npz")
    code, _, err = run_main(capsys, cli.simulate_main, "--config", "configs/default.yaml", *CHEAP,
                            "--set", "codegen.enabled=false", "--from", str(plan), "--trials", "5",
                            "--out", str(tmp_path / "sim"))
    one_line_exit_2(code, err, "--from", "declares")
    code, _, err = run_main(capsys, cli.solve_main, "--config", "configs/default.yaml", *CHEAP,
                            "--set", "solver.name=ipopt", "--set", f"nlp.warm_start={plan / 'solution.npz'}",
                            "--out", str(tmp_path / "warm"))
    one_line_exit_2(code, err, "nlp.warm_start", "declares")
    with pytest.raises(ConfigError, match="declares"):
        eh.load(plan)


def test_eh_load_of_a_damaged_run_is_a_config_error(solved, tmp_path):
    import shutil

    import eyehand_casadi as eh

    for name, data in (("summary.json", b'{"status": '), ("solution.npz", b"PK\x03\x04 not really"),
                       ("summary.json", b"[1, 2]"), ("config.yaml", b"horizon: {N: -1}")):
        d = tmp_path / f"{name}-{len(data)}"
        shutil.copytree(solved, d)
        (d / name).write_bytes(data)
        with pytest.raises(ConfigError) as info:
            eh.load(d)
        assert "\n" not in str(info.value)
    assert eh.load(solved).converged  # and an intact one loads
    older = tmp_path / "older"  # a run directory of an older version names the retired keys: dropped
    shutil.copytree(solved, older)
    cfg = yaml.safe_load((older / "config.yaml").read_text())
    cfg["codegen"].update(compiler="sh -c evil", cache_dir="/elsewhere")
    (older / "config.yaml").write_text(yaml.safe_dump(cfg))
    assert set(eh.load(older).config["codegen"]) == {"enabled", "compile_full"}


@pytest.mark.parametrize("body, words", [
    ("seeds: [" + "7" * 5000 + "]", ["spec", "digits"]),
    ("set: " + "[" * 3000 + "]" * 3000, ["spec", "nested"]),
    ("job: compare\noptions: {solvers: [foo]}", ["options.solvers", "foo"]),
    ("job: compare\noptions: {solvers: ipopt}", ["options.solvers", "list"]),
    ("job: compare\noptions: {cold: 'no'}", ["options.cold", "true or false"]),
    ("job: dense\noptions: {starts: -1}", ["options.starts"]),
])
def test_bad_sweep_specs_are_exit_2(capsys, tmp_path, body, words):
    spec = tmp_path / "spec.yaml"
    spec.write_text(body + "\n")
    code, _, err = run_main(capsys, cli.sweep_main, str(spec), "--out", str(tmp_path / "out"), "--quiet")
    one_line_exit_2(code, err, *words)
    assert not (tmp_path / "out").exists()


def test_a_sweep_out_below_a_file_is_exit_2(capsys, tmp_path):
    spec = _spec(tmp_path, [])
    code, _, err = run_main(capsys, cli.sweep_main, str(spec), "--out", str(spec / "sub"), "--quiet")
    one_line_exit_2(code, err, "--out", "a file")


def test_the_api_compare_checks_its_solvers(tmp_path):
    import eyehand_casadi as eh

    for solvers in (("foo",), "ipopt", (), ("ipopt", "ipopt")):
        with pytest.raises(ConfigError, match="^solvers: "):
            eh.compare(None, overrides={"horizon.N": 10}, solvers=solvers, write=False, echo=lambda m: None)


# 6. the --overwrite swap: a kill at any point leaves the old or the new run whole ---------------------
SWAP = textwrap.dedent("""
    import os, signal, sys
    from pathlib import Path
    import eyehand_casadi.io as eio

    final, point = Path(sys.argv[1]), int(sys.argv[2])
    run = eio.RunDirectory(final, overwrite=True)
    staging = run.stage()
    for name in ("a.txt", "b.txt", "c.txt"):
        (staging / name).write_text("new")
    real_replace, real_mkdtemp, real_rmtree = os.replace, eio.tempfile.mkdtemp, eio.shutil.rmtree
    calls = []
    die = lambda: os.kill(os.getpid(), signal.SIGKILL)

    def replace(a, b):
        real_replace(a, b)
        calls.append(b)
        if len(calls) == point:  # 1: the old run moved aside; 2: the new one in place
            die()

    def mkdtemp(*args, **kwargs):
        made = real_mkdtemp(*args, **kwargs)
        if point == 0:  # the aside directory made, nothing moved yet
            die()
        return made

    def rmtree(path, *args, **kwargs):
        if point == 3:  # half of the old run removed
            os.unlink(next(Path(path).rglob("a.txt")))
            die()
        return real_rmtree(path, *args, **kwargs)

    eio.os.replace, eio.tempfile.mkdtemp, eio.shutil.rmtree = replace, mkdtemp, rmtree
    run.publish()
""")


@pytest.mark.parametrize("point", [0, 1, 2, 3, 4])
def test_an_overwrite_killed_at_any_point_leaves_one_run_whole(tmp_path, point):
    from eyehand_casadi.io import RunDirectory

    final = tmp_path / "run"
    final.mkdir()
    for name in ("a.txt", "b.txt"):
        (final / name).write_text("old")
    proc = subprocess.run([sys.executable, "-c", SWAP, str(final), str(point)], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == (0 if point == 4 else -signal.SIGKILL), proc.stderr
    nxt = RunDirectory(final, overwrite=True)  # the next run of that place
    nxt.stage()
    nxt.discard()
    files = {p.name: p.read_text() for p in final.iterdir()}
    old, new = {"a.txt": "old", "b.txt": "old"}, {"a.txt": "new", "b.txt": "new", "c.txt": "new"}
    assert files == (old if point in (0, 1) else new), (point, files)
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # nothing left aside


def test_a_device_named_as_an_npz_is_exit_2_not_a_hang(capsys, tmp_path):
    for key in ("search.init", "nlp.warm_start"):
        code, _, err = run_main(capsys, cli.solve_main, "--config", "configs/default.yaml", *CHEAP,
                                "--set", "solver.name=ipopt", "--set", f"{key}=/dev/zero", "--out", str(tmp_path / key))
        one_line_exit_2(code, err, key, "regular file")
