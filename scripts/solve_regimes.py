#!/usr/bin/env python3
"""Solve the parameter regimes of section 4 of the paper and set what the paper says beside what
our metrics show.

    python scripts/solve_regimes.py [--regimes DIR] [--out DIR] [--set KEY=VALUE ...] [--docs]

Each configs/regimes/*.yaml is the default config with the parameter(s) of one regime changed
(the file says which and quotes the paper).  Solved one after the other with eyehand-solve's
pipeline, together with their references: the default config, and scene 03 (gates off the hands'
straight paths) for the two obstacle-weight regimes, which use that scene.  Written to --out
(default runs/regimes): one run directory per regime, `regimes.png` (a gallery of the xy plane),
`regimes.md` and `regimes.csv`.  With --docs the gallery and tables also go to docs/figures/ and the
markdown table into README.md between `<!-- regimes-table:begin -->` and `<!-- regimes-table:end -->`.

The column `reproduced` applies a fixed rule per regime to the metrics (see RULES); it says `no`
plainly where our model does not do what the paper describes.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from solve_scenes import (ROOT, ConfigError, draw_gallery, fmt, gate_fixation_distances,  # noqa: E402
                          gate_half_widths, lead_text, markdown_table, solve_config, update_readme,
                          write_csv, write_text, SHORT)
from eyehand_casadi.model import layout  # noqa: E402

# name -> (reference row, what the paper says, our rule for "reproduced")
REGIMES = {
    "sigma_h_zero": ("default", "sigma_h = 0: the eye only looks at the obstacles",
                     "no pursuit (< 0.02), every gate fixation between its obstacles"),
    "sigma_c_zero": ("default", "sigma_c = 0: gaze shifts pre-emptively, before the hand reaches the obstacles",
                     "gaze leaves both gates >= 0.1 s before their hands pass"),
    "sigma_c_large": ("default", "sigma_c > 0: gaze stays on the obstacles until the hand has passed",
                      "gaze leaves both gates < 0.1 s before their hands pass"),
    "sigma_h_pursuit": ("default", "sigma_h > 0: smooth pursuit of each hand near the obstacles",
                        "pursuit fraction >= 0.05"),
    "sigma_h_pursuit_latency": ("default", "sigma_h > 0 (and vision during slow eye movement): smooth pursuit",
                                "pursuit fraction >= 0.05"),
    "small_sigma_p": ("sigma_h_pursuit_latency", "small sigma_p: no smooth pursuit",
                      "pursuit fraction < 0.02 and below half its reference's"),
    "small_sigma_o": ("default", "small sigma_o: saccades inhibited",
                      "no gate fixated, at most one saccade (default: 3)"),
    "large_obstacle_weight": ("scene_03", "large obstacle weight: hands speed up between the obstacles",
                              "both hands faster at their gates than in the reference, by >= 1.3x their mean speed on average"),
    "small_obstacle_weight": ("scene_03", "small obstacle weight: shorter path, close to the obstacle",
                              "hand paths >= 0.5% shorter and a smaller obstacle distance than its reference"),
    "small_target_weight": ("default", "too small target weight: hands miss the target",
                            "terminal error >= 0.05"),
}
REFERENCES = {"default": None, "scene_03": ROOT / "configs" / "scenes" / "03_right_first_low_right.yaml"}


def path_length(arrays: dict) -> float:
    """Mean path length of the two hands."""
    mean = np.asarray(arrays["mean"])
    return float(np.mean([np.linalg.norm(np.diff(mean[:, i:i + 2], axis=0), axis=1).sum()
                          for i in (layout.HAND1, layout.HAND2)]))


def regime_row(name: str, cfg: dict, summary: dict, arrays: dict) -> dict:
    lead = summary["gaze_lead_s"]
    speed = summary["hand_speed_between_obstacles"]
    half = gate_half_widths(cfg)
    dist = gate_fixation_distances(summary)
    gate_fix = [f for f in summary["fixations"] if f["label"].endswith("_gate")]
    return {
        "regime": name,
        "fixation_order": ">".join(SHORT.get(x, x) for x in summary["fixation_order"]) or "-",
        "saccades": summary["saccades"],
        "pursuit_fraction": summary["pursuit_fraction"],
        "lead_right_s": lead["right"]["lead_s"],
        "lead_left_s": lead["left"]["lead_s"],
        "fixations_between": bool(gate_fix) and all(dist[g] is None or dist[g] <= half[g] for g in half),
        "min_obstacle_distance": summary["min_obstacle_distance"]["value"],
        "hand_path_length": path_length(arrays),
        "speed_ratio_right": speed["right"]["ratio"],
        "speed_ratio_left": speed["left"]["ratio"],
        "gates_passed": all(summary["gates_passed"].values()),
        "terminal_error": max(summary["terminal_error"].values()),
        "tunnelling": summary["max_hand_step"]["tunnelling"],
        "cost": summary["cost"],
        "status": summary["status"],
    }


def _leads(r):
    return [v for v in (r["lead_right_s"], r["lead_left_s"])]


RULES = {
    "sigma_h_zero": lambda r, ref: r["pursuit_fraction"] < 0.02 and r["fixations_between"],
    "sigma_c_zero": lambda r, ref: all(v is not None and v >= 0.1 for v in _leads(r)),
    "sigma_c_large": lambda r, ref: all(v is not None and v < 0.1 for v in _leads(r)),
    "sigma_h_pursuit": lambda r, ref: r["pursuit_fraction"] >= 0.05,
    "sigma_h_pursuit_latency": lambda r, ref: r["pursuit_fraction"] >= 0.05,
    "small_sigma_p": lambda r, ref: r["pursuit_fraction"] < 0.02 and r["pursuit_fraction"] < 0.5 * ref["pursuit_fraction"],
    "small_sigma_o": lambda r, ref: ("L" not in r["fixation_order"] and "R" not in r["fixation_order"]
                                     and r["saccades"] <= 1 < ref["saccades"]),
    "large_obstacle_weight": lambda r, ref: (None not in (r["speed_ratio_right"], r["speed_ratio_left"])
                                             and 0.5 * (r["speed_ratio_right"] + r["speed_ratio_left"]) >= 1.3
                                             and r["speed_ratio_right"] > ref["speed_ratio_right"]
                                             and r["speed_ratio_left"] > ref["speed_ratio_left"]),
    "small_obstacle_weight": lambda r, ref: (r["hand_path_length"] < 0.995 * ref["hand_path_length"]
                                             and r["min_obstacle_distance"] < ref["min_obstacle_distance"]),
    "small_target_weight": lambda r, ref: r["terminal_error"] >= 0.05,
}

COLUMNS = [
    ("regime", "regime", 0), ("paper", "paper (section 4)", 0), ("fixation_order", "fixations", 0),
    ("saccades", "saccades", 0), ("pursuit_fraction", "pursuit fraction", 2),
    ("leads", "gaze lead R/L (ms)", 0), ("min_obstacle_distance", "min. obstacle dist.", 4),
    ("speeds", "hand speed at gate / mean, R/L", 0), ("hand_path_length", "hand path", 3),
    ("gates_passed", "gates passed", 0),
    ("terminal_error", "terminal error", 4), ("reference", "vs", 0), ("rule", "our test", 0),
    ("reproduced", "reproduced", 0),
]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--regimes", default=str(ROOT / "configs" / "regimes"), help="directory of regime configs")
    ap.add_argument("--out", default="runs/regimes", help="output directory (runs, gallery, tables)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config key in every run (e.g. horizon.tau=0.04)")
    ap.add_argument("--only", action="append", default=[], help="solve only regimes whose name contains this")
    ap.add_argument("--docs", action="store_true",
                    help="also write docs/figures/regimes.{png,md,csv} and the README's regimes table")
    ap.add_argument("--reuse", action="store_true",
                    help="reuse the runs already in --out that were solved from the same config (tables only)")
    args = ap.parse_args(argv)

    rdir = Path(args.regimes)
    names = [n for n in REGIMES if (rdir / f"{n}.yaml").exists()]
    missing = [n for n in REGIMES if n not in names]
    if missing:
        print(f"warning: no config for {', '.join(missing)} in {rdir}", file=sys.stderr)
    if args.only:
        names = [n for n in names if any(s in n for s in args.only)]
    for n in list(names):  # a regime that is another's reference is solved with it
        ref = REGIMES[n][0]
        if ref in REGIMES and ref not in names:
            names.insert(names.index(n), ref)
    needed_refs = {REGIMES[n][0] for n in names}
    order = [r for r in REFERENCES if r in needed_refs] + names
    out = Path(args.out)
    rows, entries = {}, []
    t_all = time.perf_counter()
    for name in order:
        path = REFERENCES.get(name, rdir / f"{name}.yaml")
        t0 = time.perf_counter()
        try:
            cfg, summary, arrays, _ = solve_config(path, args.overrides, out / name, args.reuse)
        except ConfigError as e:
            print(f"error: {name}: {e}", file=sys.stderr)
            return 2
        r = regime_row(name, cfg, summary, arrays)
        rows[name] = r
        print(f"{name:26s} {r['fixation_order']:10s} saccades {r['saccades']} pursuit {r['pursuit_fraction']:.2f} "
              f"leads {lead_text(r['lead_right_s'])}/{lead_text(r['lead_left_s'])} ms "
              f"min dist {r['min_obstacle_distance']:.4f} speed {fmt(r['speed_ratio_right'], 2)}/{fmt(r['speed_ratio_left'], 2)} "
              f"path {r['hand_path_length']:.3f} terminal {r['terminal_error']:.4f} cost {r['cost']:.4f}  "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
        entries.append((f"{name}\n{r['fixation_order']}  pursuit {r['pursuit_fraction']:.2f}", arrays, summary))

    table_rows = []
    for name in order:
        r = dict(rows[name])
        r["leads"] = f"{lead_text(r['lead_right_s'])}/{lead_text(r['lead_left_s'])}"
        r["speeds"] = f"{fmt(r['speed_ratio_right'], 2)}/{fmt(r['speed_ratio_left'], 2)}"
        if name in REGIMES:
            ref_name, paper, rule = REGIMES[name]
            ok = RULES[name](rows[name], rows[ref_name])
            r.update(paper=paper, rule=rule, reference=ref_name, reproduced=ok)
            rows[name]["reproduced"] = ok
        else:
            r.update(paper="(reference)" if name == "default" else "(reference: scene 03, default weights)",
                     rule="", reference="", reproduced=None)
        table_rows.append(r)
    n_reg = [n for n in order if n in REGIMES]
    n_ok = sum(rows[n]["reproduced"] for n in n_reg)
    cfg_tau, cfg_N = cfg["horizon"]["tau"], cfg["horizon"]["N"]
    note = f"{n_ok} of {len(n_reg)} regimes show what the paper describes (rule in `our test`); tau = {cfg_tau} s, N = {cfg_N}."
    print(note + f"  ({time.perf_counter() - t_all:.0f} s in all)")
    md = markdown_table(table_rows, COLUMNS) + "\n" + note + "\n"
    csv_rows = [{k: v for k, v in r.items() if k not in ("leads", "speeds")} for r in table_rows]
    targets = [out] + ([ROOT / "docs" / "figures"] if args.docs else [])
    for d in targets:
        draw_gallery(entries, d / "regimes.png", ncols=4)
        write_text(d / "regimes.md", md)
        write_csv(csv_rows, d / "regimes.csv")
        print(f"wrote {d / 'regimes.png'}, {d / 'regimes.md'}, {d / 'regimes.csv'}")
    if args.docs:
        update_readme(ROOT / "README.md", "regimes-table", md)
        print("updated the regimes table in README.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
