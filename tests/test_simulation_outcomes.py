"""Outcomes of closed-loop trials against hand-made trajectories whose answers are known, and the
statistics against published values."""
import math

import numpy as np
import pytest

from eyehand_casadi.analysis.trial_plots import cluster_ellipse, hand_band, plot_figure2, plot_outcomes
from eyehand_casadi.pipeline.settings import model_parameters, scene
from eyehand_casadi.model import layout
from eyehand_casadi.problem import build_problem
from eyehand_casadi.simulation import outcomes as oc

HALF = 0.012  # the default obstacle half-width
TAU = 0.02


def _scene_states(T: int, N: int, default_cfg) -> np.ndarray:
    """(T, N+1, 17): the default scene held still, hands and gaze at their starts."""
    x0 = scene(default_cfg).initial_mean()
    return np.tile(x0, (T, N + 1, 1)).astype(float)


def _times(N: int) -> np.ndarray:
    return np.arange(N + 1) * TAU


def _straight(states: np.ndarray, hand: int, start, end):
    """Move a hand linearly from start to end over the trial."""
    N = states.shape[1] - 1
    s = np.linspace(0.0, 1.0, N + 1)[:, None]
    states[:, :, hand:hand + 2] = np.asarray(start) + s * (np.asarray(end) - np.asarray(start))


# ------------------------------------------------------------------------------------------------
# Collisions, on the segments between steps
# ------------------------------------------------------------------------------------------------
def test_a_step_across_an_obstacle_collides_though_both_ends_are_outside(default_cfg):
    X = _scene_states(3, 2, default_cfg)
    ob = X[0, 0, layout.OBSTACLES[2]:layout.OBSTACLES[2] + 2].copy()  # right gate, first obstacle
    # trial 0: hand 2 jumps across the obstacle in one step, both ends 0.03 (> HALF) away from it
    X[0, 1, layout.HAND2:layout.HAND2 + 2] = ob + [-0.03, 0.0]
    X[0, 2, layout.HAND2:layout.HAND2 + 2] = ob + [0.03, 0.0]
    # trial 1: the same step, 0.02 above the obstacle (outside its square all the way)
    X[1, 1, layout.HAND2:layout.HAND2 + 2] = ob + [-0.03, 0.02]
    X[1, 2, layout.HAND2:layout.HAND2 + 2] = ob + [0.03, 0.02]
    # trial 2: the hand keeps still left of the obstacle and the obstacle drifts across it
    X[2, :, layout.HAND2:layout.HAND2 + 2] = ob + [-0.03, 0.0]
    X[2, 2, layout.OBSTACLES[2]:layout.OBSTACLES[2] + 2] = ob + [-0.04, 0.0]
    t = _times(2)
    for k in (1, 2):  # the endpoints alone show no collision in trials 0 and 1
        d = X[:2, k, layout.HAND2:layout.HAND2 + 2] - X[:2, k, layout.OBSTACLES[2]:layout.OBSTACLES[2] + 2]
        assert np.all(np.abs(d).max(axis=1) > HALF)
    hit, when = oc.collisions(t, X, HALF)
    assert hit.tolist() == [True, False, True]
    # trial 0 enters the square where x = ob - HALF: (0.03 - 0.012) / 0.06 of the step after t_1
    assert when[0] == pytest.approx(t[1] + (0.03 - HALF) / 0.06 * TAU, rel=1e-12)
    assert np.isnan(when[1])
    # trial 2: the difference moves from -0.03 to +0.01 in x: it enters at -HALF, (0.03 - 0.012) / 0.04 of the step
    assert when[2] == pytest.approx(t[1] + (0.03 - HALF) / 0.04 * TAU, rel=1e-12)


def test_segment_square_clipping_cases():
    d0 = np.array([[-0.05, 0.0], [-0.05, 0.05], [0.0, 0.0], [0.02, 0.02], [0.05, 0.05], [0.011, -0.05]])
    d1 = np.array([[0.05, 0.0], [0.05, 0.05], [0.0, 0.0], [0.03, -0.03], [-0.05, -0.05], [0.011, 0.05]])
    hits, entry = oc.segment_enters_square(d0, d1, HALF)
    # through the centre; parallel above; a point inside; outside in x all along; the diagonal; vertical at x inside
    assert hits.tolist() == [True, False, True, False, True, True]
    assert entry[0] == pytest.approx((0.05 - HALF) / 0.1)
    assert entry[2] == 0.0
    assert entry[4] == pytest.approx((0.05 - HALF) / 0.1)
    assert entry[5] == pytest.approx((0.05 - HALF) / 0.1)


# ------------------------------------------------------------------------------------------------
# Gates, terminal error, realised cost, fixations
# ------------------------------------------------------------------------------------------------
def _through_gates(default_cfg, T=3, N=100):
    X = _scene_states(T, N, default_cfg)
    sc = default_cfg["scene"]
    target = np.array(sc["target"])
    left = np.mean(sc["gates"]["left"], axis=0)
    right = np.mean(sc["gates"]["right"], axis=0)
    # trial 0: both hands straight through their gate midpoints to the target (the default geometry
    # puts each gate on its hand's straight line); trial 1: the left hand passes 0.05 to the left of
    # its gate; trial 2: the right hand stops short of its gate
    for i in range(T):
        _straight(X[i:i + 1], layout.HAND1, sc["hand1_start"], target)
        _straight(X[i:i + 1], layout.HAND2, sc["hand2_start"], target)
    _straight(X[1:2], layout.HAND1, np.array(sc["hand1_start"]) - [0.05, 0.0], target - [0.05, 0.0])
    _straight(X[2:3], layout.HAND2, sc["hand2_start"], [right[0], right[1] - 0.1])
    return X, left, right, target


def test_gates_are_judged_at_the_crossing_against_the_true_obstacles(default_cfg):
    X, left, right, target = _through_gates(default_cfg)
    t = _times(X.shape[1] - 1)
    passed, when = oc.gate_passages(t, X)
    assert passed.tolist() == [[True, True], [False, True], [True, False]]
    # trial 0: the right hand crosses y = 0.4 at the fraction (0.4 - 0.05) / (0.9 - 0.05) of the trial
    assert when[0, 1] == pytest.approx((right[1] - 0.05) / (target[1] - 0.05) * t[-1], rel=1e-9)
    assert when[0, 0] == pytest.approx((left[1] - 0.05) / (target[1] - 0.05) * t[-1], rel=1e-9)
    assert np.isnan(when[2, 1])
    # a gate that drifts (truly) by 0.05 to the right after the start is missed by the straight path
    Y = X[:1].copy()
    for io in layout.OBSTACLES[2:]:
        Y[0, 10:, io] += 0.05
    assert oc.gate_passages(t, Y)[0].tolist() == [[True, False]]


def test_terminal_error_and_realised_cost_of_a_known_trajectory(default_cfg):
    X, _, _, target = _through_gates(default_cfg, T=3, N=100)
    X[:, :, layout.TARGET:layout.TARGET + 2] += [0.0, 0.01]  # the true target 0.01 above where the hands end
    err = oc.terminal_errors(X)
    np.testing.assert_allclose(err[0], [0.01, 0.01], rtol=1e-9)
    N = X.shape[1] - 1
    U = np.zeros((3, N, 6))
    U[:, :, 0:2] = np.diff(X[:, :, layout.HAND1:layout.HAND1 + 2], axis=1)
    U[:, :, 2:4] = np.diff(X[:, :, layout.HAND2:layout.HAND2 + 2], axis=1)
    cfg = {**default_cfg, "horizon": {"tau": TAU, "N": N}}
    p = model_parameters(cfg)
    problem = build_problem(p, scene(cfg), N)
    cost = oc.realised_costs(problem, X, U)
    # by hand: action cost sum |a|^2 / tau, terminal w_T sum |h - T|^2; trial 0 passes both gates
    # midway between obstacles 0.02 away (density ~ exp(-0.02^2 / (2 * 8e-6)), negligible), so
    # its gate and obstacle terms are below 1e-6 of the rest
    action = p.action_weight * np.sum(U[0, :, :4] ** 2) / TAU
    terminal = p.target_weight * np.sum(err[0] ** 2)
    assert cost[0] == pytest.approx(action + terminal, rel=1e-6)
    # trial 1 misses the left gate: the gate cost adds w_gate (the crossing is far outside)
    action1 = p.action_weight * np.sum(U[1, :, :4] ** 2) / TAU
    assert cost[1] - action1 - p.target_weight * np.sum(err[1] ** 2) == pytest.approx(p.gate_weight, rel=1e-3)


def test_fixations_their_order_and_the_leads(default_cfg):
    X, left, right, target = _through_gates(default_cfg, T=1, N=150)
    t = _times(150)
    gaze = np.tile(X[0, 0, layout.GAZE:layout.GAZE + 2], (151, 1))
    gaze[20:] = right          # one-step saccades at samples 20, 60, 110
    gaze[60:] = left
    gaze[110:] = target
    X[0, :, layout.GAZE:layout.GAZE + 2] = gaze
    passed, when = oc.gate_passages(t, X)
    fixations, orders, lead = oc.trial_fixations(t, X, when)
    assert orders == [["start", "right_gate", "left_gate", "target"]]
    assert [f["end_s"] for f in fixations[0][:3]] == pytest.approx([t[19], t[59], t[109]])
    # the gaze leaves the right gate at t[59]; its hand crosses at when[0, 1]
    assert lead[0, 1] == pytest.approx(when[0, 1] - t[59])
    assert lead[0, 0] == pytest.approx(when[0, 0] - t[109])
    out = oc.evaluate_trials(build_problem(model_parameters({**default_cfg, "horizon": {"tau": TAU, "N": 150}}),
                                           scene(default_cfg), 150), t, X, np.zeros((1, 150, 6)), HALF)
    assert out.success.tolist() == [True] and out.fixation_orders == orders
    arrays = out.arrays("belief")
    assert arrays["belief_fixation_label"].tolist() == ["start", "right_gate", "left_gate", "target"]
    assert arrays["belief_fixation_order"].tolist() == ["start -> right_gate -> left_gate -> target"]


# ------------------------------------------------------------------------------------------------
# Statistics against published values
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("count, n, lo, hi", [
    # Newcombe (1998), Statist. Med. 17:857, table I, method 3 (the score interval without correction)
    (81, 263, 0.2553, 0.3662), (15, 148, 0.0624, 0.1605), (0, 20, 0.0, 0.1611), (1, 29, 0.0061, 0.1718)])
def test_wilson_interval_against_newcombe(count, n, lo, hi):
    got = oc.wilson_interval(count, n)
    assert got == pytest.approx((lo, hi), abs=5e-5)


def test_wilson_interval_contains_the_proportion_exactly_at_zero_and_n():
    """At count 0 the score interval's lower end is exactly 0 (and 1 at count n): centre and
    half-width are equal in exact arithmetic, and a rounding residue (2e-17) above 0 made the
    error bar p - lo negative, which matplotlib rejects (eyehand-simulate exit 3, issue 21)."""
    for n in range(1, 2001):
        for count in (0, n, n // 3):
            lo, hi = oc.wilson_interval(count, n)
            assert 0.0 <= lo <= count / n <= hi <= 1.0, (count, n, lo, hi)
        assert oc.wilson_interval(0, n)[0] == 0.0 and oc.wilson_interval(n, n)[1] == 1.0


def test_mcnemar_exact_and_the_paired_difference_against_known_tables():
    # a table small enough by hand: b = 2, c = 8, p = 2 (C(10,0) + C(10,1) + C(10,2)) / 2^10
    assert oc.mcnemar_exact(2, 8)["p_two_sided"] == pytest.approx(112 / 1024, rel=1e-15)
    assert oc.mcnemar_exact(2, 8)["p_one_sided"] == pytest.approx(56 / 1024, rel=1e-15)
    assert oc.mcnemar_exact(8, 2)["p_one_sided"] == pytest.approx(1 - 11 / 1024, rel=1e-12)
    assert oc.mcnemar_exact(0, 0)["p_two_sided"] == 1.0
    # Cavo et al. (2012) in Fagerland, Lydersen and Laake, Statistical Analysis of Contingency
    # Tables (2017), ch. 8: table [[59, 6], [16, 80]]; McNemar exact conditional p = 0.0525,
    # Newcombe's square-and-add interval -0.0621 (-0.1186 to -0.0046)
    assert oc.mcnemar_exact(6, 16)["p_two_sided"] == pytest.approx(0.0525, abs=5e-5)
    assert oc.newcombe_paired_interval(59, 6, 16, 80) == pytest.approx((-0.1186, -0.0046), abs=5e-5)
    first = np.array([True] * 59 + [True] * 6 + [False] * 16 + [False] * 80)
    second = np.array([True] * 59 + [False] * 6 + [True] * 16 + [False] * 80)
    paired = oc.paired_comparison(first, second)
    assert paired["table"] == {"both": 59, "first_only": 6, "second_only": 16, "neither": 80}
    assert paired["difference"] == pytest.approx(-10 / 161)
    assert paired["difference_ci95"] == pytest.approx([-0.1186, -0.0046], abs=5e-5)


def test_the_nees_band_tells_a_consistent_filter_from_an_overconfident_one():
    rng = np.random.default_rng(5)
    consistent = oc.nees_summary(rng.chisquare(14, (500, 101)), 14)
    assert consistent["band_per_step"][0] < 14 < consistent["band_per_step"][1]
    assert 0.88 <= consistent["fraction_of_steps_in_band"] <= 1.0
    overconfident = oc.nees_summary(1.3 * rng.chisquare(14, (500, 101)), 14)  # covariance 30% too small
    assert overconfident["fraction_of_steps_in_band"] < 0.05


def test_aggregates_and_the_paired_comparison_of_two_planners(default_cfg):
    T = 10
    base = dict(collision_s=np.full(T, np.nan), gate_crossing_s=np.zeros((T, 2)), terminal_error=np.zeros((T, 2)),
                lead_s=np.full((T, 2), 0.2), fixation_orders=[["start", "target"]] * T, fixations=[[]] * T)
    passed = np.ones((T, 2), dtype=bool)
    a = oc.TrialOutcomes(collision=np.arange(T) < 1, gates_passed=passed, cost=np.ones(T), **base)
    missed = passed.copy()
    missed[5:8, 1] = False
    b = oc.TrialOutcomes(collision=np.arange(T) < 2, gates_passed=missed, cost=np.full(T, 3.0), **base)
    agg = oc.aggregate(a)
    assert agg["failure"]["count"] == 1 and agg["gate_missed"]["right"]["count"] == 0
    assert oc.aggregate(b)["failure"]["count"] == 5
    assert agg["fixation_orders"] == [{"order": "start -> target", "count": T, "fraction": 1.0}]
    cmp = oc.compare_planners(a, b)
    assert cmp["failure"]["table"] == {"both": 1, "first_only": 0, "second_only": 4, "neither": 5}
    assert cmp["failure"]["mcnemar"]["p_one_sided"] == pytest.approx(1 / 16)
    assert cmp["cost_difference"]["mean"] == pytest.approx(-2.0)


# ------------------------------------------------------------------------------------------------
# Figures
# ------------------------------------------------------------------------------------------------
def test_hand_band_and_cluster_ellipse_have_the_spread_of_their_samples():
    rng = np.random.default_rng(2)
    T = 400
    y = np.linspace(0.1, 0.9, 21)
    offsets = rng.normal(0.0, 0.02, T)
    paths = np.stack([np.stack([0.3 + offsets[i] + 0 * y, y], axis=1) for i in range(T)])
    mean, band = hand_band(paths)
    sd = offsets.std(ddof=1)
    np.testing.assert_allclose(band[:21, 0] - mean[:, 0], -sd, rtol=1e-9)  # a vertical path: its normal is -x
    np.testing.assert_allclose(band[21:, 0] - mean[::-1, 0], sd, rtol=1e-9)
    pts = rng.multivariate_normal([0.5, 0.4], [[4e-4, 0], [0, 1e-4]], 4000)
    centre, width, height, angle = cluster_ellipse(pts)
    assert centre == pytest.approx([0.5, 0.4], abs=2e-3)
    assert width == pytest.approx(4 * 0.02, rel=0.05) and height == pytest.approx(4 * 0.01, rel=0.05)
    assert abs(math.sin(math.radians(angle))) < 0.1  # the long axis along x


def test_figures_draw_what_they_are_given(tmp_path, default_cfg):
    X, left, right, target = _through_gates(default_cfg, T=3, N=40)
    xy = np.array([right, right + 0.001, right - 0.001, left, left + 0.002])
    labels = np.array(["right_gate"] * 3 + ["left_gate"] * 2)
    panel = {"title": "test", "states": X, "fixation_xy": xy, "fixation_label": labels}
    paths, info = plot_figure2([panel, panel], HALF, tmp_path / "figure2.png")
    assert info["panels"] == [{"bands": 2, "ellipses": 1, "trials": 3}] * 2  # the left gate has < 3 fixations
    assert (tmp_path / "figure2.png").stat().st_size > 0
    leads = {"left": np.array([0.1, np.nan, 0.3]), "right": np.array([0.2, 0.25, 0.15])}
    paths, info = plot_figure2([dict(panel, leads=leads), panel], HALF, tmp_path / "figure2-leads.png")
    assert info["leads"] == 5 and info["panels"][0]["trials"] == 3  # the NaN lead is not drawn
    agg = oc.aggregate(oc.TrialOutcomes(collision=np.zeros(3, bool), collision_s=np.full(3, np.nan),
                                        gates_passed=np.ones((3, 2), bool), gate_crossing_s=np.zeros((3, 2)),
                                        terminal_error=np.zeros((3, 2)), cost=np.ones(3), lead_s=np.zeros((3, 2)),
                                        fixation_orders=[[]] * 3, fixations=[[]] * 3))
    paths, info = plot_outcomes({"belief": agg, "certainty_equivalent": agg}, None, tmp_path / "outcomes.png")
    assert info["bars"] == 8 and paths == [str(tmp_path / "outcomes.png")]
