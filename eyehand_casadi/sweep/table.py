"""The sweep's tidy table: one row per cell (axis values, status, error, cost, behaviour metrics),
as `table.csv` and `table.parquet` in the sweep's directory, each written whole.

Values that are not scalars (a list or mapping swept as an axis value) are stored as JSON text.
"""
from __future__ import annotations

import json
from pathlib import Path

from ..io import atomic_write

TABLE_CSV = "table.csv"
TABLE_PARQUET = "table.parquet"


def _scalar(v):
    return v if v is None or isinstance(v, (bool, int, float, str)) else json.dumps(v, sort_keys=True)


def table_frame(rows: list[dict]):
    """A pandas DataFrame of the rows, columns in the order they first appear."""
    import pandas as pd

    columns = list(dict.fromkeys(k for r in rows for k in r))
    frame = pd.DataFrame([{k: _scalar(r.get(k)) for k in columns} for r in rows], columns=columns)
    for col in frame.columns:  # a column of mixed text and numbers is text (Parquet needs one type)
        kinds = {type(v) for v in frame[col] if v is not None and v == v}
        if str in kinds and len(kinds) > 1:
            frame[col] = [None if v is None else str(v) for v in frame[col]]
    return frame


def write_table(out: Path, rows: list[dict]) -> tuple[Path, Path]:
    frame = table_frame(rows)
    csv = atomic_write(Path(out) / TABLE_CSV, lambda tmp: frame.to_csv(tmp, index=False))
    parquet = atomic_write(Path(out) / TABLE_PARQUET, lambda tmp: frame.to_parquet(tmp, index=False))
    return csv, parquet


def read_table(out: str | Path):
    """The table of a sweep directory (pandas DataFrame)."""
    import pandas as pd

    from ..config import ConfigError

    try:
        return pd.read_parquet(Path(out) / TABLE_PARQUET)
    except Exception as e:  # missing, or damaged: pyarrow raises its own types
        raise ConfigError(f"dir: {Path(out) / TABLE_PARQUET} cannot be read as the sweep's table "
                          f"({type(e).__name__}: {str(e).strip()[:120]})")
