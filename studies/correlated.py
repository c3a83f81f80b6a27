"""The correlated report (sweeps/correlated.yaml): rigid gates and an uncertain registration; the
fixations' places and what one fixation told about the elements it did not fixate."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from eyehand_casadi.model import layout
from eyehand_casadi.sweep.reporting import Report, markdown_table, step_note, sweep_runs


GATE_OBSTACLES = {"left": (0, 1), "right": (2, 3)}  # indices into layout.OBSTACLES and ELEMENT_OF_OBSTACLE


CORRELATED_COLUMNS = [
    ("case", "case", 0), ("order", "fixation order", 0),
    ("right_from_midpoint", "1st gate: fix. from midpoint", 3),
    ("right_from_nearer_obstacle", "from nearer obstacle", 3),
    ("right_obstacle_std_after", "obstacles' std after", 4),
    ("right_target_std_after", "target's std after", 4),
    ("left_from_midpoint", "2nd gate: fix. from midpoint", 3),
    ("left_obstacle_std_after", "obstacles' std after", 4),
    ("right_lead_s", "lead 1st (s)", 2), ("left_lead_s", "lead 2nd (s)", 2),
    ("saccades", "saccades", 0), ("cost", "cost", 4),
]


def std_at(arrays: dict, k: int, element: int) -> float:
    """The larger standard deviation of an element's two coordinates at step k."""
    v = arrays["variance"][k, 2 * element:2 * element + 2]
    return float(np.sqrt(np.max(v)))


def correlated_row(name: str, summary: dict, arrays: dict) -> dict:
    """A case's row: per gate, its longest fixation's distance from the gate's midpoint and from
    its nearer obstacle, the stds of both obstacles and of the target when the gaze leaves it (what
    one fixation told about the elements it did not fixate), and the gaze lead."""
    mean = arrays["mean"]
    row = {"case": name, "order": " > ".join(summary["fixation_order"] or []), "cost": summary["cost"],
           "saccades": summary["saccades"], "status": summary["status"]}
    fix = summary["fixations"]
    for gate, (a, b) in GATE_OBSTACLES.items():
        ia, ib = layout.OBSTACLES[a], layout.OBSTACLES[b]
        pa, pb = mean[0, ia:ia + 2], mean[0, ib:ib + 2]
        on_gate = [f for f in fix if f["label"] == f"{gate}_gate"]
        if on_gate:
            f = max(on_gate, key=lambda f: f["duration_s"])
            p = np.array([f["x"], f["y"]])
            row[f"{gate}_from_midpoint"] = float(np.linalg.norm(p - 0.5 * (pa + pb)))
            row[f"{gate}_from_nearer_obstacle"] = float(min(np.linalg.norm(p - pa), np.linalg.norm(p - pb)))
            k = int(f["end_index"])
            ea, eb = layout.ELEMENT_OF_OBSTACLE[a], layout.ELEMENT_OF_OBSTACLE[b]
            row[f"{gate}_obstacle_std_after"] = [std_at(arrays, k, ea), std_at(arrays, k, eb)]
            row[f"{gate}_target_std_after"] = std_at(arrays, k, layout.ELEMENT_OF_TARGET)
        row[f"{gate}_lead_s"] = (summary["gaze_lead_s"] or {}).get(gate, {}).get("lead_s")
    row["target_std_start"] = std_at(arrays, 0, layout.ELEMENT_OF_TARGET)
    return row


def correlated_report(out: Path) -> Report:
    """The correlated cases (sweeps/correlated.yaml): the table (markdown, CSV and JSON, one row per
    cell, named by its config entry) and the xy plane of each case, `correlated_<case>.png`."""
    cells = sweep_runs(out)
    rows = [correlated_row(name, summary, arrays) for name, _, summary, arrays in cells]
    figures = {f"correlated_{name}": (arrays, summary) for name, _, summary, arrays in cells}
    note = f"The time steps: {step_note(cells)}.\n"
    return Report(markdown_table(rows, CORRELATED_COLUMNS) + "\n" + note, rows, figures=figures, json_rows=rows)
