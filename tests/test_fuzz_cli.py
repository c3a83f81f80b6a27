"""Fuzz test of the command line (issue 13): random configs and `--set` texts.

Whatever it is given, eyehand-solve ends with exit 0, 1, 2 or 3, within a bound, and exit 2 always
prints exactly one line `error: <key>: <what was expected>` (exit 3: one line `internal error: ...`).
Seeded (derandomize), sized for CI: most cases run the CLI entry in-process on a tiny problem
(N = 10, no code generation, a few iterations); a few run it as a subprocess with a timeout, which
is what "never hangs" needs.  Issue 25 adds the security and scheduler cases: the retired keys
(codegen.compiler, ..., search.scheduler) and the toolchain's environment variables with hostile
values carrying a marker command (never run), and scheduler addresses on 127.0.0.1 only (a closed
port, a silent listener, malformed ones), each one line within its bound.
"""
from __future__ import annotations

import contextlib
import io
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from eyehand_casadi import cli, executors
from eyehand_casadi.config import SCHEMA, load_config
from eyehand_casadi.trust import RETIRED_KEYS

ROOT = Path(__file__).resolve().parent.parent
ERROR_LINE = re.compile(r"^error: \S.*?: \S.*$")
INTERNAL_LINE = re.compile(r"^internal error: \S.*$")
IN_PROCESS_TIMEOUT_S = 60


def _dotted_keys(schema, prefix=""):
    for key, spec in schema.items():
        yield f"{prefix}{key}"
        if isinstance(spec, dict):
            yield from _dotted_keys(spec, f"{prefix}{key}.")


KEYS = sorted(_dotted_keys(SCHEMA)) + sorted(RETIRED_KEYS)  # the retired keys are fuzzed too (one-line errors)
# Applied after the fuzzed texts: the problem stays tiny and every solver bounded, whatever they set.
TINY = ["horizon.N=10", "horizon.tau=0.075", "belief=isotropic", "search.enabled=false", "search.workers=1",
        "codegen.enabled=false", "solver.max_iterations=5", "solver.verbose=0", "nlp.max_iter=5", "nlp.max_wall_s=5",
        "nlp.verbose=false", "nlp.codegen=false", "output.figures=false", "output.animate=false"]

numbers = st.one_of(
    st.integers(min_value=-10**6, max_value=10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 1, 2, 0.5, 1e-324, 5e-324, 1e300, -1e300, 1e-12, 1e12, 0.001, 40, 0.075]),
)
scalars = st.one_of(numbers, st.booleans(), st.none(), st.text(max_size=12),
                    st.sampled_from(["ddp", "ipopt", "fatrop", "full", "gaussian", "quu", "png", "-O2", '"', "'"]))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                       st.dictionaries(st.text(max_size=8), inner, max_size=3)),
                      max_leaves=8)
point_like = st.lists(st.floats(min_value=-0.2, max_value=1.2), min_size=0, max_size=3)


def _yaml_text(value) -> str:
    try:
        return yaml.safe_dump(value, default_flow_style=True, width=10**6).strip().removesuffix("...").strip()
    except (yaml.YAMLError, ValueError, RecursionError):
        return repr(value)


def _leaves(tree, prefix=""):
    for key, value in tree.items():
        if isinstance(value, dict):
            yield from _leaves(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


def _near(value):
    """Values near a default: mostly valid, some just outside a range."""
    if isinstance(value, bool):
        return st.booleans()
    if isinstance(value, int):
        return st.sampled_from([value, value + 1, 2 * value, 0, -1, 1])
    if isinstance(value, float):
        return st.sampled_from([value * f for f in (1, 0, 0.1, 0.5, 2, 10, 1e3, -1)])
    if isinstance(value, str):
        return st.sampled_from([value, value[:-1], value.upper(), "ddp", "ipopt", "full", "diagonal", "paper", "none"])
    if isinstance(value, list):
        return st.sampled_from([value, value[:1], value[::-1], [], [value]])
    return st.sampled_from([None, "/nonexistent.npz", "/dev/null", "."])


DEFAULT_LEAVES = sorted(_leaves(load_config(None)))
plausible_sets = st.sampled_from(DEFAULT_LEAVES).flatmap(
    lambda kv: _near(kv[1]).map(lambda v: f"{kv[0]}={_yaml_text(v)}"))

set_texts = st.one_of(
    plausible_sets, plausible_sets, plausible_sets,
    st.builds(lambda k, v: f"{k}={_yaml_text(v)}", st.sampled_from(KEYS), st.one_of(values, point_like)),
    st.builds(lambda k, v: f"{k}={v}", st.sampled_from(KEYS), st.text(max_size=20)),
    st.builds(lambda k, n: f"{k}={'9' * n}", st.sampled_from(KEYS), st.integers(4000, 6000)),  # past int-to-str
    st.builds(lambda k, v: f"{k}={v}", st.text(max_size=12), st.text(max_size=12)),
    st.text(max_size=24),
)


def _config_tree(draw_keys):
    tree: dict = {}
    for key, value in draw_keys:
        node = tree
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {}) if isinstance(node.get(part, {}), dict) else {}
        node[parts[-1]] = value
    return tree


plausible_pairs = st.sampled_from(DEFAULT_LEAVES).flatmap(lambda kv: _near(kv[1]).map(lambda v: (kv[0], v)))
config_texts = st.one_of(
    st.lists(plausible_pairs, max_size=6).map(lambda kv: yaml.safe_dump(_config_tree(kv), width=10**6)),
    st.lists(plausible_pairs, max_size=6).map(lambda kv: yaml.safe_dump(_config_tree(kv), width=10**6)),
    st.lists(st.tuples(st.sampled_from(KEYS), st.one_of(values, point_like)), max_size=5)
    .map(lambda kv: yaml.safe_dump(_config_tree(kv), width=10**6)),
    st.text(max_size=80),
    st.binary(max_size=80).map(lambda b: b.decode("latin-1")),
)


def _check(code: int, err: str):
    assert code in (0, 1, 2, 3), (code, err)
    lines = err.strip().splitlines()
    if code == 2:
        assert len(lines) == 1 and ERROR_LINE.match(lines[0]), err
    if code == 3:
        assert INTERNAL_LINE.match(lines[-1]), err
    assert "Traceback" not in err or code == 3


class _Alarm(Exception):
    pass


@contextlib.contextmanager
def _time_limit(seconds: int):
    def on_alarm(signum, frame):
        raise _Alarm(f"no exit within {seconds} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _run_in_process(config_text: str | None, sets: list[str]) -> tuple[int, str]:
    return _run_cli(config_text, [*sets, *TINY])


def _run_cli(config_text: str | None, all_sets: list[str], env: dict | None = None, argv_extra=(),
             main=cli.solve_main) -> tuple[int, str]:
    """`main` in this process on the config text (None: the defaults) with these --set texts,
    `env` set for the call (restored after); (exit code, stderr)."""
    env = env or {}
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    work = Path(tempfile.mkdtemp(prefix="eyehand-fuzz-"))
    try:
        config = ROOT / "configs" / "default.yaml"
        if config_text is not None:
            config = work / "config.yaml"
            config.write_text(config_text, encoding="utf-8", errors="surrogateescape")
        argv = ["--config", str(config), "--out", str(work / "run"), *argv_extra]
        for text in all_sets:
            argv += ["--set", text]
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), _time_limit(IN_PROCESS_TIMEOUT_S):
            try:
                code = main(argv)
            except SystemExit as e:  # argparse
                code = e.code
        return code, err.getvalue()
    finally:
        shutil.rmtree(work, ignore_errors=True)
        for k, v in saved.items():
            os.environ.pop(k) if v is None else os.environ.update({k: v})


FUZZ = settings(derandomize=True, database=None, deadline=None, max_examples=120,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@FUZZ
@given(sets=st.lists(set_texts, max_size=4))
def test_fuzzed_set_texts_end_with_a_known_exit(sets):
    code, err = _run_in_process(None, sets)
    _check(code, err)


@settings(FUZZ, max_examples=60)
@given(text=config_texts, sets=st.lists(set_texts, max_size=2))
def test_fuzzed_config_files_end_with_a_known_exit(text, sets):
    code, err = _run_in_process(text, sets)
    _check(code, err)


@pytest.mark.parametrize("sets", [
    ["solver.name=fatrop", "model.sigma_h=10", "model.sigma_c=10"],
    ["solver.name=ipopt", "nlp.warm_start=/dev/null"],
    ["horizon={N: 12, tau: 1}", "model={l_k: 1.0e-6, mu: 60}", "search.lead_times_s=[60, -60]"],
    ["model.sigma_h=1e300", "horizon.N=" + "9" * 5000],
])
def test_subprocess_runs_never_hang(tmp_path, sets):
    argv = [sys.executable, "-m", "eyehand_casadi.cli", "--config", "configs/default.yaml", "--out", str(tmp_path / "r")]
    for text in [*sets, *TINY]:
        argv += ["--set", text]
    res = subprocess.run(argv, capture_output=True, text=True, cwd=ROOT, timeout=120)
    _check(res.returncode, res.stderr)


# ------------------------------------------------------------------------------------------------
# Security and scheduler cases (issue 25): whatever a config, a --set or the environment says, no
# command runs (a marker file never appears), and a scheduler is one line within its bound.
RETIRED = sorted(RETIRED_KEYS)
HOSTILE = ["sh -c 'touch {m}' sh", "cc;touch {m};cc", "-O2 -wrapper /bin/sh,-c,touch\\ {m}", "$(touch {m})",
           "`touch {m}`", "cc && touch {m}", "-fplugin={m}", "-B{m}", "-specs={m}", "| touch {m}", "-O2\ntouch {m}"]
hostile = st.one_of(st.sampled_from(HOSTILE), st.text(max_size=12).map(lambda t: t + ";touch {m}"),
                    st.text(max_size=12).map(lambda t: "-O2 " + t + " $(touch {m})"))


def _run_cli_with(env: dict, config_text: str | None, sets: list[str], argv_extra=(), codegen=False,
                  main=cli.solve_main) -> tuple[int, str]:
    """_run_cli with the test's own `sets` after TINY and code generation on or off."""
    return _run_cli(config_text, [*TINY, *sets, f"codegen.enabled={'true' if codegen else 'false'}"], env,
                    argv_extra, main)


@settings(FUZZ, max_examples=40)
@given(key=st.sampled_from(RETIRED), value=hostile, in_file=st.booleans())
def test_fuzzed_retired_keys_run_nothing(key, value, in_file):
    with tempfile.TemporaryDirectory() as tmp:
        marker = Path(tmp) / "marker"
        value = value.replace("{m}", str(marker))
        section, name = key.split(".")
        text = yaml.safe_dump({section: {name: value}}) if in_file else None
        sets = [] if in_file else [f"{key}={_yaml_text(value)}"]
        code, err = _run_cli_with({}, text, sets, codegen=True)
        _check(code, err)
        assert code == 2 and err.startswith(f"error: {key}: no longer a config key"), err
        assert not marker.exists()


@settings(FUZZ, max_examples=40)
@given(name=st.sampled_from(["EYEHAND_CC", "EYEHAND_CFLAGS", "EYEHAND_NLP_CFLAGS"]), value=hostile)
def test_fuzzed_toolchain_environment_runs_nothing(name, value):
    with tempfile.TemporaryDirectory() as tmp:
        marker = Path(tmp) / "marker"
        value = value.replace("{m}", str(marker)).replace("\x00", "")
        code, err = _run_cli_with({name: value}, None, ["nlp.codegen=true"], codegen=True)
        _check(code, err)
        assert code == 2 and err.startswith(f"error: {name}: expected"), err
        assert not marker.exists()


@pytest.fixture(scope="module")
def loopback():
    """Addresses on 127.0.0.1 only: a port that was just closed, and one that accepts and never answers."""
    closed = socket.socket()
    closed.bind(("127.0.0.1", 0))
    closed_port = closed.getsockname()[1]
    closed.close()
    silent = socket.socket()
    silent.bind(("127.0.0.1", 0))
    silent.listen(64)
    held = []
    threading.Thread(target=lambda: [held.append(silent.accept()) for _ in iter(int, 1)], daemon=True).start()
    yield {"closed": closed_port, "silent": silent.getsockname()[1]}
    silent.close()


no_colon = st.text(alphabet=st.characters(blacklist_characters=":/\x00", blacklist_categories=("Cs",)), max_size=12)
address_kinds = st.one_of(
    st.sampled_from(["tcp://127.0.0.1:{closed}", "tcp://127.0.0.1:{silent}", "tls://127.0.0.1:{silent}",
                     "ws://127.0.0.1:{closed}", "tcp://[::1]:{closed}", "udp://127.0.0.1:{closed}"]),
    no_colon, no_colon.map(lambda t: "tcp://" + t))


@settings(FUZZ, max_examples=16)
@given(template=address_kinds, section=st.sampled_from(["search", "simulate"]), from_env=st.booleans())
def test_fuzzed_scheduler_addresses_are_one_line_within_the_bound(loopback, template, section, from_env):
    import time

    address = template.replace("{closed}", str(loopback["closed"])).replace("{silent}", str(loopback["silent"]))
    env = {"EYEHAND_SCHEDULER": address} if from_env else {}
    extra = [] if from_env else [f"--scheduler={address}"]
    main = cli.solve_main if section == "search" else cli.simulate_main
    # the bound is the probe's (CONNECT_TIMEOUT_S), timed alone: the whole command's wall time also
    # holds the problem's build, which a loaded machine stretches (58 s once); _run_cli's own time
    # limit catches a hang of the rest
    probe, durations = executors.probe_scheduler, []

    def timed_probe(*args, **kwargs):
        t0 = time.monotonic()
        try:
            return probe(*args, **kwargs)
        finally:
            durations.append(time.monotonic() - t0)

    executors.probe_scheduler = timed_probe
    try:
        code, err = _run_cli_with(env, None, [f"{section}.executor=dask", "search.enabled=true", "simulate.trials=2"],
                                  extra, main=main)
    finally:
        executors.probe_scheduler = probe
    _check(code, err)
    assert code == 2 and err.count("\n") == 1, err
    assert all(d < executors.CONNECT_TIMEOUT_S + 5 for d in durations), (durations, err)
    if "{silent}" in template:  # a socket that accepts and never answers: the probe ran and waited out its bound
        assert durations and max(durations) >= 0.9 * executors.CONNECT_TIMEOUT_S, (durations, err)
