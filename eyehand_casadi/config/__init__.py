"""Loading and validating configuration files.

A config is YAML with the sections of `configs/default.yaml`.  Model and scene values live only
there; the solver and code-generation numerics it does not set take the defaults of their options
classes (`OPTION_CLASSES`: DDPOptions, NLPOptions, CodegenOptions, under the same names).  Every
key is checked against SCHEMA: unknown keys (with a did-you-mean), wrong types and out-of-range values raise a
`ConfigError` with a one-line message naming the dotted key and what was expected.  Keys missing
from a file take the default config's values, so a file may hold only what it changes.

Its modules: `schema` (SCHEMA: every key's kind, range and choices; it imports only the lowest
floor), `fields` (one value checked against its Field), `load` (load_config, apply_overrides,
differing_keys).  The typed objects a run uses are made from a loaded config in one place,
eyehand_casadi.pipeline.settings.
"""
from __future__ import annotations

from ..errors import ConfigError
from .load import (OPTION_CLASSES, apply_overrides, changed_keys, differing_keys, load_config, option_defaults, parse_override,
                   read_yaml_file)
from .schema import DEFAULT_CONFIG, MAX_CONFIG_BYTES, MAX_INT, MAX_MAGNITUDE, SCHEMA, Field

__all__ = ["ConfigError", "DEFAULT_CONFIG", "Field", "MAX_CONFIG_BYTES", "MAX_INT", "MAX_MAGNITUDE", "OPTION_CLASSES",
           "SCHEMA", "apply_overrides", "changed_keys", "differing_keys", "load_config", "option_defaults",
           "parse_override", "read_yaml_file"]
