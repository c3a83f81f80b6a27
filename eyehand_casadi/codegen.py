"""Code generation: CasADi functions -> C -> a shared library, compiled once and cached.

`compile_functions` writes every given function into one C file (casadi.CodeGenerator), compiles
it with the system compiler and loads each function back with casadi.external.  Libraries are
cached in a user cache directory under a key that hashes the serialized functions, the flags,
the compiler's identity and the CasADi version, so a second run compiles nothing.

What runs and what loads (docs/security.md): the compiler is one program and the flags are
among trust.FLAG_RULES (both from the user's environment through
pipeline.settings.codegen_options, never from a config), and the cache must be a directory only
its user can write (trust.trusted_cache).

Safety of the cache: a library is built in a private temporary directory and moved into place
with os.replace (atomic on one file system), and its SHA-256 is recorded in a manifest written
the same way after it.  A cached library is used only when its manifest exists and its hash
matches, so neither a build killed midway nor two processes building at once can leave a broken
library that is later loaded; a library that fails the check or fails to load is rebuilt.  Two
processes that want the same key at once (two dask workers of one machine) take turns through a
lock file (`build_lock`): the second loads what the first built.
A fresh library is loaded and evaluated against the symbolic functions before it is published,
so a compiler that "succeeds" without building one (`/bin/true`, `-E`) is never cached.  With no
working compiler or any failure of the build, the symbolic functions are returned with a
one-line warning.  Build directories and temporary files left by killed processes are removed.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from .io import remove_stale, write_bytes_atomic
from .trust import check_compiler, check_flags, trusted_cache, trusted_file, without_others_write


@dataclass
class BuildInfo:
    compiled: bool       # False: fell back to CasADi's own evaluation
    cached: bool         # True: an existing library was loaded, nothing was compiled
    build_time_s: float  # code generation + compilation (0 when cached)
    load_time_s: float
    library: str | None
    key: str | None
    compiler: str
    flags: str
    message: str = ""
    model_time_s: float = 0.0  # building the symbolic model and its derivative functions

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class CodegenOptions:
    """How generated C is compiled: the derivative library, the compiled DDP iteration and the NLP
    JIT all take this one object; the home of the codegen defaults (the config's `codegen` section
    uses these names)."""

    # Generate C and compile it; False evaluates with CasADi's virtual machine.
    enabled: bool = True
    # The C compiler: one program (trust.check_compiler); set by EYEHAND_CC, not by a config.
    compiler: str = "cc"
    # Flags of the derivative library and the compiled DDP iteration (EYEHAND_CFLAGS; trust.FLAG_RULES).  Measured (README,
    # scripts/codegen_flags.py): -O2 evaluates 1.5x faster than -O1 for about the same compile time.
    flags: str = "-O2"
    # Belief full: also compile the problem's own derivative library (2.6 MB of C, ~90 s at -O2 on
    # the 2-core machine under load), with flags_full.  Only the numpy reference and the benchmark's
    # floor use it; the compiled DDP iteration (its own library, 20-40 s, cached) does not.  (-O0 was
    # the choice for the old 31 MB MX-AD file.)
    compile_full: bool = False
    flags_full: str = "-O2"
    # None: $XDG_CACHE_HOME/eyehand-casadi or ~/.cache/eyehand-casadi; set by EYEHAND_CACHE_DIR, not by
    # a config.  It must be a directory only its user can write (trust.trusted_cache).
    cache_dir: str | None = None
    # The compiled DDP iteration's stage loops (a few loops of hand-written C).
    driver_flags: str = "-O2"
    # The NLP JIT (nlpsol jit=True, CasADi's "shell" compiler plugin): -O1, and max_num_dir 1 (the
    # oracle's directional derivatives per sweep), which keeps the generated derivative code small
    # and cuts compile time ~10x against CasADi's default 64 at similar speed.
    nlp_flags: str = "-O1"
    nlp_max_num_dir: int | None = 1

    def cache_path(self) -> Path:
        return Path(self.cache_dir) if self.cache_dir else default_cache_dir()


def default_cache_dir() -> Path:
    """$XDG_CACHE_HOME/eyehand-casadi, else ~/.cache/eyehand-casadi ($EYEHAND_CACHE_DIR, when set,
    reaches CodegenOptions.cache_dir through trust.toolchain)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "eyehand-casadi"


def compiler_identity(compiler: str) -> str | None:
    """The first line of `compiler --version`, or None if the compiler cannot be run (TrustError
    when it is not one program)."""
    argv = [check_compiler(compiler, "compiler")]
    if shutil.which(argv[0]) is None:
        return None
    try:
        out = subprocess.run(argv + ["--version"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    lines = out.stdout.strip().splitlines()
    return lines[0] if lines else argv[0]


def cache_key(functions: dict[str, ca.Function], compiler_id: str, flags: str) -> str:
    h = hashlib.sha256()
    for name in sorted(functions):
        h.update(name.encode())
        h.update(functions[name].serialize().encode())
    h.update(f"|{compiler_id}|{flags}|casadi {ca.__version__}|".encode())
    return h.hexdigest()


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _load(names, lib: Path) -> dict[str, ca.Function]:
    return {name: ca.external(name, str(lib)) for name in names}


def verified_entry(lib: Path, manifest: Path) -> bool:
    """A cached library may be loaded: it and its manifest are files of this user that no one
    else can write, and the SHA-256 of the library's bytes is the one recorded when it was built."""
    if not (trusted_file(lib) and trusted_file(manifest)):
        return False
    try:
        meta = json.loads(manifest.read_text())
        return meta.get("sha256") == sha256_file(lib)
    except (OSError, ValueError):
        return False


def _check_library(functions: dict[str, ca.Function], lib: Path):
    """Raise RuntimeError unless `lib` loads and its functions evaluate as the symbolic ones do
    (at one fixed input, relative 1e-6: any optimisation flag agrees far closer)."""
    try:
        loaded = _load(functions, lib)
    except RuntimeError:
        raise RuntimeError("the built library does not load (are codegen.flags those of a shared library?)")
    for fname, fun in functions.items():
        args = [ca.DM(np.linspace(0.1, 0.9, fun.numel_in(i)).reshape(fun.size_in(i), order="F"))
                for i in range(fun.n_in())]
        want, got = fun.call(args), loaded[fname].call(args)
        for a, b in zip(want, got):
            a, b = np.array(a, dtype=float), np.array(b, dtype=float)
            if not np.allclose(a, b, rtol=1e-6, atol=1e-9 * max(1.0, float(np.nanmax(np.abs(a), initial=0.0))),
                               equal_nan=True):
                raise RuntimeError(f"the built library evaluates {fname} differently from CasADi")


def _build(functions: dict[str, ca.Function], name: str, compiler: str, flags: str, lib: Path, manifest: Path, meta: dict):
    lib.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"{name}-build-{os.getpid()}-", dir=lib.parent) as tmp:
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        for fun in functions.values():
            cg.add(fun)
        cg.generate(tmp + os.sep)
        c_file = Path(tmp) / f"{name}.c"
        out = Path(tmp) / f"{name}.so"
        cmd = [check_compiler(compiler, "compiler")] + check_flags(flags, "flags") + [
            "-shared", "-fPIC", "-o", str(out), str(c_file), "-lm"]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            err = (res.stderr or res.stdout).strip().splitlines()
            raise RuntimeError(f"{shlex.join(cmd[:1])} failed: {err[0] if err else 'no message'}")
        if not out.is_file():
            raise RuntimeError(f"{shlex.join(cmd[:1])} wrote no library")
        _check_library(functions, out)
        # Move the finished library into place first, then the manifest that vouches for it: a
        # reader that finds a manifest always finds the library it describes.
        without_others_write(out)
        os.replace(out, lib)
        meta = dict(meta, sha256=sha256_file(lib), c_bytes=c_file.stat().st_size)
        publish_manifest(manifest, meta)


def publish_manifest(manifest: Path, meta: dict):
    """The manifest written whole, then made unwritable by other users (verified_entry checks it)."""
    write_bytes_atomic(manifest, json.dumps(meta, indent=1).encode())
    without_others_write(manifest)


def compile_functions(
    functions: dict[str, ca.Function],
    name: str,
    compiler: str = "cc",
    flags: str = "-O2",
    cache_dir: str | Path | None = None,
    log=None,
) -> tuple[dict[str, ca.Function], BuildInfo]:
    """Compiled versions of `functions` (same names and signatures) and how they were obtained."""
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    check_flags(flags, "flags")
    cache = trusted_cache(Path(cache_dir) if cache_dir else default_cache_dir())
    remove_stale(cache, ("*-build-*", ".*.tmp*"))
    comp_id = compiler_identity(compiler)
    if comp_id is None:
        msg = f"warning: C compiler {compiler!r} not found; evaluating derivatives with CasADi's virtual machine (slower)"
        log(msg)
        return dict(functions), BuildInfo(False, False, 0.0, 0.0, None, None, compiler, flags, msg)
    key = cache_key(functions, comp_id, flags)
    lib = cache / f"{name}-{key[:20]}.so"
    manifest = lib.with_suffix(".json")
    meta = {"name": name, "key": key, "compiler": comp_id, "flags": flags, "casadi": ca.__version__,
            "functions": sorted(functions)}

    with build_lock(lib):
        return _load_or_build(functions, name, compiler, flags, lib, manifest, meta, key, comp_id, log)


@contextlib.contextmanager
def build_lock(lib: Path):
    """An exclusive lock (flock) on `<lib>.lock` while one process checks and builds `lib`: a
    second process (another dask worker on the machine) that wants the same key waits, then
    finds the library published and loads it instead of compiling it again.  Without fcntl, or
    where the lock file cannot be made, nothing is locked (the atomic renames still keep the cache
    sound; the library may then be compiled twice)."""
    try:
        import fcntl

        lib.parent.mkdir(parents=True, exist_ok=True)
        fh = open(lib.with_suffix(".lock"), "a")
    except (ImportError, OSError):
        yield
        return
    try:
        fcntl.flock(fh, fcntl.LOCK_EX)
        yield
    finally:
        fh.close()  # releases the lock


def _load_or_build(functions, name, compiler, flags, lib, manifest, meta, key, comp_id, log):
    try:
        valid = verified_entry(lib, manifest)
        exists = lib.exists()
    except OSError:  # cache_dir below a file, unreadable
        valid = exists = False
    if valid:
        t0 = time.perf_counter()
        try:
            loaded = _load(functions, lib)
            return loaded, BuildInfo(True, True, 0.0, time.perf_counter() - t0, str(lib), key, comp_id, flags,
                                     "cached library loaded")
        except RuntimeError:
            log(f"warning: cached library {lib} failed to load; rebuilding")
    elif exists:
        log(f"warning: cached library {lib} does not match its manifest (or is writable by others); rebuilding")

    t0 = time.perf_counter()
    try:
        _build(functions, name, compiler, flags, lib, manifest, meta)
    except (RuntimeError, OSError, ValueError) as e:
        why = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        msg = f"warning: code generation failed ({why}); evaluating derivatives with CasADi's virtual machine"
        log(msg)
        return dict(functions), BuildInfo(False, False, time.perf_counter() - t0, 0.0, None, key, compiler, flags, msg)
    build_time = time.perf_counter() - t0
    t1 = time.perf_counter()
    try:
        loaded = _load(functions, lib)
    except RuntimeError as e:  # replaced meanwhile by something that does not load
        msg = f"warning: code generation failed ({str(e).strip().splitlines()[-1][:120]}); evaluating with CasADi's virtual machine"
        log(msg)
        return dict(functions), BuildInfo(False, False, build_time, 0.0, None, key, compiler, flags, msg)
    return loaded, BuildInfo(True, False, build_time, time.perf_counter() - t1, str(lib), key, comp_id, flags,
                             f"compiled in {build_time:.1f} s")
