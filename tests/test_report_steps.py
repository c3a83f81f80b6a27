"""The reports' note of the time steps behind their rows (sweep.reporting.step_note): a refined
cell's summary.json is at its finest level's step (`tau`, `N`), its search at
`discretisation.search_tau`; the note must say both, and not take one cell's step for all."""
from eyehand_casadi.sweep.reporting import step_note


def cell(tau, N, record=None):
    return ("c", {}, {"tau": tau, "N": N, **({"discretisation": record} if record else {})}, {})


def refined(converged=True):
    return {"search_tau": 0.02, "search_N": 150, "converged": converged}


def test_unrefined_cells_are_noted_at_their_step():
    assert step_note([cell(0.02, 150), cell(0.02, 150)]) == "tau = 0.02 s, N = 150"


def test_refined_cells_give_the_search_step_each_reported_step_and_the_rule_met():
    note = step_note([cell(0.005, 600, refined()), cell(0.0025, 1200, refined(False)), cell(0.005, 600, refined())])
    assert note.startswith("searched at tau 0.02 s (N 150),")
    assert "tau 0.005 s (N 600) in 2, tau 0.0025 s (N 1200) in 1 of 3 cells" in note
    assert note.endswith("met in 2 of 3")
    assert "tau = 0.005" not in note  # not the last cell's step as if it were every cell's
