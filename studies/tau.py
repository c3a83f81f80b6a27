"""The time-step report (sweeps/tau.yaml): the plan at several time steps over one horizon and
the convergence criteria (tau_criteria)."""
from __future__ import annotations

import math
from pathlib import Path

from eyehand_casadi.config import ConfigError
from eyehand_casadi.sweep.reporting import SHORT, Report, markdown_table, sweep_runs


TAU_RATIO, TAU_LEAD_TOL = 1.8, 0.03  # the convergence criteria: cost differences shrink >= 1.8x per halving; leads in 0.03 s


TAU_COLUMNS = [("tau", "tau [s]", 0), ("N", "N", 0), ("cost_text", "cost", 0), ("order_text", "order", 0),
               ("leads", "lead left / right [s]", 0),
               ("saccade_text", "saccades: duration [ms] / peak speed [scene widths/s]", 0)]


def tau_row(cfg: dict, summary: dict) -> dict:
    """One time step's plan: cost, fixation order, gaze leads and its saccades (duration, peak speed)."""
    lead = summary["gaze_lead_s"]
    return {"tau": cfg["horizon"]["tau"], "N": cfg["horizon"]["N"], "cost": summary["cost"], "status": summary["status"],
            "order": list(summary["fixation_order"] or []),
            "lead_s": {g: (lead.get(g) or {}).get("lead_s") for g in ("left", "right")},
            "saccades": [{"start_s": s["start_s"], "duration_s": s["end_s"] - s["start_s"],
                          "peak_speed": s["peak_speed"], "amplitude": s["amplitude"]} for s in summary["saccade_list"]]}


def tau_criteria(rows: list[dict]) -> dict:
    """The convergence criteria over rows from the coarsest tau to the finest: the successive cost
    differences shrink by >= TAU_RATIO per step of tau, the same fixation order at every tau, and
    the leads at the two finest taus within TAU_LEAD_TOL (a missing lead: an infinite gap)."""
    diffs = [abs(a["cost"] - b["cost"]) for a, b in zip(rows, rows[1:])]
    ratios = [d0 / d1 if d1 > 0 else math.inf for d0, d1 in zip(diffs, diffs[1:])]
    same_order = all(r["order"] == rows[0]["order"] for r in rows)
    a, b = rows[-2]["lead_s"], rows[-1]["lead_s"]
    lead_gap = max(abs(a[g] - b[g]) if a[g] is not None and b[g] is not None else math.inf for g in a)
    out = {"cost_differences": diffs, "ratios": ratios, "ratios_ok": all(r >= TAU_RATIO for r in ratios),
           "same_order": same_order, "finest_lead_gap_s": lead_gap, "leads_ok": lead_gap <= TAU_LEAD_TOL}
    out["ok"] = out["ratios_ok"] and out["same_order"] and out["leads_ok"]
    return out


def tau_rows(out: Path) -> list[dict]:
    """The rows of a time-step sweep, coarsest tau first; its cells must span one horizon."""
    rows = sorted((tau_row(cfg, summary) for _, cfg, summary, _ in sweep_runs(out)), key=lambda r: -r["tau"])
    if len({r["tau"] for r in rows}) < 2:
        raise ConfigError("axes.horizon.tau: the tau report needs at least two different time steps")
    horizons = {round(r["tau"] * r["N"], 9) for r in rows}
    if len(horizons) > 1:
        raise ConfigError("axes.horizon.N: the tau report needs one horizon N * tau at every tau, got "
                          + ", ".join(f"{h:g} s" for h in sorted(horizons)))
    return rows


def _met(ok: bool) -> str:
    return "met" if ok else "**not met**"


def tau_markdown(rows: list[dict], crit: dict) -> str:
    """The README's tau table and the criteria, one line each, with their numbers."""
    table = []
    for r in rows:
        table.append({"tau": f"{r['tau']:g}", "N": r["N"], "cost_text": f"{r['cost']:.6f}",
                      "order_text": " > ".join(SHORT.get(x, x) for x in r["order"]) or "-",
                      "leads": " / ".join("-" if r["lead_s"][g] is None else f"{r['lead_s'][g]:.2f}" for g in ("left", "right")),
                      "saccade_text": ", ".join(f"{1000 * s['duration_s']:.0f} / {s['peak_speed']:.1f}" for s in r["saccades"]) or "-"})
    ratios = ", ".join(f"{x:.2f}x" for x in crit["ratios"]) or "none (fewer than three taus)"
    order = " > ".join(SHORT.get(x, x) for x in rows[0]["order"])
    lines = [
        f"Criteria: the successive cost differences ({', '.join(f'{d:.1e}' for d in crit['cost_differences'])}) "
        f"shrink by {ratios} per halving (>= {TAU_RATIO}x each: {_met(crit['ratios_ok'])}); "
        f"the fixation order is the same at every tau ({order if crit['same_order'] else 'it differs'}: "
        f"{_met(crit['same_order'])}); the leads at {rows[-2]['tau']:g} and {rows[-1]['tau']:g} s differ by "
        f"{crit['finest_lead_gap_s']:.3f} s (<= {TAU_LEAD_TOL}: {_met(crit['leads_ok'])}).",
        f"Converged: {'yes' if crit['ok'] else '**no**'} (horizon {rows[0]['tau'] * rows[0]['N']:g} s).",
    ]
    return markdown_table(table, TAU_COLUMNS) + "\n" + "\n\n".join(lines) + "\n"


def tau_report(out: Path) -> Report:
    """The time-step sweep's table and convergence criteria (markdown and CSV, no gallery)."""
    rows = tau_rows(out)
    crit = tau_criteria(rows)
    csv_rows = [{"tau": r["tau"], "N": r["N"], "cost": r["cost"], "status": r["status"], "order": ">".join(r["order"]),
                 "lead_left_s": r["lead_s"]["left"], "lead_right_s": r["lead_s"]["right"],
                 "saccade_durations_s": " ".join(f"{s['duration_s']:.4f}" for s in r["saccades"]),
                 "saccade_peak_speeds": " ".join(f"{s['peak_speed']:.4f}" for s in r["saccades"])} for r in rows]
    return Report(tau_markdown(rows, crit), csv_rows)
