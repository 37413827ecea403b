"""The socket load cell's statistics match its configuration (issue 16, item 5)."""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_prosthesis.common.config_io import validate_tree
from drake_prosthesis.common.errors import UserError
from drake_prosthesis.hardware.load_cell import LoadCell, LoadCellConfig

QUIET = {"noise_force_n": 0.0, "noise_moment_nm": 0.0, "bias_walk_force_n": 0.0,
         "bias_walk_moment_nm": 0.0}
F_TRUE = np.array([120.0, -700.0, 35.0])


def _samples(config: LoadCellConfig, n: int, F=F_TRUE, step_at: int | None = None,
             F_after=None) -> np.ndarray:
    """The cell's output after each of its first n samples, for a constant true F_f
    (switched to ``F_after`` after sample ``step_at``)."""
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantVectorSource(np.asarray(F, float)))
    cell = builder.AddSystem(LoadCell(config))
    builder.Connect(source.get_output_port(), cell.GetInputPort("F_f"))
    sim = Simulator(builder.Build())
    root = sim.get_mutable_context()
    out, T = [], 1.0 / config.rate_hz
    for k in range(n):
        if step_at is not None and k == step_at:
            source.get_mutable_source_value(source.GetMyMutableContextFromRoot(root)
                                            ).SetFromVector(F_after)
        sim.AdvanceTo(k * T + T / 2)   # sample k taken at k T
        out.append(cell.GetOutputPort("F_measured").Eval(cell.GetMyContextFromRoot(root)))
    return np.array(out)


def test_white_noise_matches_its_standard_deviations():
    config = LoadCellConfig(noise_force_n=1.5, noise_moment_nm=0.08, bias_walk_force_n=0.0,
                            bias_walk_moment_nm=0.0, seed=4)
    m = _samples(config, 8000)
    err = m - F_TRUE
    assert np.allclose(err.std(axis=0), config.noise_std, rtol=0.05), err.std(axis=0)
    assert np.all(np.abs(err.mean(axis=0)) < 4 * config.noise_std / math.sqrt(len(m)))
    # White: the lag-one autocorrelation is that of independent draws.
    for i in range(3):
        assert abs(np.corrcoef(err[:-1, i], err[1:, i])[0, 1]) < 4 / math.sqrt(len(m))


def test_bias_is_a_random_walk_of_the_configured_density():
    config = LoadCellConfig(**{**QUIET, "bias_walk_force_n": 0.4, "bias_walk_moment_nm": 0.03},
                            seed=2)
    m = _samples(config, 8000)
    steps = np.diff(m - F_TRUE, axis=0)          # bias increments, the true force constant
    per_sqrt_s = steps.std(axis=0) * math.sqrt(config.rate_hz)
    assert np.allclose(per_sqrt_s, config.bias_walk_std, rtol=0.05), per_sqrt_s


def test_bandwidth_is_a_first_order_low_pass():
    config = LoadCellConfig(**QUIET, bandwidth_hz=50.0)
    F_after = F_TRUE + np.array([100.0, 100.0, 10.0])
    m = _samples(config, 200, step_at=100, F_after=F_after)
    fraction = (m[100:, 0] - F_TRUE[0]) / 100.0
    T = 1.0 / config.rate_hz
    t = np.arange(len(fraction)) * T             # sample 100 is the first after the step
    expected = 1 - np.exp(-2 * math.pi * config.bandwidth_hz * (t + T))
    assert np.allclose(fraction, expected, atol=1e-9)


def test_saturates_at_its_range():
    config = LoadCellConfig(**QUIET, range_force_n=500.0, range_moment_nm=20.0)
    m = _samples(config, 5)
    assert np.allclose(m[-1], [120.0, -500.0, 20.0])


def test_same_seed_same_draws_and_validation():
    config = LoadCellConfig(seed=7)
    assert np.array_equal(_samples(config, 50), _samples(config, 50))
    assert not np.array_equal(_samples(config, 50), _samples(dc.replace(config, seed=8), 50))
    with pytest.raises(UserError, match="noise_force_n"):
        validate_tree(LoadCellConfig(noise_force_n=-1.0))
    with pytest.raises(UserError, match="bandwidth_hz"):
        validate_tree(LoadCellConfig(bandwidth_hz=0.0))
