"""The config's schema: every key's kind, range and choices (SCHEMA), and the numbers that bound
them.  It imports only the lowest floor (the choice lists, the model's names): the schema knows
what a config may say, not the solvers or the simulation that use it."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from ..choices import (BACKENDS, DETECTIONS, EXECUTORS, FIT_STATISTICS, POLICIES, REGULARIZATIONS, SOLVERS,
                       VELOCITY_METHODS, WORLD_MODELS)
from ..model.belief import BELIEFS
from ..model.parameters import LATENCY_MODELS, LATENCY_NORMS, OBSERVATION_NOISES, PROPRIOCEPTIVE_CAPS

# The defaults ship inside the package (configs/default.yaml is a link to this file), so an installed
# copy finds them wherever it runs.
DEFAULT_CONFIG = Path(__file__).resolve().parent.parent / "data" / "default.yaml"


# A config file is a few kB; anything much larger (or a device like /dev/zero) is not one.
MAX_CONFIG_BYTES = 1 << 20
# Integers of a config count steps, iterations or processes; past this they are a mistake (and a
# 5000-digit integer cannot even be printed: Python limits int-to-str conversion to 4300 digits).
MAX_INT = 10**9
# Every number of the config is a physical scale, a weight or a tolerance: outside this range it
# overflows (or underflows to 0) once squared in a variance or a cost.
MAX_MAGNITUDE = 1e12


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


SCHEMA: dict[str, Any] = {
    "seed": Field("int", lambda n: 0 <= n < 2**32, "an integer from 0 to 2**32 - 1"),
    "horizon": {
        "tau": between(1e-4, 1.0, "a time step in seconds"),
        "N": Field("int", lambda n: 2 <= n <= 100_000, "an integer from 2 to 100000"),
        "refine_levels": Field("int", lambda n: 0 <= n <= 6, "an integer from 0 to 6 (halvings of tau)"),
        "refine_lead_tol_s": between(1e-6, 1.0, "a time in seconds"),
        "refine_cost_tol": between(1e-9, 1.0, "a relative cost change"),
        "refine_carry_within": between(0.0, 1.0, "a relative cost window"),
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
        "observation_noise": Field("str", choices=OBSERVATION_NOISES),
    },
    "cost": {
        "action_weight": POS_WEIGHT,
        "eye_action_weight": POS_WEIGHT,
        "obstacle_weight": WEIGHT,
        "obstacle_variance": POSVAR,
        "obstacle_substeps": Field("int", lambda n: 1 <= n <= 16, "an integer from 1 to 16"),
        "gate_weight": WEIGHT,
        "target_weight": WEIGHT,
        "gate_margin": Field("float", lambda v: 0.0 <= v < 1.0, "a distance >= 0 and below 1 (scene widths)"),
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
    },
    "simulate": {
        "trials": Field("int", lambda n: 1 <= n <= 1_000_000, "an integer from 1 to 1000000 (trials per planner)"),
        "policy": Field("str", choices=POLICIES),
        "replan_every": Field("int", lambda n: 1 <= n <= 100_000, "an integer from 1 to 100000 (steps between re-solves)"),
        "workers": Field("int", lambda n: 0 <= n <= 1024, "an integer from 0 to 1024 (0: all cores)"),
        "executor": Field("str", choices=EXECUTORS),
    },
    "world": {
        "model": Field("str", choices=WORLD_MODELS),
        "prior_scale": between(1e-6, 1e6, "a factor on the prior's variances"),
        "scene": Field("fixed_scene"),
        "drift": Field("bool"),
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
    "fit": {
        "grid": Field("int", lambda n: 3 <= n <= 101, "an integer from 3 to 101"),
        "trials": Field("int", lambda n: 0 <= n <= 100_000, "an integer from 0 to 100000"),
        "statistics": Field("list_str", lambda xs: len(xs) > 0 and set(xs) <= set(FIT_STATISTICS),
                            "a non-empty list of " + ", ".join(FIT_STATISTICS)),
        "max_evaluations": Field("int", lambda n: 1 <= n <= 100_000, "an integer from 1 to 100000"),
        "step": between(1e-6, 0.5, "a fraction of a parameter's range"),
        "gaze_noise_deg": between(0.0, 10.0, "a gaze noise in degrees"),
        "hand_noise": between(0.0, 1.0, "a hand noise in scene widths"),
        "search": Field("bool"),
        "compile": Field("bool"),
        "workers": Field("int", lambda n: 0 <= n <= 4096, "an integer from 0 to 4096"),
        "executor": Field("str", choices=EXECUTORS),
    },
    "codegen": {
        "enabled": Field("bool"),
        "compile_full": Field("bool"),
    },
    "output": {
        "dir": Field("null_str"),
        "figures": Field("bool"),
        "formats": Field("list_str", lambda xs: len(xs) > 0 and set(xs) <= {"png", "pdf"}, "a non-empty list of png, pdf"),
        "animate": Field("bool"),
        "animation_format": Field("str", choices=("gif", "mp4")),
    },
}
