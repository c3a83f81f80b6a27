"""Writing results whole or not at all: every file goes to a temporary name in its directory and is
renamed into place (os.replace is atomic on one file system), so a reader never sees half a file;
a run's directory is written as a whole in a fresh sibling and renamed into place (RunDirectory).

Temporary names carry the writing process's id (`.<name>.tmp<pid>.`, `.<name>.staging-<pid>-`),
so that `remove_stale` can tell the leftovers of a killed process from the work of a running one.
"""
from __future__ import annotations

import io
import json
import os
import re
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml


def one_line(text: str) -> str:
    """`text` with line breaks and other control characters escaped: a message stays one line."""
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in str(text))


def error_summary(e: BaseException, with_type: bool = True, limit: int = 300) -> str:
    """One line of an exception for a message or a table row: `Type: ` (with_type) and the first
    line of its text, control characters escaped, at most `limit` characters."""
    text = str(e).strip().splitlines()[0] if str(e).strip() else ""
    return one_line(f"{type(e).__name__}: {text}" if with_type else text)[:limit]


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def _file_mode() -> int:
    """Mode of a newly created file under the current umask (mkstemp makes files 0600)."""
    return 0o666 & ~_umask()


_FILE_MODE = _file_mode()


def atomic_write(final: str | Path, write) -> Path:
    """Call write(tmp_path) for a temporary file next to `final`, then rename it onto `final`.

    The temporary file keeps `final`'s suffix, so writers that choose a format by the file name
    (matplotlib, Pillow) work unchanged.
    """
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.tmp{os.getpid()}.", suffix=final.suffix, dir=final.parent)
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


# ------------------------------------------------------------------------------------------------
# Reading files that may come from someone else (a run directory, a plan): whole or a ReadError.
MAX_NPZ_BYTES = 1 << 32  # 4 GiB of arrays; a solution.npz at N = 150, belief full, is ~30 MB
MAX_JSON_BYTES = 1 << 26


class ReadError(ValueError):
    """A file that cannot be read as what it should be (one line naming the file)."""


def _regular_file(path, name: str):
    """ReadError unless `path` is a regular file (a device such as /dev/zero never ends)."""
    import stat

    if not stat.S_ISREG(os.stat(path).st_mode):
        raise ReadError(f"{name}: not a regular file")


def _npy_header(fh):
    """(shape, dtype) of the .npy member open in `fh`, from its header alone."""
    version = np.lib.format.read_magic(fh)
    read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
    shape, _, dtype = read(fh)
    return shape, dtype


def check_npz(path: str | Path):
    """ReadError unless `path` is an .npz archive whose members may be loaded: each member's
    header checked first, no pickled objects, and no more bytes declared than the member holds (a
    header that declares a huge shape would otherwise make numpy allocate it: MemoryError).  The
    loading itself is runs.read_solution's (the one reader of a solution.npz)."""
    import zipfile

    name = str(path)
    try:
        _regular_file(path, name)
        with zipfile.ZipFile(path) as zf:
            total = 0
            for info in zf.infolist():
                with zf.open(info) as fh:
                    shape, dtype = _npy_header(fh)
                    header = fh.tell()
                if dtype.hasobject:
                    raise ReadError(f"{name}: {info.filename} holds Python objects (pickles), not numbers")
                nbytes = int(np.prod(shape, dtype=object)) * dtype.itemsize
                if nbytes > info.file_size - header:
                    raise ReadError(f"{name}: {info.filename} declares {shape} {dtype} "
                                    f"({nbytes} bytes) in {info.file_size} bytes: a damaged archive")
                total += nbytes
                if total > MAX_NPZ_BYTES:
                    raise ReadError(f"{name}: more than {MAX_NPZ_BYTES} bytes of arrays")
    except ReadError:
        raise
    except FileNotFoundError:
        raise ReadError(f"{name}: not found")
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError, TypeError, OverflowError) as e:
        raise ReadError(f"{name}: not a readable .npz archive ({error_summary(e, limit=160)})")


def read_json(path: str | Path):
    """The JSON of a file (at most MAX_JSON_BYTES); ReadError, one line, for anything else."""
    name = str(path)
    try:
        _regular_file(path, name)
        with open(path, "rb") as fh:
            data = fh.read(MAX_JSON_BYTES + 1)
        if len(data) > MAX_JSON_BYTES:
            raise ReadError(f"{name}: larger than {MAX_JSON_BYTES} bytes")
        return json.loads(data.decode("utf-8"))
    except ReadError:
        raise
    except FileNotFoundError:
        raise ReadError(f"{name}: not found")
    except (OSError, ValueError, RecursionError) as e:  # JSONDecodeError, UnicodeDecodeError are ValueErrors
        raise ReadError(f"{name}: not readable JSON ({error_summary(e, limit=160)})")


# ------------------------------------------------------------------------------------------------
# Leftovers of killed processes.
_PID_TAG = re.compile(r"(?:\.tmp|-build-|\.staging-|\.old-)(\d+)[.-]")
STALE_UNTAGGED_S = 3600.0  # an untagged leftover (older versions) is stale after an hour


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def remove_stale(directory: str | Path, patterns: tuple[str, ...]) -> list[Path]:
    """Remove entries of `directory` matching a glob of `patterns` that a killed process left:
    those whose name carries the id of a process that no longer runs, and untagged ones older
    than STALE_UNTAGGED_S.  Returns what was removed; errors (a concurrent removal) are ignored."""
    directory = Path(directory)
    removed = []
    if not directory.is_dir():
        return removed
    now = time.time()
    for pattern in patterns:
        for entry in directory.glob(pattern):
            m = _PID_TAG.search(entry.name)
            try:
                stale = not _alive(int(m.group(1))) if m else now - entry.lstat().st_mtime > STALE_UNTAGGED_S
                if not stale:
                    continue
                if entry.is_dir() and not entry.is_symlink():
                    shutil.rmtree(entry)
                else:
                    entry.unlink()
                removed.append(entry)
            except (OSError, ValueError):
                continue
    return removed


# ------------------------------------------------------------------------------------------------
class OutputError(ValueError):
    """An output directory that cannot be used (exit code 2, like a config mistake)."""


def recover_moved_aside(final: str | Path) -> list[Path]:
    """Undo what a killed --overwrite left at `final`: the old run of a `.<name>.old-<pid>-*`
    directory whose process is gone goes back to `final` if the new run never landed there
    (`final` missing), else it is removed.  Returns the directories dealt with."""
    final = Path(final)
    done = []
    if not final.parent.is_dir():
        return done
    for aside in sorted(final.parent.glob(f".{final.name}.old-*")):
        m = _PID_TAG.search(aside.name)
        if m is None or _alive(int(m.group(1))) or not aside.is_dir() or aside.is_symlink():
            continue
        try:
            moved = aside / final.name
            if moved.is_dir() and not (final.exists() or final.is_symlink()):
                os.replace(moved, final)
            shutil.rmtree(aside)
            done.append(aside)
        except OSError:
            continue
    return done


def check_not_below_a_file(path: str | Path, key: str = "--out"):
    """OutputError when `path` (not yet made) would lie below a file (--out ok.yaml/sub)."""
    path = Path(path)
    above = path.parent
    while not (above.exists() or above.is_symlink()) and above != above.parent:
        above = above.parent
    if not above.is_dir():
        raise OutputError(f"{key}: expected a directory, {path} lies below {above}, a file")


class RunDirectory:
    """The directory of one run, published as a whole.

    stage() (before any work): checks `final` (not a file, not below a file, empty unless
    `overwrite`), creates its parent and a fresh sibling `.<name>.staging-<pid>-XXXX` to write
    every file into (which proves the place writable).  publish(): renames the staging directory
    onto `final`; an existing `final` (allowed by `overwrite`) is first renamed aside and removed
    after, so `final` never holds files of two runs.  discard(): removes the staging directory.
    A process killed between the two renames leaves no `final`, the old run aside: the next
    stage() of that place puts it back (recover_moved_aside), so a kill at any point leaves the old
    run or the new one whole.
    """

    def __init__(self, final: str | Path, overwrite: bool = False, key: str = "--out"):
        self.final = Path(final)
        self.overwrite = overwrite
        self.key = key
        self.staging: Path | None = None

    def _error(self, what: str) -> OutputError:
        return OutputError(f"{self.key}: {what}")

    def _check(self):
        final = self.final
        if final.name in ("", ".", ".."):
            raise self._error(f"expected a directory name, got {str(final)!r}")
        if final.exists() or final.is_symlink():
            if not final.is_dir():
                raise self._error(f"expected a directory, {final} is a file")
            if not self.overwrite and any(final.iterdir()):
                raise self._error(f"{final} exists and is not empty (a directory holds one run: "
                                  "choose a new --out, or pass --overwrite to replace it)")
            return
        check_not_below_a_file(final, self.key)

    def stage(self) -> Path:
        recover_moved_aside(self.final)
        self._check()
        parent = self.final.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            remove_stale(parent, (f".{self.final.name}.staging-*",))
            self.staging = Path(tempfile.mkdtemp(prefix=f".{self.final.name}.staging-{os.getpid()}-", dir=parent))
            os.chmod(self.staging, 0o777 & ~_umask())
        except OSError as e:
            raise self._error(f"cannot write in {parent} ({e.strerror or e})")
        return self.staging

    def publish(self) -> Path:
        assert self.staging is not None, "stage() first"
        final, old = self.final, None
        if final.is_dir() and any(final.iterdir()):
            if not self.overwrite:  # another run published there meanwhile
                raise self._error(f"{final} was filled by another run meanwhile; this run is kept in {self.staging}")
            old = Path(tempfile.mkdtemp(prefix=f".{final.name}.old-{os.getpid()}-", dir=final.parent))
            os.replace(final, old / final.name)
        elif final.is_dir():
            final.rmdir()
        os.replace(self.staging, final)
        self.staging = None
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return final

    def discard(self):
        if self.staging is not None:
            shutil.rmtree(self.staging, ignore_errors=True)
            self.staging = None
