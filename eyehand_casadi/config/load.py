"""Loading a config: the options classes' defaults, the packaged default.yaml, the user's file,
then the `--set` overrides, each validated against the schema (`load_config`, `apply_overrides`);
and which keys differ between two configs (`differing_keys`, `changed_keys`)."""
from __future__ import annotations

import copy
import difflib
import math
import os
import re
import stat
from dataclasses import fields
from pathlib import Path
from typing import Any

import yaml

from ..codegen import CodegenOptions
from ..errors import ConfigError, clip, show
from ..runs import read_init_controls
from ..solvers.common import DDPOptions
from ..solvers.nlp import NLPOptions
from ..trust import RETIRED_KEYS, retired_message
from .fields import check_field, type_name
from .schema import DEFAULT_CONFIG, MAX_CONFIG_BYTES, SCHEMA


def _validate(tree, schema, prefix="", null_is_empty=False) -> dict:
    if tree is None and null_is_empty:  # a section whose keys are all commented out
        return {}
    if not isinstance(tree, dict):
        raise ConfigError(f"{prefix.rstrip('.') or 'config'}: expected a mapping of keys, got {type_name(tree)}")
    out = {}
    for key, value in tree.items():
        dotted = f"{prefix}{show(key) if not isinstance(key, str) else key}"
        if dotted in RETIRED_KEYS:
            raise ConfigError(retired_message(dotted))
        if not isinstance(key, str) or key not in schema:
            hint = difflib.get_close_matches(key, list(schema), 1) if isinstance(key, str) else []
            dym = f"; did you mean {prefix}{hint[0]}?" if hint else ""
            raise ConfigError(f"{dotted}: unknown key{dym}")
        spec = schema[key]
        out[key] = (_validate(value, spec, dotted + ".", null_is_empty) if isinstance(spec, dict)
                    else check_field(dotted, value, spec))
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
        if dotted in RETIRED_KEYS:
            raise ConfigError(retired_message(dotted))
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


def read_yaml_file(path: Path, what: str = "config file"):
    """The YAML of a config file (or a sweep spec, `what`): a regular file of at most
    MAX_CONFIG_BYTES of UTF-8 text; every failure a one-line ConfigError naming the file."""
    where = f"{what} {show(str(path))[1:-1]}"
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
    return tree


def _read_yaml(path: Path) -> dict:
    tree = read_yaml_file(path)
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
        raise ConfigError(f"overrides: expected a mapping of dotted keys to values, got {type_name(values)}")
    out = []
    for key, value in values.items():
        if not isinstance(key, str) or not _KEY.fullmatch(key):
            raise ConfigError(f"overrides: expected keys like horizon.N, got {show(key)}")
        out.append((key, value))
    return out


def load_config(path: str | Path | None = None, overrides: list[str] | tuple[str, ...] | dict = (),
                run_directory: bool = False) -> dict:
    """The resolved, validated configuration: the options classes' defaults, default.yaml, then
    the file, then the overrides.  run_directory: the file is a run directory's config.yaml (maybe
    of an older version), whose retired keys (trust.RETIRED_KEYS) are dropped: they choose nothing.

    overrides: `--set` texts ("horizon.N=40"), or a mapping of dotted keys to values
    ({"horizon.N": 40, "model": {"sigma_h": 0.01}}); a mapping given for a section is merged into it.
    """
    base = _validate(_merge(option_defaults(), _read_yaml(DEFAULT_CONFIG)), SCHEMA)
    cfg = base
    if path is not None:
        tree = _read_yaml(Path(path))
        if run_directory and isinstance(tree, dict):
            tree = {k: ({n: v for n, v in sec.items() if f"{k}.{n}" not in RETIRED_KEYS} if isinstance(sec, dict) else sec)
                    for k, sec in tree.items()}
        cfg = _merge(base, _validate(tree, SCHEMA, null_is_empty=True))
    return apply_overrides(cfg, overrides)


def apply_overrides(cfg: dict, overrides: list[str] | tuple[str, ...] | dict = ()) -> dict:
    """A resolved config with `overrides` (texts or a mapping, as for load_config) applied, validated."""
    raw = copy.deepcopy(cfg)
    pairs = _flatten_values(overrides) if isinstance(overrides, dict) else [parse_override(t) for t in overrides]
    for key, value in pairs:
        _apply_override(raw, key, value)
    cfg = _validate(raw, SCHEMA)
    _check_scene(cfg)
    if cfg["search"]["init"] is not None:
        read_init_controls(cfg["search"]["init"], cfg["horizon"]["N"])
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
