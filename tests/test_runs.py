"""The run directory's contract (eyehand_casadi/runs.py): the one choice of a run's directory and
the one checked reader of a solution.npz (no solver runs here)."""
from __future__ import annotations

import numpy as np
import pytest

from eyehand_casadi import runs
from eyehand_casadi.errors import ConfigError


def test_output_dir_is_the_configured_one_else_a_fresh_one(tmp_path, monkeypatch):
    assert runs.output_dir("somewhere/run", "configs/x.yaml", "-compare") == runs.Path("somewhere/run")
    monkeypatch.chdir(tmp_path)
    first = runs.output_dir(None, "configs/scene_03.yaml", "-simulate")
    assert first.parent == runs.RUNS_ROOT and first.name.startswith("scene_03-") and first.name.endswith("-simulate")
    first.mkdir(parents=True)
    second = runs.output_dir(None, "configs/scene_03.yaml", "-simulate")
    assert second != first and second.name.endswith("-simulate") and not second.exists()


def _npz(path, **arrays):
    np.savez(path, **arrays)
    return path


def test_read_solution_checks_what_it_is_asked_for(tmp_path):
    good = _npz(tmp_path / "good.npz", controls=np.zeros((4, 6)), belief=np.ones((5, 3)), t=np.arange(5.0))
    out = runs.read_solution(good, "--from", {"controls": (4, 6), "belief": (5, 3)}, ("controls", "belief"))
    assert out["controls"].dtype == float and set(out) == {"controls", "belief", "t"}
    bad = {
        "shape": (_npz(tmp_path / "shape.npz", controls=np.zeros((6, 4))), "of shape"),
        "nan": (_npz(tmp_path / "nan.npz", controls=np.full((4, 6), np.nan)), "finite"),
        "strings": (_npz(tmp_path / "str.npz", controls=np.array(["a"] * 24).reshape(4, 6)), "numbers"),
        "missing": (_npz(tmp_path / "missing.npz", U=np.zeros((4, 6))), "has no controls"),
        "pickled": (_npz(tmp_path / "pickled.npz", controls=np.array([{"a": 1}], dtype=object)), "cannot read"),
        "not a zip": (tmp_path / "text.npz", "not an .npz archive"),
        "absent": (tmp_path / "absent.npz", "not found"),
    }
    (tmp_path / "text.npz").write_text("not an archive")
    for what, (path, message) in bad.items():
        with pytest.raises(ConfigError, match=rf"^search\.init: .*{message}"):
            runs.read_solution(path, "search.init", {"controls": (4, 6)}, ("controls",))


def test_read_plan_needs_gains_only_for_a_feedback_policy(tmp_path):
    plan = _npz(tmp_path / "plan.npz", controls=np.zeros((4, 6)), belief=np.zeros((5, 3)))
    assert set(runs.read_plan(plan, 4, 3, 6, gains=False)) == {"controls", "belief"}
    with pytest.raises(ConfigError, match=r"^--from: .*has no gains \(a solve by Ipopt"):
        runs.read_plan(plan, 4, 3, 6, gains=True)
