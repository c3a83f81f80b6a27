"""Writing results whole or not at all: every file goes to a temporary name in its directory and is
renamed into place (os.replace is atomic on one file system), so a reader never sees half a file."""
from __future__ import annotations

import io
import json
import os
import tempfile
from pathlib import Path

import numpy as np
import yaml


def _file_mode() -> int:
    """Mode of a newly created file under the current umask (mkstemp makes files 0600)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


_FILE_MODE = _file_mode()


def atomic_write(final: str | Path, write) -> Path:
    """Call write(tmp_path) for a temporary file next to `final`, then rename it onto `final`.

    The temporary file keeps `final`'s suffix, so writers that choose a format by the file name
    (matplotlib, Pillow) work unchanged.
    """
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.", suffix=final.suffix, dir=final.parent)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, _FILE_MODE)
        os.replace(tmp, final)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return final


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    def write(tmp):
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())

    return atomic_write(path, write)


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if np.isfinite(v) else None  # JSON has no NaN/Inf; null says "not a number"
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def write_json_atomic(path, obj) -> Path:
    return write_bytes_atomic(path, (json.dumps(_jsonable(obj), indent=2) + "\n").encode())


def write_yaml_atomic(path, obj) -> Path:
    return write_bytes_atomic(path, yaml.safe_dump(_jsonable(obj), sort_keys=False).encode())


def write_npz_atomic(path, **arrays) -> Path:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return write_bytes_atomic(path, buf.getvalue())
