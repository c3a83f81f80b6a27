"""The sweep's registry: the jobs a cell can run and the reports `eyehand-sweep report` can write.

The engine (spec, runner, reporting) knows jobs and reports only through `registry()`: the
library's own jobs (`CORE`, sweep/jobs.py: solve, compare, simulate) and those of every study
installed under the entry-point group `eyehand_casadi.studies` (pyproject.toml; the paper's
studies, the top-level `studies` package, register STUDY there).  A study is a `Study`: its jobs
(name -> (config, options, write_dir) -> the row's fields), their options, its reports (name ->
(sweep directory) -> a reporting.Report), and which reports' tables replace a docs table.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Callable

from .jobs import JOB_OPTIONS, JOBS, OPTION_CHECKS

GROUP = "eyehand_casadi.studies"


@dataclass(frozen=True)
class Study:
    """What a study registers (every mapping read-only once registered)."""

    name: str
    jobs: dict[str, Callable] = field(default_factory=dict)
    job_options: dict[str, tuple[str, ...]] = field(default_factory=dict)
    option_checks: dict[str, Callable] = field(default_factory=dict)  # job -> (options) -> None or ConfigError
    reports: dict[str, Callable] = field(default_factory=dict)
    # report -> the docs page (relative to the repository) whose table its markdown replaces (report --docs)
    tables: dict[str, str] = field(default_factory=dict)


def _merge(studies: list[Study]) -> Study:
    """One Study of all: a job or report name registered twice is an error (naming both)."""
    jobs, options, checks, reports, tables, owner = {}, {}, {}, {}, {}, {}
    for st in studies:
        for kind, names in (("job", st.jobs), ("report", st.reports)):
            for n in names:
                if (kind, n) in owner:
                    raise RuntimeError(f"sweep registry: {kind} {n!r} is registered by {owner[kind, n]} and {st.name}")
                owner[kind, n] = st.name
        jobs.update(st.jobs)
        options.update({n: tuple(st.job_options.get(n, ())) for n in st.jobs})
        checks.update({n: st.option_checks[n] for n in st.jobs if n in st.option_checks})
        reports.update(st.reports)
        tables.update(st.tables)
    return Study("registry", jobs, options, checks, reports, tables)


def installed_studies() -> list[Study]:
    """The studies registered under GROUP, in the order of their entry points' names."""
    return [ep.load() for ep in sorted(entry_points(group=GROUP), key=lambda ep: ep.name)]


CORE = Study("eyehand_casadi", jobs=JOBS, job_options=JOB_OPTIONS, option_checks=OPTION_CHECKS)


def registry() -> Study:
    """The library's jobs and every installed study's jobs and reports."""
    return _merge([CORE] + installed_studies())
