"""The prosthesis ankle's varying-set-point PD (paper §IV, §V; issue 18 item 1).

The schedule's set point at given phases against numbers worked by hand, and
against its sources (the data's ankle angle; a gait's Bézier ankle output); the
PD torque against the law written out.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from drake_prosthesis.common.config_io import load_typed
from drake_prosthesis.common.errors import UserError
from drake_prosthesis.control.ankle_pd import (
    AnklePDConfig,
    AnkleSetPoints,
    ankle_pd_torque,
    schedule_from_data,
    schedule_from_gait,
)
from drake_prosthesis.gait.bezier import bezier
from drake_prosthesis.gait.gait_file import DomainGait
from drake_prosthesis.gait_design.mocap import load_human_gait
from drake_prosthesis.models.names import PNS, PS

#: Heel strike dorsiflexed 2°, plantarflexed to −6° at 15 % of the step (foot flat
#: loading), 10° dorsiflexion at 70 %, back to 0° at the guard.
SCHEDULE = AnkleSetPoints([0.0, 0.15, 0.7, 1.0], [2.0, -6.0, 10.0, 0.0])


@pytest.mark.parametrize("tau, expected_deg", [
    (0.0, 2.0), (0.15, -6.0), (0.7, 10.0), (1.0, 0.0),       # at the set points
    (0.075, -2.0), (0.425, 2.0), (0.85, 5.0),                # halfway between (linear)
    (-0.2, 2.0), (1.3, 0.0),                                 # held outside [0, 1]
])
def test_set_point_at_given_phases(tau, expected_deg):
    assert SCHEDULE.set_point(tau) == pytest.approx(math.radians(expected_deg), abs=1e-12)


def test_pd_torque_is_a_spring_about_the_moving_set_point_plus_a_damper():
    config = AnklePDConfig(kp_nm_per_rad=250.0, kd_nm_s_per_rad=5.0, ps=SCHEDULE)
    # τ = 0.425: θ_sp = 2°. At θ = 5°, θ̇ = 1 rad/s: −250 · 3° − 5 · 1.
    u = ankle_pd_torque(config, PS, 0.425, math.radians(5.0), 1.0)
    assert u == pytest.approx(-250.0 * math.radians(3.0) - 5.0, abs=1e-12)
    # At the set point and at rest: no torque, whatever τ.
    for tau in (0.0, 0.3, 0.9):
        assert ankle_pd_torque(config, PS, tau, SCHEDULE.set_point(tau), 0.0) == 0.0
    # The set point's motion does not enter the damper (no trajectory tracking).
    assert ankle_pd_torque(config, PS, 0.3, SCHEDULE.set_point(0.3), 0.0) == 0.0
    # pns has its own schedule (the default: 0°).
    assert ankle_pd_torque(config, PNS, 0.425, math.radians(5.0), 0.0) == pytest.approx(
        -250.0 * math.radians(5.0))
    # Saturated at the ankle's torque limit.
    assert ankle_pd_torque(config, PS, 0.0, math.radians(-60.0), 0.0) == 175.0
    assert ankle_pd_torque(config, PS, 0.0, 0.0, -1e3) == 175.0
    assert ankle_pd_torque(config, PS, 0.0, 0.0, 1e3) == -175.0


def test_schedule_from_the_data_is_the_data_ankle_angle_at_the_domain_percent():
    human = load_human_gait()
    ps = schedule_from_data(human, start_percent=0.0, count=6)
    pns = schedule_from_data(human, start_percent=50.0, count=6)
    assert ps.phases == pytest.approx([0.0, 0.2, 0.4, 0.6, 0.8, 1.0])
    for tau, deg in zip(ps.phases, ps.set_points_deg, strict=True):
        i = int(round(50.0 * tau))    # PERCENT is 0, 1, ..., 100
        assert deg == pytest.approx(math.degrees(human.ankle[i]), abs=1e-6)
    assert pns.set_points_deg[0] == pytest.approx(math.degrees(human.ankle[50]), abs=1e-6)
    # Winter's stride: push-off plantarflexion near 60 % (about −15° to −25°) is the
    # lowest set point of the prosthesis's non-stance domain, a dorsiflexed stance.
    assert min(pns.set_points_deg) < -10.0
    assert max(ps.set_points_deg) > 5.0


def test_schedule_from_a_gait_samples_its_bezier_ankle_output():
    alpha = np.array([[0.1, 0.3, -0.2, 0.0, 0.05, 0.2], [0.4, 0.2, 0.1, 0.0, -0.1, 0.3]])
    domain = DomainGait(name="ps", outputs=["prosthesis_knee", "prosthesis_ankle"],
                        bezier=alpha.tolist(), theta_plus=-0.3, theta_minus=0.3)
    s = schedule_from_gait(domain, count=5)
    for tau, deg in zip(s.phases, s.set_points_deg, strict=True):
        assert math.radians(deg) == pytest.approx(bezier(alpha, tau)[1], abs=1e-9)
    with pytest.raises(UserError, match="no output prosthesis_ankle"):
        schedule_from_gait(domain.subset(["prosthesis_knee"]))


def test_bad_schedules_are_one_line_user_errors(tmp_path):
    path = tmp_path / "ankle.yaml"
    path.write_text("ps:\n  phases: [0.0, 0.5, 0.4]\n  set_points_deg: [0, 1, 2]\n")
    with pytest.raises(UserError, match="ps.phases must increase"):
        load_typed(AnklePDConfig, filename=path)
    path.write_text("kp_nm_per_rad: -1\n")
    with pytest.raises(UserError, match="kp_nm_per_rad"):
        load_typed(AnklePDConfig, filename=path)


def test_ankle_tracking_metrics_are_the_rms_against_the_set_points_the_controller_used():
    """sim.ankle_metrics on synthetic logs: the ankle angle a known offset from the set
    point of the (domain, τ) the controller logged, read at the tick's measurement time
    (a row at t holds the tick at t − T); a missed tick is left out; a gait without an
    ankle output has no 'vs gait' number."""
    import math

    from drake_prosthesis.control.prosthesis_controller import diagnostics_fields
    from drake_prosthesis.gait.gait_file import load_gait
    from drake_prosthesis.models.names import PNS, PS
    from drake_prosthesis.sim.ankle_metrics import ankle_tracking_metrics
    pd = AnklePDConfig(ps=AnkleSetPoints([0.0, 1.0], [0.0, 20.0]),
                       pns=AnkleSetPoints([0.0, 1.0], [-10.0, 10.0]))
    T = 0.002
    t_ticks = np.arange(1, 201) * T
    fields = diagnostics_fields()
    diag = np.zeros((len(t_ticks), len(fields)))
    dom = np.where(t_ticks < 0.2, PS, PNS)
    tau = np.where(t_ticks < 0.2, t_ticks / 0.2, (t_ticks - 0.2) / 0.2)
    diag[:, fields.index("domain")] = dom
    diag[:, fields.index("tau")] = tau
    diag[5, fields.index("missed_tick")] = 1.0          # left out
    offset = {PS: 2.0, PNS: -3.0}                        # deg from the set point
    t = np.linspace(0.0, 0.4, 4001)
    x = np.zeros((len(t), 1))
    sp = np.array([pd.schedule(d).set_point(s) for d, s in zip(dom, tau, strict=True)])
    measured_at = t_ticks - T
    angle = sp + np.radians([offset[d] for d in dom])
    x[:, 0] = np.interp(t, measured_at, angle)
    diag[5, fields.index("tau")] = 0.9                   # a missed tick's junk is ignored
    logs = {"diagnostics": diag, "t_ticks": t_ticks, "t": t, "x": x}
    m = ankle_tracking_metrics(logs, pd, load_gait(), 0, T)
    assert m["prosthesis_ankle_rms_vs_set_point_deg"]["stance"] == pytest.approx(2.0, abs=1e-3)
    assert m["prosthesis_ankle_rms_vs_set_point_deg"]["swing"] == pytest.approx(3.0, abs=1e-3)
    assert m["prosthesis_ankle_rms_vs_gait_deg"] == {"stance": None, "swing": None}
    assert not math.isnan(m["prosthesis_ankle_rms_vs_set_point_deg"]["stance"])
