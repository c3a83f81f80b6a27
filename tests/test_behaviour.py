"""The behaviour of the solved model against what the paper reports (issue 5).

All solves run on the coarse grid tau = 0.04 s, N = 75 (the same 3 s as the default's tau = 0.02 s,
N = 150, which shows the same order, fixation places and leads: README, Behaviour), through the
pipeline with the default search.  About 5 searches of 5-20 s each.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image, ImageSequence

from eyehand_casadi.config import load_config
from eyehand_casadi.pipeline import run_solve

from figures import assert_plane_shows, assert_time_shows, assert_uncertainty_shows, capture_figures

ROOT = Path(__file__).resolve().parent.parent
REGIMES = ROOT / "configs" / "regimes"
COARSE = ["horizon.tau=0.04", "horizon.N=75", "solver.verbose=0", "horizon.refine_levels=0"]  # the search's own step


def solve(tmp_dir: Path, cache_dir, path=None, overrides=(), animate=False):
    cfg = load_config(path, COARSE + list(overrides) + [
        f"output.dir={tmp_dir}", f"output.animate={'true' if animate else 'false'}"])
    run = run_solve(cfg, str(path) if path else None, echo=lambda m: None)
    return cfg, run


def half_widths(cfg) -> dict[str, float]:
    out = {}
    for gate in ("left", "right"):
        (x1, y1), (x2, y2) = cfg["scene"]["gates"][gate]
        out[gate] = 0.5 * math.hypot(x2 - x1, y2 - y1)
    return out


def without_start(order):
    order = list(order)
    while order and order[0] == "start":
        order.pop(0)
    return order


def mirrored_overrides(cfg) -> list[str]:
    """x -> 1 - x for the whole scene; the left hand and gate take the right ones' mirror images."""
    sc = cfg["scene"]

    def m(p):
        return [round(1.0 - p[0], 10), p[1]]

    def gate(obstacles):
        return sorted((m(p) for p in obstacles), key=lambda p: p[0])

    return [f"scene.hand1_start={m(sc['hand2_start'])}", f"scene.hand2_start={m(sc['hand1_start'])}",
            f"scene.gaze_start={m(sc['gaze_start'])}", f"scene.target={m(sc['target'])}",
            f"scene.gates.left={gate(sc['gates']['right'])}", f"scene.gates.right={gate(sc['gates']['left'])}"]


@pytest.fixture(scope="module")
def default_figures():
    """The figures of the default run, as drawn (filled by default_run)."""
    return {}


@pytest.fixture(scope="module")
def default_run(tmp_path_factory, cache_dir, default_figures):
    out = tmp_path_factory.mktemp("behaviour-default")
    with pytest.MonkeyPatch.context() as mp:
        capture_figures(mp, default_figures)
        cfg, run = solve(out, cache_dir, animate=True)
    return cfg, run


@pytest.fixture(scope="module")
def regime(tmp_path_factory, cache_dir):
    cache = {}

    def get(name):
        if name not in cache:
            out = tmp_path_factory.mktemp(f"regime-{name}")
            cache[name] = solve(out, cache_dir, REGIMES / f"{name}.yaml")[1].summary
        return cache[name]

    return get


# ---------------------------------------------------------------- the default scene (figure 1)
def test_default_fixates_first_gate_then_second_gate_then_target(default_run):
    cfg, run = default_run
    s = run.summary
    assert run.result.status == "converged"
    # the right gate is lower: the right hand reaches it first (figure 1)
    assert without_start(s["fixation_order"]) == ["right_gate", "left_gate", "target"]
    assert all(s["gates_passed"].values())
    # saccadic plan markedly cheaper than the still eye (the trap of docs/model.md)
    plain = next(st for st in s["starts"] if st["name"] == "plain")
    assert s["cost"] < 0.8 * plain["cost"]


def test_default_fixations_lie_between_each_gates_obstacles(default_run):
    cfg, run = default_run
    half = half_widths(cfg)
    fix = run.summary["fixations"]
    for gate in ("left", "right"):
        on_gate = [f for f in fix if f["label"] == f"{gate}_gate"]
        assert on_gate, f"no fixation on the {gate} gate"
        for f in on_gate:
            # distance to the gate's midpoint within its half-width: between the two obstacles
            assert f["distance"] <= half[gate], (gate, f)


def test_default_gaze_leaves_the_first_gate_100_to_300_ms_before_its_hand(default_run):
    cfg, run = default_run
    lead = run.summary["gaze_lead_s"]["right"]
    assert lead["lead_s"] is not None
    assert 0.1 <= lead["lead_s"] <= 0.3, lead
    # the gaze leaves before the hand passes, i.e. it is not waiting for the hand
    assert lead["gaze_leaves_s"] < lead["hand_passes_s"]


def test_mirrored_scene_mirrors_the_fixation_order(default_run, tmp_path, cache_dir):
    cfg, run = default_run
    mcfg, mrun = solve(tmp_path, cache_dir, overrides=mirrored_overrides(cfg))
    assert mcfg["scene"]["gates"]["left"][0][1] < mcfg["scene"]["gates"]["right"][0][1]  # left gate lower now
    assert without_start(mrun.summary["fixation_order"]) == ["left_gate", "right_gate", "target"]
    assert without_start(run.summary["fixation_order"]) == ["right_gate", "left_gate", "target"]
    # the mirror image of the plan, so the same cost and the mirrored leads
    assert mrun.summary["cost"] == pytest.approx(run.summary["cost"], rel=1e-3)
    assert mrun.summary["gaze_lead_s"]["left"]["lead_s"] == pytest.approx(
        run.summary["gaze_lead_s"]["right"]["lead_s"], abs=0.05)


# ---------------------------------------------------------------- section 4 regimes
def test_small_sigma_o_inhibits_the_saccades_to_the_gates(default_run, regime):
    d = default_run[1].summary
    assert d["saccades"] >= 3 and {"left_gate", "right_gate"} <= set(d["fixation_order"])
    s = regime("small_sigma_o")
    # peripheral vision is good enough for the gates: no gate is fixated, fewer saccades (what is
    # left is at most the one to the target, whose variance the large target weight still prices)
    assert not {"left_gate", "right_gate"} & set(s["fixation_order"]), s["fixation_order"]
    assert s["saccades"] <= 1 < d["saccades"]
    assert s["cost"] < d["cost"]  # good peripheral vision is cheaper


def test_large_sigma_c_keeps_the_gaze_on_a_gate_until_its_hand_passes(default_run, regime):
    d = default_run[1].summary["gaze_lead_s"]
    s = regime("sigma_c_large")
    assert without_start(s["fixation_order"]) == ["right_gate", "left_gate", "target"]
    for gate in ("left", "right"):
        assert d[gate]["lead_s"] >= 0.1
        assert s["gaze_lead_s"][gate]["lead_s"] is not None
        assert s["gaze_lead_s"][gate]["lead_s"] < 0.1, (gate, s["gaze_lead_s"][gate])


def test_too_small_target_weight_misses_the_target(default_run, regime):
    assert max(default_run[1].summary["terminal_error"].values()) < 0.01
    s = regime("small_target_weight")
    assert min(s["terminal_error"].values()) > 0.05


# ---------------------------------------------------------------- figures and the movie
def _rgb(path):
    return np.asarray(Image.open(path).convert("RGB"), dtype=float)


def _count_colour(img, rgb, tol=40.0):
    return int((np.abs(img - np.asarray(rgb, dtype=float)).sum(axis=-1) < tol).sum())


BLUE, RED, BLACK = (31, 119, 180), (214, 39, 40), (0, 0, 0)  # tab:blue (left hand), tab:red (right hand)


def test_figures_are_written_and_show_the_solution(default_run, default_figures):
    cfg, run = default_run
    out = Path(run.out_dir)
    s = run.summary
    for name in ("plane", "time", "uncertainty", "convergence"):
        p = out / f"{name}.png"
        assert p.is_file() and p.stat().st_size > 10_000, p
        assert _rgb(p).std() > 5.0  # not a blank canvas
    # what was drawn is the saved solution: paths, obstacles, fixation markers and bars, variances
    with np.load(out / "solution.npz") as z:
        t, mean, variance = z["t"], z["mean"], z["variance"]
    fix = s["fixations"]
    assert len(fix) >= 3  # the two gates and the target
    assert_plane_shows(default_figures["plane"], mean, fix)
    assert_time_shows(default_figures["time"], t, mean, fix)
    assert_uncertainty_shows(default_figures["uncertainty"], t, variance)
    # each marker sits where the gaze rests during that fixation (read against the saved gaze path):
    # at its mean over the fixation, and the gaze stays inside the fovea around it
    markers = default_figures["plane"].axes[0].collections[0].get_offsets()
    for (x, y), f in zip(markers, fix):
        inside = (t >= f["start_s"] - 1e-9) & (t <= f["end_s"] + 1e-9)
        gaze = mean[inside, 4:6]
        np.testing.assert_allclose([x, y], gaze.mean(axis=0), rtol=0, atol=1e-12)
        assert np.max(np.hypot(gaze[:, 0] - x, gaze[:, 1] - y)) < cfg["model"]["eta"], f
    # the convergence figure: the best start's cost history
    conv = default_figures["convergence"].axes[0].get_lines()[0].get_ydata()
    np.testing.assert_allclose(conv, run.result.cost_history, rtol=1e-15)
    assert conv[-1] == pytest.approx(s["cost"], rel=1e-12)


def test_movie_is_written_and_moves(default_run):
    cfg, run = default_run
    p = Path(run.out_dir) / "movie.gif"
    assert p.is_file() and p.stat().st_size > 10_000
    with Image.open(p) as im:
        frames = [np.asarray(f.convert("RGB"), dtype=float) for f in ImageSequence.Iterator(im)]
    from eyehand_casadi.analysis.animation import DEFAULT_MAX_FRAMES
    assert len(frames) == min(DEFAULT_MAX_FRAMES, cfg["horizon"]["N"] + 1)
    first, middle, last = frames[0], frames[len(frames) // 2], frames[-1]
    assert first.std() > 5.0
    assert np.abs(last - first).mean() > 0.5 and np.abs(middle - first).mean() > 0.5  # things move
    # the hands' paths grow: more hand-coloured pixels at the end than at the start
    assert _count_colour(last, BLUE) > _count_colour(first, BLUE)
    assert _count_colour(last, RED) > _count_colour(first, RED)
