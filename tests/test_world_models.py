"""The true worlds' models (world.model, world.drift; issue 21): rigid worlds all passable with each
obstacle's marginal the prior's, the models sharing their streams, nominal and still scenes."""
from __future__ import annotations

import numpy as np
import pytest

from eyehand_casadi.config import load_config
from eyehand_casadi.pipeline.settings import model_parameters, scene
from eyehand_casadi.model import layout
from eyehand_casadi.problem import build_problem
from eyehand_casadi.simulation import sample_worlds

OB = layout.OBSTACLES[0]  # state index of obstacle 1; obstacles 1-4 at OB, OB+2, OB+4, OB+6


@pytest.fixture(scope="module")
def problem():
    cfg = load_config(None, ["horizon.N=10", "horizon.tau=0.3"])
    return build_problem(model_parameters(cfg), scene(cfg), 10)


def gate_vectors(x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each gate's second obstacle minus its first, (T, 2) for the left and the right gate."""
    return x0[:, OB + 2:OB + 4] - x0[:, OB:OB + 2], x0[:, OB + 6:OB + 8] - x0[:, OB + 4:OB + 6]


def test_rigid_worlds_are_all_passable_and_each_obstacle_has_the_prior_marginal(problem):
    T = 4000
    rigid = sample_worlds(problem, T, seed=3, world={"model": "rigid"})
    mean = problem.scene.initial_mean()
    designed = gate_vectors(mean[None])
    for got, want in zip(gate_vectors(rigid.x0_true), designed):
        assert np.allclose(got, want, atol=1e-12)  # the gate's shape as designed in every world
    sd = np.sqrt(problem.scene.initial_variances())
    dev = (rigid.x0_true[:, layout.TARGET:] - mean[layout.TARGET:]) / sd[4:]
    # each coordinate standard normal: mean and SD within 4 standard errors, and a normal tail
    assert np.all(np.abs(dev.mean(axis=0)) < 4 / np.sqrt(T))
    assert np.all(np.abs(dev.std(axis=0) - 1) < 4 / np.sqrt(2 * T))
    assert np.all(np.abs(np.mean(np.abs(dev) > 1.96, axis=0) - 0.05) < 4 * np.sqrt(0.05 * 0.95 / T))
    # the two gates and the target move independently of one another
    c = np.corrcoef(dev[:, [0, 2, 6]].T)
    assert np.all(np.abs(c[np.triu_indices(3, 1)]) < 4 / np.sqrt(T))
    # independent worlds from the same seed: the same draws for the hands, target and first obstacles
    independent = sample_worlds(problem, T, seed=3)
    same = [*range(0, layout.TARGET + 4), *range(OB + 4, OB + 6)]
    assert np.array_equal(rigid.x0_true[:, same], independent.x0_true[:, same])
    assert np.array_equal(rigid.process, independent.process)
    overlap = [np.max(np.abs(v), axis=1) < 2 * load_config(None)["scene"]["obstacle_size"]
               for v in gate_vectors(independent.x0_true)]
    assert np.mean(overlap[0] | overlap[1]) > 0.1  # the independent model's squares often overlap


def test_nominal_world_is_the_prior_mean_and_still_scenes_do_not_drift(problem):
    nominal = sample_worlds(problem, 3, seed=4, world={"model": "nominal"})
    assert np.array_equal(nominal.x0_true, np.tile(problem.scene.initial_mean(), (3, 1)))
    assert np.any(nominal.process != 0) and np.any(nominal.observation != 0)
    drifting = sample_worlds(problem, 3, seed=4, world={"model": "rigid"})
    still = sample_worlds(problem, 3, seed=4, world={"model": "rigid", "drift": False})
    assert np.array_equal(still.x0_true, drifting.x0_true)
    assert np.array_equal(still.process[:, :, :4], drifting.process[:, :, :4])  # the hands still move
    assert np.all(still.process[:, :, 4:] == 0) and np.all(drifting.process[:, :, 4:] != 0)


@pytest.mark.parametrize("world, field", [
    ({"model": "tilted"}, "world.model"), ({"model": "scene"}, "world.scene"),
    ({"model": "rigid", "scene": {"target": [0.5, 0.9], "obstacles": [[0.4, 0.7]] * 4}}, "world.scene"),
    ({"drift": "yes"}, "world.drift")])
def test_bad_world_settings_name_the_field(problem, world, field):
    with pytest.raises(ValueError) as err:
        sample_worlds(problem, 2, seed=1, world=world)
    assert str(err.value).startswith(f"{field}:") and "\n" not in str(err.value)
