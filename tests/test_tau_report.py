"""The tau report (sweeps/tau.yaml, studies/tau.py): scripts/tau_convergence.py on
three time steps (3 s at tau 0.04 / 0.02 / 0.01, test_tau.py's libraries, a search of one schedule),
its criteria against the cells' summary.json, the block of docs/results/time-step.md written twice, and the three
criteria on hand-made rows."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from eyehand_casadi.sweep.reporting import write_report
from studies.tau import TAU_LEAD_TOL, TAU_RATIO, tau_criteria, tau_rows
from eyehand_casadi.sweep.table import read_table

ROOT = Path(__file__).resolve().parents[1]
TAUS = (0.04, 0.02, 0.01)
ONE_SCHEDULE = ["search.orders=[[first_gate, second_gate, target]]", "search.lead_times_s=[1.0]",
                "search.target_delays_s=[0.0]", "search.routes=[[through, through]]", "search.refine_plans=0",
                "search.include_plain=false"]


def run_script(*args):
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "tau_convergence.py"), *args],
                          capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def swept(tmp_path_factory, cache_dir):
    out = tmp_path_factory.mktemp("tau") / "sweep"
    sets = [a for o in ONE_SCHEDULE for a in ("--set", o)]
    proc = run_script("--taus", *map(str, TAUS), *sets,
                      "--out", str(out), "--json", str(out / "tau.json"), "--workers", "1")
    assert proc.returncode in (0, 1), proc.stderr
    return out, proc


def summaries(out: Path) -> list[dict]:
    table = read_table(out)
    return [json.loads((out / run / "summary.json").read_text()) for run in table["run"]]


def test_the_reports_criteria_are_those_of_the_cells_summaries(swept):
    out, proc = swept
    runs = sorted(summaries(out), key=lambda s: -s["tau"])
    assert [(s["tau"], s["N"]) for s in runs] == [(0.04, 75), (0.02, 150), (0.01, 300)]
    rows = tau_rows(out)
    assert [r["cost"] for r in rows] == [s["cost"] for s in runs]
    assert [r["order"] for r in rows] == [s["fixation_order"] for s in runs]
    crit = tau_criteria(rows)
    costs = [s["cost"] for s in runs]
    assert crit["cost_differences"] == [abs(costs[0] - costs[1]), abs(costs[1] - costs[2])]
    assert crit["same_order"] == all(s["fixation_order"] == runs[0]["fixation_order"] for s in runs)
    leads = [{g: v["lead_s"] for g, v in s["gaze_lead_s"].items()} for s in runs[-2:]]
    assert crit["finest_lead_gap_s"] == pytest.approx(max(abs(leads[0][g] - leads[1][g]) for g in leads[0]))
    # the exit code, the --json and the markdown say the same
    assert proc.returncode == (0 if crit["ok"] else 1)
    assert json.loads((out / "tau.json").read_text())["criteria"]["ok"] == crit["ok"]
    md = (out / "tau.md").read_text()
    assert f"{crit['cost_differences'][0]:.1e}" in md and f"{crit['finest_lead_gap_s']:.3f} s" in md
    assert md.count("\n| ") == len(TAUS) and f"| 0.02 | 150 | {costs[1]:.6f} | R > L > T |" in md


def test_the_docs_block_is_replaced_and_a_second_report_changes_nothing(swept, tmp_path):
    out, _ = swept
    src = (ROOT / "docs" / "results" / "time-step.md").read_text()
    readme = tmp_path / "README.md"
    readme.write_text("")
    page = tmp_path / "docs" / "results" / "time-step.md"
    page.parent.mkdir(parents=True)
    page.write_text(src)
    write_report(out, docs=True, readme=readme)
    once = page.read_text()
    write_report(out, docs=True, readme=readme)
    assert page.read_text() == once and readme.read_text() == ""
    begin, end = "<!-- tau-table:begin -->\n", "<!-- tau-table:end -->"
    assert once.split(begin)[1].split(end)[0] == (out / "tau.md").read_text()
    assert once.split(begin)[0] == src.split(begin)[0] and once.split(end)[1] == src.split(end)[1]
    assert (tmp_path / "docs" / "figures" / "tau.md").read_text() == (out / "tau.md").read_text()


def rows_of(costs, orders=None, leads=((0.2, 0.3), (0.2, 0.3))):
    orders = orders or [["right_gate", "left_gate", "target"]] * len(costs)
    tail = [None] * (len(costs) - len(leads)) + list(leads)
    return [{"cost": c, "order": o, "lead_s": None if lead is None else {"left": lead[0], "right": lead[1]}}
            for c, o, lead in zip(costs, orders, tail)]


def test_each_criterion_can_fail_on_hand_made_rows():
    halving = [0.63, 0.632, 0.633, 0.6335]  # differences 2e-3, 1e-3, 5e-4: ratios 2
    ok = tau_criteria(rows_of(halving))
    assert ok["ok"] and ok["ratios"] == pytest.approx([2.0, 2.0]) and ok["finest_lead_gap_s"] == 0
    slow = tau_criteria(rows_of([0.63, 0.632, 0.6332, 0.6338]))  # ratios 1.67, 2
    assert not slow["ratios_ok"] and slow["same_order"] and slow["leads_ok"] and not slow["ok"]
    assert slow["ratios"][0] == pytest.approx(2e-3 / 1.2e-3) and slow["ratios"][0] < TAU_RATIO
    swapped = [["right_gate", "left_gate", "target"]] * 3 + [["left_gate", "right_gate", "target"]]
    order = tau_criteria(rows_of(halving, orders=swapped))
    assert order["ratios_ok"] and not order["same_order"] and not order["ok"]
    lead = tau_criteria(rows_of(halving, leads=((0.2, 0.3), (0.2, 0.3 + TAU_LEAD_TOL + 0.01))))
    assert lead["ratios_ok"] and lead["finest_lead_gap_s"] == pytest.approx(TAU_LEAD_TOL + 0.01) and not lead["ok"]
    missing = tau_criteria(rows_of(halving, leads=((0.2, 0.3), (0.2, None))))
    assert not missing["leads_ok"]
    assert tau_criteria(rows_of(halving, leads=((0.2, 0.3), (0.2, 0.3 + TAU_LEAD_TOL))))["leads_ok"]


def test_bad_time_steps_are_a_one_line_error():
    proc = run_script("--taus", "0.04", "0")
    assert proc.returncode == 2 and proc.stderr.strip() == "error: --taus: expected time steps > 0"
