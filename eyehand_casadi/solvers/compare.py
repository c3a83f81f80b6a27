"""Compare two solutions of one OptimalControlProblem (typically DDP against the multiple-shooting NLP).

Generic: only SolverResult fields are used.  The verdict `agree` is judged against a tolerance
dict with the keys of DEFAULT_TOLERANCES:

    cost_rel    |J_a - J_b| / max(1, |J_a|)
    controls    max_k,i |u_a - u_b|            (absolute, in control units)
    states      max_k,i |x_a - x_b|            (absolute, in state units)
    kkt_primal  max |constraint| of the NLP at solution a          (dynamics and x_0 = x0)
    kkt_dual    max |grad_{x,u} Lagrangian| of the NLP at solution a with a's costates

so a DDP solution "agrees" when it is the NLP's solution to these tolerances *and* a KKT point of the
NLP with DDP's own V_x as multipliers (an independent check of DDP's backward pass).  Both results
must also report convergence.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from .nlp import kkt_residuals
from .result import SolverResult

DEFAULT_TOLERANCES: dict[str, float] = {
    "cost_rel": 1e-6,
    "controls": 1e-4,
    "states": 1e-4,
    "kkt_primal": 1e-6,
    "kkt_dual": 1e-4,
}


def _num(v) -> float | None:
    return None if v is None else float(v)


def _summary(res: SolverResult) -> dict[str, Any]:
    return {
        "solver": str(res.solver),
        "cost": float(res.cost),
        "status": str(res.status),
        "converged": bool(res.converged),
        "iterations": int(res.iterations),
        "wall_time_s": float(res.wall_time_s),
    }


def _note(a: SolverResult, b: SolverResult, cost_rel: float, tol: dict, kkt: dict | None, reasons: list) -> str:
    """The verdict as a plain sentence (different local minima said with both costs)."""
    Ja, Jb = float(a.cost), float(b.cost)
    if not (cost_rel <= tol["cost_rel"]):
        both = a.converged and b.converged
        kkt_ok = kkt is None or (kkt["primal"] <= tol["kkt_primal"] and kkt["dual"] <= tol["kkt_dual"])
        lower = a.solver if Ja < Jb else b.solver
        costs = (f"{a.solver} cost {Ja:.12g}, {b.solver} cost {Jb:.12g} "
                 f"(relative difference {cost_rel:.3e}); {lower} found the lower cost")
        if both and kkt_ok:
            return f"The two solvers reached different local minima: {costs}."
        if not kkt_ok:
            return (f"The solutions differ: {costs}. The {a.solver} solution is not a KKT point of "
                    f"the NLP (primal {kkt['primal']:.2e}, dual {kkt['dual']:.2e} with its costates), "
                    "so it is not a local minimum of this problem as reported.")
        return f"The solvers reached different points, not both converged: {costs}."
    if reasons:
        return (f"Costs agree ({a.solver} {Ja:.12g}, {b.solver} {Jb:.12g}) but: " + "; ".join(reasons) + ".")
    return f"Both solvers reach the same solution (cost {Ja:.12g} vs {Jb:.12g})."


def _tolerances(tolerances: dict[str, float] | None) -> dict[str, float]:
    """DEFAULT_TOLERANCES with the given ones (known keys only) as floats."""
    tol = dict(DEFAULT_TOLERANCES)
    if tolerances:
        unknown = set(tolerances) - set(DEFAULT_TOLERANCES)
        if unknown:
            raise ValueError(f"unknown tolerance keys {sorted(unknown)}; known: {sorted(DEFAULT_TOLERANCES)}")
        tol.update({k: float(v) for k, v in tolerances.items()})
    return tol


def _trajectories(problem, a: SolverResult, b: SolverResult) -> tuple[np.ndarray, ...]:
    """Xa, Ua, Xb, Ub as float arrays, each of the problem's shape."""
    N, nx, nu = problem.N, problem.nx, problem.nu
    Xa, Ua = np.asarray(a.X, float), np.asarray(a.U, float)
    Xb, Ub = np.asarray(b.X, float), np.asarray(b.U, float)
    for name, arr, shape in (("ddp X", Xa, (N + 1, nx)), ("ddp U", Ua, (N, nu)),
                             ("nlp X", Xb, (N + 1, nx)), ("nlp U", Ub, (N, nu))):
        if arr.shape != shape:
            raise ValueError(f"{name} has shape {arr.shape}, the problem needs {shape}")
    return Xa, Ua, Xb, Ub


def _kkt_at(problem, Xa, Ua, a: SolverResult, tol: dict, reasons: list, warnings: list) -> dict | None:
    """The NLP's KKT residuals at the DDP solution with its costates (None without costates),
    a reason for each above its tolerance."""
    if a.costates is None:
        warnings.append("ddp result has no costates: NLP KKT residuals at its solution not checked")
        return None
    kkt = kkt_residuals(problem, Xa, Ua, a.costates)
    if not (kkt["primal"] <= tol["kkt_primal"]):
        reasons.append(f"kkt_primal at ddp solution: {kkt['primal']:.3e} > {tol['kkt_primal']:.1e} "
                       f"(worst at stage {kkt['worst_primal_stage']})")
    if not (kkt["dual"] <= tol["kkt_dual"]):
        reasons.append(f"kkt_dual at ddp solution with its costates: {kkt['dual']:.3e} > "
                       f"{tol['kkt_dual']:.1e} (worst at stage {kkt['worst_dual_stage']})")
    return kkt


def _certificate(a: SolverResult, warnings: list) -> float | None:
    """DDP's certificate (the smallest eigenvalue of Quu), with a warning when it is not > 0."""
    cert = _num(a.info.get("certificate_min_eig_quu") if isinstance(a.info, dict) else None)
    if cert is not None and not cert > 0:
        warnings.append(f"ddp certificate: min eigenvalue of Q_uu is {cert:.3e} <= 0, "
                        "the ddp solution is not certified a strict local minimum")
    return cert


def compare_solutions(problem, ddp_result: SolverResult, nlp_result: SolverResult,
                      tolerances: dict[str, float] | None = None) -> dict[str, Any]:
    """A JSON-friendly report comparing two solutions (a = ddp_result, b = nlp_result).

    Keys: ddp, nlp (solver, cost, status, converged, iterations, wall_time_s); cost_rel_diff,
    max_abs_du, max_abs_dx, worst_control_stage, worst_state_stage; kkt_at_ddp (kkt_residuals of
    the NLP at a with a's costates, None if a has none); ddp_certificate_min_eig_quu (from
    a.info["certificate_min_eig_quu"], None if absent); tolerances; agree; reasons (why not);
    warnings; note (plain sentence, e.g. different local minima with both costs).
    """
    tol = _tolerances(tolerances)
    a, b = ddp_result, nlp_result
    N, nx, nu = problem.N, problem.nx, problem.nu
    Xa, Ua, Xb, Ub = _trajectories(problem, a, b)

    Ja, Jb = float(a.cost), float(b.cost)
    cost_rel = abs(Ja - Jb) / max(1.0, abs(Ja))
    du = np.abs(Ua - Ub)
    dx = np.abs(Xa - Xb)
    max_du = float(du.max()) if du.size else 0.0
    max_dx = float(dx.max()) if dx.size else 0.0

    reasons: list[str] = []
    warnings: list[str] = []
    for res, role in ((a, "ddp"), (b, "nlp")):
        if not res.converged:
            reasons.append(f"{role} result ({res.solver}) did not converge: status {res.status!r}")
    if not (cost_rel <= tol["cost_rel"]):
        reasons.append(f"cost: relative difference {cost_rel:.3e} > {tol['cost_rel']:.1e}")
    if not (max_du <= tol["controls"]):
        k = int(np.unravel_index(np.argmax(du), du.shape)[0])
        reasons.append(f"controls: max |u_a - u_b| = {max_du:.3e} > {tol['controls']:.1e} (worst at stage {k})")
    if not (max_dx <= tol["states"]):
        k = int(np.unravel_index(np.argmax(dx), dx.shape)[0])
        reasons.append(f"states: max |x_a - x_b| = {max_dx:.3e} > {tol['states']:.1e} (worst at stage {k})")

    kkt = _kkt_at(problem, Xa, Ua, a, tol, reasons, warnings)
    cert = _certificate(a, warnings)

    note = _note(a, b, cost_rel, tol, kkt, reasons)
    return {
        "problem": str(getattr(problem, "name", "")),
        "N": int(N), "nx": int(nx), "nu": int(nu),
        "ddp": _summary(a),
        "nlp": _summary(b),
        "cost_rel_diff": float(cost_rel),
        "max_abs_du": max_du,
        "max_abs_dx": max_dx,
        "worst_control_stage": int(np.unravel_index(np.argmax(du), du.shape)[0]) if du.size else 0,
        "worst_state_stage": int(np.unravel_index(np.argmax(dx), dx.shape)[0]) if dx.size else 0,
        "kkt_at_ddp": kkt,
        "ddp_certificate_min_eig_quu": cert,
        "tolerances": tol,
        "agree": not reasons,
        "reasons": reasons,
        "warnings": warnings,
        "note": note,
    }


def _fmt(v, spec=".6e") -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return format(v, spec)


def format_comparison(report: dict[str, Any]) -> str:
    """Plain-text table of a compare_solutions report; the last line is `agree: true|false`."""
    a, b = report["ddp"], report["nlp"]
    tol = report["tolerances"]
    w0, w1 = 34, 22
    lines = [f"comparison of {a['solver']} and {b['solver']} on {report.get('problem', '')} "
             f"(N={report['N']}, nx={report['nx']}, nu={report['nu']})"]
    lines.append(f"{'':{w0}}{a['solver']:>{w1}}{b['solver']:>{w1}}")
    lines.append(f"{'cost':{w0}}{_fmt(a['cost'], '.12g'):>{w1}}{_fmt(b['cost'], '.12g'):>{w1}}")
    lines.append(f"{'status':{w0}}{a['status']:>{w1}}{b['status']:>{w1}}")
    lines.append(f"{'iterations':{w0}}{a['iterations']:>{w1}d}{b['iterations']:>{w1}d}")
    lines.append(f"{'wall time [s]':{w0}}{_fmt(a['wall_time_s'], '.4f'):>{w1}}"
                 f"{_fmt(b['wall_time_s'], '.4f'):>{w1}}")
    lines.append("")
    lines.append(f"{'':{w0}}{'value':>{w1}}{'tolerance':>{w1}}")

    def row(label, value, tkey):
        t = tol.get(tkey) if tkey else None
        ok = "" if t is None or value is None else ("  ok" if value <= t else "  FAIL")
        lines.append(f"{label:{w0}}{_fmt(value, '.3e'):>{w1}}{_fmt(t, '.1e'):>{w1}}{ok}")

    row("relative cost difference", report["cost_rel_diff"], "cost_rel")
    row(f"max |u_a - u_b| (stage {report['worst_control_stage']})", report["max_abs_du"], "controls")
    row(f"max |x_a - x_b| (stage {report['worst_state_stage']})", report["max_abs_dx"], "states")
    kkt = report.get("kkt_at_ddp")
    if kkt is not None:
        row(f"KKT primal at {a['solver']} (stage {kkt['worst_primal_stage']})", kkt["primal"], "kkt_primal")
        row(f"KKT dual at {a['solver']} (stage {kkt['worst_dual_stage']})", kkt["dual"], "kkt_dual")
    else:
        lines.append(f"{'KKT at ' + a['solver']:{w0}}{'not checked':>{w1}}")
    cert = report.get("ddp_certificate_min_eig_quu")
    lines.append(f"{'certificate min eig Q_uu':{w0}}{_fmt(cert, '.3e'):>{w1}}")
    lines.append("")
    lines.append(f"note: {report['note']}")
    for wmsg in report.get("warnings", []):
        lines.append(f"warning: {wmsg}")
    for r in report.get("reasons", []):
        lines.append(f"reason: {r}")
    lines.append(f"agree: {'true' if report['agree'] else 'false'}")
    return "\n".join(lines)
