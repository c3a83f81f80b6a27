"""Readers: the samples table (CSV or Parquet) and an EyeLink ASC export (through pymovements).

`read_samples` returns the table as a pandas DataFrame with the format's columns (format.py);
it checks only that the file can be read and has the columns: `check.check_data` checks the
content.  `read_eyelink` turns one trial's EyeLink ASC file (gaze in pixels, read by pymovements'
`gaze.from_asc`) and the same trial's hand samples (a CSV with t, left_x, left_y, right_x,
right_y in scene units, from the experiment's own software) into rows of the format.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from .format import COLUMNS, POSITION_COLUMNS, DataError, Screen

HAND_FILE_COLUMNS = ("t", "left_x", "left_y", "right_x", "right_y")


def _table(path: Path, columns) -> pd.DataFrame:
    where = str(path)
    try:
        if path.suffix.lower() == ".parquet":
            df = pd.read_parquet(path)
        else:
            df = pd.read_csv(path)
    except FileNotFoundError:
        raise DataError(f"{where}: not found")
    except Exception as e:  # pandas / pyarrow raise many types for a damaged file
        raise DataError(f"{where}: cannot read as {path.suffix.lstrip('.') or 'a table'} "
                        f"({str(e).splitlines()[0] if str(e) else type(e).__name__})")
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise DataError(f"{where}: column {missing[0]}: missing (expected columns {', '.join(columns)})")
    return df


def read_samples(path: str | Path) -> pd.DataFrame:
    """The samples table of a data set, with the format's columns in the format's order."""
    df = _table(Path(path), COLUMNS)
    return df[list(COLUMNS)]


def write_samples(df: pd.DataFrame, path: str | Path):
    """Write a samples table (CSV or Parquet by the suffix); Parquet keeps positions as float32
    (1e-7 scene widths, far below any tracker's noise) and t as float64."""
    path = Path(path)
    if path.suffix.lower() == ".parquet":
        df.astype({c: "float32" for c in POSITION_COLUMNS}).to_parquet(path, index=False)
    else:
        df.to_csv(path, index=False, float_format="%.6g")


def read_eyelink(asc: str | Path, hands: str | Path, screen: Screen, subject: str, trial: int,
                 scene: str) -> pd.DataFrame:
    """One trial as rows of the format: the gaze of an EyeLink ASC file, the hands of a CSV.

    The ASC's samples (pymovements' `from_asc`: time in ms, pixel [x, y], missing samples of a
    blink as null) are converted to scene units with `screen.scene_px`; t starts at the first
    sample.  The hands (t in s from the same start) are interpolated onto the gaze's times.
    """
    import pymovements as pm

    where = str(asc)
    try:
        with warnings.catch_warnings():  # from_asc warns about fields the ASC lacks (mount, resolution)
            warnings.simplefilter("ignore")
            gaze = pm.gaze.from_asc(str(asc))
    except FileNotFoundError:
        raise DataError(f"{where}: not found")
    except Exception as e:
        raise DataError(f"{where}: cannot read as an EyeLink ASC file ({str(e).splitlines()[0] if str(e) else type(e).__name__})")
    samples = gaze.samples
    if samples.height < 2 or "pixel" not in samples.columns:
        raise DataError(f"{where}: expected gaze samples in pixels, got {samples.height} rows with columns {samples.columns}")
    ms = samples["time"].to_numpy().astype(float)
    px = np.array([[np.nan, np.nan] if v is None or v[0] is None or v[1] is None else v
                   for v in samples["pixel"].to_list()], dtype=float)
    t = (ms - ms[0]) / 1000.0
    xy = screen.px_to_scene(px)
    hand = _table(Path(hands), HAND_FILE_COLUMNS)
    th = hand["t"].to_numpy(dtype=float)
    out = {"subject": subject, "trial": int(trial), "scene": scene, "t": t, "gaze_x": xy[:, 0], "gaze_y": xy[:, 1]}
    for c in HAND_FILE_COLUMNS[1:]:
        out[c] = np.interp(t, th, hand[c].to_numpy(dtype=float), left=np.nan, right=np.nan)
    return pd.DataFrame(out)[list(COLUMNS)]
