"""Tests of the analysis layer on synthetic traces whose answers are known by construction."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from PIL import Image, ImageSequence

from eyehand_casadi.analysis import (animate, analyse, detect_fixations, frame_indices,
                                     plot_convergence, plot_plane, plot_time, plot_uncertainty)
from eyehand_casadi.analysis import animation as animation_module
from eyehand_casadi.model import layout

from figures import assert_plane_shows, assert_time_shows, assert_uncertainty_shows, capture_figures

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
N, TAU = 150, 0.02
T = np.arange(N + 1) * TAU  # 0 .. 3 s

# The synthetic scene (scene widths): the right gate is lower, so the right hand reaches it first.
OBST = {1: (0.25, 0.50), 2: (0.35, 0.50), 3: (0.65, 0.35), 4: (0.75, 0.35)}
LEFT_GATE = (0.30, 0.50)   # midpoint of obstacles 1, 2; width 0.1
RIGHT_GATE = (0.70, 0.35)  # midpoint of obstacles 3, 4; width 0.1
TARGET = (0.50, 0.90)
GAZE_START = (0.50, 0.50)
HAND1_START, HAND2_START = (0.20, 0.10), (0.80, 0.10)
K_RIGHT_PASS, K_LEFT_PASS = 60, 100  # samples at which each hand is at its gate's midpoint
HAND2_END = (TARGET[0] + 0.03, TARGET[1] - 0.04)  # hand2 ends 0.05 from the target
# gaze: start, then (jump interval k -> new point): lands on sample k+1
GAZE_SCHEDULE = ((20, RIGHT_GATE), (45, LEFT_GATE), (90, TARGET))


def polyline(points, knots):
    """(N+1, 2) positions moving at constant speed between points[i] at samples knots[i]."""
    pts = np.asarray(points, dtype=float)
    k = np.arange(N + 1)
    return np.column_stack([np.interp(k, knots, pts[:, 0]), np.interp(k, knots, pts[:, 1])])


def piecewise_constant(start, schedule):
    """Gaze at `start`, jumping to schedule[j][1] during interval schedule[j][0]."""
    g = np.tile(np.asarray(start, dtype=float), (N + 1, 1))
    for k, p in schedule:
        g[k + 1 :] = p
    return g


def make_solution(schedule=GAZE_SCHEDULE, hand2_via=RIGHT_GATE, gaze=None):
    """A solution dict with straight-line hand paths through the gates (N = 150, tau = 0.02)."""
    mean = np.zeros((N + 1, layout.NX_MEAN))
    mean[:, layout.HAND1 : layout.HAND1 + 2] = polyline(
        [HAND1_START, LEFT_GATE, TARGET], [0, K_LEFT_PASS, N])
    mean[:, layout.HAND2 : layout.HAND2 + 2] = polyline(
        [HAND2_START, hand2_via, HAND2_END], [0, K_RIGHT_PASS, N])
    mean[:, layout.GAZE : layout.GAZE + 2] = (piecewise_constant(GAZE_START, schedule)
                                              if gaze is None else gaze)
    mean[:, layout.K] = 0.5
    mean[:, layout.TARGET : layout.TARGET + 2] = TARGET
    for j, io in enumerate(layout.OBSTACLES):
        mean[:, io : io + 2] = OBST[j + 1]
    variance = np.empty((N + 1, layout.N_UNCERTAIN))
    for e in range(layout.N_ELEMENTS):
        base = 1e-4 if e in layout.ELEMENT_OF_HAND else 1e-2
        variance[:, 2 * e : 2 * e + 2] = (base * np.exp(-T * (e + 1) / 3.0))[:, None]
    return {"t": T.copy(), "mean": mean, "variance": variance,
            "controls": np.hstack([np.diff(mean[:, c : c + 2], axis=0)
                                   for c in (layout.HAND1, layout.HAND2, layout.GAZE)])}


def mirror(sol):
    """x -> 1 - x, and swap the hands and the gates (obstacles 1,2 <-> 3,4) to keep the roles."""
    mean = sol["mean"].copy()
    xs = [layout.HAND1, layout.HAND2, layout.GAZE, layout.TARGET, *layout.OBSTACLES]
    mean[:, xs] = 1.0 - mean[:, xs]
    perm = np.arange(layout.NX_MEAN)
    o1, o2, o3, o4 = layout.OBSTACLES
    for a, b in ((layout.HAND1, layout.HAND2), (o1, o4), (o2, o3)):
        perm[[a, a + 1, b, b + 1]] = [b, b + 1, a, a + 1]
    mean = mean[:, perm]
    vperm = np.arange(layout.N_UNCERTAIN)
    for a, b in ((0, 1), (3, 6), (4, 5)):  # element swaps: hand1<->hand2, obst1<->4, obst2<->3
        vperm[[2 * a, 2 * a + 1, 2 * b, 2 * b + 1]] = [2 * b, 2 * b + 1, 2 * a, 2 * a + 1]
    u = sol["controls"].copy()
    u[:, [0, 2, 4]] *= -1.0
    u = u[:, [2, 3, 0, 1, 4, 5]]
    return {"t": sol["t"].copy(), "mean": mean, "variance": sol["variance"][:, vperm],
            "controls": u}


# ---------------------------------------------------------------- fixation detection
def test_piecewise_constant_trace_gives_exact_fixations():
    pts = [(0.5, 0.5), (0.7, 0.35), (0.3, 0.5), (0.31, 0.52), (0.5, 0.9)]
    jumps = [20, 45, 70, 90]  # interval index of each jump
    g = piecewise_constant(pts[0], list(zip(jumps, pts[1:])))
    fix, sac = detect_fixations(T, g)
    starts = [0] + [k + 1 for k in jumps]
    ends = jumps + [N]
    assert [(f.start_index, f.end_index) for f in fix] == list(zip(starts, ends))
    for f, p, a, b in zip(fix, pts, starts, ends):
        assert (f.x, f.y) == pytest.approx(p, abs=1e-14)
        assert f.start_s == pytest.approx(T[a], abs=1e-14)
        assert f.end_s == pytest.approx(T[b], abs=1e-14)
        assert f.duration_s == pytest.approx(T[b] - T[a], abs=1e-14)
    assert [(s.start_index, s.end_index) for s in sac] == [(k, k + 1) for k in jumps]
    amps = [math.dist(p, q) for p, q in zip(pts[:-1], pts[1:])]
    assert [s.amplitude for s in sac] == pytest.approx(amps, abs=1e-14)


def test_multistep_saccade_with_noise_is_one_saccade():
    rng = np.random.default_rng(0)
    a, b = np.array([0.5, 0.5]), np.array([0.7, 0.35])
    k = 60  # the saccade takes intervals 60, 61, 62: samples 61, 62 are in flight
    g = np.tile(a, (N + 1, 1))
    g[k + 1], g[k + 2] = a + (b - a) / 3, a + 2 * (b - a) / 3
    g[k + 3 :] = b
    g = g + rng.normal(0.0, 1e-4, g.shape)  # noise speed ~ 1e-2 scene widths/s, far below 1
    fix, sac = detect_fixations(T, g)
    assert [(f.start_index, f.end_index) for f in fix] == [(0, k), (k + 3, N)]
    for f in fix:
        assert (f.x, f.y) == pytest.approx(g[f.start_index : f.end_index + 1].mean(axis=0),
                                           abs=1e-15)
    assert (fix[0].x, fix[0].y) == pytest.approx(a, abs=1e-4)
    assert (fix[1].x, fix[1].y) == pytest.approx(b, abs=1e-4)
    assert len(sac) == 1
    assert (sac[0].start_index, sac[0].end_index) == (k, k + 3)
    assert sac[0].amplitude == pytest.approx(np.linalg.norm(g[k + 3] - g[k]), abs=1e-15)


def test_short_pause_inside_a_saccade_is_not_a_fixation():
    # jump, hold 2 samples (one slow interval, 0.02 s < min_duration 0.05 s), jump again
    g = piecewise_constant((0.5, 0.5), [(50, (0.6, 0.5)), (51, (0.7, 0.5))])
    fix, sac = detect_fixations(T, g)
    assert [(f.start_index, f.end_index) for f in fix] == [(0, 50), (52, N)]
    assert len(sac) == 1 and (sac[0].start_index, sac[0].end_index) == (50, 52)
    # with a held stretch of 4 intervals (0.08 s) it is a fixation and there are two saccades
    g = piecewise_constant((0.5, 0.5), [(50, (0.6, 0.5)), (55, (0.7, 0.5))])
    fix, sac = detect_fixations(T, g)
    assert [(f.start_index, f.end_index) for f in fix] == [(0, 50), (51, 55), (56, N)]
    assert len(sac) == 2


def test_slow_motion_is_not_a_saccade():
    # pursuit-like drift at 0.3 scene widths/s, then a saccade
    g = np.zeros((N + 1, 2))
    g[:, 0] = 0.2 + 0.3 * T
    g[100:, 0] += 0.2
    fix, sac = detect_fixations(T, g)
    assert [(f.start_index, f.end_index) for f in fix] == [(0, 99), (100, N)]
    assert len(sac) == 1
    # a lower threshold than the drift speed makes every interval fast: no fixation at all
    fix, sac = detect_fixations(T, g, velocity_threshold=0.2)
    assert fix == [] and len(sac) == 1 and (sac[0].start_index, sac[0].end_index) == (0, N)


def test_default_threshold_separates_the_models_saccades_from_pursuit():
    """What the default threshold is for (fixations.py): the solutions' saccades glide at about
    0.9 scene widths/s and must be saccades; pursuit of a hand at up to 1.5 x its mean 0.3 scene
    widths/s must stay inside a fixation."""
    for speed, saccade in ((0.9, True), (0.45, False)):
        g = np.tile([0.3, 0.5], (N + 1, 1))
        g[50:60, 0] += speed * TAU * np.arange(1, 11)  # 10 intervals at `speed`
        g[60:, 0] = g[59, 0]
        fix, sac = detect_fixations(T, g)
        if saccade:
            assert [(f.start_index, f.end_index) for f in fix] == [(0, 49), (59, N)] and len(sac) == 1
        else:
            assert [(f.start_index, f.end_index) for f in fix] == [(0, N)] and sac == []


# ---------------------------------------------------------------- labelling and timing
def test_order_labels_and_gaze_lead():
    m = analyse(make_solution())
    json.dumps(m)  # JSON-friendly
    assert m["fixation_order"] == ["start", "right_gate", "left_gate", "target"]
    assert [f["label"] for f in m["fixations"]] == ["start", "right_gate", "left_gate", "target"]
    assert [f["distance"] for f in m["fixations"]] == pytest.approx([0.0] * 4, abs=1e-12)
    assert m["saccades"] == 3
    # by construction: the gaze jumps during interval k (leaves at t[k]); hands pass at their knots
    k_right, k_left = GAZE_SCHEDULE[1][0], GAZE_SCHEDULE[2][0]
    lead = m["gaze_lead_s"]
    assert lead["right"]["gaze_leaves_s"] == pytest.approx(k_right * TAU, abs=1e-12)
    assert lead["right"]["hand_passes_s"] == pytest.approx(K_RIGHT_PASS * TAU, abs=1e-9)
    assert lead["right"]["lead_s"] == pytest.approx((K_RIGHT_PASS - k_right) * TAU, abs=1e-9)
    assert lead["left"]["gaze_leaves_s"] == pytest.approx(k_left * TAU, abs=1e-12)
    assert lead["left"]["hand_passes_s"] == pytest.approx(K_LEFT_PASS * TAU, abs=1e-9)
    assert lead["left"]["lead_s"] == pytest.approx((K_LEFT_PASS - k_left) * TAU, abs=1e-9)
    assert m["gates_passed"] == {"left": True, "right": True}
    assert m["terminal_error"]["hand1"] == pytest.approx(0.0, abs=1e-12)
    assert m["terminal_error"]["hand2"] == pytest.approx(0.05, abs=1e-12)


def test_gate_never_fixated_gives_none_and_gaze_staying_gives_negative_lead():
    # never looks at the left gate; stays on the right gate until 0.3 s after the right hand passed
    k_stay = K_RIGHT_PASS + 15
    m = analyse(make_solution(schedule=((20, RIGHT_GATE), (k_stay, TARGET))))
    assert m["fixation_order"] == ["start", "right_gate", "target"]
    assert m["gaze_lead_s"]["left"]["gaze_leaves_s"] is None
    assert m["gaze_lead_s"]["left"]["lead_s"] is None
    assert m["gaze_lead_s"]["right"]["lead_s"] == pytest.approx((K_RIGHT_PASS - k_stay) * TAU,
                                                                abs=1e-9)


def test_gaze_leaves_uses_the_last_gate_fixation_before_the_hand_passes():
    # right gate fixated twice: before the right hand passes (leaves at t[40]) and again after
    sched = ((20, RIGHT_GATE), (40, LEFT_GATE), (K_RIGHT_PASS + 10, RIGHT_GATE), (90, TARGET))
    m = analyse(make_solution(schedule=sched))
    assert m["fixation_order"] == ["start", "right_gate", "left_gate", "right_gate", "target"]
    assert m["gaze_lead_s"]["right"]["gaze_leaves_s"] == pytest.approx(40 * TAU, abs=1e-12)
    assert m["gaze_lead_s"]["right"]["lead_s"] == pytest.approx((K_RIGHT_PASS - 40) * TAU,
                                                                abs=1e-9)


def test_mirrored_scene_mirrors_the_order():
    sol = make_solution()
    m, mm = analyse(sol), analyse(mirror(sol))
    swap = {"left_gate": "right_gate", "right_gate": "left_gate"}
    assert mm["fixation_order"] == ["start", "left_gate", "right_gate", "target"]
    assert mm["fixation_order"] == [swap.get(x, x) for x in m["fixation_order"]]
    for side, other in (("left", "right"), ("right", "left")):
        for key in ("gaze_leaves_s", "hand_passes_s", "lead_s"):
            assert mm["gaze_lead_s"][side][key] == pytest.approx(m["gaze_lead_s"][other][key],
                                                                 abs=1e-9)
    assert mm["terminal_error"]["hand1"] == pytest.approx(m["terminal_error"]["hand2"], abs=1e-12)


def test_hand_going_around_its_gate_does_not_pass():
    m = analyse(make_solution(hand2_via=(0.85, 0.35)))  # right of obstacle 4 (x = 0.75)
    assert m["gates_passed"] == {"left": True, "right": False}
    assert m["gate_crossings"]["right"]["x"] == pytest.approx(0.85, abs=1e-9)


def test_max_hand_step_flags_a_jump():
    sol = make_solution()
    m = analyse(sol)
    # straight segments at constant speed: step = segment length / its number of steps
    segs = [(HAND1_START, LEFT_GATE, K_LEFT_PASS), (LEFT_GATE, TARGET, N - K_LEFT_PASS),
            (HAND2_START, RIGHT_GATE, K_RIGHT_PASS), (RIGHT_GATE, HAND2_END, N - K_RIGHT_PASS)]
    expected = max(math.dist(p, q) / n for p, q, n in segs)
    mh = m["max_hand_step"]
    assert mh["value"] == pytest.approx(expected, rel=1e-12)
    assert mh["gate_width"] == pytest.approx(0.1, abs=1e-12)
    assert mh["ratio"] == pytest.approx(expected / 0.1, rel=1e-12)
    assert mh["tunnelling"] is False
    # a deliberate jump of 0.12 upward for hand1 across its gate line
    k = K_LEFT_PASS - 2
    h1 = sol["mean"][:, layout.HAND1 : layout.HAND1 + 2]
    step_before = h1[k + 1] - h1[k]
    sol["mean"][k + 1 :, layout.HAND1 + 1] += 0.12
    mj = analyse(sol)["max_hand_step"]
    value = float(np.linalg.norm(step_before + [0.0, 0.12]))
    assert (mj["hand"], mj["index"]) == ("hand1", k)
    assert mj["value"] == pytest.approx(value, rel=1e-12)
    assert mj["ratio"] == pytest.approx(value / 0.1, rel=1e-12)
    assert mj["ratio"] > 1.0 and mj["tunnelling"] is True
    assert analyse(sol, gate_width=0.5)["max_hand_step"]["ratio"] == pytest.approx(value / 0.5,
                                                                                   rel=1e-12)


def test_min_obstacle_distance_finds_the_close_approach():
    sol = make_solution()
    k = 37
    sol["mean"][k, layout.HAND1 : layout.HAND1 + 2] = np.array(OBST[2]) + [0.0, 0.004]
    d = analyse(sol)["min_obstacle_distance"]
    assert (d["hand"], d["obstacle"], d["index"]) == ("hand1", "obstacle2", k)
    assert d["value"] == pytest.approx(0.004, abs=1e-12)
    assert d["time_s"] == pytest.approx(k * TAU, abs=1e-12)


def test_pursuit_fraction_and_hand_speed():
    base = analyse(make_solution())
    assert base["pursuit_fraction"] == 0.0
    # gaze rides 0.01 to the right of the right hand from sample 20 to sample 60 (40 intervals)
    sol = make_solution()
    g = sol["mean"][:, layout.GAZE : layout.GAZE + 2]
    g[20:61] = sol["mean"][20:61, layout.HAND2 : layout.HAND2 + 2] + [0.01, 0.0]
    g[61:] = TARGET
    m = analyse(sol)
    assert m["pursuit_fraction"] == pytest.approx(40 * TAU / (N * TAU), abs=1e-12)
    assert m["pursuit"]["by_hand"]["hand1"] == 0.0
    # speed of the right hand: 0.2 s window around its crossing = 5 steps of each segment
    s1 = math.dist(HAND2_START, RIGHT_GATE) / (K_RIGHT_PASS * TAU)
    s2 = math.dist(RIGHT_GATE, HAND2_END) / ((N - K_RIGHT_PASS) * TAU)
    hs = base["hand_speed_between_obstacles"]["right"]
    assert hs["window_mean_speed"] == pytest.approx(0.5 * (s1 + s2), rel=1e-9)
    overall = (math.dist(HAND2_START, RIGHT_GATE) + math.dist(RIGHT_GATE, HAND2_END)) / (N * TAU)
    assert hs["overall_mean_speed"] == pytest.approx(overall, rel=1e-9)
    assert hs["ratio"] == pytest.approx(0.5 * (s1 + s2) / overall, rel=1e-9)


# ---------------------------------------------------------------- figures and movie
def _assert_png(path):
    with open(path, "rb") as fh:
        assert fh.read(8) == PNG_MAGIC
    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        assert im.size[0] > 100 and im.size[1] > 100


def test_figures_show_the_paths_and_fixations_where_the_solution_puts_them(tmp_path, monkeypatch):
    sol = make_solution()
    m = analyse(sol)
    drawn = capture_figures(monkeypatch)
    # the fixations of the synthetic gaze, by construction: start, right gate, left gate, target
    known = [GAZE_START, RIGHT_GATE, LEFT_GATE, TARGET]
    np.testing.assert_allclose([(f["x"], f["y"]) for f in m["fixations"]], known, rtol=0, atol=1e-12)
    paths, _ = plot_plane(sol, m, tmp_path / "plane.png")
    _assert_png(paths[0])
    assert_plane_shows(drawn["plane"], sol["mean"], m["fixations"])
    np.testing.assert_allclose(drawn["plane"].axes[0].collections[0].get_offsets(), known, atol=1e-12)
    paths, _ = plot_time(sol, m, tmp_path / "time")
    _assert_png(paths[0])
    assert_time_shows(drawn["time"], T, sol["mean"], m["fixations"])
    # the bars start where the gaze lands: one sample after each jump interval
    bars = [c for c in drawn["time"].axes[0].collections if c.get_label() == "fixations"][0]
    starts = [seg[0][0] for seg in bars.get_segments()]
    assert starts == pytest.approx([0.0] + [(k + 1) * TAU for k, _ in GAZE_SCHEDULE], abs=1e-12)
    # dotted lines where each hand passes its gate
    crossings = sorted(ln.get_xdata()[0] for ln in drawn["time"].axes[0].get_lines() if ln.get_linestyle() == ":")
    assert crossings == pytest.approx([K_RIGHT_PASS * TAU, K_LEFT_PASS * TAU], abs=1e-9)
    paths, _ = plot_uncertainty(sol, m, tmp_path / "uncertainty", formats=("png", "pdf"))
    assert [p[-3:] for p in paths] == ["png", "pdf"]
    _assert_png(paths[0])
    with open(paths[1], "rb") as fh:
        assert fh.read(5) == b"%PDF-"
    assert_uncertainty_shows(drawn["uncertainty"], T, sol["variance"])
    # one shaded span per fixation over its duration
    spans = [(p.get_x(), p.get_x() + p.get_width()) for p in drawn["uncertainty"].axes[0].patches]
    np.testing.assert_allclose(spans, [(f["start_s"], f["end_s"]) for f in m["fixations"]], rtol=0, atol=1e-12)
    # fewer fixations: fewer markers, at the remaining places
    m2 = analyse(make_solution(schedule=((20, RIGHT_GATE), (90, TARGET))))
    plot_plane(sol, m2, tmp_path / "plane2")
    np.testing.assert_allclose(drawn["plane2"].axes[0].collections[0].get_offsets(),
                               [GAZE_START, RIGHT_GATE, TARGET], atol=1e-12)
    # without formats, a .pdf path gives a PDF
    paths, _ = plot_convergence([1.0], [1.0], tmp_path / "conv.pdf")
    with open(paths[0], "rb") as fh:
        assert paths[0].endswith("conv.pdf") and fh.read(5) == b"%PDF-"
    # only the final files remain: the temporary files were moved
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "conv.pdf", "plane.png", "plane2.png", "time.png", "uncertainty.pdf", "uncertainty.png"]


def test_convergence_plot_draws_the_histories(tmp_path, monkeypatch):
    drawn = capture_figures(monkeypatch)
    paths, _ = plot_convergence([10.0, 5.0, 2.0, 1.9], [1.0, 0.1, 1e-3, 0.0], tmp_path / "c1")
    _assert_png(paths[0])
    ax_c, ax_g = drawn["c1"].axes
    np.testing.assert_array_equal(ax_c.get_lines()[0].get_xydata(), [[0, 10.0], [1, 5.0], [2, 2.0], [3, 1.9]])
    np.testing.assert_array_equal(ax_g.get_lines()[0].get_xydata(), [[0, 1.0], [1, 0.1], [2, 1e-3]])  # 0 left out
    assert ax_c.get_yscale() == "log" and ax_g.get_yscale() == "log"
    paths, _ = plot_convergence([], None, tmp_path / "c2")
    _assert_png(paths[0])
    ax_c, ax_g = drawn["c2"].axes
    assert ax_c.get_lines() == [] and ax_g.get_lines() == []
    assert "no cost history" in [x.get_text() for x in ax_c.texts]
    paths, _ = plot_convergence([-3.0], [float("nan")], tmp_path / "c3")
    _assert_png(paths[0])
    ax_c, ax_g = drawn["c3"].axes
    np.testing.assert_array_equal(ax_c.get_lines()[0].get_xydata(), [[0, -3.0]])
    assert ax_c.get_yscale() == "linear" and ax_g.get_lines() == []


def test_animation_gif_has_the_expected_frames(tmp_path):
    sol = make_solution()
    path, info = animate(sol, tmp_path / "movie.gif", max_frames=12)
    with Image.open(path) as im:
        assert im.format == "GIF"
        frames = [np.asarray(f.convert("RGB"), dtype=float) for f in ImageSequence.Iterator(im)]
    assert len(frames) == 12 == info["n_frames"]
    # consecutive frames differ: the hands and the gaze move in every interval of the synthetic plan
    assert all(np.abs(b - a).mean() > 0.01 for a, b in zip(frames, frames[1:]))
    assert info["frame_indices"][0] == 0 and info["frame_indices"][-1] == N
    assert [p.name for p in tmp_path.iterdir()] == ["movie.gif"]


def test_frame_subsampling_and_movie_format_errors(tmp_path, monkeypatch):
    idx = frame_indices(N + 1)  # default: at most 100
    assert idx.size == 100 and idx[0] == 0 and idx[-1] == N and np.all(np.diff(idx) > 0)
    assert np.array_equal(frame_indices(40), np.arange(40))
    assert np.array_equal(frame_indices(N + 1, None), np.arange(N + 1))
    monkeypatch.setattr(animation_module.shutil, "which", lambda name: None)
    with pytest.raises(RuntimeError, match="ffmpeg"):
        animate(make_solution(), tmp_path / "movie.mp4", max_frames=3)
    with pytest.raises(ValueError, match="gif"):
        animate(make_solution(), tmp_path / "movie.avi", max_frames=3)
    assert list(tmp_path.iterdir()) == []


def test_solution_loaded_from_npz_gives_the_same_analysis(tmp_path):
    sol = make_solution()
    np.savez(tmp_path / "solution.npz", **sol, fovea_radius=0.05)
    with np.load(tmp_path / "solution.npz") as npz:
        m = analyse(npz)
    ref = analyse(sol, fovea_radius=0.05)
    assert m["parameters"]["fovea_radius"] == 0.05
    assert json.dumps(m, sort_keys=True) == json.dumps(ref, sort_keys=True)
