"""`eyehand-data check`: a data set validated row by row, its gaps reported.

Errors (a `DataError`: one line naming the file, the row and the column; exit 2): a missing
column, a value of the wrong type, a scene not in the metadata (or whose config does not load), a
trial whose scene changes, time not increasing within a trial, a sample interval that is not a
whole number of sampling periods (an irregular rate), a finite position outside the scene (the
unit square widened by `recordings.scene_margin`).  Not errors, reported: gaps, i.e. runs of
missing positions (NaN: blinks, a lost hand) and dropped samples (an interval of k > 1 periods).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from eyehand_casadi.errors import ConfigError

from .format import GAZE_COLUMNS, HAND_COLUMNS, POSITION_COLUMNS, DataError, Metadata, read_metadata
from .read import read_samples
from .settings import RecordingSettings, SceneSettings

# A scene config file read into its SceneSettings (a ConfigError if it does not load):
# pipeline.data.load_scene, the one reader of config files on the data path.
SceneLoader = Callable[[Path], SceneSettings]


@dataclass(frozen=True)
class Trial:
    """One trial's samples: t (n,) s from the start, gaze (n, 2), hands {hand1, hand2} (n, 2)."""

    subject: str
    trial: int
    scene: str
    t: np.ndarray
    gaze: np.ndarray
    hands: dict = field(default_factory=dict)


def _first_bad(mask: np.ndarray, rows: np.ndarray) -> int | None:
    hit = np.flatnonzero(mask)
    return None if hit.size == 0 else int(rows[hit[0]])


def _typed(df: pd.DataFrame, where: str) -> pd.DataFrame:
    """subject as text, trial as int, t and positions as floats; a bad value names its row."""
    out = df.copy()
    rows = np.arange(1, len(df) + 1)
    if len(df) == 0:
        raise DataError(f"{where}: no samples")
    for col in ("t",) + POSITION_COLUMNS:
        num = pd.to_numeric(df[col], errors="coerce")
        wrong = num.isna() if col == "t" else num.isna() & df[col].notna()  # NaN: a missing position, not a missing time
        bad = _first_bad(wrong.to_numpy(), rows)
        if bad is not None:
            raise DataError(f"{where}: row {bad}: column {col}: expected a number, got {df[col].iloc[bad - 1]!r}")
        out[col] = num.astype(float)
    trial = pd.to_numeric(df["trial"], errors="coerce")
    bad = _first_bad((trial.isna() | (trial != np.floor(trial))).to_numpy(), rows)
    if bad is not None:
        raise DataError(f"{where}: row {bad}: column trial: expected an integer, got {df['trial'].iloc[bad - 1]!r}")
    out["trial"] = trial.astype(int)
    for col in ("subject", "scene"):
        bad = _first_bad(df[col].isna().to_numpy(), rows)
        if bad is not None:
            raise DataError(f"{where}: row {bad}: column {col}: expected a name, got an empty value")
        out[col] = df[col].astype(str)
    return out


def _check_scenes(df: pd.DataFrame, meta: Metadata, load_scene: SceneLoader, where: str) -> dict[str, SceneSettings]:
    rows = np.arange(1, len(df) + 1)
    bad = _first_bad(~df["scene"].isin(list(meta.scenes)).to_numpy(), rows)
    if bad is not None:
        raise DataError(f"{where}: row {bad}: column scene: {df['scene'].iloc[bad - 1]!r} is not a scene of "
                        f"{meta.path.name} (scenes: {', '.join(meta.scenes)})")
    scenes = {}
    for name in sorted(set(df["scene"])):
        try:
            scenes[name] = load_scene(meta.scenes[name])
        except ConfigError as e:
            raise DataError(f"{meta.path}: scenes.{name}: {e}")
    return scenes


def _check_trial(g: pd.DataFrame, rate: float, tolerance: float, margin: float, where: str) -> dict:
    """One trial's rows (file order): scene constant, time increasing at the rate, positions inside."""
    rows = g.index.to_numpy() + 1
    sub, tr = g["subject"].iloc[0], int(g["trial"].iloc[0])
    bad = _first_bad((g["scene"] != g["scene"].iloc[0]).to_numpy(), rows)
    if bad is not None:
        raise DataError(f"{where}: row {bad}: column scene: trial {sub}/{tr} changes scene")
    t = g["t"].to_numpy()
    dt = np.diff(t)
    bad = _first_bad(dt <= 0, rows[1:])
    if bad is not None:
        raise DataError(f"{where}: row {bad}: column t: not increasing within trial {sub}/{tr}")
    periods = dt * rate
    whole = np.round(periods)
    bad = _first_bad(np.abs(periods - whole) > tolerance * np.maximum(whole, 1.0), rows[1:])
    if bad is not None:
        raise DataError(f"{where}: row {bad}: column t: interval {dt[bad - rows[1]] * 1000:.3g} ms is not a whole "
                        f"number of sampling periods ({1000 / rate:.3g} ms at {rate:g} Hz): irregular rate")
    for col in POSITION_COLUMNS:
        v = g[col].to_numpy()
        bad = _first_bad(np.isfinite(v) & ((v < -margin) | (v > 1 + margin)), rows)
        if bad is not None:
            raise DataError(f"{where}: row {bad}: column {col}: {v[bad - rows[0]]:.4g} is outside the scene "
                            f"[{-margin:g}, {1 + margin:g}]")
    return _gaps(g, whole, rate)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(m))
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist()))


def _gaps(g: pd.DataFrame, whole: np.ndarray, rate: float) -> dict:
    t = g["t"].to_numpy()
    out = {"subject": g["subject"].iloc[0], "trial": int(g["trial"].iloc[0]), "scene": g["scene"].iloc[0],
           "samples": int(len(g)), "duration_s": float(t[-1] - t[0]), "dropped_samples": int((whole - 1).sum()), "gaps": []}
    for what, cols in (("gaze", GAZE_COLUMNS), ("left hand", HAND_COLUMNS["hand1"]), ("right hand", HAND_COLUMNS["hand2"])):
        missing = g[list(cols)].isna().any(axis=1).to_numpy()
        for a, b in _runs(missing):
            out["gaps"].append({"what": what, "row": int(g.index[a]) + 1, "start_s": float(t[a]),
                                "samples": b - a, "duration_s": float((b - a) / rate)})
    return out


def check_data(data, settings: RecordingSettings, load_scene: SceneLoader) -> tuple[Metadata, list[Trial], dict, dict]:
    """Validate a data set (its directory or metadata file); returns (metadata, trials, the
    scenes by name (SceneSettings, each config read by `load_scene`), report)."""
    meta = read_metadata(data)
    where = str(meta.samples)
    df = _typed(read_samples(meta.samples), where)
    scenes = _check_scenes(df, meta, load_scene, where)
    trials, report = [], []
    for (sub, tr), g in df.groupby(["subject", "trial"], sort=False):
        report.append(_check_trial(g, meta.sampling_rate_hz, settings.rate_tolerance, settings.scene_margin, where))
        hands = {h: g[list(c)].to_numpy() for h, c in HAND_COLUMNS.items()}
        trials.append(Trial(str(sub), int(tr), g["scene"].iloc[0], g["t"].to_numpy() - g["t"].iloc[0],
                            g[list(GAZE_COLUMNS)].to_numpy(), hands))
    summary = {"data": str(meta.path), "synthetic": meta.synthetic, "samples": int(len(df)),
               "subjects": sorted(set(df["subject"])), "trials": len(trials), "scenes": sorted(scenes),
               "sampling_rate_hz": meta.sampling_rate_hz,
               "gaps": sum(len(r["gaps"]) for r in report), "dropped_samples": sum(r["dropped_samples"] for r in report),
               "per_trial": report}
    return meta, trials, scenes, summary


def summary_lines(summary: dict) -> list[str]:
    """The check's report as a few lines of text."""
    tag = " (synthetic)" if summary["synthetic"] else ""
    lines = [f"{summary['data']}{tag}: {summary['samples']} samples, {len(summary['subjects'])} subjects, "
             f"{summary['trials']} trials, scenes {', '.join(summary['scenes'])}, {summary['sampling_rate_hz']:g} Hz: ok",
             f"gaps: {summary['gaps']} runs of missing positions, {summary['dropped_samples']} dropped samples"]
    for r in summary["per_trial"]:
        for gap in r["gaps"]:
            lines.append(f"  {r['subject']}/{r['trial']}: {gap['what']} missing from row {gap['row']} "
                         f"(t {gap['start_s']:.3f} s), {gap['samples']} samples ({gap['duration_s'] * 1000:.0f} ms)")
    return lines
