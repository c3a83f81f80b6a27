import copy
import os
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")


@pytest.fixture(scope="session")
def cache_dir(tmp_path_factory, xdist_worker):
    """One code-generation cache for the whole session, so each library is compiled once.  Under
    pytest-xdist (`-n 2`) the workers share it (the directory beside their own temporary roots):
    the cache is safe to share (one flock per library, atomic renames: eyehand_casadi/codegen.py),
    and a cache per worker would compile every library twice."""
    if xdist_worker == "master":
        return tmp_path_factory.mktemp("codegen-cache")
    shared = tmp_path_factory.getbasetemp().parent / "codegen-cache"
    shared.mkdir(exist_ok=True)
    return shared


@pytest.fixture(scope="session")
def xdist_worker(request):
    """pytest-xdist's worker name ("gw0", ...), or "master" without it (`make test` runs either)."""
    return getattr(request.config, "workerinput", {}).get("workerid", "master")


@pytest.fixture(scope="session")
def default_cfg():
    from eyehand_casadi.config import load_config

    return load_config(None)


@pytest.fixture(scope="session")
def coarse_cfg(default_cfg, cache_dir):
    """The default problem on a coarser grid (tau = 0.04 s, N = 75: still 3 s), to keep CI short; a
    fresh copy per test module is not needed: its users only read it."""
    cfg = copy.deepcopy(default_cfg)
    cfg["horizon"].update(tau=0.04, N=75)
    cfg["solver"]["verbose"] = 0
    return cfg


@pytest.fixture(autouse=True)
def _no_user_cache(monkeypatch, tmp_path_factory, cache_dir):
    # Never write to the developer's real cache from a test; the session's one code cache comes
    # from the environment, as a user's does (a config cannot name it: docs/security.md).  The
    # toolchain and scheduler variables of the developer's shell do not reach the tests.
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path_factory.getbasetemp() / "xdg-cache"))
    monkeypatch.setenv("EYEHAND_CACHE_DIR", str(cache_dir))
    for name in ("EYEHAND_CC", "EYEHAND_SCHEDULER"):
        monkeypatch.delenv(name, raising=False)
    for name in ("EYEHAND_CFLAGS", "EYEHAND_NLP_CFLAGS"):
        monkeypatch.setenv(name, TEST_CFLAGS)
    yield


# The suite compiles ~45 generated libraries (~50 MB of C: a belief form, parameter set or step
# each); at the shipped -O2 that is most of its time.  It compiles them at -O0 instead: measured on
# the 2.6 MB derivative library, gcc -O0 takes 4.1 s of CPU against 39 s at -O2, and the library
# evaluates 1.5x slower (1.70 ms against 1.13 ms for all its functions).  Without -march gcc emits
# no fused multiply-adds at either level, so the results are the same IEEE arithmetic.  The shipped
# flags are still compiled and checked: compile_functions' own default (-O2) in tests/test_codegen.py
# and the CodegenOptions defaults in tests/test_architecture.py (which clears these variables).
TEST_CFLAGS = "-O0"


def pytest_configure(config):
    os.environ.setdefault("MPLBACKEND", "Agg")


# The slow tier (`make test-all` runs it, `make test` = -m "not slow" leaves it out): the tests that
# dominate the suite's time, measured with `pytest --durations=80` (docs/development.md), each a
# module or a test (all its parameters).  A test may also carry @pytest.mark.slow itself.
SLOW = (
    "test_closed_loop_agent.py::test_the_default_policy_succeeds_more_often_than_mean_feedback",  # 4 x 200 trials, N 40
    "test_fit.py::test_a_key_without_influence_is_called_not_determined",  # eyehand-fit end to end at N 40
    "test_fit.py::test_recovery_of_the_obstacle_weight_at_N40",             # and with 32 closed-loop trials
    "test_fit.py::test_the_estimates_do_not_depend_on_the_local_workers",  # two fits at N 40, spawned workers
    "test_fit.py::test_searched_evaluations_are_refined_like_eyehand_solve",  # a searched, refined fit at N 40
    "test_behaviour.py",            # the model's behaviour: searches at N = 75, one per regime
    "test_bench.py",                # scripts/bench.py end to end
    "test_compare.py",              # DDP against Ipopt on the eye-hand problem (test_nlp.py: small problems)
    "test_certainty_equivalent.py::test_certainty_equivalent_optimum_keeps_the_eye_still",
    "test_codegen.py::test_pipeline_reports_cached_build",
    "test_codegen.py::test_second_build_is_a_cache_hit_and_corruption_is_rebuilt",
    "test_codegen.py::test_compiled_functions_equal_symbolic",
    "test_cli_matrix.py::test_model_variants_run_end_to_end",
    "test_fast_path.py::test_backward_pass_equals_reference_incl_failed_factorisations",  # these three
    "test_fast_path.py::test_rollout_equals_reference",                # compile four iterations at N = 150
    "test_fast_path.py::test_solve_gives_the_same_iterates",
    "test_full_belief.py::test_compiled_backward_pass_and_rollout_equal_reference",
    "test_full_belief.py::test_compiled_solve_gives_the_reference_iterates",
    "test_full_belief.py::test_covariance_stays_positive_definite_along_a_solve",
    "test_full_belief.py::test_nlp_polished_from_ddp_agrees_on_the_full_form",
    "test_fuzz_cli.py::test_fuzzed_set_texts_end_with_a_known_exit",
    "test_search.py",               # the search on the eye-hand problem (test_search_rules.py: its rules)
    "test_simulate_cli.py::test_outputs_read_back",                   # these share a solved simulation
    "test_simulate_cli.py::test_belief_space_plan_fails_less_often_than_certainty_equivalence",
    "test_simulate_cli.py::test_from_a_run_directory_reuses_its_plans_and_reproduces_its_trials",
    "test_simulate_cli.py::test_the_table_script_reports_the_run",
    "test_simulate_cli.py::test_other_policies_run_in_the_same_worlds",
    "test_simulate_cli.py::test_the_benefit_holds_with_the_feedback_policy_too",
    "test_simulate_cli.py::test_trials_on_a_dask_cluster_equal_the_local_ones",
    "test_simulate_cli.py::test_a_from_directory_must_hold_a_plan_of_the_same_config",
    "test_simulation_engine.py::test_other_beliefs_reproduce_the_plan_and_match_the_reference",
    "test_surrogate.py::test_the_surrogate_search_is_no_worse_than_the_full_beliefs_own_stage_one",
    "test_surrogate.py::test_the_surrogate_search_on_a_dask_cluster_equals_the_local_one",
    "test_tau.py",                  # one schedule at tau 0.04, 0.02, 0.01
    "test_tau_report.py::test_the_reports_criteria_are_those_of_the_cells_summaries",
    "test_tau_report.py::test_the_docs_block_is_replaced_and_a_second_report_changes_nothing",
)


def pytest_collection_modifyitems(config, items):
    modules = {Path(item.fspath).name: item.module for item in items if getattr(item, "module", None)}
    stale = [s for s in SLOW if "::" in s and s.split("::")[0] in modules
             and not hasattr(modules[s.split("::")[0]], s.split("::")[1])]
    if stale:  # a renamed test would silently join the fast tier
        raise pytest.UsageError(f"conftest.SLOW names tests that do not exist: {stale}")
    for item in items:
        name = Path(item.fspath).name + "::" + item.name.split("[")[0]
        if any(name == s or name.startswith(s + "::") or name.split("::")[0] == s for s in SLOW):
            item.add_marker(pytest.mark.slow)
