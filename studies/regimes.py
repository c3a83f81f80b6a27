"""The regimes report (sweeps/regimes.yaml): the paper's section 4, each regime beside its
reference and a fixed rule for "reproduced" (RULES): what the paper says, what the plan does."""
from __future__ import annotations

from pathlib import Path

from eyehand_casadi.config import ConfigError
from eyehand_casadi.sweep.reporting import SHORT, fmt, lead_text, markdown_table, step_note, sweep_runs

from .geometry import gate_fixation_distances, gate_half_widths, hand_path_length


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


REFERENCE_TEXT = {"default": "(reference)", "scene_03": "(reference: scene 03, default weights)"}


def _leads(r):
    return [r["lead_right_s"], r["lead_left_s"]]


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


REGIME_COLUMNS = [
    ("regime", "regime", 0), ("paper", "paper (section 4)", 0), ("fixation_order", "fixations", 0),
    ("saccades", "saccades", 0), ("pursuit_fraction", "pursuit fraction", 2),
    ("leads", "gaze lead R/L (ms)", 0), ("min_obstacle_distance", "min. obstacle dist.", 4),
    ("speeds", "hand speed at gate / mean, R/L", 0), ("hand_path_length", "hand path", 3),
    ("gates_passed", "gates passed", 0),
    ("terminal_error", "terminal error", 4), ("reference", "vs", 0), ("rule", "our test", 0),
    ("reproduced", "reproduced", 0),
]


def regime_row(name: str, cfg: dict, summary: dict, arrays: dict) -> dict:
    lead, speed = summary["gaze_lead_s"], summary["hand_speed_between_obstacles"]
    half, dist = gate_half_widths(cfg), gate_fixation_distances(summary)
    gate_fix = [f for f in summary["fixations"] if f["label"].endswith("_gate")]
    return {
        "regime": name,
        "fixation_order": ">".join(SHORT.get(x, x) for x in summary["fixation_order"]) or "-",
        "saccades": summary["saccades"], "pursuit_fraction": summary["pursuit_fraction"],
        "lead_right_s": lead["right"]["lead_s"], "lead_left_s": lead["left"]["lead_s"],
        "fixations_between": bool(gate_fix) and all(dist[g] is None or dist[g] <= half[g] for g in half),
        "min_obstacle_distance": summary["min_obstacle_distance"]["value"],
        "hand_path_length": hand_path_length(arrays),
        "speed_ratio_right": speed["right"]["ratio"], "speed_ratio_left": speed["left"]["ratio"],
        "gates_passed": all(summary["gates_passed"].values()),
        "terminal_error": max(summary["terminal_error"].values()),
        "tunnelling": summary["max_hand_step"]["tunnelling"], "cost": summary["cost"], "status": summary["status"],
    }


def regimes_report(out: Path) -> tuple[str, list[dict], list, dict]:
    """(markdown, csv rows, gallery entries, gallery options) of the regimes against their references."""
    cells = sweep_runs(out)
    rows = {name: regime_row(name, cfg, summary, arrays) for name, cfg, summary, arrays in cells}
    missing = sorted({REGIMES[n][0] for n in rows if n in REGIMES} - set(rows))
    if missing:
        raise ConfigError(f"configs: the regimes' references {', '.join(missing)} are not cells of the sweep")
    table_rows, entries = [], []
    for name, cfg, summary, arrays in cells:
        r = dict(rows[name])
        r["leads"] = f"{lead_text(r['lead_right_s'])}/{lead_text(r['lead_left_s'])}"
        r["speeds"] = f"{fmt(r['speed_ratio_right'], 2)}/{fmt(r['speed_ratio_left'], 2)}"
        if name in REGIMES:
            ref_name, paper, rule = REGIMES[name]
            r.update(paper=paper, rule=rule, reference=ref_name, reproduced=RULES[name](rows[name], rows[ref_name]))
        else:
            r.update(paper=REFERENCE_TEXT.get(name, "(reference)"), rule="", reference="", reproduced=None)
        table_rows.append(r)
        entries.append((f"{name}\n{r['fixation_order']}  pursuit {r['pursuit_fraction']:.2f}", arrays, summary))
    regimes = [r for r in table_rows if r["regime"] in REGIMES]
    note = (f"{sum(r['reproduced'] for r in regimes)} of {len(regimes)} regimes show what the paper describes "
            f"(rule in `our test`); {step_note(cells)}.")
    csv_rows = [{k: v for k, v in r.items() if k not in ("leads", "speeds")} for r in table_rows]
    return markdown_table(table_rows, REGIME_COLUMNS) + "\n" + note + "\n", csv_rows, entries, {}
