"""The Prosthesis sub-Diagram: one rate, what it may see at its ports, the F_f
source chosen by the controller's declared need, a model of its own per system,
one torque limit, and the controller protocol (issue 13)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.framework import LeafSystem

import drake_prosthesis as dp
from drake_prosthesis.control.prosthesis_controller import force_source
from drake_prosthesis.hardware.motor import saturate, torque_limits
from drake_prosthesis.models.params import ProsthesisParams


def _ports(system, kind: str) -> list[str]:
    n = system.num_input_ports() if kind == "in" else system.num_output_ports()
    get = system.get_input_port if kind == "in" else system.get_output_port
    return [get(i).get_name() for i in range(n)]


def _period(system) -> float:
    attribute = system.GetUniquePeriodicDiscreteUpdateAttribute()
    return attribute.period_sec() if attribute is not None else system.period


def test_every_part_of_the_prosthesis_ticks_at_its_one_rate(tmp_path):
    cfg = tmp_path / "rate.yaml"
    cfg.write_text("prosthesis: {rate_hz: 400.0, sensors: hardware, "
                   "hardware: {velocity: difference}}\n")
    config = dp.load_scenario("paper-hardware", cfg, controller="id-clf-qp-fest")
    prosthesis = dp.build_diagram(config, detail="loop").prosthesis
    parts = {s.get_name(): s for s in prosthesis.GetSystems()}
    assert set(parts) == {"sensors", "force_estimator", "prosthesis_controller", "motor_drive"}
    for name, system in parts.items():
        assert _period(system) == pytest.approx(1 / 400.0), name


def test_the_drives_velocity_is_sampled_at_the_drive_rate_and_read_at_the_tick():
    """paper-hardware's default velocity: the motion controller's, sampled at its own
    rate (a discrete update every 1 ms) and read with the rest at the 200 Hz tick."""
    config = dp.load_scenario("paper-hardware")
    sensors = dp.build_diagram(config, detail="loop").prosthesis.GetSubsystemByName("sensors")
    assert config.prosthesis.hardware.velocity == "drive"
    assert _period(sensors) == pytest.approx(1 / config.prosthesis.hardware.drive_rate_hz)
    assert sensors.period == pytest.approx(config.prosthesis.period_s)  # the sample

@pytest.mark.parametrize("scenario, law, oracle", [
    ("paper-sim", "id-clf-qp-ff", True),
    ("paper-sim", "pd", True),                 # its swing law uses the exact F_f
    ("paper-hardware", "id-clf-qp-fest", False),
    ("paper-hardware", "pd", False),
])
def test_the_f_f_source_follows_the_laws_declared_need(scenario, law, oracle):
    built = dp.build_diagram(dp.load_scenario(scenario, controller=law), detail="loop")
    assert (built.controller.force_source == "oracle") == oracle
    names = {s.get_name() for s in built.diagram.GetSystems()}
    assert ("interaction_force_oracle" in names) == oracle
    # What the prosthesis may see: the plant's state and domain through its
    # sensors, the exact F_f only when its law asks for it.
    assert _ports(built.prosthesis, "in") == ["x", "domain"] + (["F_f"] if oracle else [])
    assert ("F_f" in _ports(built.controller, "in")) == oracle
    assert _ports(built.prosthesis, "out")[0] == "u_s"


def test_lc_x_reads_the_cell_and_its_torque_answer_never_the_oracle():
    """-lc-x: the prosthesis touches the plant's state, domain and the socket wrench (its
    load cell) only; the controller's F_per_u comes from its force source (the cell's
    reading made affine in u_s by the human's reflected inertia), with the cell's step
    deficit; -lc has no F_per_u."""
    from drake_prosthesis.estimation.load_cell_force import LoadCellForce

    built = dp.build_diagram(dp.load_scenario("paper-hardware", controller="id-clf-qp-lc-x"),
                             detail="loop")
    assert built.controller.force_source == "estimator"
    assert _ports(built.prosthesis, "in") == ["x", "domain", "socket_wrench"]
    assert "F_per_u" in _ports(built.controller, "in")
    source = built.prosthesis.GetSubsystemByName("force_estimator")
    assert isinstance(source, LoadCellForce) and source.reflected is not None
    assert 1e-3 < source.step_deficit < 1e-2
    plain = dp.build_diagram(dp.load_scenario("paper-hardware", controller="id-clf-qp-lc"),
                             detail="loop")
    assert "F_per_u" not in _ports(plain.controller, "in")


def test_force_source_is_the_most_any_law_needs():
    config = dp.ProsthesisConfig(stance="id-clf-qp-fest", swing="pd", swing_force="exact")
    assert force_source(config) == "estimator"   # a PD swing reads no force
    config.swing = "feedback-linearization"
    assert force_source(config) == "oracle"
    config.stance, config.swing_force = "id-clf-qp", "none"
    assert force_source(config) == "none"


@pytest.mark.parametrize("law", ["id-clf-qp-ff", "id-clf-qp-fest-ri"])
def test_each_system_has_a_model_of_its_own(law):
    """One model per system, but the controller and its force estimator (one processor)
    share theirs: the stance QP's model is the estimator's (-fest-ri: the reflected one;
    the controller's own is the estimator's socket model), so eq. 11 at x̄_{k−1} reads the
    D̄, H̄ the QP computed there (tests/test_performance.py: the same logs bit for bit)."""
    built = dp.build_diagram(dp.load_scenario("paper-sim", controller=law))
    systems = {s.get_name(): s for s in built.diagram.GetSystems()}
    p = built.prosthesis
    assert p.estimator.model is p.controller.qp.model
    if law == "id-clf-qp-fest-ri":
        assert p.estimator.socket_model is p.controller.model
    else:
        assert p.estimator.model is p.controller.model
    models = [built.plant.model, systems["human_controller"].model,
              systems["interaction_force_oracle"].model, systems["torso_push"].model
              if "torso_push" in systems else None, p.sensors.full, p.sensors.sub,
              p.estimator.model, p.controller.model, systems["true_state"].full,
              systems["force_truth"].sub.model]
    models = [m for m in models if m is not None]
    # the one shared pair (-ff: estimator and controller; -fest-ri's reflected stance
    # model is not in the list), every other model distinct
    assert len({id(m) for m in models}) == len(models) - (law == "id-clf-qp-ff")


def test_one_torque_limit_for_the_controller_the_qp_and_the_motor():
    config = dp.load_scenario("paper-hardware", controller="id-clf-qp-fest")
    p = dp.build_diagram(config, detail="loop").prosthesis
    u_max = torque_limits(ProsthesisParams(), p.controller.model.actuator_names())
    np.testing.assert_array_equal(p.controller.u_max, u_max)
    np.testing.assert_array_equal(p.motor.u_max, u_max)
    np.testing.assert_array_equal(p.controller.qp.u_max, u_max)
    np.testing.assert_array_equal(saturate(np.array([1e4]), u_max), u_max)
    np.testing.assert_array_equal(saturate(np.array([-1e4]), u_max), -u_max)


class _NoForceSource(LeafSystem):
    def __init__(self, subsystem, gait, u_max, config):
        super().__init__()
        self.u_max = u_max


def test_a_controller_without_the_protocol_is_a_one_line_error():
    config = dp.load_scenario("paper-sim", steps=1)
    with pytest.raises(dp.UserError, match="_NoForceSource: force_source must be one of"):
        dp.build_diagram(config, prosthesis_controller_factory=_NoForceSource)
    _NoForceSource.force_source = "none"
    try:
        with pytest.raises(dp.UserError, match="has no input port x_bar"):
            dp.build_diagram(config, prosthesis_controller_factory=_NoForceSource)
    finally:
        del _NoForceSource.force_source


def test_the_default_controller_meets_the_protocol():
    controller = dp.build_diagram(dp.load_scenario("paper-sim"), detail="loop").controller
    assert isinstance(controller, dp.ProsthesisControllerProtocol)
