"""The scenes report (sweeps/scenes.yaml): the experiment's 12 gate arrangements; per scene the
expected fixation order from the geometry alone (paper section 5) against the plan's, where the
gates are fixated, the gaze-hand timing, and a gallery of the xy plane."""
from __future__ import annotations

from pathlib import Path

from eyehand_casadi.sweep.reporting import SHORT, lead_text, markdown_table, step_note, sweep_runs

from .geometry import expected_order, gate_fixation_distances, gate_half_widths


SCENE_COLUMNS = [
    ("scene", "scene", 0), ("expected_order", "expected", 0), ("fixation_order", "fixations", 0),
    ("order_as_expected", "order ok", 0), ("fix_dist_first", "fix. dist. 1st gate", 3),
    ("fix_dist_second", "fix. dist. 2nd gate", 3), ("fixations_between", "between (<= half gate width)", 0),
    ("lead_first_s", "lead 1st (s)", 2), ("lead_second_s", "lead 2nd (s)", 2),
    ("gates_passed", "gates passed", 0), ("saccades", "saccades", 0),
    ("min_obstacle_distance", "min. obst. dist.", 3), ("terminal_error", "terminal error", 4),
    ("cost", "cost", 4), ("still_eye_cost", "still-eye cost", 4),
]


def scene_row(name: str, cfg: dict, summary: dict) -> dict:
    """The scene table's row: order, fixation places, gaze-hand timing, passing, errors."""
    expected = expected_order(cfg)
    order = list(summary["fixation_order"] or [])
    while order and order[0] == "start":  # the initial fixation at the start point
        order.pop(0)
    first, second = expected[0].split("_")[0], expected[1].split("_")[0]
    half, dist, lead = gate_half_widths(cfg), gate_fixation_distances(summary), summary["gaze_lead_s"]
    return {
        "scene": name, "first_gate": first,
        "expected_order": ">".join(SHORT[x] for x in expected),
        "fixation_order": ">".join(SHORT.get(x, x) for x in summary["fixation_order"]),
        "order_as_expected": order == expected,
        "fix_dist_first": dist[first], "fix_dist_second": dist[second], "half_width": min(half.values()),
        "fixations_between": all(dist[g] is not None and dist[g] <= half[g] for g in (first, second)),
        "lead_first_s": lead[first]["lead_s"], "lead_second_s": lead[second]["lead_s"],
        "gates_passed": all(summary["gates_passed"].values()), "saccades": summary["saccades"],
        "min_obstacle_distance": summary["min_obstacle_distance"]["value"],
        "terminal_error": max(summary["terminal_error"].values()), "cost": summary["cost"],
        "still_eye_cost": next((s["cost"] for s in summary.get("starts", []) if s["name"] == "plain"), None),
        "status": summary["status"],
    }


def scenes_report(out: Path) -> tuple[str, list[dict], list, dict]:
    """(markdown, csv rows, gallery entries, gallery options) of the scenes."""
    cells = sweep_runs(out)
    rows, entries = [], []
    for name, cfg, summary, arrays in cells:
        row = scene_row(name, cfg, summary)
        rows.append(row)
        lf, ls = lead_text(row["lead_first_s"]), lead_text(row["lead_second_s"])
        title = f"{name.split('_', 1)[0]} {name.split('_', 1)[-1].replace('_', ' ')}\n{row['fixation_order']}  lead {lf}/{ls} ms"
        entries.append((title, arrays, summary))
    note = (f"{sum(r['order_as_expected'] for r in rows)} of {len(rows)} scenes fixate in the expected order, "
            f"{sum(r['fixations_between'] for r in rows)} of {len(rows)} between each gate's obstacles; "
            f"{step_note(cells)}.")
    gallery = {"suptitle": "the 12 scenes: hands (blue left, red right), gaze (dashed), fixations numbered; "
               "lead = gaze leaves a gate before its hand passes (1st/2nd gate)"}
    return markdown_table(rows, SCENE_COLUMNS) + "\n" + note + "\n", rows, entries, gallery
