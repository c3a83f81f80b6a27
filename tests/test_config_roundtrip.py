"""Every config key survives a round trip (file -> config -> config.yaml -> config, and --set), and
every model, cost, scene and prior key reaches the parameter it names."""
import copy
import dataclasses

import numpy as np
import pytest
import yaml

from eyehand_casadi.config import SCHEMA, Field, load_config
from eyehand_casadi.pipeline.settings import model_parameters, scene
from eyehand_casadi.io import write_yaml_atomic


def _leaves(tree, schema, prefix=""):
    """(dotted key, value, Field) for every leaf of a config, in schema order."""
    for key, spec in schema.items():
        if isinstance(spec, dict):
            yield from _leaves(tree[key], spec, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", tree[key], spec


def _changed(key: str, value, spec: Field):
    """A valid value different from `value` for the field."""
    kind = spec.kind
    if kind == "float":
        candidates = [value * 1.5, value * 0.5, value + 0.5] if value else [0.5, 1.0]
    elif kind == "int":
        candidates = [value + 1, value - 1]
    elif kind == "bool":
        candidates = [not value]
    elif kind == "str":
        candidates = [c for c in spec.choices if c != value] if spec.choices else [value + "x"]
    elif kind == "null_str":
        candidates = [f"some/{key}.path"] if value is None else [None]
    elif kind == "list_str":
        candidates = [["pdf"], ["png", "pdf"], value[:1]]  # value[:1]: a shorter list (fit.statistics)
    elif kind == "list_float":
        candidates = [[round(v + 0.05, 6) for v in value]]
    elif kind in ("orders", "routes"):
        candidates = [list(reversed(value)), value[:1]]
    elif kind == "point":
        candidates = [[round(c + 0.01, 6) for c in value], [round(c - 0.01, 6) for c in value]]
    elif kind == "gate":
        candidates = [[[round(p[0] + 0.01, 6), p[1]] for p in value]]
    elif kind == "fixed_scene":  # world.scene: null or a true scene in the scene section's form
        candidates = [None] if value is not None else [
            {"target": [0.5, 0.88], "gates": {"left": [[0.41, 0.7], [0.46, 0.71]], "right": [[0.63, 0.4], [0.68, 0.4]]}}]
    else:  # pragma: no cover - a new kind of field: this test must learn it
        raise AssertionError(f"{key}: unknown field kind {kind}")
    for c in candidates:
        if c != value and (spec.check is None or spec.check(c)):
            return c
    raise AssertionError(f"{key}: no changed value found")  # pragma: no cover


def _set(tree, dotted, value):
    *path, last = dotted.split(".")
    for p in path:
        tree = tree[p]
    tree[last] = value


@pytest.fixture(scope="module")
def changed(tmp_path_factory):
    default = load_config(None)
    cfg = copy.deepcopy(default)
    for key, value, spec in _leaves(default, SCHEMA):
        _set(cfg, key, _changed(key, value, spec))
    init = tmp_path_factory.mktemp("init") / "start.npz"  # search.init is read when the config loads
    np.savez(init, controls=np.zeros((cfg["horizon"]["N"], 6)))
    cfg["search"]["init"] = str(init)
    cfg["belief"] = "full"  # the shared offsets (changed to > 0) need the full covariance
    assert cfg["belief"] != default["belief"]
    return default, cfg


def test_every_key_of_the_schema_has_a_default():
    default = load_config(None)  # _leaves raises KeyError for a schema key without a value
    keys = [k for k, _, _ in _leaves(default, SCHEMA)]
    assert len(keys) == len(set(keys)) > 60


def test_every_key_round_trips_through_a_file_and_config_yaml(changed, tmp_path):
    default, cfg = changed
    f = tmp_path / "all.yaml"
    f.write_text(yaml.safe_dump(cfg, sort_keys=False))
    loaded = load_config(f)
    written = tmp_path / "config.yaml"
    write_yaml_atomic(written, loaded)  # as eyehand-solve writes it
    again = load_config(written)
    for (key, want, _), (_, got, _), (_, back, _), (_, before, _) in zip(
            _leaves(cfg, SCHEMA), _leaves(loaded, SCHEMA), _leaves(again, SCHEMA), _leaves(default, SCHEMA)):
        assert got == want and back == want, key
        assert got != before, key


def test_every_key_can_be_set_on_the_command_line(changed):
    default, cfg = changed
    overrides = [f"{key}={yaml.safe_dump(value, default_flow_style=True).strip().removesuffix('...').strip()}"
                 for key, value, _ in _leaves(cfg, SCHEMA)]
    loaded = load_config(None, overrides)
    for (key, want, _), (_, got, _) in zip(_leaves(cfg, SCHEMA), _leaves(loaded, SCHEMA)):
        assert got == want, key


def test_model_and_cost_keys_reach_their_parameters(changed):
    _, cfg = changed
    p = model_parameters(cfg)
    for section in ("model", "cost"):
        for key, value in cfg[section].items():
            assert getattr(p, key) == value, f"{section}.{key}"
    assert p.tau == cfg["horizon"]["tau"]
    names = {f.name for f in dataclasses.fields(p)}
    assert names == set(cfg["model"]) | set(cfg["cost"]) | {"tau"}


def test_scene_and_prior_keys_reach_the_scene(changed):
    _, cfg = changed
    sc, s, pr = scene(cfg), cfg["scene"], cfg["prior"]
    assert sc.hand1_start == tuple(s["hand1_start"]) and sc.hand2_start == tuple(s["hand2_start"])
    assert sc.gaze_start == tuple(s["gaze_start"]) and sc.target == tuple(s["target"])
    assert sc.obstacles == tuple(tuple(p) for p in s["gates"]["left"] + s["gates"]["right"])
    assert sc.k0 == s["k0"]
    assert (sc.prior_hand_variance, sc.prior_target_variance, sc.prior_obstacle_variance) == \
        (pr["hand_variance"], pr["target_variance"], pr["obstacle_variance"])
    x0 = sc.initial_mean()
    assert list(x0[0:2]) == s["hand1_start"] and list(x0[2:4]) == s["hand2_start"]
    assert list(x0[4:6]) == s["gaze_start"] and x0[6] == s["k0"] and list(x0[7:9]) == s["target"]
