"""Loading and validating configuration files.

A config is YAML with the sections of `configs/default.yaml`.  Model and scene values live only
there; the solver and code-generation numerics it does not set take the defaults of their options
classes (`OPTION_CLASSES`: DDPOptions, NLPOptions, CodegenOptions, under the same names).  Every
key is checked against SCHEMA: unknown keys (with a did-you-mean), wrong types and out-of-range values raise a
`ConfigError` with a one-line message naming the dotted key and what was expected.  Keys missing
from a file take the default config's values, so a file may hold only what it changes.
"""
from __future__ import annotations

import copy
import difflib
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Callable

import yaml

from .codegen import CodegenOptions
from .model.belief import BELIEFS
from .model.parameters import LATENCY_MODELS, LATENCY_NORMS, PROPRIOCEPTIVE_CAPS, ModelParameters, Scene
from .solvers.common import BACKENDS, REGULARIZATIONS, SOLVERS, DDPOptions
from .solvers.nlp import NLPOptions

# The defaults ship inside the package (configs/default.yaml is a link to this file), so an installed
# copy finds them wherever it runs.
DEFAULT_CONFIG = Path(__file__).resolve().parent / "data" / "default.yaml"


class ConfigError(ValueError):
    """A mistake in the user's configuration: shown as one line, exit code 2."""


@dataclass(frozen=True)
class Field:
    kind: str  # float | int | bool | str | point | gate | list_str | null_str
    check: Callable[[Any], bool] | None = None
    expected: str = ""
    choices: tuple[str, ...] = ()


def _pos(x):
    return x > 0


def _nonneg(x):
    return x >= 0


POS = Field("float", _pos, "a number > 0")
NONNEG = Field("float", _nonneg, "a number >= 0 (a variance or weight cannot be negative)")
POSVAR = Field("float", _pos, "a variance > 0")
POINT = Field("point", lambda p: all(0.0 <= c <= 1.0 for c in p), "a point [x, y] inside the unit-square scene")

SCHEMA: dict[str, Any] = {
    "seed": Field("int", _nonneg, "an integer >= 0"),
    "horizon": {
        "tau": POS,
        "N": Field("int", lambda n: n >= 2, "an integer >= 2"),
    },
    "belief": Field("str", choices=BELIEFS),
    "model": {
        "latency_model": Field("str", choices=LATENCY_MODELS),
        "latency_speed": POS,
        "alpha_k": NONNEG,
        "norm_eps": POS,
        "latency_norm": Field("str", choices=LATENCY_NORMS),
        "sigma_h": NONNEG,
        "sigma_c": NONNEG,
        "sigma_o": POSVAR,
        "eta": NONNEG,
        "l_d": POS,
        "distance_eps": POS,
        "delay_amplitude": NONNEG,
        "mu": NONNEG,
        "l_k": POS,
        "sigma_p": POSVAR,
        "proprioceptive_cap": Field("str", choices=PROPRIOCEPTIVE_CAPS),
    },
    "cost": {
        "action_weight": POS,
        "eye_action_weight": POS,
        "obstacle_weight": NONNEG,
        "obstacle_variance": POSVAR,
        "obstacle_substeps": Field("int", lambda n: 1 <= n <= 16, "an integer from 1 to 16"),
        "target_weight": NONNEG,
    },
    "scene": {
        "hand1_start": POINT,
        "hand2_start": POINT,
        "gaze_start": POINT,
        "target": POINT,
        "gates": {"left": Field("gate"), "right": Field("gate")},
        "obstacle_size": Field("float", lambda x: 0 < x < 0.25, "a number in (0, 0.25)"),
        "k0": NONNEG,
    },
    "prior": {
        "hand_variance": POSVAR,
        "target_variance": POSVAR,
        "obstacle_variance": POSVAR,
    },
    "solver": {
        "name": Field("str", choices=SOLVERS),
        "max_iterations": Field("int", lambda n: n >= 1, "an integer >= 1"),
        "tol_expected": NONNEG,
        "tol_cost": NONNEG,
        "tol_grad": NONNEG,
        "regularization": Field("str", choices=REGULARIZATIONS),
        "backend": Field("str", choices=BACKENDS),
        "verbose": Field("int", lambda n: 0 <= n <= 2, "0, 1 or 2"),
    },
    "nlp": {
        "max_iter": Field("int", lambda n: n >= 1, "an integer >= 1"),
        "tol": POS,
        "codegen": Field("bool"),
        "warm_start": Field("null_str"),
        "verbose": Field("bool"),
    },
    "compare": {
        "cost_rel": POS,
        "controls": POS,
        "states": POS,
        "kkt_primal": POS,
        "kkt_dual": POS,
    },
    "search": {
        "enabled": Field("bool"),
        "include_plain": Field("bool"),
        "orders": Field("orders"),
        "lead_times_s": Field("list_float", lambda xs: len(xs) > 0, "a non-empty list of times in seconds"),
        "target_delays_s": Field("list_float", lambda xs: len(xs) > 0, "a non-empty list of times in seconds"),
        "min_dwell_s": NONNEG,
        "workers": Field("int", _nonneg, "an integer >= 0 (0: all cores)"),
    },
    "codegen": {
        "enabled": Field("bool"),
        "compiler": Field("str", lambda s: bool(s.strip()), "a compiler command"),
        "flags": Field("str"),
        "compile_full": Field("bool"),
        "flags_full": Field("str"),
        "cache_dir": Field("null_str"),
    },
    "output": {
        "dir": Field("null_str"),
        "figures": Field("bool"),
        "formats": Field("list_str", lambda xs: len(xs) > 0 and set(xs) <= {"png", "pdf"}, "a non-empty list of png, pdf"),
        "animate": Field("bool"),
        "animation_format": Field("str", choices=("gif", "mp4")),
    },
}


def _type_name(v) -> str:
    return "null" if v is None else type(v).__name__


def _check_field(key: str, value, spec: Field):
    kind = spec.kind
    if kind == "float":
        if isinstance(value, str):
            # PyYAML (YAML 1.1) reads 1e-3 without a dot as a string; accept what float() reads.
            try:
                value = float(value)
            except ValueError:
                pass
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {_type_name(value)} {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{key}: expected a finite number, got {value!r}")
    elif kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {_type_name(value)} {value!r}")
    elif kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {_type_name(value)} {value!r}")
    elif kind == "str":
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {_type_name(value)} {value!r}")
        if spec.choices and value not in spec.choices:
            hint = difflib.get_close_matches(value, spec.choices, 1)
            dym = f" (did you mean {hint[0]!r}?)" if hint else ""
            raise ConfigError(f"{key}: expected one of {', '.join(spec.choices)}, got {value!r}{dym}")
    elif kind == "null_str":
        if value is not None and not isinstance(value, str):
            raise ConfigError(f"{key}: expected a path string or null, got {_type_name(value)} {value!r}")
    elif kind == "list_str":
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"{key}: expected a list of strings, got {value!r}")
    elif kind == "list_float":
        if not isinstance(value, list) or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value):
            raise ConfigError(f"{key}: expected a list of numbers, got {value!r}")
        value = [float(v) for v in value]
    elif kind == "orders":
        from .guesses import ORDER_TOKENS

        if not isinstance(value, list) or not value or not all(isinstance(o, list) and o for o in value):
            raise ConfigError(f"{key}: expected a non-empty list of gaze orders, each a list of {', '.join(ORDER_TOKENS)}")
        for o in value:
            for tok in o:
                if tok not in ORDER_TOKENS:
                    hint = difflib.get_close_matches(str(tok), ORDER_TOKENS, 1)
                    dym = f" (did you mean {hint[0]!r}?)" if hint else ""
                    raise ConfigError(f"{key}: unknown element {tok!r} in order {o}; expected one of {', '.join(ORDER_TOKENS)}{dym}")
    elif kind == "point":
        value = _point(key, value)
    elif kind == "gate":
        if not isinstance(value, list) or len(value) != 2:
            raise ConfigError(f"{key}: expected two obstacles [[x, y], [x, y]], got {value!r}")
        value = [_point(f"{key}[{i}]", v) for i, v in enumerate(value)]
        for i, p in enumerate(value):
            if not all(0.0 <= c <= 1.0 for c in p):
                raise ConfigError(f"{key}[{i}]: expected a point inside the unit-square scene, got {p}")
    if spec.check is not None and not spec.check(value):
        raise ConfigError(f"{key}: expected {spec.expected}, got {value!r}")
    return value


def _point(key, value):
    if (
        not isinstance(value, (list, tuple)) or len(value) != 2
        or any(isinstance(c, bool) or not isinstance(c, (int, float)) for c in value)
    ):
        raise ConfigError(f"{key}: expected a point [x, y] of two numbers, got {value!r}")
    return [float(c) for c in value]


def _validate(tree, schema, prefix="") -> dict:
    if not isinstance(tree, dict):
        raise ConfigError(f"{prefix.rstrip('.') or 'config'}: expected a mapping of keys, got {_type_name(tree)}")
    out = {}
    for key, value in tree.items():
        dotted = f"{prefix}{key}"
        if key not in schema:
            hint = difflib.get_close_matches(str(key), list(schema), 1)
            dym = f"; did you mean {prefix}{hint[0]}?" if hint else ""
            raise ConfigError(f"{dotted}: unknown key{dym}")
        spec = schema[key]
        out[key] = _validate(value, spec, dotted + ".") if isinstance(spec, dict) else _check_field(dotted, value, spec)
    return out


def _merge(base: dict, over: dict) -> dict:
    res = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(res.get(k), dict):
            res[k] = _merge(res[k], v)
        else:
            res[k] = copy.deepcopy(v)
    return res


def _check_scene(cfg: dict):
    sc = cfg["scene"]
    r = sc["obstacle_size"]
    for gate in ("left", "right"):
        (x1, y1), (x2, y2) = sc["gates"][gate]
        gap = math.hypot(x2 - x1, y2 - y1)
        if gap <= 2 * r:
            raise ConfigError(
                f"scene.gates.{gate}: obstacles overlap (centres {gap:.3g} apart, need more than "
                f"2 * scene.obstacle_size = {2 * r:.3g})"
            )
        # Hands move up from their starts to the target; a gate outside that band cannot be passed.
        hand = sc["hand1_start"] if gate == "left" else sc["hand2_start"]
        y_gate = 0.5 * (y1 + y2)
        lo, hi = sorted((hand[1], sc["target"][1]))
        if not lo < y_gate < hi:
            which = "hand1_start" if gate == "left" else "hand2_start"
            raise ConfigError(
                f"scene.gates.{gate}: unreachable, the gate (y = {y_gate:.3g}) must lie between scene.{which} "
                f"(y = {hand[1]:.3g}) and scene.target (y = {sc['target'][1]:.3g})"
            )
    if cfg["horizon"]["N"] * cfg["horizon"]["tau"] > 60:
        raise ConfigError("horizon: N * tau must be at most 60 s, got %.3g s" % (cfg["horizon"]["N"] * cfg["horizon"]["tau"]))


def parse_override(text: str) -> tuple[str, Any]:
    """'section.key=value' -> ('section.key', parsed YAML value)."""
    if "=" not in text:
        raise ConfigError(f"--set {text}: expected dotted.key=value")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key:
        raise ConfigError(f"--set {text}: expected dotted.key=value")
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError as e:
        raise ConfigError(f"--set {key}: value {raw!r} is not valid YAML ({str(e).splitlines()[0]})")
    return key, value


def _apply_override(tree: dict, key: str, value):
    parts = key.split(".")
    node, schema = tree, SCHEMA
    for i, part in enumerate(parts):
        dotted = ".".join(parts[: i + 1])
        if not isinstance(schema, dict) or part not in schema:
            options = list(schema) if isinstance(schema, dict) else []
            hint = difflib.get_close_matches(part, options, 1)
            prefix = ".".join(parts[:i])
            dym = f"; did you mean {prefix + '.' if prefix else ''}{hint[0]}?" if hint else ""
            raise ConfigError(f"{dotted}: unknown key{dym}")
        schema = schema[part]
        if i == len(parts) - 1:
            node[part] = value
        else:
            if isinstance(schema, dict) and not isinstance(node.get(part), dict):
                node[part] = {}
            elif not isinstance(schema, dict):
                raise ConfigError(f"{dotted}: is a value, not a section")
            node = node[part]


def _read_yaml(path: Path) -> dict:
    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        raise ConfigError(f"config file {path}: not found")
    except OSError as e:
        raise ConfigError(f"config file {path}: cannot be read ({e.strerror})")
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"config file {path}: not valid YAML{where}")
    return {} if data is None else data


# Sections whose keys that are fields of an options class take that class's defaults, under the
# same names (the packaged YAML does not repeat them).
OPTION_CLASSES = (("solver", DDPOptions), ("nlp", NLPOptions), ("codegen", CodegenOptions))


def option_defaults() -> dict:
    """{section: {key: default}} of the config keys whose defaults live in an options class."""
    out = {}
    for section, cls in OPTION_CLASSES:
        names = {f.name: f for f in fields(cls)}
        out[section] = {key: names[key].default for key in SCHEMA[section] if key in names}
    return out


def load_config(path: str | Path | None = None, overrides: list[str] | tuple[str, ...] = ()) -> dict:
    """The resolved, validated configuration: the options classes' defaults, default.yaml, then
    the file, then the overrides."""
    base = _validate(_merge(option_defaults(), _read_yaml(DEFAULT_CONFIG)), SCHEMA)
    cfg = base
    if path is not None and Path(path).resolve() != DEFAULT_CONFIG:
        user = _read_yaml(Path(path))
        cfg = _merge(base, _validate(user, SCHEMA))
    raw = copy.deepcopy(cfg)
    for text in overrides:
        key, value = parse_override(text)
        _apply_override(raw, key, value)
    cfg = _validate(raw, SCHEMA)
    _check_scene(cfg)
    return cfg


def model_parameters(cfg: dict) -> ModelParameters:
    m, c = cfg["model"], cfg["cost"]
    return ModelParameters(tau=cfg["horizon"]["tau"], **m, **c)


def scene(cfg: dict) -> Scene:
    sc, pr = cfg["scene"], cfg["prior"]
    gates = sc["gates"]
    return Scene(
        hand1_start=tuple(sc["hand1_start"]), hand2_start=tuple(sc["hand2_start"]),
        gaze_start=tuple(sc["gaze_start"]), target=tuple(sc["target"]),
        obstacles=tuple(tuple(p) for p in gates["left"] + gates["right"]),
        k0=sc["k0"], prior_hand_variance=pr["hand_variance"],
        prior_target_variance=pr["target_variance"], prior_obstacle_variance=pr["obstacle_variance"],
    )
