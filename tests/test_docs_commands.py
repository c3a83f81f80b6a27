"""Every shell command the README and the docs site show, run as written at cheap settings.

A fenced `sh` block in README.md or docs/**/*.md is preceded by a marker line:

    <!-- docs-test: run -->              the block runs here (bash -euo pipefail), in a scratch
                                         directory, at cheap settings (below)
    <!-- docs-test: skip (REASON) -->    it cannot run in a test, and REASON says why and where
                                         its code path is tested instead

Cheap settings: the scratch directory's configs/ holds every config of the repository with
`horizon: {N: 40, tau: 0.075}`, `search.enabled: false` and `solver.verbose: 0` merged in, and
`eyehand-simulate` runs `--trials 6 --workers 1` (appended, so they win over the block's own).
Everything else is the block's text: the same commands, options, paths and their exit codes.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md"] + sorted((ROOT / "docs").rglob("*.md"))
BLOCK = re.compile(r"^```(?:sh|bash|shell)\n(.*?)^```", re.S | re.M)
MARKER = re.compile(r"<!-- docs-test: (run|skip \((.+?)\)) -->\n$")
CHEAP = {"horizon": {"N": 40, "tau": 0.075}, "search": {"enabled": False}, "solver": {"verbose": 0}}
PRELUDE = """\
eyehand-simulate() { command eyehand-simulate "$@" --trials 6 --workers 1; }
python() { command "$EYEHAND_TEST_PYTHON" "$@"; }
"""


def shell_blocks():
    """(page, line, marker or None, skip reason, text) of every fenced shell block."""
    found = []
    for page in PAGES:
        src = page.read_text()
        for m in BLOCK.finditer(src):
            before = src[:m.start()]
            marker = MARKER.search(before[before.rstrip("\n").rfind("\n") + 1:] if before else "")
            found.append((page.relative_to(ROOT), before.count("\n") + 1,
                          marker.group(1).split()[0] if marker else None,
                          marker.group(2) if marker else None, m.group(1)))
    return found


BLOCKS = shell_blocks()
RUN = [b for b in BLOCKS if b[2] == "run"]


def test_every_shell_block_is_run_or_says_why_not():
    assert len(BLOCKS) >= 8 and len(RUN) >= 4  # the pages were read
    unmarked = [f"{p}:{line}" for p, line, kind, _, _ in BLOCKS if kind is None]
    assert not unmarked, f"shell blocks without a <!-- docs-test: ... --> marker: {unmarked}"
    for p, line, kind, reason, _ in BLOCKS:
        assert kind == "run" or len(reason.split()) >= 4, f"{p}:{line}: a skip needs its reason"


def _scratch(tmp_path: Path, cache_dir: Path) -> dict:
    """A scratch checkout: the cheap configs, the repository's sweeps and scripts, an empty
    docs/figures, and the session's compiled libraries."""
    for src in (ROOT / "configs").rglob("*.yaml"):
        cfg = yaml.safe_load(src.read_text()) or {}
        for section, values in CHEAP.items():
            cfg[section] = {**(cfg.get(section) or {}), **values}
        dst = tmp_path / "configs" / src.relative_to(ROOT / "configs")
        dst.parent.mkdir(parents=True, exist_ok=True)
        dst.write_text(yaml.safe_dump(cfg))
    for name in ("sweeps", "scripts"):
        (tmp_path / name).symlink_to(ROOT / name)
    (tmp_path / "docs" / "figures").mkdir(parents=True)
    (tmp_path / ".venv").symlink_to(sys.prefix)  # the venv itself: a lone link to python loses it
    (tmp_path / "xdg").mkdir()
    (tmp_path / "xdg" / "eyehand-casadi").symlink_to(cache_dir)
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path / "xdg"), EYEHAND_TEST_PYTHON=sys.executable,
               MPLBACKEND="Agg", PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    return env


@pytest.mark.slow
@pytest.mark.parametrize("page,line,text", [(p, line, t) for p, line, _, _, t in RUN],
                         ids=[f"{p}:{line}" for p, line, *_ in RUN])
def test_the_docs_command_runs(page, line, text, tmp_path, cache_dir):
    env = _scratch(tmp_path, cache_dir)
    script = "set -euo pipefail\n" + PRELUDE + text
    proc = subprocess.run(["bash", "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=900, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, f"{page}:{line} exit {proc.returncode}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    # what the block says it writes is there
    for target in re.findall(r"--out (\S+)", text):
        if "$" not in target:
            assert (tmp_path / target).is_dir(), target
    for target in re.findall(r"^cp \S+ (\S+)$", text, re.M):
        assert (tmp_path / target).stat().st_size > 0, target


def test_scratch_configs_are_cheap_and_otherwise_the_repository_s(tmp_path, cache_dir):
    from eyehand_casadi.config import load_config

    _scratch(tmp_path, cache_dir)
    for src in (ROOT / "configs").rglob("*.yaml"):
        cheap = load_config(tmp_path / "configs" / src.relative_to(ROOT / "configs"))
        full = load_config(src)
        assert cheap["horizon"]["N"] == 40 and cheap["search"]["enabled"] is False
        assert cheap["scene"] == full["scene"] and cheap["model"] == full["model"], src
    assert shutil.which("bash")


def test_the_site_s_api_example_is_the_readme_s():
    """docs/usage.md repeats the README's Python example (tests/test_user_surface.py runs it)."""
    pat = re.compile(r"<!-- api-example:begin -->\s*```python\n(.*?)```", re.S)
    readme, usage = (pat.search((ROOT / p).read_text()) for p in ("README.md", "docs/usage.md"))
    assert readme and usage and readme.group(1) == usage.group(1)


def test_the_readme_s_links_reach_files_of_the_repository():
    """The README is read on its own (the site does not include it): its relative links must exist."""
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", (ROOT / "README.md").read_text())
    local = [link for link in links if "://" not in link]
    assert len(local) >= 10
    missing = [link for link in local if not (ROOT / link).exists()]
    assert not missing, missing
