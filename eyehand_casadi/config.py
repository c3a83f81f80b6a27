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
import os
import re
import reprlib
import shlex
import stat
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Callable

import numpy as np
import yaml

from .codegen import CodegenOptions
from .executors import EXECUTORS
from .model.belief import BELIEFS
from .model.parameters import LATENCY_MODELS, LATENCY_NORMS, PROPRIOCEPTIVE_CAPS, ModelParameters, Scene
from .simulation.engine import POLICIES
from .solvers.common import BACKENDS, REGULARIZATIONS, SOLVERS, DDPOptions
from .solvers.nlp import NLPOptions

# The defaults ship inside the package (configs/default.yaml is a link to this file), so an installed
# copy finds them wherever it runs.
DEFAULT_CONFIG = Path(__file__).resolve().parent / "data" / "default.yaml"


# A config file is a few kB; anything much larger (or a device like /dev/zero) is not one.
MAX_CONFIG_BYTES = 1 << 20
# Integers of a config count steps, iterations or processes; past this they are a mistake (and a
# 5000-digit integer cannot even be printed: Python limits int-to-str conversion to 4300 digits).
MAX_INT = 10**9
# Every number of the config is a physical scale, a weight or a tolerance: outside this range it
# overflows (or underflows to 0) once squared in a variance or a cost.
MAX_MAGNITUDE = 1e12


class ConfigError(ValueError):
    """A mistake in the user's configuration: shown as one line, exit code 2."""


def clip(text: str, n: int = 80) -> str:
    """A message's prose (e.g. a parser's complaint) cut to n characters, on one line."""
    text = show(str(text))[1:-1] if not str(text).isprintable() else str(text)
    return text if len(text) <= n else text[: n - 3] + "..."


def show(value) -> str:
    """A short, one-line repr of a user's value for an error message (whatever its size or depth)."""
    short = reprlib.Repr()
    short.maxstring = short.maxother = 60
    short.maxlist, short.maxlevel = 6, 3
    try:
        text = short.repr(value)
    except (ValueError, RecursionError):  # an int with more digits than Python prints
        text = f"<{type(value).__name__} too large to print>"
    return text.encode("unicode_escape").decode("ascii") if not text.isprintable() else text


@dataclass(frozen=True)
class Field:
    kind: str  # float | int | bool | str | point | gate | list_str | null_str
    check: Callable[[Any], bool] | None = None
    expected: str = ""
    choices: tuple[str, ...] = ()


def between(lo: float, hi: float, what: str, lo_open: bool = False) -> Field:
    """A float in [lo, hi] ((lo, hi] with lo_open): a range outside which the value makes no sense."""
    if lo_open:
        return Field("float", lambda x: lo < x <= hi, f"{what} in ({lo:g}, {hi:g}]")
    return Field("float", lambda x: lo <= x <= hi, f"{what} in [{lo:g}, {hi:g}]")


# Generic kinds bound the magnitude (MAX_MAGNITUDE); the physical ranges below are narrower.
POS = Field("float", lambda x: 1.0 / MAX_MAGNITUDE <= x <= MAX_MAGNITUDE,
            f"a number > 0 (from {1 / MAX_MAGNITUDE:g} to {MAX_MAGNITUDE:g})")
NONNEG = Field("float", lambda x: 0 <= x <= MAX_MAGNITUDE,
               f"a number >= 0 (a variance or weight cannot be negative), at most {MAX_MAGNITUDE:g}")
POSVAR = Field("float", lambda x: 1e-20 <= x <= 1e6, "a variance > 0 (from 1e-20 to 1e6)")
NOISE_STD = between(0.0, 10.0, "a noise std per sqrt(s) in scene widths")
LENGTH = between(1e-9, 10.0, "a length in scene widths")
TIME = between(1e-6, 60.0, "a time in seconds")
WEIGHT = between(0.0, 1e8, "a weight")
POS_WEIGHT = between(1e-8, 1e8, "a weight")
TOLERANCE = Field("float", lambda x: 0 <= x < 1, "a tolerance in [0, 1)")
POS_TOLERANCE = Field("float", lambda x: 0 < x < 1, "a tolerance in (0, 1)")
POINT = Field("point", lambda p: all(0.0 <= c <= 1.0 for c in p), "a point [x, y] inside the unit-square scene")


def _shell_words(s: str) -> bool:
    try:
        shlex.split(s)
        return True
    except ValueError:
        return False


def _command(s: str) -> bool:
    return _shell_words(s) and bool(shlex.split(s))

# eyehand-data's fixation detectors and velocity estimates (pymovements' names; recordings/events.py)
DETECTIONS = ("ivt", "idt")
VELOCITY_METHODS = ("smooth", "neighbors", "preceding")

SCHEMA: dict[str, Any] = {
    "seed": Field("int", lambda n: 0 <= n < 2**32, "an integer from 0 to 2**32 - 1"),
    "horizon": {
        "tau": between(1e-4, 1.0, "a time step in seconds"),
        "N": Field("int", lambda n: 2 <= n <= 100_000, "an integer from 2 to 100000"),
    },
    "belief": Field("str", choices=BELIEFS),
    "model": {
        "latency_model": Field("str", choices=LATENCY_MODELS),
        "latency_speed": between(1e-6, 1e3, "an eye speed in scene widths per second"),
        "latency_rate": between(1e-6, 1e6, "a decay rate in 1/s"),
        "alpha_k": between(0.0, 1e9, "a rate"),
        "norm_eps": LENGTH,
        "latency_norm": Field("str", choices=LATENCY_NORMS),
        "sigma_h": NOISE_STD,
        "sigma_c": NOISE_STD,
        "sigma_gate": NOISE_STD,
        "sigma_scene": NOISE_STD,
        "sigma_o": POSVAR,
        "eta": between(0.0, 10.0, "a radius in scene widths"),
        "l_d": LENGTH,
        "distance_eps": LENGTH,
        "delay_amplitude": between(0.0, 1e6, "a noise density"),
        "mu": between(0.0, 60.0, "a time in seconds"),
        "l_k": TIME,
        "sigma_p": POSVAR,
        "proprioceptive_cap": Field("str", choices=PROPRIOCEPTIVE_CAPS),
    },
    "cost": {
        "action_weight": POS_WEIGHT,
        "eye_action_weight": POS_WEIGHT,
        "obstacle_weight": WEIGHT,
        "obstacle_variance": POSVAR,
        "obstacle_substeps": Field("int", lambda n: 1 <= n <= 16, "an integer from 1 to 16"),
        "gate_weight": WEIGHT,
        "target_weight": WEIGHT,
    },
    "scene": {
        "hand1_start": POINT,
        "hand2_start": POINT,
        "gaze_start": POINT,
        "target": POINT,
        "gates": {"left": Field("gate"), "right": Field("gate")},
        "obstacle_size": Field("float", lambda x: 0 < x < 0.25, "a number in (0, 0.25)"),
        "k0": between(0.0, 60.0, "a time in seconds"),
    },
    "prior": {
        "hand_variance": between(1e-20, 1.0, "a variance in squared scene widths"),
        "target_variance": between(1e-20, 1.0, "a variance in squared scene widths"),
        "obstacle_variance": between(1e-20, 1.0, "a variance in squared scene widths"),
        "gate_offset_variance": between(0.0, 1.0, "a variance in squared scene widths"),
        "scene_offset_variance": between(0.0, 1.0, "a variance in squared scene widths"),
    },
    "solver": {
        "name": Field("str", choices=SOLVERS),
        "max_iterations": Field("int", lambda n: 1 <= n <= 100_000, "an integer from 1 to 100000"),
        "max_wall_s": between(0.0, 86400.0, "a wall time in seconds", lo_open=True),
        "tol_expected": TOLERANCE,
        "tol_cost": TOLERANCE,
        "tol_grad": TOLERANCE,
        "regularization": Field("str", choices=REGULARIZATIONS),
        "backend": Field("str", choices=BACKENDS),
        "verbose": Field("int", lambda n: 0 <= n <= 2, "0, 1 or 2"),
    },
    "nlp": {
        "max_iter": Field("int", lambda n: 1 <= n <= 100_000, "an integer from 1 to 100000"),
        "max_wall_s": between(0.0, 86400.0, "a wall time in seconds", lo_open=True),
        "tol": POS_TOLERANCE,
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
        "lead_times_s": Field("list_float", lambda xs: 0 < len(xs) <= 100 and all(abs(x) <= 60 for x in xs),
                              "a non-empty list of at most 100 times in seconds, each within +-60"),
        "target_delays_s": Field("list_float", lambda xs: 0 < len(xs) <= 100 and all(abs(x) <= 60 for x in xs),
                                 "a non-empty list of at most 100 times in seconds, each within +-60"),
        "min_dwell_s": between(0.0, 60.0, "a time in seconds"),
        "saccade_s": between(0.0, 1.0, "a time in seconds"),
        "routes": Field("routes"),
        "refine_plans": Field("int", lambda n: 0 <= n <= 16, "an integer from 0 to 16"),
        "refine_steps_s": Field("list_float", lambda xs: len(xs) <= 20 and all(0 < x <= 10 for x in xs),
                                "a list of at most 20 times in seconds, each in (0, 10]"),
        "refine_max_solves": Field("int", lambda n: 0 <= n <= 10000, "an integer from 0 to 10000"),
        "init": Field("null_str"),
        "surrogate": Field("bool"),
        "surrogate_plans": Field("int", lambda n: 1 <= n <= 16, "an integer from 1 to 16"),
        "workers": Field("int", lambda n: 0 <= n <= 1024, "an integer from 0 to 1024 (0: all cores)"),
        "executor": Field("str", choices=EXECUTORS),
        "scheduler": Field("null_str"),
    },
    "simulate": {
        "trials": Field("int", lambda n: 1 <= n <= 1_000_000, "an integer from 1 to 1000000 (trials per planner)"),
        "policy": Field("str", choices=POLICIES),
        "replan_every": Field("int", lambda n: 1 <= n <= 100_000, "an integer from 1 to 100000 (steps between re-solves)"),
        "workers": Field("int", lambda n: 0 <= n <= 1024, "an integer from 0 to 1024 (0: all cores)"),
        "executor": Field("str", choices=EXECUTORS),
        "scheduler": Field("null_str"),
    },
    "world": {
        "prior_scale": between(1e-6, 1e6, "a factor on the prior's variances"),
        "scene": Field("fixed_scene"),
    },
    "recordings": {
        "detection": Field("str", choices=DETECTIONS),
        "velocity_threshold_deg_s": between(1e-3, 1e4, "a gaze speed in degrees per second"),
        "dispersion_threshold_deg": between(1e-4, 90.0, "a dispersion in degrees"),
        "min_fixation_s": between(0.0, 10.0, "a time in seconds"),
        "velocity_method": Field("str", choices=VELOCITY_METHODS),
        "rate_tolerance": between(0.0, 0.5, "a fraction of a sampling period"),
        "scene_margin": between(0.0, 10.0, "a length in scene widths"),
        "bootstrap": Field("int", lambda n: 10 <= n <= 1_000_000, "an integer from 10 to 1000000"),
        "confidence": Field("float", lambda x: 0 < x < 1, "a probability in (0, 1)"),
    },
    "codegen": {
        "enabled": Field("bool"),
        "compiler": Field("str", _command, "a compiler command (quotes balanced, as a shell splits it)"),
        "flags": Field("str", _shell_words, "compiler flags (quotes balanced, as a shell splits them)"),
        "compile_full": Field("bool"),
        "flags_full": Field("str", _shell_words, "compiler flags (quotes balanced, as a shell splits them)"),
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


def _got(v) -> str:
    return "null" if v is None else f"{_type_name(v)} {show(v)}"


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
            raise ConfigError(f"{key}: expected a number, got {_got(value)}")
        try:
            value = float(value)
        except OverflowError:  # an integer beyond the float range
            raise ConfigError(f"{key}: expected a finite number, got {show(value)}")
        if not math.isfinite(value):
            raise ConfigError(f"{key}: expected a finite number, got {show(value)}")
    elif kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {_got(value)}")
        if abs(value) > MAX_INT:
            raise ConfigError(f"{key}: expected an integer of at most {MAX_INT:g} in size, got {show(value)}")
    elif kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {_got(value)}")
    elif kind == "str":
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {_got(value)}")
        if spec.choices and value not in spec.choices:
            hint = difflib.get_close_matches(value, spec.choices, 1)
            dym = f" (did you mean {hint[0]!r}?)" if hint else ""
            raise ConfigError(f"{key}: expected one of {', '.join(spec.choices)}, got {show(value)}{dym}")
    elif kind == "null_str":
        if value is not None and not isinstance(value, str):
            raise ConfigError(f"{key}: expected a path string or null, got {_got(value)}")
        if isinstance(value, str) and (not value.strip() or "\0" in value):
            raise ConfigError(f"{key}: expected a path string or null, got {show(value)}")
    elif kind == "list_str":
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"{key}: expected a list of strings, got {show(value)}")
    elif kind == "list_float":
        if not isinstance(value, list) or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value):
            raise ConfigError(f"{key}: expected a list of numbers, got {show(value)}")
        try:
            value = [float(v) for v in value]
        except OverflowError:
            raise ConfigError(f"{key}: expected a list of finite numbers, got {show(value)}")
        if not all(math.isfinite(v) and abs(v) <= MAX_MAGNITUDE for v in value):
            raise ConfigError(f"{key}: expected a list of finite numbers, got {show(value)}")
    elif kind == "orders":
        from .guesses import ORDER_TOKENS

        if not isinstance(value, list) or not value or not all(isinstance(o, list) and o for o in value):
            raise ConfigError(f"{key}: expected a non-empty list of gaze orders, each a list of {', '.join(ORDER_TOKENS)}")
        for o in value:
            for tok in o:
                if not isinstance(tok, str) or tok not in ORDER_TOKENS:
                    hint = difflib.get_close_matches(tok, ORDER_TOKENS, 1) if isinstance(tok, str) else []
                    dym = f" (did you mean {hint[0]!r}?)" if hint else ""
                    raise ConfigError(f"{key}: unknown element {show(tok)} in order {show(o)}; "
                                      f"expected one of {', '.join(ORDER_TOKENS)}{dym}")
    elif kind == "routes":
        from .guesses import HAND_ROUTES

        ok = isinstance(value, list) and value and all(
            isinstance(r, list) and len(r) == 2 and all(x in HAND_ROUTES for x in r) for r in value)
        if not ok:
            raise ConfigError(f"{key}: expected a non-empty list of [left hand, right hand] routes, each one of "
                              f"{', '.join(HAND_ROUTES)}, got {show(value)}")
    elif kind == "point":
        value = _point(key, value)
    elif kind == "fixed_scene":
        value = _fixed_scene(key, value)
    elif kind == "gate":
        if not isinstance(value, list) or len(value) != 2:
            raise ConfigError(f"{key}: expected two obstacles [[x, y], [x, y]], got {show(value)}")
        value = [_point(f"{key}[{i}]", v) for i, v in enumerate(value)]
        for i, p in enumerate(value):
            if not all(0.0 <= c <= 1.0 for c in p):
                raise ConfigError(f"{key}[{i}]: expected a point inside the unit-square scene, got {p}")
    if spec.check is not None and not spec.check(value):
        raise ConfigError(f"{key}: expected {spec.expected}, got {show(value)}")
    return value


def _point(key, value):
    if (
        not isinstance(value, (list, tuple)) or len(value) != 2
        or any(isinstance(c, bool) or not isinstance(c, (int, float)) for c in value)
    ):
        raise ConfigError(f"{key}: expected a point [x, y] of two numbers, got {show(value)}")
    try:
        point = [float(c) for c in value]
    except OverflowError:
        point = [math.inf]
    if not all(math.isfinite(c) for c in point):
        raise ConfigError(f"{key}: expected a point [x, y] of two finite numbers, got {show(value)}")
    return point


def _fixed_scene(key, value):
    """null, or a true scene {target: [x, y], gates: {left: [[x, y], [x, y]], right: [...]}} (the
    `scene` section's form), each point checked as there."""
    if value is None:
        return None
    form = "null or {target: [x, y], gates: {left: [[x, y], [x, y]], right: [[x, y], [x, y]]}}"
    if not isinstance(value, dict) or set(value) != {"target", "gates"}:
        raise ConfigError(f"{key}: expected {form}, got {show(value)}")
    gates = value["gates"]
    if not isinstance(gates, dict) or set(gates) != {"left", "right"}:
        raise ConfigError(f"{key}.gates: expected {{left: [[x, y], [x, y]], right: [[x, y], [x, y]]}}, got {show(gates)}")
    return {"target": _check_field(f"{key}.target", value["target"], POINT),
            "gates": {g: _check_field(f"{key}.gates.{g}", gates[g], Field("gate")) for g in ("left", "right")}}


def _validate(tree, schema, prefix="", null_is_empty=False) -> dict:
    if tree is None and null_is_empty:  # a section whose keys are all commented out
        return {}
    if not isinstance(tree, dict):
        raise ConfigError(f"{prefix.rstrip('.') or 'config'}: expected a mapping of keys, got {_type_name(tree)}")
    out = {}
    for key, value in tree.items():
        dotted = f"{prefix}{show(key) if not isinstance(key, str) else key}"
        if not isinstance(key, str) or key not in schema:
            hint = difflib.get_close_matches(key, list(schema), 1) if isinstance(key, str) else []
            dym = f"; did you mean {prefix}{hint[0]}?" if hint else ""
            raise ConfigError(f"{dotted}: unknown key{dym}")
        spec = schema[key]
        out[key] = (_validate(value, spec, dotted + ".", null_is_empty) if isinstance(spec, dict)
                    else _check_field(dotted, value, spec))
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
    if cfg["belief"] != "full":
        for key in ("model.sigma_gate", "model.sigma_scene", "prior.gate_offset_variance", "prior.scene_offset_variance"):
            section, name = key.split(".")
            if cfg[section][name] > 0:
                raise ConfigError(f"{key}: a shared offset correlates the belief, so it needs belief full "
                                  f"(belief {cfg['belief']} has no covariances)")
    if cfg["search"]["surrogate"] and cfg["belief"] != "full":
        raise ConfigError(f"search.surrogate: the surrogate stands in for the full belief; belief {cfg['belief']} "
                          "is solved directly (set it false, or belief full)")
    if cfg["horizon"]["N"] * cfg["horizon"]["tau"] > 60:
        raise ConfigError("horizon: N * tau must be at most 60 s, got %.3g s" % (cfg["horizon"]["N"] * cfg["horizon"]["tau"]))


_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")


def _parse_yaml(text: str):
    """PyYAML on a user's text; any failure of the parser is a property of the text (a syntax
    error, a 5000-digit integer, a date out of range, nesting deeper than Python's stack)."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise ConfigError(f"not valid YAML{where} ({clip(problem)})")
    except RecursionError:
        raise ConfigError("not valid YAML (nested too deeply)")
    except (ValueError, OverflowError, TypeError) as e:
        why = str(e).splitlines()[0] if str(e) else type(e).__name__
        if "digits" in why:
            why = "an integer with more digits than Python converts (4300)"
        raise ConfigError(f"not valid YAML ({clip(why)})")


def parse_override(text: str) -> tuple[str, Any]:
    """'section.key=value' -> ('section.key', parsed YAML value)."""
    if not isinstance(text, str) or "=" not in text:
        raise ConfigError(f"--set {show(text)}: expected dotted.key=value, e.g. horizon.N=100")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not _KEY.fullmatch(key):
        raise ConfigError(f"--set {show(text)}: expected dotted.key=value with a key like horizon.N or model")
    try:
        value = _parse_yaml(raw) if raw.strip() else None
    except ConfigError as e:
        raise ConfigError(f"--set {key}: value {show(raw)} is {e}")
    return key, value


def _apply_override(tree: dict, key: str, value):
    """Set `key` (dotted) in `tree`.  A mapping given for a section is merged into it (validated
    against the section's schema first), so `--set horizon={N: 40}` changes N only and
    `--set model={}` changes nothing."""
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
            if isinstance(schema, dict):
                update = _validate(value, schema, dotted + ".")
                node[part] = _merge(node[part], update) if isinstance(node.get(part), dict) else update
            else:
                node[part] = value
        else:
            if isinstance(schema, dict) and not isinstance(node.get(part), dict):
                node[part] = {}
            elif not isinstance(schema, dict):
                raise ConfigError(f"{dotted}: is a value, not a section")
            node = node[part]


def _read_yaml(path: Path) -> dict:
    """The YAML mapping of a config file: a regular file of at most MAX_CONFIG_BYTES of UTF-8 text."""
    where = f"config file {show(str(path))[1:-1]}"
    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError(f"{where}: not a regular file")
        if st.st_size > MAX_CONFIG_BYTES:
            raise ConfigError(f"{where}: expected a YAML file of at most {MAX_CONFIG_BYTES} bytes, got {st.st_size}")
        with open(path, "rb") as fh:
            data = fh.read(MAX_CONFIG_BYTES + 1)
    except FileNotFoundError:
        raise ConfigError(f"{where}: not found")
    except OSError as e:
        raise ConfigError(f"{where}: cannot be read ({e.strerror or e})")
    except ValueError:  # a NUL in the path
        raise ConfigError(f"{where}: not a valid path")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ConfigError(f"{where}: expected UTF-8 text, got byte 0x{data[e.start]:02x} at offset {e.start}")
    if "\0" in text:
        raise ConfigError(f"{where}: expected YAML text, got a binary file (NUL bytes)")
    try:
        tree = _parse_yaml(text)
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}")
    return {} if tree is None else tree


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


def _flatten_values(values: dict) -> list[tuple[str, Any]]:
    """{"horizon.N": 40, "model": {"sigma_h": 0.01}} -> [("horizon.N", 40), ("model", {...})]."""
    if not isinstance(values, dict):
        raise ConfigError(f"overrides: expected a mapping of dotted keys to values, got {_type_name(values)}")
    out = []
    for key, value in values.items():
        if not isinstance(key, str) or not _KEY.fullmatch(key):
            raise ConfigError(f"overrides: expected keys like horizon.N, got {show(key)}")
        out.append((key, value))
    return out


def load_config(path: str | Path | None = None, overrides: list[str] | tuple[str, ...] | dict = ()) -> dict:
    """The resolved, validated configuration: the options classes' defaults, default.yaml, then
    the file, then the overrides.

    overrides: `--set` texts ("horizon.N=40"), or a mapping of dotted keys to values
    ({"horizon.N": 40, "model": {"sigma_h": 0.01}}); a mapping given for a section is merged into it.
    """
    base = _validate(_merge(option_defaults(), _read_yaml(DEFAULT_CONFIG)), SCHEMA)
    cfg = base
    if path is not None:
        cfg = _merge(base, _validate(_read_yaml(Path(path)), SCHEMA, null_is_empty=True))
    return apply_overrides(cfg, overrides)


def apply_overrides(cfg: dict, overrides: list[str] | tuple[str, ...] | dict = ()) -> dict:
    """A resolved config with `overrides` (texts or a mapping, as for load_config) applied, validated."""
    raw = copy.deepcopy(cfg)
    pairs = _flatten_values(overrides) if isinstance(overrides, dict) else [parse_override(t) for t in overrides]
    for key, value in pairs:
        _apply_override(raw, key, value)
    cfg = _validate(raw, SCHEMA)
    _check_scene(cfg)
    for section, what in (("search", "starts"), ("simulate", "trials")):
        if cfg[section]["executor"] == "dask" and not cfg[section]["scheduler"]:
            raise ConfigError(f"{section}.scheduler: expected the dask scheduler's address (tcp://HOST:PORT) "
                              f"for {section}.executor dask (where the {what} run)")
    if cfg["search"]["init"] is not None:
        load_init_controls(cfg)
    return cfg


def differing_keys(a: dict, b, counts=lambda value: True, prefix: str = "") -> list[str]:
    """Dotted keys of config tree `a` whose values differ from those of `b` (a mapping of `a` is
    compared key by key, also where `b` has none there); `counts(value)` picks which of a's values
    are reported."""
    out = []
    for k, v in a.items():
        d = b.get(k) if isinstance(b, dict) else None
        if isinstance(v, dict):
            out += differing_keys(v, d, counts, f"{prefix}{k}.")
        elif v != d and counts(v):
            out.append(f"{prefix}{k}")
    return out


def _is_number(value) -> bool:
    return isinstance(value, (int, float, list)) and not isinstance(value, bool)


def changed_keys(cfg: dict, numbers_only: bool = True) -> list[str]:
    """Dotted keys whose value differs from the packaged defaults (numbers only by default): the
    suspects when a config passes validation and the model still is not finite."""
    return differing_keys(cfg, load_config(None), _is_number if numbers_only else (lambda value: True))


def load_init_controls(cfg: dict) -> np.ndarray:
    """The controls (N, 6) of `search.init`: a solution.npz of eyehand-solve or any .npz with an
    array `controls` of shape (N, 6), finite; anything else is a ConfigError."""
    path = cfg["search"]["init"]
    want = (cfg["horizon"]["N"], 6)
    try:
        with np.load(path, allow_pickle=False) as data:
            if "controls" not in data.files:
                raise ConfigError(f"search.init: {path} has no array 'controls' (expected a solution.npz or an .npz "
                                  f"with controls of shape {want})")
            U = data["controls"]
    except ConfigError:
        raise
    except (OSError, ValueError, EOFError) as e:
        raise ConfigError(f"search.init: cannot read {path} as an .npz file ({str(e).splitlines()[0] if str(e) else type(e).__name__})")
    if U.shape != want or not np.issubdtype(U.dtype, np.number):
        raise ConfigError(f"search.init: {path} has controls of shape {U.shape} ({U.dtype}), this config needs {want} numbers "
                          "(the same horizon.N)")
    U = U.astype(float)
    if not np.all(np.isfinite(U)):
        raise ConfigError(f"search.init: {path} has non-finite controls")
    return U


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
        prior_gate_offset_variance=pr["gate_offset_variance"], prior_scene_offset_variance=pr["scene_offset_variance"],
    )


def read_solution(path, key: str, want: dict[str, tuple], required: tuple[str, ...],
                  hints: dict[str, str] | None = None) -> dict:
    """Every array of a solution.npz of eyehand-solve, those named in `want` checked: numbers of
    exactly that shape (no transposes), finite, as floats; the `required` ones present (a missing
    one's message gets `hints[name]`).  The file must be a regular .npz without pickled objects.
    Anything else is a ConfigError on `key` (the config key or option that named the file)."""
    import zipfile

    import numpy as np

    name = show(str(path))
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            raise ConfigError(f"{key}: {name} is not a regular file")
        if not zipfile.is_zipfile(path):
            raise ConfigError(f"{key}: expected a solution.npz written by eyehand-solve, {name} is not an .npz archive")
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in required if k not in data.files]
            if missing:
                hint = "".join((hints or {}).get(k, "") for k in missing)
                raise ConfigError(f"{key}: expected a solution.npz of eyehand-solve, {name} has no "
                                  f"{', '.join(missing)}{hint}")
            arrays = {k: data[k] for k in data.files}
    except ConfigError:
        raise
    except FileNotFoundError:
        raise ConfigError(f"{key}: {name} not found")
    except OSError as e:
        raise ConfigError(f"{key}: cannot read {name} ({e.strerror or e})")
    except (ValueError, zipfile.BadZipFile, EOFError) as e:  # pickled objects, a damaged archive
        raise ConfigError(f"{key}: cannot read {name} as a solution.npz ({clip(str(e).splitlines()[0] if str(e) else type(e).__name__)})")
    for k, shape in want.items():
        if k not in arrays:
            continue
        arr = arrays[k]
        if arr.dtype.kind not in "fiu":
            raise ConfigError(f"{key}: {name}: expected {k} of numbers, got dtype {arr.dtype}")
        if arr.shape != shape:
            raise ConfigError(f"{key}: {name}: expected {k} of shape {shape} (this config's N and belief), "
                              f"got {arr.shape}")
        arr = arr.astype(float)
        if not np.all(np.isfinite(arr)):
            raise ConfigError(f"{key}: {name}: expected finite {k}, got NaN or infinite entries")
        arrays[k] = arr
    return arrays


def read_warm_start(path: str, n_steps: int, nx: int, nu: int) -> dict:
    """States, controls and (if saved) costates of a solution.npz, checked against the problem:
    `belief` (N+1, nx) and `controls` (N, nu) of finite numbers, and `costates`, when present,
    (N+1, nx) and finite (read_solution).  Anything else is a ConfigError on nlp.warm_start."""
    out = read_solution(path, "nlp.warm_start",
                        {"belief": (n_steps + 1, nx), "controls": (n_steps, nu), "costates": (n_steps + 1, nx)},
                        ("belief", "controls"))
    return {"X": out["belief"], "U": out["controls"], "costates": out.get("costates")}
