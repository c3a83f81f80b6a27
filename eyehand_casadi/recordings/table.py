"""The comparison's table (markdown): the three criteria, model against data, with intervals."""
from __future__ import annotations

NAMES = {"right_gate": "right gate", "left_gate": "left gate", "target": "target", "start": "start"}


def _ci(ci, fmt="{:+.3f}") -> str:
    return "[" + ", ".join(fmt.format(c) for c in ci) + "]"


def _xy(p) -> str:
    return "-" if p is None else f"({p[0]:.3f}, {p[1]:.3f})"


def scene_rows(s: dict) -> list[str]:
    c = s["criteria"]
    o = c["order"]
    order = ", ".join(NAMES[x] for x in o["model_order"])
    p = o["pooled"]
    rows = [f"| 1. fixation order | {order} | {p['count']} of {p['n']} trials in the model's order: "
            f"{p['p']:.2f} {_ci(p['ci'], '{:.2f}')} | "
            + "; ".join(f"{k} {v['count']}/{v['n']}" for k, v in o["per_subject"].items()) + " |"]
    for label, e in c["locations"].items():
        if "distance" not in e:
            rows.append(f"| 1. fixations at the {NAMES[label]} | {_xy(e['model'])} | {e['fixations']} fixations | - |")
            continue
        ell = e.get("ellipse_2sd", {})
        rows.append(f"| 1. fixations at the {NAMES[label]} | {_xy(e['model'])} | centre {_xy(e.get('centre'))}, "
                    f"2-SD ellipse {ell.get('width', 0):.3f} x {ell.get('height', 0):.3f}; distance from the model "
                    f"{e['distance']:.4f} {_ci(e['distance_ci'], '{:.4f}')} | "
                    + "; ".join(f"{k} {v:.4f}" for k, v in e["per_subject"].items()) + " |")
    for hand, side in (("hand1", "left"), ("hand2", "right")):
        h = c["hands"][hand]
        rows.append(f"| 2. {side} hand path | the plan | RMS distance of the mean path {h['rms_distance']:.4f} "
                    f"{_ci(h['rms_distance_ci'], '{:.4f}')} against the trials' SD {h['trial_sd']:.4f} "
                    f"(ratio {h['ratio']:.2f}) | "
                    + "; ".join(f"{k} {v['rms_distance']:.3f}/{v['trial_sd']:.3f}" for k, v in h["per_subject"].items()) + " |")
    for gate in ("right", "left"):
        e = c["leads"][gate]
        if e.get("difference_s") is None:
            rows.append(f"| 3. gaze leaves the {gate} gate before its hand | {e['model_s']} | {e['trials']} trials | - |")
            continue
        rows.append(f"| 3. gaze leaves the {gate} gate before its hand (s) | {e['model_s']:.3f} | mean {e['data_mean_s']:.3f} "
                    f"({e['trials']} trials); difference {e['difference_s']:+.3f} {_ci(e['difference_ci_s'])} | "
                    + "; ".join(f"{k} {v['mean_s']:.3f}" for k, v in e["per_subject"].items()) + " |")
    return rows


def comparison_table(report: dict) -> str:
    d = report["data"]
    tag = "synthetic data" if d["synthetic"] else "data"
    conf = int(round(100 * report["settings"]["confidence"]))
    lines = []
    for name, s in report["scenes"].items():
        lines += [f"### Scene {name}: the model against {tag} ({len(s['subjects'])} subjects, {s['trials']} trials)", "",
                  f"Intervals: {conf}% (Wilson for the fraction, two-stage bootstrap over subjects and trials otherwise).", "",
                  f"| criterion | model | {tag}, pooled | per subject |", "|---|---|---|---|"] + scene_rows(s) + [""]
        if "closed_loop" in s:
            cl = s["closed_loop"]
            lines += [f"Closed loop ({cl['trials']} trials of eyehand-simulate): orders "
                      + "; ".join(f"{k}: {v}" for k, v in cl["orders"].items())
                      + "; mean leads " + ", ".join(f"{g} {v:.3f} s" for g, v in cl["lead_mean_s"].items() if v is not None), ""]
    return "\n".join(lines)
