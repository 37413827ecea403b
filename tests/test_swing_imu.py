"""The swing ID-CLF-QP, the socket IMU and its filter (issue 17, items 3-4; beyond the paper)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import random_state
from drake_prosthesis.common.errors import UserError
from drake_prosthesis.control.id_clf_qp import QPWeights
from drake_prosthesis.control.joint_laws import swing_feedback_linearization
from drake_prosthesis.control.prosthesis_controller import diagnostic
from drake_prosthesis.control.res_clf import RESCLF
from drake_prosthesis.control.swing_clf_qp import SwingCLFQP, swing_torque_given_base
from drake_prosthesis.hardware.imu import ImuConfig
from drake_prosthesis.hardware.imu_filter import ESTIMATE_FIELDS, THETA, SocketEkf
from drake_prosthesis.models.names import PNS
from drake_prosthesis.plant.subsystem import ProsthesisSubsystem
from drake_prosthesis.sim.scenarios import load_scenario
from drake_prosthesis.sim.simulation import simulate

BASE = ("base_x", "base_z", "base_pitch")


def _swing_case(model, seed):
    q, v = random_state(model, seed, interface_rigid=False)
    rng = np.random.default_rng(100 + seed)
    knee = [model.v_index("prosthesis_knee")]
    y, y_dot, ydd_d = rng.normal(scale=0.2, size=1), rng.normal(size=1), rng.normal(size=1) * 5
    # The interaction term J̄_fᵀ F_f of a socket wrench: nothing on the knee's row.
    force = ProsthesisSubsystem(model).interaction_jacobian(q, v).T @ rng.normal(scale=200,
                                                                                size=3)
    return q, v, knee, y, y_dot, ydd_d, force


@pytest.mark.parametrize("seed", range(5))
def test_swing_qp_torque_equals_swing_feedback_linearization_with_exact_model_and_force(
        sub_sim, seed):
    """Model and F exact, limits inactive, σ → 0: the QP's torque is feedback
    linearization's with q̈_knee = ÿ_d + ν_pd (the RES-CLF's own PD), and with the
    base acceleration that torque produces measured instead of F (swing_force: imu), too."""
    q, v, knee, y, y_dot, ydd_d, force = _swing_case(sub_sim, seed)
    clf = RESCLF(1, 0.05)
    qp = SwingCLFQP(sub_sim, knee, clf, np.array([1e6]), QPWeights(sigma=1e-10, rho=1e4))
    r = qp.solve(q, v, y, y_dot, ydd_d, force)
    assert r.success and r.delta < 1e-6
    qdd_knee = ydd_d + clf.nu_pd(y, y_dot)
    u_fl = swing_feedback_linearization(sub_sim, q, v, knee, qdd_knee, force)
    assert r.u == pytest.approx(u_fl, rel=1e-4, abs=1e-3)
    assert r.Vdot <= r.bound + 1e-6
    # The base acceleration the exact F and that torque give (eq. 4 forward), measured:
    qdd = np.linalg.solve(sub_sim.mass_matrix(q), sub_sim.B @ u_fl + force - sub_sim.bias(q, v))
    base = [sub_sim.v_index(j) for j in BASE]
    r_imu = qp.solve(q, v, y, y_dot, ydd_d, np.zeros(sub_sim.nv), qdd[base])
    assert r_imu.success and r_imu.u == pytest.approx(u_fl, rel=1e-4, abs=1e-3)
    assert swing_torque_given_base(sub_sim, q, v, knee, qdd_knee, base, qdd[base]) == \
        pytest.approx(u_fl, rel=1e-9, abs=1e-9)


def test_gyro_integration_error_has_the_configured_random_walk():
    """Prediction only (a swing), exact start and bias: θ̂ − θ after n samples is the sum
    of n white gyro samples times T, so its standard deviation is N_g √(n T). Over 250
    seeds the sample standard deviation lies within 15 % of it (the sample std's own
    relative spread is 1/√(2·250) = 4.5 %), and the mean within 4 standard errors of 0."""
    imu = ImuConfig(gyro_bias_walk=0.0)
    ekf = SocketEkf(imu, imu.filter)
    T, n, seeds = 1e-3, 400, 250
    sigma = imu.white_stds(T)[0]
    truth_rate = 3.0 * np.sin(np.linspace(0, np.pi, n))    # a swing-like pitch rate
    errors = []
    for seed in range(seeds):
        noise = np.random.default_rng(seed).standard_normal(n) * sigma
        x, P = ekf.initial(0.0, np.zeros(2))
        x[1] = imu.gyro_bias_rad_s                           # the bias, known
        theta = 0.0
        for k in range(n):
            x, P = ekf.predict(x, P, truth_rate[k] + imu.gyro_bias_rad_s + noise[k],
                               np.array([0.0, 9.81]), T)
            theta += truth_rate[k] * T
        errors.append(x[THETA] - theta)
    expected = imu.gyro_noise_density * math.sqrt(n * T)
    assert np.std(errors) == pytest.approx(expected, rel=0.15)
    assert abs(np.mean(errors)) < 4 * expected / math.sqrt(seeds)   # unbiased


@pytest.fixture(scope="module")
def imu_walk():
    """Two steps of paper-hardware with the IMU (BMI160 noise and offsets): one swing."""
    config = load_scenario("paper-hardware", steps=2)
    config.prosthesis.hardware.imu.enabled = True
    config.prosthesis.swing, config.prosthesis.swing_force = "clf-qp", "imu"
    return config, simulate(config)


def test_filter_pitch_error_in_a_recorded_swing_is_within_its_noise_bound(imu_walk):
    """In swing the filter integrates the gyro from its toe-off estimate (σ₀, and σ_b
    of the gyro bias), so its pitch error after t is within

        σ(t) = √((σ₀ + t σ_b)² + N_g² t + σ_w² t³ / 3)

    (Cauchy-Schwarz on the cross term; white noise N_g, bias walk σ_w: the configured
    IMU). Every swing tick is within 3 σ(t), and the bound is not vacuous: the first
    swing follows one stance of aiding (σ₀ ≈ 0.65°, the gyro's 3 °/s offset not yet
    learnt to better than ≈ 1 °/s), so 3 σ stays below 4° (measured 3.5°, the error's
    largest 0.69°)."""
    config, result = imu_walk
    logs, imu = result.logs, config.prosthesis.hardware.imu
    assert result.summary["steps_completed"] == 2
    est, truth = logs["imu_estimate"], logs["imu_truth"]
    domain = np.round(diagnostic(logs["diagnostics"], "domain"))[:len(est)]
    t = logs["t_ticks"][:len(est)]
    swing = np.flatnonzero(domain == PNS)
    assert len(swing) > 50
    start = swing[0]
    s0 = est[start, ESTIMATE_FIELDS.index("theta_sigma")]
    sb = est[start, ESTIMATE_FIELDS.index("gyro_bias_sigma")]
    dt = t[swing] - t[start]
    bound = np.sqrt((s0 + dt * sb) ** 2 + imu.gyro_noise_density ** 2 * dt
                    + imu.gyro_bias_walk ** 2 * dt ** 3 / 3)
    error = est[swing, THETA] - truth[swing, 0]
    assert np.all(np.abs(error) <= 3 * bound)
    assert 3 * bound.max() < math.radians(4.0)


def test_swing_summary_says_which_law_ran_and_what_it_saw(imu_walk):
    _, result = imu_walk
    swing = result.summary["swing"]
    assert swing["law"] == "clf-qp" and swing["force"] == "imu"
    assert "IMU's filter" in swing["saw"]
    assert result.summary["rms_swing_knee_deg"] < 5.0
    assert result.summary["swing_clf_condition_met_fraction"] > 0.9


@pytest.mark.parametrize("yaml, field", [
    ("prosthesis: {swing: clf}", "prosthesis.swing"),
    ("prosthesis: {swing: clf-qp, swing_force: imu}", "prosthesis.swing_force"),
    ("prosthesis: {hardware: {imu: {enabled: true, rate_hz: 300.0}}}",
     "prosthesis.hardware.imu.rate_hz"),
    ("prosthesis: {hardware: {imu: {gyro_noise_density: -1.0}}}",
     "prosthesis.hardware.imu.gyro_noise_density"),
    ("prosthesis: {hardware: {imu: {filter: {acceleration_window: 0}}}}",
     "prosthesis.hardware.imu.filter.acceleration_window"),
])
def test_bad_swing_and_imu_config_is_a_one_line_user_error(tmp_path, yaml, field):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml + "\n")
    scenario = "paper-sim" if "swing_force: imu" in yaml else "paper-hardware"
    with pytest.raises(UserError) as err:
        load_scenario(scenario, path)
    message = str(err.value)
    assert field in message and "\n" not in message


def test_controller_swing_clf_qp_tick_is_the_qp_with_the_exact_force(sub_sim):
    """The controller's swing tick with ``swing: clf-qp``, ``swing_force: exact``: the
    torque of feedback linearization with ÿ_knee = ν_pd, F = J̄_fᵀ F_f from the oracle
    port, in the swing phase (τ, τ̇) of the sensors (the wiring of the QP above)."""
    from test_controller_units import Tick

    from drake_prosthesis.control.joint_laws import swing_outputs

    tick = Tick(sub_sim, swing="clf-qp", swing_force="exact")
    q, v, *_ = _swing_case(sub_sim, 0)
    phase = (0.4, 2.0)
    tick.set(q, v, PNS, phase)
    out = tick.run()
    ctrl = tick.ctrl
    knee = ctrl._v_idx
    y, y_dot, ydd_d = swing_outputs(q[ctrl._q_idx], v[knee], ctrl.gait_pns.curves, *phase)
    force = ProsthesisSubsystem(sub_sim).interaction_jacobian(q, v).T @ tick.F_f
    u_fl = swing_feedback_linearization(sub_sim, q, v, knee, ydd_d + ctrl.clf.nu_pd(y, y_dot),
                                        force)
    assert np.all(np.abs(u_fl) < ctrl.u_max)          # the limits inactive
    assert out["u_s"] == pytest.approx(u_fl, rel=1e-4, abs=1e-3)
    assert out["d"].qp_solved == 1.0 and out["d"].delta < 1e-6


def test_midpoint_swing_hold_extrapolates_the_law_torque_half_a_tick(sub_sim):
    """``swing_hold: midpoint`` holds u_k + ½ (u_k − u_{k−1}) of the swing law's own
    torques (the ZOH's half-tick delay removed to first order), not on a swing's first
    two ticks (the first has no last torque; with ``swing_force: imu`` its base
    acceleration reads zero, so the second does not extrapolate from it), and starts
    again after a stance tick. The law's torques are those of ``swing_hold: tick``."""
    from test_controller_units import Tick

    from drake_prosthesis.models.names import PS

    q, v, *_ = _swing_case(sub_sim, 1)
    phases = [(0.10, 2.0), (0.25, 2.4), (0.45, 2.8), (0.60, 2.2)]
    domains = [PNS, PNS, PNS, PNS, PS, PNS, PNS, PNS]
    phases = [*phases, (0.0, 0.0), *phases[:3]]
    runs = {}
    for hold in ("tick", "midpoint"):
        tick = Tick(sub_sim, swing="feedback-linearization", swing_force="exact",
                    swing_hold=hold)
        u = []
        for k, (domain, phase) in enumerate(zip(domains, phases, strict=True)):
            tick.set(q, v, domain, phase)
            u.append(tick.run(k * tick.config.period_s)["u_s"][0])
        runs[hold] = np.array(u)
    law, held = runs["tick"], runs["midpoint"]
    assert np.ptp(law[:4]) > 1.0                       # the torques differ tick to tick
    swing_ticks = [0, 1, 2, 3, 5, 6, 7]
    expected = law.copy()
    for k in (2, 3, 7):                                # the third tick of a swing on
        expected[k] = law[k] + 0.5 * (law[k] - law[k - 1])
    assert held[swing_ticks] == pytest.approx(expected[swing_ticks], rel=1e-9, abs=1e-9)
    assert held[4] == pytest.approx(law[4], abs=1e-9)  # stance: untouched


@pytest.fixture(scope="module")
def held_swing_walks():
    """Eight steps of paper-hardware (no IMU) with the swing feedback linearization and
    the exact force, its torque held at the tick (the reference) and at the midpoint."""
    runs = {}
    for hold in ("tick", "midpoint"):
        config = load_scenario("paper-hardware", steps=8)
        config.prosthesis.swing, config.prosthesis.swing_force = (
            "feedback-linearization", "exact")
        config.prosthesis.swing_hold = hold
        runs[hold] = simulate(config)
    return runs


def _strikes(logs):
    """(knee at each prosthesis strike (deg), each swing's duration (s))."""
    t, x, dom = logs["t"], logs["x"], np.round(logs["domain"][:, 0])
    knee = list(logs["joint_names"]).index("prosthesis_knee")
    strike = np.flatnonzero((dom[:-1] == PNS) & (dom[1:] != PNS))
    toe_off = np.flatnonzero((dom[:-1] != PNS) & (dom[1:] == PNS))
    durations = [t[s] - t[toe_off[toe_off < s][-1]] for s in strike]
    return np.degrees(x[strike, knee]), np.array(durations)


def test_midpoint_hold_lands_the_swing_on_the_design_and_keeps_the_pace(held_swing_walks):
    """The default gait's swing foot reaches the ground grazing (0.4 mm above it over
    the last 1.5 % of τ), so 0.1° of knee decides when it strikes. With the swing
    torque held at the tick the knee lags (too flexed) at the end of the swing, the
    foot strikes early at τ ≈ 0.98 with the knee at 1.8-2.0° instead of the design's
    3.3-3.9°, and each swing is slower than the last (0.474 → 0.558 s over 3 swings).
    Held at the midpoint the knee strikes at 3.4-4.0° and the pace holds (0.480 →
    0.476 s) — measured in docs/swing.md; the thresholds sit between the two."""
    for hold, run in held_swing_walks.items():
        assert run.summary["steps_completed"] == 8, hold
    knee, durations = _strikes(held_swing_walks["midpoint"].logs)
    assert len(knee) >= 3
    assert np.all(knee > 2.9)
    assert durations[-1] < 1.03 * durations[0]
    knee_tick, durations_tick = _strikes(held_swing_walks["tick"].logs)
    assert np.all(knee_tick < 2.5) and durations_tick[-1] > 1.1 * durations_tick[0]
