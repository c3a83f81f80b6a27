"""fit.png: each parameter's profile (Q - Q_min, the 3.84 line, the estimate and its profile interval);
for two or more parameters, a pair plot of the grid's objective with the estimate's 95% ellipse."""
from __future__ import annotations

import numpy as np

from eyehand_casadi.analysis.plots import new_figure, save_figure

from .estimate import CHI2_1_95


def _profile_axis(ax, key, xs, q, p, q_min):
    ax.plot(xs, q - q_min, "o-", color="k", ms=3)
    ax.axhline(CHI2_1_95, color="grey", ls=":", lw=1)
    ax.set_xlabel(key)
    ax.set_ylabel("Q - Q_min")
    if p["determined"]:
        ax.axvline(p["estimate"], color="C3")
        ax.axvspan(*p["interval_95"], color="C3", alpha=0.15, label="95% (profile)")
        ax.set_title(f"{key} = {p['estimate']:.4g} +- {p['standard_error']:.2g}", fontsize=9)
        ax.legend(fontsize=7)
    else:
        ax.set_title(p["message"][:70], fontsize=7)


def plot_fit(report: dict, profiles: dict, grid: list[dict], keys: list[str], path):
    n = len(keys)
    cols = n + (1 if n >= 2 else 0)
    fig = new_figure(figsize=(4 * cols, 3.6))
    axes = [fig.add_subplot(1, cols, i + 1) for i in range(cols)]
    for j, k in enumerate(keys):
        _profile_axis(axes[j], k, *profiles[k], report["parameters"][k], report["objective"])
    if n >= 2:
        ax = axes[n]
        pts = np.array([r["theta"] for r in grid])
        q = np.array([r["objective"] for r in grid])
        sc = ax.scatter(pts[:, 0], pts[:, 1], c=np.log10(1 + q - q.min()), cmap="viridis", s=25)
        fig.colorbar(sc, ax=ax, label="log10(1 + Q - Q_min)")
        p0, p1 = (report["parameters"][k] for k in keys[:2])
        ax.plot(p0["objective_minimum_at"], p1["objective_minimum_at"], "r*", ms=12)
        ax.set_xlabel(keys[0])
        ax.set_ylabel(keys[1])
    title = "eyehand-fit" + (" (synthetic data)" if report.get("synthetic") else "")
    fig.suptitle(title, fontsize=10)
    return save_figure(fig, path, ("png",))
