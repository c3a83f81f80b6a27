"""Eye-hand coordination as belief-space optimal control (Erez et al., AAAI 2011).

The Python API (see eyehand_casadi.api and the README):

    import eyehand_casadi as eh
    run = eh.solve("configs/default.yaml", overrides={"horizon.N": 40})
    run = eh.load("runs/default")
    sim = eh.simulate("configs/default.yaml", overrides={"simulate.trials": 200}, from_dir="runs/default")
"""
from __future__ import annotations


def solve(*args, **kwargs):
    """eyehand_casadi.api.solve (imported on first use, so `import eyehand_casadi` stays light)."""
    from .api import solve as _solve

    return _solve(*args, **kwargs)


def compare(*args, **kwargs):
    """eyehand_casadi.api.compare."""
    from .api import compare as _compare

    return _compare(*args, **kwargs)


def simulate(*args, **kwargs):
    """eyehand_casadi.api.simulate (eyehand-simulate: the closed loop)."""
    from .api import simulate as _simulate

    return _simulate(*args, **kwargs)


def load(run_dir):
    """eyehand_casadi.api.load."""
    from .api import load as _load

    return _load(run_dir)


__all__ = ["compare", "load", "simulate", "solve"]
