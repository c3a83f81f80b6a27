"""Sweeps: many runs of the pipeline (a grid or zip of config overrides, config files, seeds) on
dask.distributed, with one run directory per cell and a tidy table (README, "Sweeps")."""
from .registry import Study, registry
from .runner import SweepResult, local_cluster, run_cell, run_sweep
from .spec import Cell, expand, parse_spec, read_spec

__all__ = ["Cell", "Study", "SweepResult", "expand", "local_cluster", "parse_spec", "read_spec", "run_cell",
           "registry", "run_sweep"]
