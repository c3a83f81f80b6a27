"""The library's jobs of a sweep's cell: functions (config, options, write_dir) -> the row's result
fields, registered as registry.CORE; the options (names and values: OPTION_CHECKS) are checked
when the spec is read (sweep/spec.py), so that a mistake is one line before anything runs, not an
error in every cell.

Each job writes its run's files into `write_dir` (the usual summary.json, solution.npz,
config.yaml, ...) through the same pipeline step as its command, and returns the fields of the
cell's row (status, cost and the behaviour metrics); an exception is the cell's error.  A new job
is one entry of JOBS (or of a study's Study):

- `solve`: pipeline.run_solve (eyehand-solve);
- `compare`: pipeline.run_compare (eyehand-compare); options `solvers` (default [ipopt]), `cold`;
- `simulate`: pipeline.run_simulate (eyehand-simulate; its `simulate` and `world` sections are
  config keys, so they are axes like any other).
"""
from __future__ import annotations

from pathlib import Path

from ..errors import ConfigError


def _silent(msg: str):
    pass


def solve_fields(summary: dict) -> dict:
    """The row fields of a solve's summary.json: status, cost and the behaviour metrics."""
    lead = summary.get("gaze_lead_s") or {}
    speed = summary.get("hand_speed_between_obstacles") or {}
    gates = summary.get("gates_passed") or {}
    terminal = summary.get("terminal_error") or {}
    from ..solvers.result import CONVERGED_STATUSES

    row = {"status": summary.get("status"), "ok": summary.get("status") in CONVERGED_STATUSES, "cost": summary.get("cost"), "iterations": summary.get("iterations"),
           "fixation_order": ">".join(summary.get("fixation_order") or []),
           "saccades": summary.get("saccades"), "pursuit_fraction": summary.get("pursuit_fraction"),
           "gates_passed": all(gates.values()) if gates else None,
           "terminal_error": max(terminal.values()) if terminal else None,
           "min_obstacle_distance": (summary.get("min_obstacle_distance") or {}).get("value")}
    for g in ("left", "right"):
        row[f"lead_{g}_s"] = (lead.get(g) or {}).get("lead_s")
        row[f"speed_ratio_{g}"] = (speed.get(g) or {}).get("ratio")
    plain = [s["cost"] for s in summary.get("starts", []) if s.get("name") == "plain"]
    row["still_eye_cost"] = plain[0] if plain else None
    return row


def solve_job(cfg: dict, options: dict, write_dir: Path) -> dict:
    from ..pipeline import run_solve

    return solve_fields(run_solve(cfg, None, echo=_silent, write_dir=write_dir).summary)


def compare_job(cfg: dict, options: dict, write_dir: Path) -> dict:
    from ..pipeline import check_compare_config, run_compare

    check_compare_config(cfg)
    check_compare_options(options)
    report = run_compare(cfg, None, solvers=tuple(options.get("solvers", ("ipopt",))),
                         cold=options.get("cold", True), echo=_silent, write_dir=write_dir)
    return {"status": "agree" if report.get("agree") else "disagree", "ok": bool(report.get("agree")), "agree": bool(report.get("agree")),
            "cost": (report.get("ddp") or {}).get("cost"), "cost_rel_diff": report.get("cost_rel_diff"),
            "max_abs_du": report.get("max_abs_du"), "max_abs_dx": report.get("max_abs_dx")}


def simulate_job(cfg: dict, options: dict, write_dir: Path) -> dict:
    """pipeline.run_simulate (eyehand-simulate): both planners' trials in the same worlds; the row
    has each planner's failure rate and the paired difference with its McNemar p."""
    from ..pipeline import run_simulate

    out = run_simulate(cfg, None, echo=_silent, write_dir=write_dir)
    planners, paired = out.report["planners"], out.report["paired"]
    f = paired["failure"]
    return {"status": "converged" if out.converged else "not_converged", "ok": bool(out.converged),
            "failure_belief": planners["belief"]["failure"]["p"],
            "failure_certainty_equivalent": planners["certainty_equivalent"]["failure"]["p"],
            "failure_difference": f["difference"], "failure_difference_lo": f["difference_ci95"][0],
            "failure_difference_hi": f["difference_ci95"][1], "mcnemar_p": f["mcnemar"]["p_two_sided"],
            "cost_difference": paired["cost_difference"]["mean"]}


# The library's jobs in the registry (sweep/registry.py, CORE), with the options each takes (checked
# when the spec is read, before anything runs); the studies register theirs (e.g. `dense`) beside them.
JOBS = {"solve": solve_job, "compare": compare_job, "simulate": simulate_job}
JOB_OPTIONS = {"solve": (), "compare": ("solvers", "cold"), "simulate": ()}


def check_compare_options(options: dict):
    """The compare job's options: solvers a list of NLP solvers, cold true or false."""
    from ..pipeline.compare import check_compare_solvers

    if "solvers" in options:
        check_compare_solvers(options["solvers"], "options.solvers")
    if "cold" in options and not isinstance(options["cold"], bool):
        raise ConfigError(f"options.cold: expected true or false, got {options['cold']!r:.40}")


# job -> its options' values check (the names are checked against JOB_OPTIONS)
OPTION_CHECKS = {"compare": check_compare_options}
