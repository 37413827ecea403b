"""Closed-loop claims asserted on what the closed loop did, not on what the QP predicted.

The QP's own V̇ meets its CLF row by construction (the row is a constraint),
and "finite and within 120 Nm" is guaranteed by the clip. These tests check
instead: the torque of a failed QP tick is the PD law's; the estimator, fed the
QP's λ̄_h as the controller passes it, recovers the true joint-space force to
what eq. 11 achieves; and ID-CLF-QP+F_est falls at 1 kHz but walks at the
rate of the paper's condition ("a controller at a high enough frequency").
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram

from drake_prosthesis.control.prosthesis_controller import diagnostic
from drake_prosthesis.sim.diagram import build_diagram
from drake_prosthesis.sim.scenarios import load_scenario
from drake_prosthesis.sim.simulation import gait_initial_state, simulate

#: The paper-sim scenario's controller settings stated explicitly (the human's
#: torque held at 1 kHz, N = 1), so that these claims do not follow a change of
#: defaults.
EXPLICIT = "human: {{rate_hz: 1000.0}}\nprosthesis: {{estimator_n: 1, rate_hz: {rate}{more}}}\n"


def _scenario(tmp_path, controller: str, rate_hz: float, extra: str = "",
              prosthesis: str = ""):
    """paper-sim, one step, with the explicit settings and ``extra`` YAML."""
    path = tmp_path / f"{controller}_{rate_hz:g}.yaml"
    path.write_text(EXPLICIT.format(rate=rate_hz, more=prosthesis) + extra)
    return load_scenario("paper-sim", path, controller=controller, steps=1)


def test_failed_qp_ticks_command_the_pd_law(tmp_path):
    """On every tick whose QP failed, u_s = clip(−K_p y − K_d ẏ) with the stance
    PD gains, on that tick's own y, ẏ (the fallback of the controller)."""
    config = _scenario(tmp_path, "id-clf-qp-ff", 1000.0,
                       prosthesis=", qp_max_iter: 1, qp_fallback_solver: false")
    run = simulate(config)
    diag = run.logs["diagnostics"]
    failed = diagnostic(diag, "qp_failed") > 0
    assert failed.sum() > 10
    kp, kd = config.prosthesis.pd_kp, config.prosthesis.pd_kd
    y, y_dot = diagnostic(diag, "y")[failed], diagnostic(diag, "y_dot")[failed]
    pd = np.clip(-kp * y - kd * y_dot, -120.0, 120.0)
    assert np.abs(pd).max() > 1.0  # the law is not trivially zero on these ticks
    assert run.logs["u_s"][failed, 0] == pytest.approx(pd, rel=1e-12, abs=1e-12)
    assert np.all(diagnostic(diag, "fallback")[failed] == 1.0)


def _find(diagram: Diagram, name: str):
    """The system called ``name`` anywhere inside ``diagram`` (sub-diagrams too)."""
    for system in diagram.GetSystems():
        if system.get_name() == name:
            return system
        if isinstance(system, Diagram):
            found = _find(system, name)
            if found is not None:
                return found
    return None


def test_estimator_fed_the_qps_lambda_recovers_the_true_force(tmp_path):
    """ID-CLF-QP+F_f at 10 kHz over 0.05 s of stance; at each tick k the estimator's
    𝓕^avg_{k−1} plus the controller's held J̄_hᵀλ̄_{h,k−1} (what eq. 11 subtracts)
    against the true J̄_hᵀλ_g + J̄_fᵀF_f averaged over the tick (its ends, both with
    u_{s,k−1} applied). Eq. 11 evaluates D̄ and H̄ at the tick's start, so the error is
    first order in the period: 7e-4 here (1.5e-3 at 5 kHz, 3.7e-3 at 1 kHz)."""
    rate = 10000.0
    config = _scenario(tmp_path, "id-clf-qp-ff", rate)
    built = build_diagram(config)
    simulator = Simulator(built.diagram)
    root = simulator.get_mutable_context()
    plant = built.plant
    plant.set_initial_state(plant.GetMyMutableContextFromRoot(root),
                            *gait_initial_state(plant, built.gait))
    root.SetAccuracy(1e-8)
    estimator, controller, truth = (_find(built.diagram, n) for n in (
        "force_estimator", "prosthesis_controller", "force_truth"))
    contexts = [s.GetMyContextFromRoot(root) for s in (estimator, controller, truth)]

    def port(i: int, name: str) -> np.ndarray:
        system = (estimator, controller, truth)[i]
        return system.GetOutputPort(name).Eval(contexts[i]).copy()

    simulator.Initialize()
    period = 1.0 / rate  # tick k is at k · period exactly as Drake computes it
    errors, forces, start = [], [], None
    for k in range(1, int(0.05 * rate)):
        simulator.AdvanceTo(k * period)       # the tick at k · period is still pending
        end = port(2, "joint_space_force")
        if start is not None:
            mid = 0.5 * (start[1] + end)
            errors.append(port(0, "F_hat") + start[0] - mid)
            forces.append(mid)
        simulator.AdvancePendingEvents()      # tick k: new u_s, λ̄_h, estimator sample
        start = (port(1, "Jh_T_lambda"), port(2, "joint_space_force"))
    forces, errors = np.array(forces), np.array(errors)
    rms_force = np.sqrt(np.mean(forces**2))
    nrmse = np.sqrt(np.mean(errors**2)) / rms_force
    assert rms_force > 30.0                   # a real force on the prosthesis
    assert nrmse < 1.5e-3, nrmse


def test_estimated_force_qp_falls_at_1khz_and_walks_at_20khz(tmp_path):
    """The README's status: ID-CLF-QP+F_est at the issue's 1 kHz falls within its
    first stance; at 20 kHz (the paper's "high enough frequency") it tracks the
    knee to under a degree, its force estimate within 5 %, with no QP failure or
    limit violation (a short run: 0.2 s of the first stance, about 10 s)."""
    slow = simulate(_scenario(tmp_path, "id-clf-qp-fest", 1000.0)).summary
    assert slow["fell"] and slow["steps_completed"] == 0
    assert slow["fall_time_s"] < 1.0
    short = "max_sim_time_s: 0.2\n"
    fast = simulate(_scenario(tmp_path, "id-clf-qp-fest", 20000.0, short)).summary
    assert not fast["fell"] and fast["sim_time_s"] >= 0.2 - 1e-9
    assert fast["rms_stance_knee_deg"] < 1.0
    assert fast["force_estimate_nrmse"] < 0.05
    assert fast["qp_failures"] == 0 and fast["torque_limit_violations"] == 0
    # Over the same 0.2 s the 1 kHz run is already far off, and its measured V
    # rarely decreases at the CLF's rate (0.03 of its ticks against 0.39).
    early = simulate(_scenario(tmp_path, "id-clf-qp-fest", 1000.0, short)).summary
    assert early["rms_stance_knee_deg"] > 3.0 > 3 * fast["rms_stance_knee_deg"]
    assert early["clf_closed_loop_met_fraction"] < 0.1 < 0.3 < fast[
        "clf_closed_loop_met_fraction"]
