"""Generated C code: equality with the symbolic functions, the cache, the fallback."""
import json
import os
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from eyehand_casadi.pipeline.settings import model_parameters, run_settings, scene
from eyehand_casadi.codegen import compile_functions
from eyehand_casadi.ocp import COMPILED_FUNCTIONS
from eyehand_casadi.problem import build_problem


def _problem(cfg, belief="isotropic", N=12):
    return build_problem(model_parameters(cfg), scene(cfg), N, belief)


def _per_stage(prob):
    return {k: prob.ocp.functions[k] for k in COMPILED_FUNCTIONS}


def _random_inputs(fun, rng, x0):
    args = []
    for i in range(fun.n_in()):
        n = fun.size1_in(i)
        if n == x0.size:  # a belief vector: keep variances positive
            x = x0 * rng.uniform(0.5, 1.5, n)
            x[:17] = rng.uniform(0.1, 0.9, 17)
            args.append(x)
        else:
            args.append(rng.normal(scale=0.05, size=n))
    return args


@pytest.mark.parametrize("belief", ["isotropic", "diagonal"])
def test_compiled_functions_equal_symbolic(default_cfg, cache_dir, belief):
    prob = _problem(default_cfg, belief)
    sym = _per_stage(prob)
    compiled, info = compile_functions(sym, prob.ocp.name, cache_dir=cache_dir)
    assert info.compiled
    assert all(f.is_a("External") for f in compiled.values())
    rng = np.random.default_rng(0)
    for name, fun in sym.items():
        for _ in range(3):
            args = _random_inputs(fun, rng, prob.ocp.x0)
            for a, b in zip(fun(*args) if fun.n_out() > 1 else [fun(*args)],
                            compiled[name](*args) if fun.n_out() > 1 else [compiled[name](*args)]):
                a, b = np.array(a), np.array(b)
                assert np.max(np.abs(a - b)) <= 1e-12 * max(1.0, np.max(np.abs(a))), name


def test_batched_compiled_trajectory_equals_symbolic(default_cfg, cache_dir):
    prob = _problem(default_cfg, N=20)
    U = np.random.default_rng(1).normal(scale=0.01, size=(20, 6))
    X, c = prob.ocp.rollout(U)
    d_sym = prob.ocp.stage_derivatives(X, U)
    h_sym = prob.ocp.lagrangian_hessians(X, U, X[1:])
    compiled, _ = compile_functions(_per_stage(prob), prob.ocp.name, cache_dir=cache_dir)
    prob.ocp.use_functions(compiled)
    X2, c2 = prob.ocp.rollout(U)
    assert np.max(np.abs(X2 - X)) <= 1e-12 and abs(c2 - c) <= 1e-12 * abs(c)
    d = prob.ocp.stage_derivatives(X, U)
    h = prob.ocp.lagrangian_hessians(X, U, X[1:])
    for k in d_sym:
        assert np.allclose(d[k], d_sym[k], rtol=1e-12, atol=1e-14), k
    for k in h_sym:
        assert np.allclose(h[k], h_sym[k], rtol=1e-12, atol=1e-14), k


def test_second_build_is_a_cache_hit_and_corruption_is_rebuilt(default_cfg, tmp_path):
    prob = _problem(default_cfg)
    funs = _per_stage(prob)
    _, first = compile_functions(funs, prob.ocp.name, cache_dir=tmp_path)
    assert first.compiled and not first.cached and first.build_time_s > 0
    _, second = compile_functions(funs, prob.ocp.name, cache_dir=tmp_path)
    assert second.cached and second.library == first.library and second.build_time_s == 0.0

    # A library replaced by garbage (a disk error, a foreign write) is not loaded ...
    # (replaced, not overwritten in place: this process still has the old file mapped, and
    # writing into a mapped library kills the process, which is why builds only ever rename)
    lib = Path(first.library)
    lib.unlink()
    lib.write_bytes(b"\x7fELF not really a library")
    messages = []
    compiled, third = compile_functions(funs, prob.ocp.name, cache_dir=tmp_path, log=messages.append)
    assert not third.cached and third.compiled
    assert any("rebuilding" in m for m in messages)
    # ... it is rebuilt, and the rebuilt one evaluates correctly.
    x, u = prob.ocp.x0, np.full(6, 0.01)
    assert np.allclose(np.array(compiled["f"](x, u)), np.array(funs["f"](x, u)), rtol=1e-14, atol=0)
    meta = json.loads(Path(first.library).with_suffix(".json").read_text())
    assert meta["flags"] == "-O2" and len(meta["sha256"]) == 64  # -O2: compile_functions default
    # no temporary files or build directories are left in the cache (the lock file stays)
    assert sorted(p.suffix for p in tmp_path.iterdir()) == [".json", ".lock", ".so"]


def _build_after(barrier, funs, name, cache, results):
    barrier.wait()
    _, info = compile_functions(funs, name, cache_dir=cache)
    results.put((info.compiled, info.cached))


def test_two_processes_building_one_key_at_once_compile_it_once(default_cfg, tmp_path):
    """Two dask workers of one machine wanting the same library: the second waits for the first's
    build and loads it."""
    import multiprocessing as mp

    prob = _problem(default_cfg)
    funs = {"f": prob.ocp.functions["f"]}
    ctx = mp.get_context("fork")
    barrier, results = ctx.Barrier(2), ctx.Queue()
    procs = [ctx.Process(target=_build_after, args=(barrier, funs, prob.ocp.name, tmp_path, results)) for _ in range(2)]
    for p in procs:
        p.start()
    outcome = sorted(results.get(timeout=300) for _ in procs)
    for p in procs:
        p.join()
    assert outcome == [(True, False), (True, True)]  # one build, one cache hit


def test_cache_key_depends_on_flags(default_cfg, tmp_path):
    prob = _problem(default_cfg)
    funs = {"f": prob.ocp.functions["f"]}
    _, a = compile_functions(funs, "keytest", flags="-O0", cache_dir=tmp_path)
    _, b = compile_functions(funs, "keytest", flags="-O1", cache_dir=tmp_path)
    assert a.key != b.key and not b.cached


def test_missing_compiler_falls_back_and_still_evaluates(default_cfg, tmp_path):
    prob = _problem(default_cfg)
    funs = _per_stage(prob)
    messages = []
    got, info = compile_functions(funs, prob.ocp.name, compiler="no-such-cc-xyz", cache_dir=tmp_path,
                                  log=messages.append)
    assert not info.compiled and info.library is None
    assert len(messages) == 1 and "no-such-cc-xyz" in messages[0] and "\n" not in messages[0]
    prob.ocp.use_functions(got)
    U = np.full((prob.N, 6), 0.002)
    X, c = prob.ocp.rollout(U)
    assert np.isfinite(c) and X.shape == (prob.N + 1, prob.ocp.nx)
    assert np.allclose(X[1, :6], prob.ocp.x0[:6] + U[0])
    assert not list(tmp_path.iterdir())


def test_pipeline_reports_cached_build(default_cfg, tmp_path, monkeypatch):
    import copy

    from eyehand_casadi.pipeline import build, ddp_solver

    cfg = copy.deepcopy(default_cfg)
    monkeypatch.setenv("EYEHAND_CACHE_DIR", str(tmp_path))
    cfg["horizon"]["N"] = 10
    lines = []
    problem1, info1 = build(run_settings(cfg), lines.append)
    ddp_solver(run_settings(cfg), problem1, echo=lines.append)
    cfg["horizon"]["N"] = 30  # the compiled per-stage library does not depend on N
    problem2, info2 = build(run_settings(cfg), lines.append)
    ddp_solver(run_settings(cfg), problem2, echo=lines.append)
    assert not info1.cached and info2.cached
    codegen_lines = [m for m in lines if m.startswith("code generation:")]
    assert "fresh build" in codegen_lines[0] and "cached library" in codegen_lines[1]
    # the compiled DDP iteration is cached too, whatever N
    iteration_lines = [m for m in lines if m.startswith("compiled DDP iteration")]
    assert "built in" in iteration_lines[0] and iteration_lines[1].endswith("cached")
    assert os.path.exists(info2.library)


def test_batched_functions_follow_replaced_stage_functions():
    """The batches over N stages are built on first use from the per-stage functions in place then,
    and rebuilt after use_functions replaces those (a stale map would evaluate the old functions)."""
    from problems import nonconvex_problem

    ocp = nonconvex_problem(0.5)
    X, U = np.full((ocp.N, 1), 0.5), np.full((ocp.N, 1), 0.3)
    before = np.array(ocp.functions["l_map"](X.T, U.T)).ravel()
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    ocp.use_functions({"l": ca.Function("l", [x, u], [2 * (0.1 * x[0] ** 2 + (u[0] ** 2 - 1) ** 2)])})
    after = np.array(ocp.functions["l_map"](X.T, U.T)).ravel()
    assert np.allclose(after, 2 * before) and before.shape == (ocp.N,)
    assert "l_map" not in ocp.functions.per_stage() and "l" in ocp.functions.per_stage()
    with pytest.raises(KeyError):
        ocp.functions["no_such_map"]
