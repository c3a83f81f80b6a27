"""The package's structure: no import cycle, no module-level mutable state, short functions, one
home per default and per choice list.

Each test reads the package's sources (ast) or its imported modules; none runs a solver except
the mutable-state check, which solves small problems to see that no module global changes.
"""
from __future__ import annotations

import ast
import copy
import dataclasses
import importlib
from pathlib import Path

import numpy as np
import pytest
import yaml

import eyehand_casadi

PACKAGE_DIR = Path(eyehand_casadi.__file__).resolve().parent
MAX_FUNCTION_LINES = 60   # a screenful
MAX_MODULE_LINES = 400    # a few hundred lines
# Calls that change a dict, list or set in place.
MUTATORS = {"append", "extend", "insert", "update", "setdefault", "pop", "popitem", "clear", "add", "discard",
            "remove", "sort", "reverse", "__setitem__", "__delitem__"}


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(PACKAGE_DIR.rglob("*.py")):
        parts = path.relative_to(PACKAGE_DIR.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


MODULES = _modules()


def _trees() -> dict[str, ast.Module]:
    return {name: ast.parse(path.read_text(), str(path)) for name, path in MODULES.items()}


TREES = _trees()


def _imported_modules(name: str, tree: ast.Module) -> set[str]:
    """The package modules `name` imports anywhere (module level or inside functions)."""
    package = name if MODULES[name].name == "__init__.py" else name.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in MODULES else mod for a in node.names]
        else:
            continue
        out |= {t for t in targets if t in MODULES and t != name}
    return out


def test_import_graph_has_no_cycle():
    graph = {name: _imported_modules(name, tree) for name, tree in TREES.items()}
    assert graph["eyehand_casadi.pipeline.build"] >= {"eyehand_casadi.solvers.ddp"}  # the walk sees imports
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(node, path):
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycle = path[path.index(nxt):] + [nxt]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])


def test_the_two_ddp_engines_do_not_import_each_other():
    graph = {name: _imported_modules(name, tree) for name, tree in TREES.items()}
    assert "eyehand_casadi.solvers.ddp" not in graph["eyehand_casadi.solvers.ddp_compiled"]
    assert "eyehand_casadi.solvers.common" in graph["eyehand_casadi.solvers.ddp_compiled"]
    assert "eyehand_casadi.solvers.common" in graph["eyehand_casadi.solvers.ddp"]


def _module_level_names(tree: ast.Module) -> set[str]:
    names = set()
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(node, ast.AnnAssign) else []
        for t in targets:
            if isinstance(t, ast.Name):
                names.add(t.id)
    return names


def _mutable_globals(name: str) -> dict[str, object]:
    module = importlib.import_module(name)
    return {k: v for k, v in vars(module).items()
            if k in _module_level_names(TREES[name]) and isinstance(v, (dict, list, set, bytearray))}


def test_no_module_mutates_or_rebinds_its_globals():
    problems = []
    for name, tree in TREES.items():
        mutable = set(_mutable_globals(name))
        for node in ast.walk(tree):
            if isinstance(node, ast.Global):
                problems.append(f"{name}: `global {', '.join(node.names)}`")
            elif isinstance(node, (ast.Assign, ast.AugAssign, ast.Delete)):
                targets = node.targets if isinstance(node, (ast.Assign, ast.Delete)) else [node.target]
                for t in targets:
                    base = t.value if isinstance(t, ast.Subscript) else t if isinstance(node, ast.AugAssign) else None
                    if isinstance(base, ast.Name) and base.id in mutable:
                        problems.append(f"{name}:{node.lineno}: {base.id} changed in place")
            elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                  and node.func.attr in MUTATORS and isinstance(node.func.value, ast.Name)
                  and node.func.value.id in mutable):
                problems.append(f"{name}:{node.lineno}: {node.func.value.id}.{node.func.attr}(...)")
    assert problems == []


def test_nothing_is_keyed_by_id():
    calls = [f"{name}:{node.lineno}" for name, tree in TREES.items() for node in ast.walk(tree)
             if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "id"]
    assert calls == []


def test_module_globals_unchanged_by_solves(cache_dir):
    """Solving with both DDP engines, the NLP and the search leaves every module-level dict, list
    and set as it was (a cache or a setting kept in a module would change one)."""
    from eyehand_casadi.codegen import CodegenOptions
    from eyehand_casadi.search import StartRunner, best_index, given_start
    from eyehand_casadi.solvers.ddp import DDPSolver
    from eyehand_casadi.solvers.nlp import NLPSolver
    from problems import PROBLEMS

    for name in MODULES:
        importlib.import_module(name)
    before = {name: copy.deepcopy(_mutable_globals(name)) for name in MODULES}
    prob = PROBLEMS["pendulum"]()
    solvers = [DDPSolver(prob, backend=be, codegen=CodegenOptions(cache_dir=str(cache_dir))) for be in ("compiled", "numpy")]
    starts = [given_start(f"s{i}", np.full((prob.N, prob.nu), 0.1 * i)) for i in range(3)]
    for solver in solvers:
        with StartRunner(solver.solve, workers=1) as runner:
            results = runner.solve_all(starts)
        assert results[best_index(results)].converged
    assert NLPSolver(prob, "ipopt").solve().converged
    after = {name: _mutable_globals(name) for name in MODULES}
    changed = [f"{name}.{key}" for name in MODULES for key in set(before[name]) | set(after[name])
               if repr(before[name].get(key)) != repr(after[name].get(key))]
    assert changed == []


def test_no_function_is_longer_than_a_screenful():
    long = [f"{name}.{node.name}: {node.end_lineno - node.lineno + 1} lines"
            for name, tree in TREES.items() for node in ast.walk(tree)
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
            and node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES]
    assert long == []


# ------------------------------------------------------------------------------------------------
# One home per default
# ------------------------------------------------------------------------------------------------
def _packaged_yaml() -> dict:
    from eyehand_casadi.config import DEFAULT_CONFIG

    return yaml.safe_load(DEFAULT_CONFIG.read_text())


def test_model_and_scene_values_live_only_in_the_yaml():
    from eyehand_casadi.config import load_config
    from eyehand_casadi.model.parameters import ModelParameters, Scene
    from eyehand_casadi.pipeline.settings import model_parameters, recording_settings, scene
    from eyehand_casadi.recordings.settings import RecordingSettings, SceneSettings

    for cls in (ModelParameters, Scene, RecordingSettings, SceneSettings):
        with_default = [f.name for f in dataclasses.fields(cls)
                        if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING]
        assert with_default == [], f"{cls.__name__} fields with a second default: {with_default}"
    raw = _packaged_yaml()
    cfg = load_config(None)
    params = model_parameters(cfg)
    for section in ("model", "cost"):
        for key, value in raw[section].items():
            assert getattr(params, key) == (pytest.approx(value) if isinstance(value, float) else value), key
    assert scene(cfg).k0 == raw["scene"]["k0"]
    assert dataclasses.asdict(recording_settings(cfg)) == raw["recordings"]


def test_solver_and_codegen_defaults_are_defined_once():
    """The packaged YAML does not repeat a default of DDPOptions, NLPOptions or CodegenOptions,
    and the loaded config takes exactly those defaults under the same names."""
    from eyehand_casadi.config import OPTION_CLASSES, SCHEMA, load_config

    raw, cfg = _packaged_yaml(), load_config(None)
    for section, cls in OPTION_CLASSES:
        names = {f.name: f.default for f in dataclasses.fields(cls)}
        repeated = sorted(set(raw.get(section) or {}) & set(names))
        assert repeated == [], f"{section}: {repeated} are defined in {cls.__name__} and again in default.yaml"
        shared = [key for key in SCHEMA[section] if key in names]
        assert shared, section
        for key in shared:
            assert cfg[section][key] == names[key], f"{section}.{key}"


def test_config_options_build_the_solver_options_unchanged(default_cfg):
    from eyehand_casadi.codegen import CodegenOptions
    from eyehand_casadi.pipeline import codegen_options, ddp_options, nlp_options
    from eyehand_casadi.solvers.common import DDPOptions
    from eyehand_casadi.solvers.nlp import NLPOptions

    assert ddp_options(default_cfg) == DDPOptions()
    assert nlp_options(default_cfg) == NLPOptions()
    import os

    # the environment's cache (conftest), nothing else: the defaults of CodegenOptions (without the
    # suite's own compiler flags, conftest.TEST_CFLAGS, which the environment sets)
    with pytest.MonkeyPatch.context() as mp:
        for name in ("EYEHAND_CFLAGS", "EYEHAND_NLP_CFLAGS"):
            mp.delenv(name)
        assert codegen_options(default_cfg) == CodegenOptions(cache_dir=os.environ["EYEHAND_CACHE_DIR"])
    cfg = copy.deepcopy(default_cfg)
    cfg["solver"]["tol_grad"] = 1e-3
    assert ddp_options(cfg, "ilqr") == DDPOptions(method="ilqr", tol_grad=1e-3)


def _choice_lists() -> dict[str, tuple]:
    from eyehand_casadi import choices
    from eyehand_casadi.model import parameters
    from eyehand_casadi.model.belief import BELIEFS

    return {"BELIEFS": BELIEFS, "METHODS": choices.METHODS, "REGULARIZATIONS": choices.REGULARIZATIONS,
            "BACKENDS": choices.BACKENDS, "NLP_SOLVERS": choices.NLP_SOLVERS, "SOLVERS": choices.SOLVERS,
            "EXECUTORS": choices.EXECUTORS, "POLICIES": choices.POLICIES,
            "LATENCY_MODELS": parameters.LATENCY_MODELS, "LATENCY_NORMS": parameters.LATENCY_NORMS,
            "PROPRIOCEPTIVE_CAPS": parameters.PROPRIOCEPTIVE_CAPS}


def test_choice_lists_are_defined_once_and_imported():
    from eyehand_casadi.config import SCHEMA

    lists = _choice_lists()
    uses = {"belief": "BELIEFS", "solver.name": "SOLVERS", "solver.regularization": "REGULARIZATIONS",
            "solver.backend": "BACKENDS", "model.latency_model": "LATENCY_MODELS",
            "model.latency_norm": "LATENCY_NORMS", "model.proprioceptive_cap": "PROPRIOCEPTIVE_CAPS",
            "search.executor": "EXECUTORS", "simulate.executor": "EXECUTORS", "simulate.policy": "POLICIES"}
    for key, list_name in uses.items():
        spec = SCHEMA
        for part in key.split("."):
            spec = spec[part]
        assert spec.choices is lists[list_name], key
    # Nowhere else in the package is one of these lists typed out again.
    wanted = {frozenset(v): k for k, v in lists.items()}
    retyped = []
    for name, tree in TREES.items():
        for node in ast.walk(tree):
            if isinstance(node, (ast.Tuple, ast.List, ast.Set)) and len(node.elts) >= 2 and all(
                    isinstance(e, ast.Constant) and isinstance(e.value, str) for e in node.elts):
                key = frozenset(e.value for e in node.elts)
                if key in wanted:
                    retyped.append(f"{name}:{node.lineno} {wanted[key]}")
    homes = {"eyehand_casadi.choices:", "eyehand_casadi.model.parameters:"}
    assert [r for r in retyped if not any(r.startswith(h) for h in homes)] == []


def test_cli_choices_are_the_solver_lists(capsys):
    from eyehand_casadi.cli import solve_main
    from eyehand_casadi.choices import SOLVERS

    with pytest.raises(SystemExit):
        solve_main(["--config", "x.yaml", "--solver", "newton"])
    err = capsys.readouterr().err
    assert all(repr(s) in err for s in SOLVERS)



# ------------------------------------------------------------------------------------------------
# The layer map: which room may import which
# ------------------------------------------------------------------------------------------------
# Each room (a module or a subpackage of eyehand_casadi) has a floor; a module imports only rooms on
# lower floors, or its own room.  The solvers know nothing of eyes and hands (no model, no problem),
# the config's schema nothing of the solvers' iterations or the simulation, and nothing below the
# workflows knows the config's mapping (it gets typed objects, pipeline.settings).
FLOORS = {
    "errors": 0, "choices": 0, "io": 0, "scenes": 0, "trust": 0, "local_models": 0,
    "model": 1, "runs": 1, "executors": 1,
    "ocp": 2, "analysis": 2,
    "problem": 3, "guesses": 3, "codegen": 3,
    "solvers": 4,
    "config": 5, "search": 5,
    "simulation": 6,
    "recordings": 7,  # data and analysis: human (or synthetic) trials beside the model
    "fit": 8,  # eyehand-fit's estimator on typed settings: statistics, objective, journal, stages
    "pipeline": 9,
    "sweep": 10, "api": 10,
    "cli": 11,
    "cli_data": 12,  # eyehand-data: on the CLI's parser, exit codes and error policy (cli._run)
    "cli_fit": 12,   # eyehand-fit, the same
    "": 13,  # the package's __init__: the API's names, imported on first use
}
# Rooms a room must not import even when they lie below it.
FORBIDDEN = {"solvers": {"model", "problem", "guesses", "ocp", "search", "config", "runs"},
             "config": {"simulation", "search", "executors", "pipeline"},
             "runs": {"config", "pipeline"},
             # the data's analysis takes typed objects: the configs and run directories are read by
             # its workflow (pipeline.data)
             "recordings": {"config", "runs"},
             # the fit's estimator takes typed settings; its workflow (pipeline.fit) reads the configs
             "fit": {"config"}}
# Modules held to a lower floor than their room: the config's schema and checks know only the
# lowest floors (choice lists, the model's names, the guesses' tokens), nothing of the solvers.
MODULE_FLOORS = {"eyehand_casadi.config.schema": 3, "eyehand_casadi.config.fields": 4}


def _room(module: str) -> str:
    parts = module.split(".")[1:]
    return parts[0] if parts else ""


def test_every_room_has_a_floor():
    assert sorted({_room(m) for m in MODULES} - set(FLOORS)) == []


def test_rooms_import_only_the_floors_below():
    wrong = []
    for name, tree in TREES.items():
        room = _room(name)
        for target in sorted(_imported_modules(name, tree)):
            other = _room(target)
            if other == room:
                continue
            floor = MODULE_FLOORS.get(name, FLOORS[room])
            if FLOORS[other] >= floor or other in FORBIDDEN.get(room, ()):
                wrong.append(f"{name} (floor {floor}) imports {target} (floor {FLOORS[other]})")
    assert wrong == []


def test_no_module_is_longer_than_a_few_hundred_lines():
    long = [f"{name}: {len(path.read_text().splitlines())} lines" for name, path in MODULES.items()
            if len(path.read_text().splitlines()) > MAX_MODULE_LINES]
    assert long == []


# ------------------------------------------------------------------------------------------------
# Measured limits
# ------------------------------------------------------------------------------------------------
CONFIG_SECTIONS = ("seed", "horizon", "belief", "model", "cost", "scene", "prior", "solver", "nlp", "compare",
                   "search", "simulate", "world", "recordings", "fit", "codegen", "output")
# Where a config mapping is read: its own package (schema, loading) and the typed border.
CONFIG_READERS = ("eyehand_casadi.config", "eyehand_casadi.pipeline.settings")


def _config_reads(tree: ast.Module) -> list[int]:
    """Lines that subscript a config-like name (cfg, config, *_cfg) with a section's name."""
    return [node.lineno for node in ast.walk(tree)
            if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name)
            and (node.value.id in ("cfg", "config") or node.value.id.endswith("_cfg"))
            and isinstance(node.slice, ast.Constant) and node.slice.value in CONFIG_SECTIONS]


def test_the_config_mapping_is_read_in_one_module():
    reads = [f"{name}:{line}" for name, tree in TREES.items() if not name.startswith(CONFIG_READERS)
             for line in _config_reads(tree)]
    assert reads == []
    assert _config_reads(TREES["eyehand_casadi.pipeline.settings"])  # the check sees reads


def test_solution_npz_is_read_in_one_function():
    """np.load appears once in the package: in runs.read_solution, the checked reader of every
    solution.npz (search.init, nlp.warm_start, --from, api.load, the reports)."""
    loads = [(name, func.name) for name, tree in TREES.items() for func in ast.walk(tree)
             if isinstance(func, (ast.FunctionDef, ast.AsyncFunctionDef))
             for node in ast.walk(func) if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
             and node.func.attr == "load" and isinstance(node.func.value, ast.Name) and node.func.value.id == "np"]
    assert loads == [("eyehand_casadi.runs", "read_solution")]


def test_the_library_does_not_import_the_studies():
    """The studies (the top-level `studies` package: the paper's reports and the dense job) sit above
    the library; the sweep engine knows them only through its registry (sweep/registry.py)."""
    importers = [name for name, tree in TREES.items() for node in ast.walk(tree)
                 if isinstance(node, (ast.Import, ast.ImportFrom))
                 and any((a.name if isinstance(node, ast.Import) else node.module or "").split(".")[0] == "studies"
                         for a in node.names)]
    assert importers == []
    from eyehand_casadi.sweep import registry

    known = registry()
    assert {"solve", "compare", "simulate"} <= set(known.jobs)  # the library's own jobs
    assert set(known.tables) <= set(known.reports)
