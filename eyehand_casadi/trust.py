"""What a config, a `--set` or a sweep spec cannot choose (docs/security.md): the C compiler and
its flags, the directory compiled libraries are loaded from, and the dask scheduler the run
talks to.  They come from the environment of the person running the command:

    EYEHAND_CC           the C compiler, one program (a name on PATH or a path; default cc)
    EYEHAND_CFLAGS       flags of the derivative library and the compiled DDP iteration
    EYEHAND_NLP_CFLAGS   flags of the NLP JIT (nlp.codegen)
    EYEHAND_CACHE_DIR    the code cache (default $XDG_CACHE_HOME/eyehand-casadi, ~/.cache/...)
    EYEHAND_SCHEDULER    the dask scheduler (or --scheduler on the command line)

Flags are limited to FLAG_RULES: optimisation levels and the target architecture.  Anything
else (gcc's `-wrapper`, `-fplugin=`, `-B`, `-specs=`) can run a program, so it is refused; and
-ffast-math / -Ofast are refused too: they let the compiler assume no NaN and no infinity, while
the solvers detect a diverging step by its non-finite cost (isfinite in the generated C may be
folded to true), and results would change between machines.  The compiler reaches CasADi's
`system()` (the NLP JIT builds a shell command line), so it is one word of plain characters.

The cache is trusted only when it is a directory of the current user that nobody else can write
(the library files and their manifests likewise); a library is loaded only after the SHA-256 of
its bytes matches the one its manifest recorded when it was built (codegen.verified_entry).

This module sits at the bottom of the package: it imports nothing of it.
"""
from __future__ import annotations

import os
import re
import shutil
import stat
from pathlib import Path

ENV_CC = "EYEHAND_CC"
ENV_CFLAGS = "EYEHAND_CFLAGS"
ENV_NLP_CFLAGS = "EYEHAND_NLP_CFLAGS"
ENV_CACHE_DIR = "EYEHAND_CACHE_DIR"
ENV_SCHEDULER = "EYEHAND_SCHEDULER"
DOCS = "docs/security.md"

# The allowed flags: an optimisation level, the target architecture / tuning / CPU.
FLAG_RULES = (
    re.compile(r"-O[0-3sg]?"),
    re.compile(r"-(march|mtune|mcpu)=[A-Za-z0-9][A-Za-z0-9._+-]{0,63}"),
)
FLAGS_EXPECTED = "flags among -O0 -O1 -O2 -O3 -Os -Og, -march=ARCH, -mtune=CPU, -mcpu=CPU"
# One program: a name or path of plain characters (no spaces, quotes, ; | & $ ` or globs).
COMPILER_WORD = re.compile(r"[A-Za-z0-9_./+-]{1,4096}")

# Config keys that used to choose a program, a library or a server, and where each lives now.
RETIRED_KEYS = {
    "codegen.compiler": f"the C compiler comes from the environment variable {ENV_CC}",
    "codegen.flags": f"the compiler flags come from the environment variable {ENV_CFLAGS}",
    "codegen.flags_full": f"the compiler flags come from the environment variable {ENV_CFLAGS}",
    "codegen.cache_dir": f"the code cache comes from the environment variable {ENV_CACHE_DIR}",
    "search.scheduler": f"the scheduler comes from --scheduler or the environment variable {ENV_SCHEDULER}",
    "simulate.scheduler": f"the scheduler comes from --scheduler or the environment variable {ENV_SCHEDULER}",
    "fit.scheduler": f"the scheduler comes from the environment variable {ENV_SCHEDULER}",
}


class TrustError(ValueError):
    """A toolchain, cache or scheduler setting that is refused (one line; exit code 2)."""


def retired_message(key: str) -> str:
    return (f"{key}: no longer a config key (a config is data: it cannot choose a program, a library "
            f"or a server); {RETIRED_KEYS[key]} ({DOCS})")


def check_flags(text: str, where: str = ENV_CFLAGS) -> list[str]:
    """The words of a flags setting, each matching FLAG_RULES; TrustError otherwise."""
    if not isinstance(text, str):
        raise TrustError(f"{where}: expected {FLAGS_EXPECTED}, got {type(text).__name__}")
    words = text.split()
    for w in words:
        if not any(rule.fullmatch(w) for rule in FLAG_RULES):
            raise TrustError(f"{where}: expected {FLAGS_EXPECTED}, got {w[:60]!r} ({DOCS})")
    return words


def check_compiler(text: str, where: str = ENV_CC) -> str:
    """A compiler setting as one program word; TrustError for anything a shell would read as more."""
    if not isinstance(text, str) or not COMPILER_WORD.fullmatch(text.strip()):
        raise TrustError(f"{where}: expected one program (a name on PATH or a path, no spaces or shell "
                         f"characters), got {str(text)[:60]!r} ({DOCS})")
    return text.strip()


def toolchain(environ=None) -> dict:
    """The CodegenOptions fields that the environment sets: compiler, flags (derivative library,
    full belief, compiled iteration) and nlp_flags, each checked; cache_dir when set.  Unset
    variables leave CodegenOptions' defaults."""
    env = os.environ if environ is None else environ
    out: dict = {}
    if env.get(ENV_CC, "").strip():
        out["compiler"] = check_compiler(env[ENV_CC])
    if env.get(ENV_CFLAGS, "").strip():
        flags = " ".join(check_flags(env[ENV_CFLAGS], ENV_CFLAGS))
        out.update(flags=flags, flags_full=flags, driver_flags=flags)
    if env.get(ENV_NLP_CFLAGS, "").strip():
        out["nlp_flags"] = " ".join(check_flags(env[ENV_NLP_CFLAGS], ENV_NLP_CFLAGS))
    if env.get(ENV_CACHE_DIR, "").strip():
        out["cache_dir"] = env[ENV_CACHE_DIR].strip()
    return out


def resolved_compiler(compiler: str) -> str | None:
    """The compiler's absolute path (checked as one word), or None when it is not found."""
    return shutil.which(check_compiler(compiler, "compiler"))


def _writable_by_others(st: os.stat_result) -> bool:
    return bool(st.st_mode & (stat.S_IWGRP | stat.S_IWOTH))


def _owned_by_us(st: os.stat_result) -> bool:
    return not hasattr(os, "getuid") or st.st_uid == os.getuid()


def trusted_cache(path: str | Path) -> Path:
    """The code cache `path`, created (mode 0700) if missing; TrustError unless it is a directory of
    this user that no other user can write (else anyone could plant a library and its manifest)."""
    path = Path(path)
    try:
        path.mkdir(mode=0o700, parents=True, exist_ok=True)
        st = os.stat(path)
    except OSError as e:
        raise TrustError(f"code cache {path}: cannot be used ({e.strerror or e}); set {ENV_CACHE_DIR} ({DOCS})")
    if not stat.S_ISDIR(st.st_mode):
        raise TrustError(f"code cache {path}: not a directory; set {ENV_CACHE_DIR} ({DOCS})")
    if not _owned_by_us(st) or _writable_by_others(st):
        raise TrustError(f"code cache {path}: expected a directory of yours that no other user can write "
                         f"(owner uid {st.st_uid}, mode {stat.S_IMODE(st.st_mode):o}); chmod go-w it or set "
                         f"{ENV_CACHE_DIR} ({DOCS})")
    return path


def trusted_file(path: str | Path) -> bool:
    """`path` is a regular file (not a link) of this user that no other user can write."""
    try:
        st = os.lstat(path)
    except OSError:
        return False
    return stat.S_ISREG(st.st_mode) and _owned_by_us(st) and not _writable_by_others(st)


def scheduler_address(given: str | None = None, environ=None) -> str | None:
    """The dask scheduler's address: `given` (the command line's --scheduler), else
    EYEHAND_SCHEDULER, else None."""
    env = os.environ if environ is None else environ
    if given:
        return given
    return env.get(ENV_SCHEDULER, "").strip() or None


def without_others_write(path: str | Path):
    """Clear the group and other write bits of a file this process wrote into the cache (a umask
    of 002 would leave it group-writable, and trusted_file would then refuse it)."""
    mode = stat.S_IMODE(os.stat(path).st_mode)
    os.chmod(path, mode & ~(stat.S_IWGRP | stat.S_IWOTH))
