"""The surrogate search for the full belief (issue 12): the marginal problem it runs on, and that its
re-solved plans are at least as good as the full belief's own search from the same stage-1 starts.

The scene of tests/test_full_belief.py (rigid gates and an uncertain registration, tau = 0.075 s,
N = 40), so that the full iteration's library compiled there is reused here.
"""
from __future__ import annotations

import copy

import casadi as ca
import numpy as np
import pytest

from eyehand_casadi.pipeline.settings import model_parameters, run_settings, scene, search_options
from eyehand_casadi.config import ConfigError, apply_overrides, load_config
from eyehand_casadi.model import layout
from eyehand_casadi.model.belief import FullBelief
from eyehand_casadi.model.dynamics import process_noise_covariance
from eyehand_casadi.model.observation import observation_variances
from eyehand_casadi.pipeline import build, local_solver, solve_plan
from eyehand_casadi.problem import build_problem
from eyehand_casadi.search import StartRunner, best_index, build_starts

CORRELATED = ["belief=full", "horizon.tau=0.075", "horizon.N=40",
              "prior.obstacle_variance=1e-4", "prior.gate_offset_variance=6e-4", "prior.scene_offset_variance=3e-4",
              "model.sigma_c=3e-4", "model.sigma_gate=8e-4", "model.sigma_scene=5e-4",
              "search.orders=[[first_gate, second_gate, target]]", "search.lead_times_s=[1.3, 0.9]",
              "search.target_delays_s=[-0.15]", "search.routes=[[through, through], [straight, straight]]",
              "search.refine_plans=1", "search.refine_max_solves=8", "search.refine_steps_s=[0.3, 0.15]",
              "search.workers=2", "solver.verbose=0"]


@pytest.fixture(scope="module")
def cfg():
    return load_config(None, CORRELATED)


def _quiet(*_):
    pass


def test_the_marginal_problem_keeps_each_coordinates_variance_and_drops_the_rest(cfg):
    """x0 holds the diagonal of Sigma_0; one step is eq. 4 per coordinate with the diagonal of Q."""
    p, sc = model_parameters(cfg), scene(cfg)
    full = build_problem(p, sc, cfg["horizon"]["N"], "full")
    marginal = build_problem(p, sc, cfg["horizon"]["N"], "diagonal", marginal=True)
    Sigma0 = FullBelief.numpy_covariance(full.ocp.x0[layout.NX_MEAN:])
    assert np.max(np.abs(Sigma0 - np.diag(np.diag(Sigma0)))) > 1e-4  # the scene is correlated
    np.testing.assert_allclose(marginal.ocp.x0[layout.NX_MEAN:], np.diag(Sigma0), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(marginal.ocp.x0[:layout.NX_MEAN], full.ocp.x0[:layout.NX_MEAN])
    u = np.array([0.01, 0.02, -0.01, 0.015, 0.03, -0.02])
    x1 = np.asarray(marginal.ocp.functions["f"](marginal.ocp.x0, u)).ravel()
    h = np.diag(Sigma0) + np.diag(process_noise_covariance(p))
    W = np.asarray(ca.evalf(observation_variances(ca.DM(marginal.ocp.x0[:layout.NX_MEAN]), p))).ravel()
    np.testing.assert_allclose(x1[layout.NX_MEAN:], h * W / (h + W), rtol=1e-12, atol=0)
    iso = build_problem(p, sc, cfg["horizon"]["N"], "isotropic", marginal=True)
    np.testing.assert_allclose(iso.split(iso.ocp.x0)[1], np.diag(Sigma0), rtol=0, atol=1e-15)


def test_without_correlations_the_marginal_problem_is_the_problem():
    plain = load_config(None, ["horizon.tau=0.075", "horizon.N=40"])
    p, sc = model_parameters(plain), scene(plain)
    a = build_problem(p, sc, 40, "isotropic")
    b = build_problem(p, sc, 40, "isotropic", marginal=True)
    rng = np.random.default_rng(0)
    x = a.ocp.x0 + np.concatenate([rng.normal(scale=0.01, size=17), np.zeros(7)])
    u = rng.normal(scale=0.02, size=6)
    np.testing.assert_array_equal(a.ocp.x0, b.ocp.x0)
    for name in ("f", "l"):
        np.testing.assert_array_equal(np.asarray(a.ocp.functions[name](x, u)), np.asarray(b.ocp.functions[name](x, u)))


def test_the_marginal_problem_needs_a_compact_belief(cfg):
    with pytest.raises(ValueError, match="compact belief"):
        build_problem(model_parameters(cfg), scene(cfg), 40, "full", marginal=True)


def test_the_surrogate_with_a_compact_belief_is_a_config_error():
    with pytest.raises(ConfigError, match=r"^search\.surrogate: .*belief isotropic"):
        load_config(None, ["search.surrogate=true"])


@pytest.fixture(scope="module")
def surrogate_plan(cfg):
    problem, _ = build(run_settings(cfg), _quiet, _quiet)
    on = apply_overrides(copy.deepcopy(cfg), ["search.surrogate=true"])
    return problem, solve_plan(run_settings(on), problem, _quiet, _quiet)


def test_the_surrogate_search_is_no_worse_than_the_full_beliefs_own_stage_one(cfg, surrogate_plan):
    """The plan re-solved from the surrogate's best is converged, cheaper than (or as cheap as) every
    stage-1 start solved directly in the full belief, and each re-solve started from the surrogate
    plan's controls."""
    problem, plan = surrogate_plan
    search = plan.search
    assert search.surrogate is not None and len(search.surrogate.starts) > len(search.starts) >= 1
    stand_in = {s.name: r for s, r in zip(search.surrogate.starts, search.surrogate.results)}
    for st in search.starts:
        assert st.stage == "surrogate"
        np.testing.assert_array_equal(st.U0, stand_in[st.name].U)
    assert plan.result.converged
    with StartRunner(local_solver(run_settings(cfg), problem, "ddp", 0, _quiet, _quiet), 2) as runner:
        direct = runner.solve_all(build_starts(problem, search_options(cfg)))
    best_direct = direct[best_index(direct)]
    assert plan.result.cost <= best_direct.cost * (1 + 1e-6), (plan.result.cost, best_direct.cost)
    assert plan.extra["surrogate"]["plans"] == len(search.surrogate.starts)


def test_the_surrogate_search_on_a_dask_cluster_equals_the_local_one(cfg, surrogate_plan, monkeypatch):
    """search.executor dask with the surrogate: the stand-in's starts and the full re-solves run as
    tasks of a 2-worker LocalCluster (pipeline.WorkerSolve, marginal for the stand-in) and give the
    local search's starts and costs."""
    from distributed import Client

    from eyehand_casadi.sweep.runner import local_cluster

    problem, local = surrogate_plan
    with local_cluster(2) as cluster, Client(cluster, set_as_default=False) as client:
        monkeypatch.setenv("EYEHAND_SCHEDULER", cluster.scheduler_address)  # the user's environment names it
        on = apply_overrides(copy.deepcopy(cfg), ["search.surrogate=true", "search.executor=dask"])
        remote = solve_plan(run_settings(on), problem, _quiet, _quiet)
        built = client.run(lambda dask_worker: list(getattr(dask_worker, "eyehand_built", {})))
    assert any("marginal" in k for keys in built.values() for k in keys)  # the stand-in's starts ran there
    for a, b in ((local.search.surrogate, remote.search.surrogate), (local.search, remote.search)):
        assert [s.name for s in b.starts] == [s.name for s in a.starts]
        np.testing.assert_allclose([r.cost for r in b.results], [r.cost for r in a.results], rtol=1e-9)
    assert remote.result.cost == pytest.approx(local.result.cost, rel=1e-9)
