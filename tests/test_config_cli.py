"""Config validation and the CLI's handling of user mistakes."""
import subprocess
import sys
from pathlib import Path

import pytest

from eyehand_casadi.config import ConfigError, load_config

ROOT = Path(__file__).resolve().parent.parent


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "eyehand_casadi.cli", *args], capture_output=True, text=True,
                          cwd=cwd or ROOT)


@pytest.mark.parametrize(
    "override, needle",
    [
        ("horizon.tua=0.02", "horizon.tua: unknown key; did you mean horizon.tau?"),
        ("model.sigma_h=abc", "model.sigma_h: expected a number"),
        ("horizon.N=true", "horizon.N: expected an integer"),
        ("model.sigma_h=-0.1", "model.sigma_h: expected a noise std per sqrt(s) in scene widths in [0, 10]"),
        ("prior.obstacle_variance=-1e-3", "prior.obstacle_variance: expected a variance in squared scene widths"),
        ("horizon.N=1", "horizon.N: expected an integer from 2 to 100000"),
        ("horizon.tau=0", "horizon.tau: expected a time step in seconds in [0.0001, 1]"),
        ("scene.target=[0.5, 1.4]", "scene.target: expected a point [x, y] inside the unit-square scene"),
        ("scene.gates.left=[[0.30, 0.6], [0.301, 0.6]]", "scene.gates.left: obstacles overlap"),
        ("scene.gates.right=[[0.65, 0.95], [0.75, 0.95]]", "scene.gates.right: unreachable"),
        ("belief=ful", "belief: expected one of isotropic, diagonal, full, got 'ful' (did you mean 'full'?)"),
    ],
)
def test_each_error_class_names_the_key(override, needle):
    with pytest.raises(ConfigError) as e:
        load_config(None, [override])
    assert needle in str(e.value)
    assert "\n" not in str(e.value)


def test_unknown_key_in_a_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("modle:\n  sigma_h: 0.1\n")
    with pytest.raises(ConfigError, match=r"^modle: unknown key; did you mean model\?$"):
        load_config(bad)


def test_overrides_apply_and_files_merge_over_defaults(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("horizon:\n  N: 40\n")
    cfg = load_config(f, ["model.sigma_h=0.03", "scene.gates.right=[[0.6, 0.4], [0.7, 0.4]]"])
    assert cfg["horizon"]["N"] == 40 and cfg["horizon"]["tau"] == 0.02
    assert cfg["model"]["sigma_h"] == 0.03
    assert cfg["scene"]["gates"]["right"] == [[0.6, 0.4], [0.7, 0.4]]


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--config", "configs/default.yaml", "--set", "horizon.NN=3"], "horizon.NN: unknown key; did you mean horizon.N?"),
        (["--config", "configs/default.yaml", "--set", "model.sigma_o=-1"], "model.sigma_o: expected a variance > 0"),
        (["--config", "configs/default.yaml", "--set", "horizon.N=1"], "horizon.N: expected an integer from 2 to 100000"),
        (["--config", "configs/default.yaml", "--set", "scene.hand1_start=[-0.1, 0.0]"], "scene.hand1_start"),
        (["--config", "configs/default.yaml", "--set", "nonsense"], "expected dotted.key=value"),
        (["--config", "does/not/exist.yaml"], "config file does/not/exist.yaml: not found"),
    ],
)
def test_cli_errors_exit_2_with_one_line_and_no_traceback(args, needle, tmp_path):
    res = _cli(*args, "--out", str(tmp_path / "out"))
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0]
    assert "Traceback" not in res.stderr + res.stdout
    assert not (tmp_path / "out").exists()
