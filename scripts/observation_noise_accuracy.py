"""Accuracy of E_b[sigmoid] (eq. 6 averaged over an element's belief N(mean, std^2 I_2), the term of
model.observation_noise: expected) for the closed form the model uses and for Gauss-Hermite rules,
against the exact integral (the distance to the gaze is Rice distributed; an adaptive trapezoid on
its density, scaled Bessel function, 40001 points over mean +- 10 std).

Prints, per rule, the largest relative error over |mean - gaze| in [0, 0.12] at each std, and the
same along a solved plan's nominal belief (every obstacle and the target at every step: the
distances and variances that occur), with the number of eq. 6 evaluations per element.

    .venv/bin/python scripts/observation_noise_accuracy.py [--plan examples/model_default] [--json out.json]
"""
from __future__ import annotations

import argparse
import json

import numpy as np
from scipy.special import erf, i0e

from eyehand_casadi.config import load_config
from eyehand_casadi.model import layout
from eyehand_casadi.model.observation import expected_fovea_sigmoid, quadrature_rule
from eyehand_casadi.pipeline.settings import model_parameters
from eyehand_casadi.runs import read_solution

STDS = (0.001, 0.002, 0.003, 0.004, 0.006, 0.008, 0.01, 0.015, 0.02, 0.03, 0.04)


def sigmoid(t):
    return 0.5 + t / (2 * np.sqrt(t * t + 1))


def exact(nu: float, std: float, eta: float, l_d: float) -> float:
    """E[sigmoid((d - eta) / l_d)], d ~ Rice(nu, std), by the trapezoid rule on the density
    r / std^2 exp(-(r - nu)^2 / (2 std^2)) i0e(r nu / std^2) (the scaled Bessel keeps it finite)."""
    r = np.linspace(0.0, nu + 10 * std, 40001)[1:]
    pdf = r / std ** 2 * np.exp(-(r - nu) ** 2 / (2 * std ** 2)) * i0e(r * nu / std ** 2)
    return float(np.trapezoid(pdf * sigmoid((r - eta) / l_d), r) / np.trapezoid(pdf, r))


def gauss_hermite(nu, std, eta, l_d, n):
    u1, u2, w = quadrature_rule(n)
    nu, std = np.asarray(nu)[..., None], np.asarray(std)[..., None]
    d = np.sqrt((nu + std * u1) ** 2 + (std * u2) ** 2)
    return sigmoid((d - eta) / l_d) @ w


def rules(eta, l_d):
    closed = lambda nu, std: expected_fovea_sigmoid(nu, std ** 2, eta, l_d, erf, np.sqrt, np.exp, np.log)  # noqa: E731
    out = {"closed form (4 erf)": (4, closed)}
    for n in (2, 4, 6, 8, 12):
        out[f"Gauss-Hermite {n}x{n}"] = (n * n // 2, lambda nu, std, n=n: gauss_hermite(nu, std, eta, l_d, n))
    return out


def plan_points(run_dir: str, p) -> tuple[np.ndarray, np.ndarray]:
    """(nu, std) of the target and the four obstacles at every step of a plan's nominal belief."""
    sol = read_solution(f"{run_dir}/solution.npz", "--plan")
    mean, var = sol["mean"], sol["variance"]
    gaze = mean[:, layout.GAZE:layout.GAZE + 2]
    nus, stds = [], []
    for e, (name, i) in enumerate(zip(layout.UNCERTAIN_ELEMENTS, layout.UNCERTAIN_STATE_INDEX)):
        if name.startswith("hand"):
            continue
        nus.append(np.sqrt(np.sum((mean[:, i:i + 2] - gaze) ** 2, axis=1) + p.distance_eps ** 2))
        stds.append(np.sqrt(0.5 * (var[:, 2 * e] + var[:, 2 * e + 1])))
    return np.concatenate(nus), np.concatenate(stds)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plan", default="examples/model_default")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    p = model_parameters(load_config(None))
    nus = np.linspace(0.0, 0.12, 241)
    ref = {std: np.array([exact(nu, std, p.eta, p.l_d) for nu in nus]) for std in STDS}
    pn, ps = plan_points(args.plan, p)
    pref = np.array([exact(a, b, p.eta, p.l_d) for a, b in zip(pn, ps)])
    print(f"largest relative error over |mean - gaze| in [0, 0.12]; eta {p.eta}, l_d {p.l_d}")
    print(f"{'rule':24s} {'evals':>5s} " + " ".join(f"{s:7.3f}" for s in STDS) + "  plan: max / rms")
    table = {}
    for name, (evals, fn) in rules(p.eta, p.l_d).items():
        errs = [float(np.max(np.abs(fn(nus, np.full_like(nus, s)) / ref[s] - 1))) for s in STDS]
        pe = fn(pn, ps) / pref - 1
        table[name] = {"evaluations": evals, "max_rel_error": dict(zip(map(str, STDS), errs)),
                       "plan_max": float(np.max(np.abs(pe))), "plan_rms": float(np.sqrt(np.mean(pe ** 2)))}
        print(f"{name:24s} {evals:5d} " + " ".join(f"{e:7.4f}" for e in errs)
              + f"  {table[name]['plan_max']:.4f} / {table[name]['plan_rms']:.4f}")
    print(f"plan {args.plan}: {pn.size} (element, step) points, std {ps.min():.4f}-{ps.max():.4f}, "
          f"|mean - gaze| {pn.min():.4f}-{pn.max():.4f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(table, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
