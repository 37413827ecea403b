"""The hardware model of issue 5 (paper §V, AMPRO3): encoders, base kinematics,
sampled sensors, motor drive, and their configuration."""

from __future__ import annotations

import dataclasses as dc

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from conftest import random_state
from drake_prosthesis.common.config_io import load_typed
from drake_prosthesis.common.errors import UserError
from drake_prosthesis.gait.gait_file import DomainGait, Gait
from drake_prosthesis.hardware.base_kinematics import (
    flat_foot_pitch,
    stance_base_state,
    swing_base_state,
)
from drake_prosthesis.hardware.encoder import (
    encoder_counts,
    joint_angle,
    joint_resolution,
    quantize,
)
from drake_prosthesis.hardware.faults import Fault, FaultConfig
from drake_prosthesis.hardware.hardware_config import HardwareConfig
from drake_prosthesis.hardware.hardware_sensors import HardwareSensors
from drake_prosthesis.hardware.ideal_sensors import IdealSensors
from drake_prosthesis.hardware.motor import MotorDrive
from drake_prosthesis.models.names import SOCKET_FRAME
from drake_prosthesis.models.params import ProsthesisParams
from drake_prosthesis.plant.constraints import InterfaceConstraint, PointContact, stack
from drake_prosthesis.plant.hybrid_plant import PNS, PS, HumanProsthesisPlant, PlantConfig
from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.plant.subsystem import subsystem_state_from_full

T = 0.005  # the default 200 Hz tick
#: Counts per motor revolution of a (practically) infinite-resolution encoder:
#: 5e-14 rad at the knee.
FINE = 2**40
SOLE = "prosthesis_sole"
FEET = {PS: "prosthesis_sole", PNS: "left_sole"}


def _gait() -> Gait:
    d = [DomainGait(name, 0.4, foot, -0.3, 0.3, ["prosthesis_knee"], [[0.0, 0.0]])
         for name, foot in (("ps", "prosthesis_sole"), ("pns", "left_sole"))]
    return Gait(domains=d)


def _joints(sub: PlanarModel) -> list[str]:
    return [j for j in ("prosthesis_knee", "prosthesis_ankle") if sub.has_joint(j)]


def _imu(model: PlanarModel, q, v) -> tuple[float, float]:
    """The true socket pitch and pitch rate."""
    return (model.frame_pitch(q, SOCKET_FRAME),
            float(model.frame_twist_jacobian(q, SOCKET_FRAME)[2] @ v))


def _constrained(model: PlanarModel, q, v, foot: str):
    """v projected onto the domain's constraints: interface rigid, ``foot`` at rest."""
    anchor = tuple(model.point_position(q, foot))
    J = stack(model, [InterfaceConstraint(), PointContact(foot, anchor)], q, v).J
    return v - np.linalg.pinv(J) @ (J @ v)


# --- encoders ---------------------------------------------------------------------------
def test_one_count_is_a_motor_revolution_through_the_gear_ratio():
    assert joint_resolution(8192, 120.0) == pytest.approx(2 * np.pi / (8192 * 120))
    assert joint_resolution(8192, 120.0) == pytest.approx(6.39e-6, rel=1e-3)
    assert joint_resolution(8192, 175.0) == pytest.approx(4.38e-6, rel=1e-3)


@pytest.mark.parametrize("reduction", [120.0, 175.0])
def test_quantization_steps_by_one_count_and_errs_by_at_most_half(reduction):
    step = joint_resolution(8192, reduction)
    angles = np.random.default_rng(0).uniform(-2.0, 2.0, 20000)
    reported = quantize(angles, 8192, reduction)
    assert np.max(np.abs(reported - angles)) <= 0.5 * step * (1 + 1e-9)
    assert np.max(np.abs(reported - angles)) > 0.49 * step  # the bound is attained
    n = reported / step
    np.testing.assert_allclose(n, np.rint(n), atol=1e-6)  # whole counts
    levels = np.unique(quantize(np.linspace(0.0, 20 * step, 4001), 8192, reduction))
    assert len(levels) == 21
    np.testing.assert_allclose(np.diff(levels), step, rtol=1e-9)
    counts = encoder_counts([0.49 * step, 0.51 * step, -0.51 * step], 8192, reduction)
    assert counts.tolist() == [0, 1, -1]
    np.testing.assert_allclose(joint_angle(counts, 8192, reduction), [0.0, step, -step])


def test_encoder_counts_per_joint_use_each_joints_reduction():
    steps = np.array([joint_resolution(8192, 120.0), joint_resolution(8192, 175.0)])
    counts = encoder_counts(3.0 * steps, 8192, [120.0, 175.0])
    assert counts.tolist() == [3, 3]


@pytest.mark.parametrize("counts, reduction", [(0, 120.0), (-8192, 120.0), (8192, 0.0)])
def test_encoder_refuses_unphysical_resolution(counts, reduction):
    with pytest.raises(ValueError):
        joint_resolution(counts, reduction)


# --- base kinematics --------------------------------------------------------------------
@pytest.mark.parametrize("config", ["sim", "full"])
@pytest.mark.parametrize("seed", range(4))
def test_stance_base_state_is_the_true_state_up_to_the_sole_offset(request, config, seed):
    full = request.getfixturevalue("full_sim" if config == "sim" else "full")
    sub = request.getfixturevalue("sub_sim" if config == "sim" else "sub_full")
    q, v = random_state(full, seed)
    v = _constrained(full, q, v, SOLE)
    true = subsystem_state_from_full(full, sub, q, v)
    sole = full.point_position(q, SOLE)
    joints = _joints(sub)
    pitch, rate = _imu(full, q, v)
    est = stance_base_state(sub, joints, q[[full.q_index(j) for j in joints]],
                            v[[full.v_index(j) for j in joints]], pitch, rate)
    offset = np.zeros(sub.nq)
    offset[sub.q_index("base_x")], offset[sub.q_index("base_z")] = sole
    np.testing.assert_allclose(est.q + offset, true.q, atol=1e-12)
    np.testing.assert_allclose(est.v, true.v, atol=1e-10)
    np.testing.assert_allclose(sub.point_position(est.q, SOLE), 0.0, atol=1e-12)
    np.testing.assert_allclose(sub.point_velocity(est.q, est.v, SOLE), 0.0, atol=1e-10)


def test_swing_base_state_holds_position_and_zeroes_translation(sub_sim):
    s = swing_base_state(sub_sim, ["prosthesis_knee"], [0.3], [1.5], -0.2, 0.7, (0.4, 0.9))
    q = dict(zip(("x", "z", "pitch", "knee"), s.q, strict=True))
    v = dict(zip(("x", "z", "pitch", "knee"), s.v, strict=True))
    assert (q["x"], q["z"], q["pitch"], q["knee"]) == (0.4, 0.9, -0.2, 0.3)
    assert (v["x"], v["z"], v["pitch"], v["knee"]) == (0.0, 0.0, 0.7, 1.5)


def test_flat_foot_gives_the_base_pitch_from_knee_and_ankle(sub_full, sub_sim):
    joints = ["prosthesis_knee", "prosthesis_ankle"]
    angles, rates = np.array([0.4, -0.15]), np.array([2.0, -0.7])
    pitch, rate = flat_foot_pitch(sub_full, joints, angles, rates)
    # knee about +y, ankle about −y (dorsiflexion positive): foot pitch = base + knee − ankle
    assert pitch == pytest.approx(angles[1] - angles[0])
    assert rate == pytest.approx(rates[1] - rates[0])
    est = stance_base_state(sub_full, joints, angles, rates, pitch, rate)
    assert sub_full.frame_pitch(est.q, "prosthesis_foot") == pytest.approx(0.0, abs=1e-12)
    assert sub_full.frame_twist_jacobian(est.q, "prosthesis_foot")[2] @ est.v == pytest.approx(
        0.0, abs=1e-12)
    with pytest.raises(ValueError, match="ankle"):
        flat_foot_pitch(sub_sim, ["prosthesis_knee"], [0.4], [2.0])


# --- HardwareSensors on the plant -------------------------------------------------------
class _Consumer(LeafSystem):
    """A discrete consumer at the sensor rate: stores the x_bar it reads at each tick."""

    def __init__(self, size: int, period: float):
        super().__init__()
        self.DeclareVectorInputPort("x_bar", size)
        index = self.DeclareDiscreteState(size)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareStateOutputPort("read", index)

    def _update(self, context, state) -> None:
        state.get_mutable_vector(0).SetFromVector(self.get_input_port(0).Eval(context))


@dc.dataclass
class _Rig:
    sim: Simulator
    plant: HumanProsthesisPlant
    hardware: HardwareSensors
    ideal: IdealSensors
    consumer: _Consumer

    def eval(self, system, port: str) -> np.ndarray:
        context = system.GetMyContextFromRoot(self.sim.get_context())
        return system.GetOutputPort(port).Eval(context).copy()

    def x(self) -> np.ndarray:
        return self.eval(self.plant, "x")


def _rig(full_sim: PlanarModel, sub_sim: PlanarModel, config: HardwareConfig,
         domain: int = PS) -> _Rig:
    """The plant (crouched, moving, constant knee torque) with both sensor systems."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(HumanProsthesisPlant(PlanarModel(full_sim.urdf), PlantConfig()))
    u_r = builder.AddSystem(ConstantVectorSource(np.zeros(3)))
    u_s = builder.AddSystem(ConstantVectorSource(np.array([5.0])))
    builder.Connect(u_r.get_output_port(), plant.GetInputPort("u_r"))
    builder.Connect(u_s.get_output_port(), plant.GetInputPort("u_s"))
    hardware = builder.AddSystem(HardwareSensors(
        PlanarModel(full_sim.urdf), PlanarModel(sub_sim.urdf), _gait(), config,
        ProsthesisParams(), T))
    ideal = builder.AddSystem(IdealSensors(PlanarModel(full_sim.urdf),
                                           PlanarModel(sub_sim.urdf), _gait()))
    for system in (hardware, ideal):
        builder.Connect(plant.GetOutputPort("x"), system.GetInputPort("x"))
        builder.Connect(plant.GetOutputPort("domain"), system.GetInputPort("domain"))
    consumer = builder.AddSystem(_Consumer(sub_sim.nq + sub_sim.nv, T))
    builder.Connect(hardware.GetOutputPort("x_bar"), consumer.get_input_port(0))
    sim = Simulator(builder.Build())
    root = sim.get_mutable_context()
    root.SetAccuracy(1e-8)
    model = plant.model
    q = np.zeros(model.nq)
    for joint, deg in (("base_pitch", 3.0), ("left_hip", 4.0), ("left_knee", 8.0),
                       ("right_hip", 2.0), ("prosthesis_knee", 4.0)):
        q[model.q_index(joint)] = np.radians(deg)
    foot = model.point_position(q, FEET[domain])
    q[model.q_index("base_x")] -= foot[0]
    q[model.q_index("base_z")] -= foot[1]
    v = _constrained(model, q, 0.5 * np.random.default_rng(1).normal(size=model.nv),
                     FEET[domain])
    plant.set_initial_state(plant.GetMyMutableContextFromRoot(root), q, v, domain)
    return _Rig(sim, plant, hardware, ideal, consumer)


def _ports(system) -> tuple[list, list]:
    inputs = [(system.get_input_port(i).get_name(), system.get_input_port(i).size())
              for i in range(system.num_input_ports())]
    outputs = [(system.get_output_port(i).get_name(), system.get_output_port(i).size())
               for i in range(system.num_output_ports())]
    return inputs, outputs


@pytest.mark.parametrize("config", ["sim", "full"])
def test_hardware_sensors_have_the_ideal_sensors_ports(request, config):
    full = request.getfixturevalue("full_sim" if config == "sim" else "full")
    sub = request.getfixturevalue("sub_sim" if config == "sim" else "sub_full")
    hardware = HardwareSensors(full, sub, _gait(), HardwareConfig(), ProsthesisParams(), T)
    assert _ports(hardware) == _ports(IdealSensors(full, sub, _gait()))


def test_hardware_sensors_equal_ideal_up_to_sole_offset_and_differencing(full_sim, sub_sim):
    """Zero noise, infinite resolution: ideal sensors, the sole at the origin, and the
    knee velocity the backward difference of the true knee angle over one tick."""
    rig = _rig(full_sim, sub_sim, HardwareConfig(encoder_counts_per_rev=FINE))
    sub = PlanarModel(sub_sim.urdf)
    nq = sub.nq
    ix, iz, ip, ik = (sub.q_index(j) for j in ("base_x", "base_z", "base_pitch",
                                                 "prosthesis_knee"))
    vxz, vk = [sub.v_index("base_x"), sub.v_index("base_z")], sub.v_index("prosthesis_knee")
    full = PlanarModel(full_sim.urdf)
    previous_knee = None
    for k in range(12):
        rig.sim.AdvanceTo(k * T)
        hw, ideal = rig.eval(rig.hardware, "x_bar"), rig.eval(rig.ideal, "x_bar")
        x = rig.x()
        sole = full.point_position(x[:full.nq], SOLE)
        # Positions: the same, up to the sole's position.
        np.testing.assert_allclose(hw[[ip, ik]], ideal[[ip, ik]], atol=1e-12)
        np.testing.assert_allclose(hw[[ix, iz]] + sole, ideal[[ix, iz]], atol=1e-12)
        # Rates: the gyro exact; the knee the tick's backward difference (the true
        # velocity on the first tick); the base from the sole at rest.
        assert hw[nq + ip] == pytest.approx(ideal[nq + ip], abs=1e-12)
        knee_rate = ideal[nq + vk] if previous_knee is None else (
            (ideal[ik] - previous_knee) / T)
        assert hw[nq + vk] == pytest.approx(knee_rate, abs=1e-9)
        J = sub.point_jacobian(ideal[:nq], SOLE)
        # The hardware's base rate puts the sole at rest; the true sole moves by the
        # plant's constraint-velocity residual J v (integration error, ~1e-6 m/s).
        correction = np.linalg.solve(J[:, vxz], J[:, vk] * (knee_rate - ideal[nq + vk])
                                     + J @ ideal[nq:])
        np.testing.assert_allclose(hw[nq:][vxz], ideal[nq:][vxz] - correction, atol=1e-9)
        if k > 0:
            assert abs(knee_rate - ideal[nq + vk]) > 1e-3  # differencing is visible
        np.testing.assert_array_equal(rig.eval(rig.hardware, "domain"),
                                      rig.eval(rig.ideal, "domain"))
        np.testing.assert_allclose(rig.eval(rig.hardware, "swing_phase"),
                                   rig.eval(rig.ideal, "swing_phase"), atol=1e-12)
        previous_knee = ideal[ik]


def test_a_consumer_at_tick_k_reads_tick_ks_measurement_held_between_ticks(full_sim,
                                                                            sub_sim):
    rig = _rig(full_sim, sub_sim, HardwareConfig())
    for k in range(1, 6):
        # Simulator.AdvanceTo(t_k) stops before the updates at t_k: the outputs
        # there are what every update at t_k reads.
        rig.sim.AdvanceTo(k * T)
        at_tick = rig.eval(rig.hardware, "x_bar")
        ideal_at_tick = rig.eval(rig.ideal, "x_bar")
        assert at_tick[2] == pytest.approx(ideal_at_tick[2], abs=1e-12)  # t_k, not t_{k-1}
        rig.sim.AdvanceTo(k * T + 0.6 * T)
        np.testing.assert_array_equal(rig.eval(rig.consumer, "read"), at_tick)
        np.testing.assert_array_equal(rig.eval(rig.hardware, "x_bar"), at_tick)  # held
        assert abs(rig.eval(rig.ideal, "x_bar")[2] - ideal_at_tick[2]) > 1e-6  # moved on


def test_hardware_sensors_in_swing_hold_the_base_position(full_sim, sub_sim):
    rig = _rig(full_sim, sub_sim, HardwareConfig(encoder_counts_per_rev=FINE), domain=PNS)
    start = None
    for k in range(4):
        rig.sim.AdvanceTo(k * T)
        hw, ideal = rig.eval(rig.hardware, "x_bar"), rig.eval(rig.ideal, "x_bar")
        assert rig.eval(rig.hardware, "domain")[0] == PNS
        start = hw[:2] if start is None else start
        np.testing.assert_array_equal(hw[:2], start)  # x, z held
        np.testing.assert_array_equal(hw[4:6], 0.0)   # their rates not observed
        np.testing.assert_allclose(hw[[2, 3, 6]], ideal[[2, 3, 6]], atol=1e-12)


# --- HardwareSensors on prescribed inputs ------------------------------------------------
def _moving_state(full: PlanarModel) -> tuple[np.ndarray, np.ndarray]:
    q, v = random_state(full, 5)
    return q, _constrained(full, q, v, SOLE)


def _open_loop(full_sim: PlanarModel, sub_sim: PlanarModel, configs: list[HardwareConfig],
               ticks: int, domain_switch_s: float | None = None,
               faults: FaultConfig | None = None) -> list[dict]:
    """Sensors fed x(t) = x₀ + t ẋ₀ and a domain 0 → 1 at ``domain_switch_s``; their
    outputs at each tick, one dict of arrays per config."""
    q, v = _moving_state(full_sim)
    x0 = np.concatenate([q, v])
    x1 = np.concatenate([q + v, v])
    builder = DiagramBuilder()
    x_source = builder.AddSystem(TrajectorySource(
        PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.column_stack([x0, x1]))))
    switch = 10.0 if domain_switch_s is None else domain_switch_s
    d_source = builder.AddSystem(TrajectorySource(
        PiecewisePolynomial.ZeroOrderHold([0.0, switch, 20.0], np.array([[0.0, 1.0, 1.0]]))))
    systems = []
    for config in configs:
        s = builder.AddSystem(HardwareSensors(PlanarModel(full_sim.urdf),
                                              PlanarModel(sub_sim.urdf), _gait(), config,
                                              ProsthesisParams(), T, faults))
        builder.Connect(x_source.get_output_port(), s.GetInputPort("x"))
        builder.Connect(d_source.get_output_port(), s.GetInputPort("domain"))
        systems.append(s)
    sim = Simulator(builder.Build())
    logs = [{"x_bar": [], "domain": [], "x": []} for _ in configs]
    for k in range(ticks):
        sim.AdvanceTo(k * T)
        for s, log in zip(systems, logs, strict=True):
            context = s.GetMyContextFromRoot(sim.get_context())
            log["x_bar"].append(s.GetOutputPort("x_bar").Eval(context).copy())
            log["domain"].append(s.GetOutputPort("domain").Eval(context)[0])
            log["x"].append(s.GetInputPort("x").Eval(context).copy())
    return [{key: np.array(value) for key, value in log.items()} for log in logs]


NOISY = dict(encoder_noise_rad=1e-3, imu_pitch_noise_rad=1e-2, imu_rate_noise_rad_s=5e-2)


def test_noise_is_deterministic_per_seed(full_sim, sub_sim):
    configs = [HardwareConfig(seed=3, **NOISY), HardwareConfig(seed=3, **NOISY),
               HardwareConfig(seed=4, **NOISY), HardwareConfig()]
    first, again, other, quiet = _open_loop(full_sim, sub_sim, configs, 10)
    second_run = _open_loop(full_sim, sub_sim, configs[:1], 10)[0]
    np.testing.assert_array_equal(first["x_bar"], again["x_bar"])
    np.testing.assert_array_equal(first["x_bar"], second_run["x_bar"])
    assert np.all(first["x_bar"][:, :4] != other["x_bar"][:, :4])
    assert np.all(first["x_bar"][:, :4] != quiet["x_bar"][:, :4])


def test_noise_has_the_configured_spread(full_sim, sub_sim):
    noisy, quiet = _open_loop(full_sim, sub_sim, [HardwareConfig(seed=1, **NOISY),
                                                  HardwareConfig()], 300)
    error = noisy["x_bar"] - quiet["x_bar"]
    assert np.std(error[:, 2]) == pytest.approx(1e-2, rel=0.15)   # IMU pitch
    assert np.std(error[:, 6]) == pytest.approx(5e-2, rel=0.15)   # IMU rate
    assert np.std(error[:, 3]) == pytest.approx(1e-3, rel=0.15)   # knee encoder
    step = joint_resolution(8192, 120.0)
    counts = noisy["x_bar"][:, 3] / step
    np.testing.assert_allclose(counts, np.rint(counts), atol=1e-6)  # still whole counts


def test_filtered_velocity_is_a_first_order_low_pass_of_the_difference(full_sim, sub_sim):
    config = HardwareConfig(velocity="filtered", velocity_cutoff_hz=20.0, **NOISY)
    diff, filtered = _open_loop(full_sim, sub_sim, [HardwareConfig(**NOISY), config], 40)
    a = 1.0 - np.exp(-2 * np.pi * 20.0 * T)
    d, f = diff["x_bar"][:, 7], filtered["x_bar"][:, 7]
    assert f[0] == d[0]
    np.testing.assert_allclose(f[1:], f[:-1] + a * (d[1:] - f[:-1]), rtol=1e-12, atol=1e-12)
    assert np.std(np.diff(f)) < 0.5 * np.std(np.diff(d))  # smoother


def test_foot_switch_reports_the_domain_late_by_whole_ticks(full_sim, sub_sim):
    switch = 0.0123  # between ticks 2 and 3
    on_time, late = _open_loop(full_sim, sub_sim, [
        HardwareConfig(encoder_counts_per_rev=FINE),
        HardwareConfig(encoder_counts_per_rev=FINE, foot_switch_delay_s=0.007)], 8,
        domain_switch_s=switch)
    assert on_time["domain"].tolist() == [0, 0, 0, 1, 1, 1, 1, 1]
    assert late["domain"].tolist() == [0, 0, 0, 0, 0, 1, 1, 1]  # ceil(1.4) = 2 ticks
    x_bar = late["x_bar"]
    np.testing.assert_array_equal(x_bar[5:, :2], np.repeat(x_bar[4:5, :2], 3, axis=0))
    np.testing.assert_array_equal(x_bar[5:, 4:6], 0.0)
    assert np.all(np.abs(x_bar[:5, 4:6]) > 0)  # stance: from the sole at rest


def test_flat_foot_needs_an_ankle(full_sim, sub_sim):
    with pytest.raises(UserError, match="base_pitch_from"):
        HardwareSensors(full_sim, sub_sim, _gait(), HardwareConfig(base_pitch_from="flat-foot"),
                        ProsthesisParams(), T)


# --- MotorDrive -------------------------------------------------------------------------
class _Commands(LeafSystem):
    """A stand-in controller: held output 10 (k + 1) Nm from its update at tick k."""

    def __init__(self, period: float, n: int):
        super().__init__()
        index = self.DeclareDiscreteState(n)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareStateOutputPort("u_s", index)

    def _update(self, context, state) -> None:
        state.get_mutable_vector(0).SetFromVector(
            context.get_discrete_state(0).get_value() + 10.0)


def _drive(sub: PlanarModel, config: HardwareConfig, source: LeafSystem):
    builder = DiagramBuilder()
    source = builder.AddSystem(source)
    drive = builder.AddSystem(MotorDrive(sub, ProsthesisParams(), config, T))
    builder.Connect(source.get_output_port(0), drive.GetInputPort("u_command"))
    sim = Simulator(builder.Build())

    def out(port: str) -> np.ndarray:
        return drive.GetOutputPort(port).Eval(drive.GetMyContextFromRoot(sim.get_context()))
    return sim, out


@pytest.mark.parametrize("latency", [0, 1])
def test_motor_drive_saturates_at_peak_times_reduction_and_counts(sub_full, latency):
    command = np.array([300.0, -50.0])
    sim, out = _drive(sub_full, HardwareConfig(latency_ticks=latency),
                      ConstantVectorSource(command))
    sim.AdvanceTo(4 * T + 0.5 * T)
    np.testing.assert_array_equal(out("u_s"), [120.0, -50.0])  # knee: 1 Nm × 120
    np.testing.assert_array_equal(out("saturated"), [5.0, 0.0])  # ticks 0..4
    sim2, out2 = _drive(sub_full, HardwareConfig(latency_ticks=latency),
                        ConstantVectorSource(np.array([-10.0, -400.0])))
    sim2.AdvanceTo(2 * T + 0.5 * T)
    np.testing.assert_array_equal(out2("u_s"), [-10.0, -175.0])  # ankle: 1 Nm × 175
    np.testing.assert_array_equal(out2("saturated"), [0.0, 3.0])


@pytest.mark.parametrize("latency", [0, 1])
def test_motor_drive_delays_by_exactly_the_latency(sub_sim, latency):
    sim, out = _drive(sub_sim, HardwareConfig(latency_ticks=latency), _Commands(T, 1))
    for k in range(16):
        sim.AdvanceTo(k * T + 0.5 * T)
        commanded = 10.0 * (k + 1 - latency)  # the command of tick k − latency
        assert out("u_s")[0] == min(commanded, 120.0)
        assert out("saturated")[0] == max(0, k - latency - 10)  # from 120 Nm on


def test_motor_drive_refuses_a_latency_longer_than_a_step(sub_sim):
    with pytest.raises(UserError, match="latency_ticks"):
        MotorDrive(sub_sim, ProsthesisParams(), HardwareConfig(latency_ticks=2), T)


# --- HardwareConfig ---------------------------------------------------------------------
def test_default_hardware_config_is_the_papers_noise_free_prosthesis():
    config = load_typed(HardwareConfig, data="")
    assert config == HardwareConfig()
    assert (config.encoder_counts_per_rev, config.latency_ticks) == (8192, 0)
    assert config.foot_switch_delay_ticks(T) == 0
    # The delay rounds up to whole ticks of the prosthesis's one period.
    assert dc.replace(config, foot_switch_delay_s=0.007).foot_switch_delay_ticks(T) == 2
    assert dc.replace(config, foot_switch_delay_s=0.010).foot_switch_delay_ticks(T) == 2


BAD_CONFIGS = [
    ("encoder_counts_per_rev", 0), ("encoder_counts_per_rev", -8192),
    ("encoder_counts_per_rev", 8192.5),
    ("latency_ticks", 2), ("latency_ticks", -1),
    ("velocity", "kalman"), ("velocity_cutoff_hz", 0.0),
    ("encoder_noise_rad", -1e-3), ("imu_pitch_noise_rad", -0.01),
    ("imu_rate_noise_rad_s", float("inf")),
    ("seed", -1), ("foot_switch_delay_s", -0.005), ("base_pitch_from", "mocap"),
]


@pytest.mark.parametrize("field, value", BAD_CONFIGS)
def test_unphysical_hardware_config_is_a_one_line_error_naming_the_field(field, value):
    with pytest.raises(UserError) as error:
        dc.replace(HardwareConfig(), **{field: value}).validate("hardware.")
    message = str(error.value)
    assert f"hardware.{field}" in message and "\n" not in message


@pytest.mark.parametrize("text, field", [("rate_hz: 200", "rate_hz"),
                                         ("encoder_counts_per_rev: -4096",
                                          "encoder_counts_per_rev"),
                                         ("latency_ticks: 3", "latency_ticks"),
                                         ("velocity: magic", "velocity")])
def test_hardware_config_from_yaml_is_validated_on_load(text, field):
    with pytest.raises(UserError, match=field):
        load_typed(HardwareConfig, data=text)


# --- sensor faults (issue 8) ---------------------------------------------------------------
def _faulted(full_sim, sub_sim, fault: Fault, ticks: int = 8) -> tuple[dict, dict]:
    """The same open-loop run without and with ``fault``: (clean, faulted) logs."""
    config = HardwareConfig(encoder_counts_per_rev=FINE)
    clean = _open_loop(full_sim, sub_sim, [config], ticks)[0]
    faulted = _open_loop(full_sim, sub_sim, [config], ticks,
                         faults=FaultConfig(events=[fault]))[0]
    return clean, faulted


def _knee(sub: PlanarModel) -> tuple[int, int]:
    return sub.q_index("prosthesis_knee"), sub.nq + sub.v_index("prosthesis_knee")


def test_nan_reading_shows_only_on_its_ticks_and_the_next_difference_spans_the_gap(
        full_sim, sub_sim):
    clean, bad = _faulted(full_sim, sub_sim, Fault("encoder-nan", 2 * T, 2 * T))
    q_k, v_k = _knee(sub_sim)
    assert np.isnan(bad["x_bar"][2:4]).all()  # the whole x̄: the base comes from the knee
    np.testing.assert_array_equal(bad["x_bar"][:2], clean["x_bar"][:2])
    # After the fault the angle is the true reading; the velocity differences it against
    # the last good reading (tick 1) over 3 T: on a constant-velocity input, the same.
    np.testing.assert_allclose(bad["x_bar"][4:, [q_k, v_k]], clean["x_bar"][4:, [q_k, v_k]],
                               atol=1e-9)


def test_stuck_reading_freezes_the_angle_and_reads_zero_velocity(full_sim, sub_sim):
    clean, bad = _faulted(full_sim, sub_sim, Fault("encoder-stuck", 2 * T, 2 * T))
    q_k, v_k = _knee(sub_sim)
    assert clean["x_bar"][1, v_k] != 0.0
    np.testing.assert_array_equal(bad["x_bar"][2:4, q_k], clean["x_bar"][1, q_k])
    np.testing.assert_array_equal(bad["x_bar"][2:4, v_k], 0.0)
    # The first reading after it jumps: the stuck ticks' motion arrives in one difference.
    np.testing.assert_allclose(bad["x_bar"][4, v_k], 3 * clean["x_bar"][4, v_k], rtol=1e-6)
    np.testing.assert_allclose(bad["x_bar"][5:, [q_k, v_k]], clean["x_bar"][5:, [q_k, v_k]],
                               atol=1e-9)


def test_dropped_reading_holds_angle_and_velocity_then_differences_over_the_gap(
        full_sim, sub_sim):
    clean, bad = _faulted(full_sim, sub_sim, Fault("encoder-dropped", 2 * T, 2 * T))
    q_k, v_k = _knee(sub_sim)
    np.testing.assert_array_equal(bad["x_bar"][2:4, q_k], clean["x_bar"][1, q_k])
    np.testing.assert_array_equal(bad["x_bar"][2:4, v_k], clean["x_bar"][1, v_k])
    # No spike: the next difference is over the three ticks since the last reading.
    np.testing.assert_allclose(bad["x_bar"][4:, [q_k, v_k]], clean["x_bar"][4:, [q_k, v_k]],
                               atol=1e-9)


def test_imu_nan_makes_x_bar_nan_for_its_tick_only(full_sim, sub_sim):
    clean, bad = _faulted(full_sim, sub_sim, Fault("imu-nan", 3 * T))
    assert np.isnan(bad["x_bar"][3]).all()
    finite = [k for k in range(len(bad["x_bar"])) if k != 3]
    np.testing.assert_array_equal(bad["x_bar"][finite], clean["x_bar"][finite])


def test_fault_window_is_start_to_start_plus_duration_or_one_tick():
    f = Fault("missed-tick", 0.1, 0.0)
    assert [f.active(t, T) for t in (0.095, 0.1, 0.105)] == [False, True, False]
    f = Fault("missed-tick", 0.1, 0.012)
    assert [f.active(t, T) for t in (0.1, 0.105, 0.11, 0.115)] == [True, True, True, False]


# --- the motion controller's velocity (velocity: drive) ----------------------------------
def _knee_wave(full_sim, sub_sim, configs: list[HardwareConfig], ticks: int,
               amplitude: float = 0.5, omega: float = 2 * np.pi * 2.0) -> tuple[list, callable]:
    """Sensors fed a knee angle θ(t) = A sin ωt (all else still); their x̄ at each tick."""
    q, _ = random_state(full_sim, 5)
    k_q, k_v = full_sim.q_index("prosthesis_knee"), full_sim.nq + full_sim.v_index(
        "prosthesis_knee")
    times = np.arange(0.0, ticks * T + 0.01, 2e-5)
    xs = np.tile(np.concatenate([q, np.zeros(full_sim.nv)])[:, None], (1, len(times)))
    xs[k_q] = q[k_q] + amplitude * np.sin(omega * times)
    xs[k_v] = amplitude * omega * np.cos(omega * times)
    builder = DiagramBuilder()
    x_source = builder.AddSystem(TrajectorySource(PiecewisePolynomial.CubicShapePreserving(
        times, xs)))
    d_source = builder.AddSystem(ConstantVectorSource([0.0]))
    systems = []
    for config in configs:
        s = builder.AddSystem(HardwareSensors(PlanarModel(full_sim.urdf),
                                              PlanarModel(sub_sim.urdf), _gait(), config,
                                              ProsthesisParams(), T))
        builder.Connect(x_source.get_output_port(), s.GetInputPort("x"))
        builder.Connect(d_source.get_output_port(), s.GetInputPort("domain"))
        systems.append(s)
    sim = Simulator(builder.Build())
    logs = [[] for _ in configs]
    for k in range(ticks):
        sim.AdvanceTo(k * T)
        for s, log in zip(systems, logs, strict=True):
            log.append(s.GetOutputPort("x_bar").Eval(s.GetMyContextFromRoot(
                sim.get_context())).copy())

    def theta(t):
        return q[k_q] + amplitude * np.sin(omega * np.asarray(t))
    return [np.array(log) for log in logs], theta


def test_drive_velocity_is_the_drives_own_difference_and_lags_by_half_its_period(
        full_sim, sub_sim):
    drive = HardwareConfig(encoder_counts_per_rev=FINE, velocity="drive", drive_rate_hz=1000.0)
    (d, c), theta = _knee_wave(full_sim, sub_sim, [drive, HardwareConfig(
        encoder_counts_per_rev=FINE)], 30)
    v_k = sub_sim.nq + sub_sim.v_index("prosthesis_knee")
    t = np.arange(30) * T
    Td = 1e-3
    # From the second tick on: (θ(t_k) − θ(t_k − T_d)) / T_d, the drive's own samples.
    np.testing.assert_allclose(d[1:, v_k], (theta(t[1:]) - theta(t[1:] - Td)) / Td,
                               atol=1e-7)
    np.testing.assert_allclose(c[1:, v_k], (theta(t[1:]) - theta(t[1:] - T)) / T, atol=1e-7)
    # A backward difference is the velocity half its period ago: T_d/2 instead of T/2.
    true = 0.5 * 2 * np.pi * 2.0 * np.cos(2 * np.pi * 2.0 * t[1:])
    lag_drive = np.max(np.abs(d[1:, v_k] - true))
    lag_tick = np.max(np.abs(c[1:, v_k] - true))
    assert lag_tick / lag_drive == pytest.approx(T / Td, rel=0.02)


def test_drive_velocity_noise_is_two_independent_readings_over_its_period(full_sim, sub_sim):
    noisy = HardwareConfig(velocity="drive", seed=2, encoder_noise_rad=1e-4)
    quiet = HardwareConfig(velocity="drive")
    (n, q), _ = _knee_wave(full_sim, sub_sim, [noisy, quiet], 400)
    v_k = sub_sim.nq + sub_sim.v_index("prosthesis_knee")
    q_k = sub_sim.q_index("prosthesis_knee")
    assert np.std(n[1:, v_k] - q[1:, v_k]) == pytest.approx(np.sqrt(2) * 1e-4 / 1e-3, rel=0.12)
    assert np.std(n[:, q_k] - q[:, q_k]) == pytest.approx(1e-4, rel=0.12)


def test_drive_rate_must_be_a_whole_multiple_of_the_controllers():
    from drake_prosthesis.prosthesis.config import ProsthesisConfig
    config = ProsthesisConfig(rate_hz=300.0, sensors="hardware",
                              hardware=HardwareConfig(velocity="drive", drive_rate_hz=1000.0))
    with pytest.raises(UserError, match=r"prosthesis\.hardware\.drive_rate_hz"):
        config.validate("prosthesis.")
    dc.replace(config, rate_hz=200.0).validate("prosthesis.")


def test_drive_cutoff_low_passes_the_drives_differences_at_its_own_rate(full_sim, sub_sim):
    """v_j = v_{j−1} + a (Δθ_j / T_d − v_{j−1}) at every drive reading j (1 kHz), from
    the joint velocity at the first; read at the 200 Hz ticks."""
    cutoff, Td = 100.0, 1e-3
    config = HardwareConfig(encoder_counts_per_rev=FINE, velocity="drive", drive_cutoff_hz=cutoff)
    (x,), theta = _knee_wave(full_sim, sub_sim, [config], 30)
    v_k = sub_sim.nq + sub_sim.v_index("prosthesis_knee")
    a = 1.0 - np.exp(-2 * np.pi * cutoff * Td)
    t = np.arange(0, 30 * T + 1e-9, Td)
    v = np.empty(len(t))
    v[0] = 0.5 * 2 * np.pi * 2.0                       # θ̇(0) = A ω
    for j in range(1, len(t)):
        v[j] = v[j - 1] + a * ((theta(t[j]) - theta(t[j - 1])) / Td - v[j - 1])
    np.testing.assert_allclose(x[1:, v_k], v[::5][1:30], atol=1e-7)
