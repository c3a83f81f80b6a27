"""The human-data path (eyehand_casadi.recordings, eyehand-data): the reader's errors, the event
analysis against synthetic data with known events, the model through the data path against the
plan analysis, and the coverage of the comparison's intervals.

The data are synthetic (recordings.synthetic: a scripted agent, not the model)."""
from __future__ import annotations

import dataclasses
import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from eyehand_casadi.analysis import analyse
from eyehand_casadi.cli_data import data_main
from eyehand_casadi.config import load_config
from eyehand_casadi.pipeline.settings import recording_settings, scene
from eyehand_casadi.recordings import events, synthetic
from eyehand_casadi.recordings.compare import model_result
from eyehand_casadi.recordings.format import read_metadata
from eyehand_casadi.runs import read_solution
from eyehand_casadi.simulation.outcomes import wilson_interval

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "synthetic_subjects"
MODEL_RUN = ROOT / "examples" / "model_default"


@pytest.fixture(scope="module")
def settings():
    return recording_settings(load_config(None))


@pytest.fixture(scope="module")
def m0():
    return scene(load_config(None)).initial_mean()


@pytest.fixture(scope="module")
def plan():
    return read_solution(MODEL_RUN / "solution.npz", "run", {}, ("t", "mean"))


# ------------------------------------------------------------------------------------------------
# The reader's errors: one line, exit 2, naming file, row and column; nothing written
# ------------------------------------------------------------------------------------------------
@pytest.fixture
def small_set(tmp_path):
    """A one-subject, two-trial synthetic data set as CSV in tmp_path/data, at 250 Hz."""
    out = tmp_path / "data"
    assert data_main(["synthesize", "--out", str(out), "--subjects", "1", "--trials", "2", "--rate", "250",
                      "--format", "csv", "--scene", f"default={ROOT / 'configs' / 'default.yaml'}"]) == 0
    return out


def _edit(data: Path, change):
    path = data / "synthetic_samples.csv"
    df = pd.read_csv(path)
    df = change(df)
    df.to_csv(path, index=False)


def _set(df, row, col, value):
    df = df.astype({col: object}) if isinstance(value, str) else df
    df.loc[row - 1, col] = value
    return df


BAD_SAMPLES = {
    "missing column": (lambda df: df.drop(columns=["right_y"]), ("column right_y", "missing")),
    "non-monotone time": (lambda df: _set(df, 11, "t", df.loc[8, "t"]), ("row 11", "column t", "not increasing")),
    "irregular rate": (lambda df: _set(df, 21, "t", df.loc[20, "t"] + 0.0013), ("row 21", "column t", "irregular rate")),
    "outside the scene": (lambda df: _set(df, 31, "left_x", 1.7), ("row 31", "column left_x", "outside the scene")),
    "unknown scene": (lambda df: _set(df, 41, "scene", "nowhere"), ("row 41", "column scene", "'nowhere'")),
    "not a number": (lambda df: _set(df, 51, "gaze_y", "abc"), ("row 51", "column gaze_y", "expected a number")),
    "scene changes within a trial": (lambda df: df.assign(scene=["default"] * 60 + ["other"] * (len(df) - 60)), ("row 61", "column scene")),
}


@pytest.mark.parametrize("case", sorted(BAD_SAMPLES))
def test_check_names_file_row_and_column_and_exits_2(case, small_set, capsys):
    change, words = BAD_SAMPLES[case]
    if case == "scene changes within a trial":  # a second scene that exists, so only the change is wrong
        meta = yaml.safe_load((small_set / "metadata.yaml").read_text())
        meta["scenes"]["other"] = meta["scenes"]["default"]
        (small_set / "metadata.yaml").write_text(yaml.safe_dump(meta))
    _edit(small_set, change)
    assert data_main(["check", str(small_set)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and "Traceback" not in err
    assert "synthetic_samples.csv" in err
    for w in words:
        assert w in err, (w, err)


BAD_METADATA = {
    "scene config missing": (lambda m: m["scenes"].update(default="../nowhere.yaml"), "scenes.default"),
    "no sampling rate": (lambda m: m.pop("sampling_rate_hz"), "sampling_rate_hz: required"),
    "bad screen": (lambda m: m["screen"].update(distance_cm=-3), "screen.distance_cm"),
    "wrong format": (lambda m: m.update(format="other"), "format"),
}


@pytest.mark.parametrize("case", sorted(BAD_METADATA))
def test_bad_metadata_is_one_line_and_compare_writes_nothing(case, small_set, tmp_path, capsys):
    change, words = BAD_METADATA[case]
    path = small_set / "metadata.yaml"
    meta = yaml.safe_load(path.read_text())
    change(meta)
    path.write_text(yaml.safe_dump(meta))
    out = tmp_path / "cmp"
    assert data_main(["compare", "--data", str(small_set), "--run", str(MODEL_RUN), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "metadata.yaml" in err and words in err, err
    assert not out.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".cmp")]


def test_gaps_are_reported_not_errors(small_set, capsys):
    _edit(small_set, lambda df: df.assign(gaze_x=np.where(df.index.isin(range(100, 130)), np.nan, df.gaze_x)))
    _edit(small_set, lambda df: df.drop(index=range(400, 403)))  # three dropped samples of trial 1
    assert data_main(["check", str(small_set)]) == 0
    out = capsys.readouterr().out
    assert "3 dropped samples" in out
    assert "gaze missing from row 101" in out and "30 samples (120 ms)" in out


def test_a_run_of_another_scene_is_refused(small_set, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(MODEL_RUN, run)
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    cfg["scene"]["target"] = [0.45, 0.9]
    (run / "config.yaml").write_text(yaml.safe_dump(cfg))
    assert data_main(["compare", "--data", str(small_set), "--run", str(run), "--out", str(tmp_path / "cmp")]) == 2
    assert "matches none of the data's scenes" in capsys.readouterr().err
    assert not (tmp_path / "cmp").exists()


def test_eyelink_asc_through_pymovements(tmp_path):
    """An EyeLink ASC trial (gaze in pixels, a blink as '.') and a hands CSV become rows of the
    format: t from 0 in s, the gaze in scene units through the screen's scene_px, the blink NaN."""
    from eyehand_casadi.recordings.read import read_eyelink

    screen = synthetic.EXAMPLE_SCREEN
    px = screen.scene_to_px(np.array([[0.5, 0.5], [0.25, 0.75], [0.6, 0.4]]))
    lines = ["** CONVERTED FROM D:\\x.edf using edfapi 4.2.1", "** DATE: Wed Mar  8 09:25:20 2023",
             "** TYPE: EDF_FILE BINARY EVENT SAMPLE TAGGED", "** VERSION: EYELINK II 1", "**", "",
             "MSG\t1000 DISPLAY_COORDS 0 0 1919 1079", "START\t1000 \tRIGHT\tSAMPLES\tEVENTS",
             "SAMPLES\tGAZE\tRIGHT\tRATE\t 500.00\tTRACKING\tCR\tFILTER\t2"]
    rows = [(1000, px[0]), (1002, px[1]), (1004, None), (1006, px[2])]
    for ms, p in rows:
        lines.append(f"{ms}\t   .\t   .\t    0.0\t...") if p is None else lines.append(f"{ms}\t{p[0]:.1f}\t{p[1]:.1f}\t700.0\t...")
    lines.append("END\t1008 \tSAMPLES\tEVENTS\tRES\t  38.54\t  31.12")
    (tmp_path / "t.asc").write_text("\n".join(lines) + "\n")
    pd.DataFrame({"t": [0.0, 0.01], "left_x": [0.2, 0.3], "left_y": [0.1, 0.2], "right_x": [0.8, 0.7],
                  "right_y": [0.1, 0.3]}).to_csv(tmp_path / "hands.csv", index=False)
    df = read_eyelink(tmp_path / "t.asc", tmp_path / "hands.csv", screen, "P1", 3, "default")
    assert df["t"].tolist() == pytest.approx([0.0, 0.002, 0.004, 0.006])
    assert np.allclose(df[["gaze_x", "gaze_y"]].iloc[[0, 1, 3]].to_numpy(), [[0.5, 0.5], [0.25, 0.75], [0.6, 0.4]], atol=1e-3)
    assert df[["gaze_x", "gaze_y"]].iloc[2].isna().all()
    assert df["left_x"].iloc[3] == pytest.approx(0.2 + 0.1 * 0.6)


# ------------------------------------------------------------------------------------------------
# The event analysis recovers known events of synthetic data
# ------------------------------------------------------------------------------------------------
def _analysed(df, truth, m0, settings, rate):
    out = []
    for tr, (_, g) in zip(truth, df.groupby(["subject", "trial"], sort=False)):
        hands = {"hand1": g[["left_x", "left_y"]].to_numpy(), "hand2": g[["right_x", "right_y"]].to_numpy()}
        out.append((tr, events.analyse_trial(g["t"].to_numpy(), g[["gaze_x", "gaze_y"]].to_numpy(), hands, m0,
                                             synthetic.EXAMPLE_SCREEN, rate, settings)))
    return out


def _amplitude_deg(a, b):
    return float(np.linalg.norm(np.diff(events.to_degrees(np.array([[a["x"], a["y"]], [b["x"], b["y"]]]),
                                                          synthetic.EXAMPLE_SCREEN), axis=0)))


def test_known_events_are_recovered_at_500_hz(m0, settings):
    """Fixation onsets within 2 samples after the primary saccades (>= 5 deg; the corrective 1-3 deg
    ones within 4: their speed is below 30 deg/s for their first and last ~4 ms), offsets within 2
    samples, positions within the landing jitter, leads within 10 ms, the same order."""
    rate, pop = 500.0, synthetic.Population(blinks_per_s=0.0)
    df, truth = synthetic.synthesize({"default": m0}, 4, 6, rate, seed=3, population=pop)
    jitter = pop.jitter_deg / synthetic.EXAMPLE_SCREEN.degrees_per_scene_width()
    primaries = 0
    for tr, got in _analysed(df, truth, m0, settings, rate):
        assert got["fixation_order"] == tr["fixation_order"]
        assert len(got["fixations"]) == len(tr["fixations"])
        for i, (want, f) in enumerate(zip(tr["fixations"], got["fixations"])):
            if i > 0:
                big = _amplitude_deg(tr["fixations"][i - 1], want) >= 5.0
                primaries += big
                assert abs(f["start_s"] - want["start_s"]) * rate <= (2 if big else 4) + 1e-9
            if i < len(tr["fixations"]) - 1:
                assert abs(f["end_s"] - want["end_s"]) * rate <= 4 + 1e-9
                assert abs(f["end_s"] - want["end_s"]) * rate <= 2 + 1e-9 or _amplitude_deg(want, tr["fixations"][i + 1]) < 5
            assert math.dist((f["x"], f["y"]), (want["x"], want["y"])) < jitter
        for gate in ("left", "right"):
            assert abs(got["gaze_lead_s"][gate]["lead_s"] - tr["gaze_lead_s"][gate]["lead_s"]) < 0.010
    assert primaries >= 3 * len(truth)


# I-DT ends a fixation when the window's dispersion passes the threshold (1 deg): a saccade has then
# moved the gaze by about half a degree, ~10 ms after it started, so its leads are short by that much.
@pytest.mark.parametrize("detection, lag_s", [("ivt", (-0.010, 0.010)), ("idt", (-0.015, 0.002))])
def test_blinks_leave_order_and_leads_unchanged(detection, lag_s, m0, settings):
    rate = 500.0
    df, truth = synthetic.synthesize({"default": m0}, 3, 4, rate, seed=4,
                                     population=synthetic.Population(blinks_per_s=1.0))
    assert df["gaze_x"].isna().sum() > 0
    for tr, got in _analysed(df, truth, m0, dataclasses.replace(settings, detection=detection), rate):
        assert got["fixation_order"] == tr["fixation_order"]
        for gate in ("left", "right"):
            error = got["gaze_lead_s"][gate]["lead_s"] - tr["gaze_lead_s"][gate]["lead_s"]
            assert lag_s[0] < error < lag_s[1]


# ------------------------------------------------------------------------------------------------
# The model through the data path: the plan analysis's order and leads
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("rate", [250.0, 500.0, 1000.0])
def test_the_plan_through_the_data_path_gives_the_plan_analysis(rate, plan, m0, settings):
    meta = read_metadata(EXAMPLE)
    meta = type(meta)(**{**meta.__dict__, "sampling_rate_hz": rate})
    planned = analyse(plan)
    got = model_result(plan["t"], plan["mean"], m0, meta, settings)
    assert got["fixation_order"] == planned["fixation_order"] == ["right_gate", "left_gate", "target"]
    for gate in ("left", "right"):
        # the plan's fixation ends at the step its saccade starts; resampled, within 3 tracker samples
        assert abs(got["gaze_lead_s"][gate]["lead_s"] - planned["gaze_lead_s"][gate]["lead_s"]) <= 3 / rate + 1e-9
        assert got["gate_crossings"][gate]["time_s"] == pytest.approx(planned["gate_crossings"][gate]["time_s"], abs=1e-9)


# ------------------------------------------------------------------------------------------------
# Coverage of the comparison's intervals
# ------------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_lead_intervals_cover_the_true_difference(plan, m0, settings):
    """200 seeded synthetic data sets (8 subjects x 3 trials, 250 Hz) whose population mean lead
    differs from the model's by +0.05 s (right) and -0.03 s (left): the 95% two-stage bootstrap
    intervals cover the truth in >= 90% of the sets, the Wilson interval of the coverage above 0.85."""
    import sys

    sys.path.insert(0, str(ROOT / "scripts"))
    from data_coverage import coverage

    out = coverage(sets=200, subjects=8, trials=3, rate=250.0, bootstrap=500, seed=0)
    for gate, k in out["covered"].items():
        assert k / out["sets"] >= 0.90, (gate, out)
        assert wilson_interval(k, out["sets"])[0] > 0.85, (gate, out)


# ------------------------------------------------------------------------------------------------
# The documented example (docs/data.md, README "Comparing with human trials")
# ------------------------------------------------------------------------------------------------
def _block(text: str, name: str) -> str:
    return text.split(f"<!-- {name}:begin -->\n", 1)[1].split(f"<!-- {name}:end -->", 1)[0]


def test_the_documented_example_runs_and_its_table_is_current(tmp_path):
    """docs/data.md's commands (check, compare) run on the shipped example in a copy of the
    clone's examples/ and configs/; the table they write is the one the page shows, and the figure
    is written."""
    import shlex
    import subprocess
    import sys

    doc = (ROOT / "docs" / "data.md").read_text()
    assert "docs/data.md" in (ROOT / "README.md").read_text()
    for name in ("examples", "configs"):
        shutil.copytree(ROOT / name, tmp_path / name, symlinks=False)
    commands = [shlex.split(line) for line in _block(doc, "data-example").splitlines() if "eyehand-data" in line]
    assert [c[1] for c in commands] == ["check", "compare"]
    for cmd in commands:
        run = subprocess.run([sys.executable, "-m", "eyehand_casadi.cli_data", *cmd[1:]], cwd=tmp_path,
                             capture_output=True, text=True, timeout=600)
        assert run.returncode == 0, run.stderr
    out = tmp_path / "runs" / "data_comparison"
    assert (out / "figure_default.png").stat().st_size > 10_000
    assert (out / "data_comparison.md").read_text().strip() == _block(doc, "data-table").strip()


def test_closed_loop_trials_go_through_the_same_path(plan, tmp_path, capsys):
    """--simulate: an eyehand-simulate directory's belief trials (here the plan itself, five times,
    with hand jitter below the threshold) are analysed like the data: the plan's order and leads."""
    sim = tmp_path / "sim"
    sim.mkdir()
    shutil.copy(MODEL_RUN / "config.yaml", sim / "config.yaml")
    rng = np.random.default_rng(0)
    states = np.repeat(plan["mean"][None], 5, axis=0)
    states[:, :, :4] += 1e-4 * rng.standard_normal(states[:, :, :4].shape)
    np.savez(sim / "trials.npz", t=plan["t"], belief_true_states=states)
    out = tmp_path / "cmp"
    assert data_main(["compare", "--data", str(EXAMPLE), "--run", str(MODEL_RUN), "--simulate", str(sim),
                      "--out", str(out), "--set", "recordings.bootstrap=50"]) == 0
    report = __import__("json").loads((out / "data_comparison.json").read_text())
    loop, model = report["scenes"]["default"]["closed_loop"], report["scenes"]["default"]["model"]
    assert loop["orders"] == {"right_gate > left_gate > target": 5}
    for gate in ("left", "right"):
        assert loop["lead_mean_s"][gate] == pytest.approx(model["gaze_lead_s"][gate]["lead_s"], abs=0.003)
    assert "Closed loop (5 trials" in (out / "data_comparison.md").read_text()


def _random_plan(rng, m0, tau=0.02, n=150):
    """A model-like trajectory (the solution contract: t, mean) with random timing: straight
    minimum-jerk hands, the gaze jumping in 1-3 steps to the right gate, the left gate, the target."""
    t = np.arange(n + 1) * tau
    mean = np.tile(m0, (n + 1, 1))
    for i in (0, 2):
        s = synthetic.minimum_jerk(t / rng.uniform(2.5, 3.0))
        mean[:, i:i + 2] = m0[i:i + 2] + s[:, None] * (m0[7:9] - m0[i:i + 2])
    points = [0.5 * (m0[13:15] + m0[15:17]), 0.5 * (m0[9:11] + m0[11:13]), m0[7:9]]
    jumps = np.sort(rng.choice(np.arange(5, 140, 8), size=3, replace=False))
    gaze = np.tile(m0[4:6], (n + 1, 1))
    for k, p in zip(jumps, points):
        steps = int(rng.integers(1, 4))
        for j in range(steps + 1):
            gaze[k + j:] = gaze[k - 1] + (j / steps) * (p - gaze[k - 1])
    mean[:, 4:6] = gaze
    return {"t": t, "mean": mean}


def test_random_model_like_trajectories_through_both_analyses(m0, settings):
    """Twenty model-like trajectories with random saccade times and 1-3 step saccades: the data
    path at 500 Hz gives the plan analysis's order and, wherever it finds a lead, the same lead
    within 3 tracker samples."""
    meta = read_metadata(EXAMPLE)
    rng = np.random.default_rng(7)
    compared = 0
    for _ in range(20):
        sol = _random_plan(rng, m0)
        planned, got = analyse(sol), model_result(sol["t"], sol["mean"], m0, meta, settings)
        assert got["fixation_order"] == planned["fixation_order"]
        for gate in ("left", "right"):
            a, b = planned["gaze_lead_s"][gate]["lead_s"], got["gaze_lead_s"][gate]["lead_s"]
            assert (a is None) == (b is None)
            if a is not None:
                compared += 1
                assert abs(a - b) <= 3 / meta.sampling_rate_hz + 1e-9
    assert compared >= 20
