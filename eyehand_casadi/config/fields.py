"""One config value checked against its schema Field (`check_field`): its kind, then its range;
a mistake is a ConfigError naming the dotted key and what was expected."""
from __future__ import annotations

import difflib
import math

from ..errors import ConfigError, show
from ..guesses import HAND_ROUTES, ORDER_TOKENS
from .schema import MAX_INT, MAX_MAGNITUDE, POINT, Field


def type_name(v) -> str:
    return "null" if v is None else type(v).__name__


def _got(v) -> str:
    return "null" if v is None else f"{type_name(v)} {show(v)}"


def _float(key: str, value, spec: Field):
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
    return value


def _int(key: str, value, spec: Field):
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{key}: expected an integer, got {_got(value)}")
    if abs(value) > MAX_INT:
        raise ConfigError(f"{key}: expected an integer of at most {MAX_INT:g} in size, got {show(value)}")
    return value


def _bool(key: str, value, spec: Field):
    if not isinstance(value, bool):
        raise ConfigError(f"{key}: expected true or false, got {_got(value)}")
    return value


def _did_you_mean(value, choices) -> str:
    hint = difflib.get_close_matches(value, choices, 1) if isinstance(value, str) else []
    return f" (did you mean {hint[0]!r}?)" if hint else ""


def _str(key: str, value, spec: Field):
    if not isinstance(value, str):
        raise ConfigError(f"{key}: expected a string, got {_got(value)}")
    if spec.choices and value not in spec.choices:
        raise ConfigError(f"{key}: expected one of {', '.join(spec.choices)}, got {show(value)}"
                          f"{_did_you_mean(value, spec.choices)}")
    return value


def _null_str(key: str, value, spec: Field):
    if value is not None and not isinstance(value, str):
        raise ConfigError(f"{key}: expected a path string or null, got {_got(value)}")
    if isinstance(value, str) and (not value.strip() or "\0" in value):
        raise ConfigError(f"{key}: expected a path string or null, got {show(value)}")
    return value


def _list_str(key: str, value, spec: Field):
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ConfigError(f"{key}: expected a list of strings, got {show(value)}")
    return value


def _list_float(key: str, value, spec: Field):
    if not isinstance(value, list) or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value):
        raise ConfigError(f"{key}: expected a list of numbers, got {show(value)}")
    try:
        value = [float(v) for v in value]
    except OverflowError:
        raise ConfigError(f"{key}: expected a list of finite numbers, got {show(value)}")
    if not all(math.isfinite(v) and abs(v) <= MAX_MAGNITUDE for v in value):
        raise ConfigError(f"{key}: expected a list of finite numbers, got {show(value)}")
    return value


def _orders(key: str, value, spec: Field):
    if not isinstance(value, list) or not value or not all(isinstance(o, list) and o for o in value):
        raise ConfigError(f"{key}: expected a non-empty list of gaze orders, each a list of {', '.join(ORDER_TOKENS)}")
    for o in value:
        for tok in o:
            if not isinstance(tok, str) or tok not in ORDER_TOKENS:
                raise ConfigError(f"{key}: unknown element {show(tok)} in order {show(o)}; "
                                  f"expected one of {', '.join(ORDER_TOKENS)}{_did_you_mean(tok, ORDER_TOKENS)}")
    return value


def _routes(key: str, value, spec: Field):
    ok = isinstance(value, list) and value and all(
        isinstance(r, list) and len(r) == 2 and all(x in HAND_ROUTES for x in r) for r in value)
    if not ok:
        raise ConfigError(f"{key}: expected a non-empty list of [left hand, right hand] routes, each one of "
                          f"{', '.join(HAND_ROUTES)}, got {show(value)}")
    return value


def _point(key, value, spec: Field | None = None):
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


def _gate(key: str, value, spec: Field):
    if not isinstance(value, list) or len(value) != 2:
        raise ConfigError(f"{key}: expected two obstacles [[x, y], [x, y]], got {show(value)}")
    value = [_point(f"{key}[{i}]", v) for i, v in enumerate(value)]
    for i, p in enumerate(value):
        if not all(0.0 <= c <= 1.0 for c in p):
            raise ConfigError(f"{key}[{i}]: expected a point inside the unit-square scene, got {p}")
    return value


def _fixed_scene(key, value, spec: Field | None = None):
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
    return {"target": check_field(f"{key}.target", value["target"], POINT),
            "gates": {g: check_field(f"{key}.gates.{g}", gates[g], Field("gate")) for g in ("left", "right")}}


# Field.kind -> its check: (dotted key, value, Field) -> the value as the config keeps it
KINDS = {"float": _float, "int": _int, "bool": _bool, "str": _str, "null_str": _null_str, "list_str": _list_str,
         "list_float": _list_float, "orders": _orders, "routes": _routes, "point": _point,
         "fixed_scene": _fixed_scene, "gate": _gate}


def check_field(key: str, value, spec: Field):
    """`value` of the dotted `key` checked against its Field: its kind (KINDS), then its range."""
    value = KINDS[spec.kind](key, value, spec)
    if spec.check is not None and not spec.check(value):
        raise ConfigError(f"{key}: expected {spec.expected}, got {show(value)}")
    return value
