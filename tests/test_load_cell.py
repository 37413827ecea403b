"""The socket load cell's statistics match its configuration (issue 16, item 5)."""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from conftest import mid_stance_walk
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


def test_step_deficit_is_what_the_next_ticks_reading_lacks_of_a_step():
    """A step in F_f at a 200 Hz tick: the sample at the tick's instant still sees the old
    force, the next tick reads the sample before its instant (9 of 10 samples of the new
    force), which lacks ``step_deficit`` of the step (-lc-x adds it back)."""
    config = LoadCellConfig(**QUIET)
    T = 1.0 / 200.0
    F_after = F_TRUE + np.array([100.0, -300.0, 40.0])
    m = _samples(config, 31, step_at=11, F_after=F_after)  # the tick at sample 10
    lacks = (F_after - m[19]) / (F_after - F_TRUE)             # read by the tick at 20
    beta = LoadCell(config).step_deficit(T)
    np.testing.assert_allclose(lacks, beta, rtol=1e-9)
    assert 1e-3 < beta < 1e-2                  # (1 − a)^9 for 200 Hz behind 2 kHz samples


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


# --- the reading as the force of eq. 4 (estimation.load_cell_force) ---------------------
def _reading(sub_sim, q, v, u, F, domain: int, samples: float = 1.0):
    from drake_prosthesis.estimation.load_cell_force import LoadCellForce

    system = LoadCellForce(sub_sim)
    context = system.CreateDefaultContext()
    for port, value in (("x_bar", np.concatenate([q, v])), ("u_s", u),
                        ("Jh_T_lambda", np.zeros(sub_sim.nv)), ("domain", [float(domain)]),
                        ("F_measured", F), ("samples", [samples])):
        system.GetInputPort(port).FixValue(context, np.asarray(value, float))
    return {name: system.GetOutputPort(name).Eval(context).copy()
            for name in ("F_hat", "net_force", "count")}


def _socket_jacobian(model, q) -> np.ndarray:
    """J̄_f from Drake: the socket frame's spatial velocity in its own frame, (x, z, pitch)."""
    from pydrake.multibody.tree import JacobianWrtVariable

    plant, context = model.plant, model.plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    frame = plant.GetFrameByName("prosthesis_thigh")   # the socket (models.names)
    J = plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, frame,
                                          np.zeros(3), plant.world_frame(), frame)
    return J[[3, 5, 1]]


def test_load_cell_force_is_the_readings_joint_space_force_and_keeps_the_foot_at_rest(sub_sim):
    """F_hat = J̄_fᵀ F_meas (J̄_f from Drake); in stance net_force − F_hat is a sole force
    J̄_hᵀλ that, with the torque and the reading, leaves the stance sole unaccelerated
    (eq. 4-5); in swing there is none; no sample or a NaN reading: no estimate."""
    from drake_prosthesis.plant.hybrid_plant import PNS, PS

    rng = np.random.default_rng(4)
    q = rng.normal(size=sub_sim.nq) * 0.2
    v = rng.normal(size=sub_sim.nv) * 0.5
    u, F = np.array([35.0]), np.array([80.0, -650.0, 12.0])
    JfT_F = _socket_jacobian(sub_sim, q).T @ F
    stance = _reading(sub_sim, q, v, u, F, PS)
    np.testing.assert_allclose(stance["F_hat"], JfT_F, rtol=1e-10, atol=1e-9)
    assert stance["count"][0] == 1.0
    sole = "prosthesis_sole"
    J = sub_sim.point_jacobian(q, sole)
    qdd = np.linalg.solve(sub_sim.mass_matrix(q), sub_sim.B @ u + stance["net_force"]
                          - sub_sim.bias(q, v))
    np.testing.assert_allclose(J @ qdd + sub_sim.point_bias_acceleration(q, v, sole), 0.0,
                               atol=1e-8)
    ground = stance["net_force"] - JfT_F
    np.testing.assert_allclose(ground, J.T @ np.linalg.lstsq(J.T, ground, rcond=None)[0],
                               atol=1e-8)                       # a force at the sole only
    assert np.linalg.norm(ground) > 10.0
    swing = _reading(sub_sim, q, v, u, F, PNS)
    np.testing.assert_allclose(swing["net_force"], swing["F_hat"], rtol=1e-12)
    for bad in (_reading(sub_sim, q, v, u, F, PS, samples=0.0),
                _reading(sub_sim, q, v, u, np.array([np.nan, 0.0, 0.0]), PS)):
        assert bad["count"][0] == 0.0
        np.testing.assert_array_equal(bad["F_hat"], 0.0)
        np.testing.assert_array_equal(bad["net_force"], 0.0)



@pytest.fixture(scope="module")
def mid_stance():
    """The gait, a plant and a mid-stance state of an id-clf-qp-ff walk (as
    test_reflected_inertia's ``setup``)."""
    return mid_stance_walk()


def test_lc_x_term_gives_the_closed_loops_acceleration_under_a_new_torque(mid_stance):
    """-lc-x (``LoadCellForce`` with the human's tracking model): a reading of the true
    F_f made under u_prev, turned into F_hat + F_per_u u_s, puts into eq. 4-5 of the light
    prosthesis the q̈̄ the full model (eq. 1-3, the paper's feedback-linearizing human
    reacting, on the gait) has under a new torque; F_per_u is D̄ A − B̄ − J̄_hᵀ L of the
    reflected model, and the term at u_prev is the reading. The reading held (-lc) is not."""
    from test_reflected_inertia import _closed_loop_subsystem_accel, reflected, subsystem_state

    from conftest import load
    from drake_prosthesis.control.human_controller import HumanControlConfig, HumanController
    from drake_prosthesis.estimation.load_cell_force import (
        LoadCellForce,
        reflected_force_per_torque,
    )
    from drake_prosthesis.plant.constraints import stack
    from drake_prosthesis.plant.dynamics import solve_constrained, solve_kkt
    from drake_prosthesis.plant.hybrid_plant import PS
    from drake_prosthesis.plant.subsystem import ProsthesisSubsystem

    gait, plant, q0, v0 = mid_stance
    s = subsystem_state(plant, q0, v0)
    ri = reflected(gait, "tracking")
    h = ri.human_map(s.q, s.v)                 # the full state on the gait at this q̄, q̄̇
    human = HumanController(load("human_prosthesis", "sim"), plant.constraints_per_domain(),
                            gait, HumanControlConfig(rate_hz=0.0))
    u_prev, u_new = np.array([15.0]), np.array([55.0])
    anchor = plant.model.point_position(h.q, plant.feet[PS])
    F_true = solve_constrained(plant.model, plant.constraints(PS, anchor), h.q, h.v,
                               plant.torque_vector(human.torque(h.q, h.v, u_prev, PS)[0],
                                                   u_prev)).multiplier("F_f")
    model = load("prosthesis", "sim")
    system = LoadCellForce(model, ri)
    context = system.CreateDefaultContext()
    for port, value in (("x_bar", np.concatenate([s.q, s.v])), ("u_s", u_prev),
                        ("Jh_T_lambda", np.zeros(model.nv)), ("domain", [float(PS)]),
                        ("F_measured", F_true), ("samples", [1.0])):
        system.GetInputPort(port).FixValue(context, np.asarray(value, float))
    F_hat = system.GetOutputPort("F_hat").Eval(context)
    per_u = system.GetOutputPort("F_per_u").Eval(context).reshape(model.nv, 1)
    light = ProsthesisSubsystem(model)
    JfT_F = light.interaction_jacobian(s.q, s.v).T @ F_true
    np.testing.assert_allclose(F_hat + per_u @ u_prev, JfT_F, rtol=1e-9, atol=1e-7)
    np.testing.assert_allclose(per_u, reflected_force_per_torque(
        light, ProsthesisSubsystem(ri), s.q, s.v), rtol=1e-12, atol=1e-12)

    def light_accel(term, per, u):
        c = stack(model, light.stance_constraints(), s.q, s.v)
        top = (model.B + per) @ u + term - model.bias(s.q, s.v)
        return solve_kkt(model.mass_matrix(s.q), c.J, top, -c.Jdot_v)[0]

    true_prev = _closed_loop_subsystem_accel(plant, human, h.q, h.v, u_prev[0])
    true_new = _closed_loop_subsystem_accel(plant, human, h.q, h.v, u_new[0])
    scale = np.max(np.abs(true_new))
    np.testing.assert_allclose(light_accel(JfT_F, 0 * per_u, u_prev), true_prev, rtol=1e-6,
                               atol=1e-6 * scale)                # the reading is the truth
    np.testing.assert_allclose(light_accel(F_hat, per_u, u_new), true_new, rtol=1e-6,
                               atol=1e-6 * scale)
    held = light_accel(JfT_F, 0 * per_u, u_new)                  # -lc: the reading held
    assert np.max(np.abs(held - true_new)) > 10 * scale
