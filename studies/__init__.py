"""The paper's studies, apart from the library: the sweeps' reports (the scenes of section 5, the
regimes of section 4, the dense check of the search, correlated uncertainty, the time step) and
the `dense` job, registered into the sweep engine's registry (eyehand_casadi/sweep/registry.py)
under the entry point `eyehand_casadi.studies` (pyproject.toml): `eyehand-sweep SPEC` runs their
jobs and `eyehand-sweep report DIR [--docs]` writes their reports (sweep/reporting.py).

A sweep's spec names its report (`report: scenes`): scenes (sweeps/scenes.yaml), regimes
(sweeps/regimes.yaml), dense (sweeps/dense.yaml, markdown and CSV only), correlated
(sweeps/correlated.yaml: a plane figure per case and correlated.json) or tau (sweeps/tau.yaml,
markdown and CSV only).
"""
from __future__ import annotations

from eyehand_casadi.sweep.registry import Study

from .correlated import correlated_report
from .dense import check_dense_options, dense_job, dense_report
from .regimes import regimes_report
from .scenes import scenes_report
from .tau import tau_report

# the results page (beside the README) whose table each report's markdown replaces, between
# <!-- NAME-table:begin/end -->
DOCS_TABLES = {"scenes": "docs/results/scenes.md", "regimes": "docs/results/regimes.md",
               "dense": "docs/results/optimality.md", "correlated": "docs/results/correlated.md",
               "tau": "docs/results/time-step.md"}
REPORTS = {"scenes": scenes_report, "regimes": regimes_report, "dense": dense_report,
           "correlated": correlated_report, "tau": tau_report}
STUDY = Study("studies", jobs={"dense": dense_job}, job_options={"dense": ("starts",)},
              option_checks={"dense": check_dense_options}, reports=REPORTS,
              tables=DOCS_TABLES)
