"""Reliability (issue 8): bad input, controller faults, model error and pushes, falls,
nothing lost. (Determinism: ``test_plant.test_same_config_gives_identical_logs``.)"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from drake_prosthesis.cli import main
from drake_prosthesis.common.files import atomic_write_bytes, failed_path
from drake_prosthesis.control.prosthesis_controller import diagnostic
from drake_prosthesis.gait.gait_file import DEFAULT_GAIT_FILE, load_gait
from drake_prosthesis.models.model_error import ModelError, true_plant_params
from drake_prosthesis.models.params import ModelParams
from drake_prosthesis.plant.hybrid_plant import PS
from drake_prosthesis.sim.diagram import build_diagram
from drake_prosthesis.sim.disturbance import PUSH_FRAME, PushConfig, TorsoPush
from drake_prosthesis.sim.scenarios import load_scenario
from drake_prosthesis.sim.simulation import simulate

REPO = Path(__file__).resolve().parent.parent
GAIT_TEXT = DEFAULT_GAIT_FILE.read_text()


# --- 1. bad input: one line naming the problem, exit 2 ------------------------------------
def _gait_with(tmp_path: Path, old: str, new: str) -> str:
    path = tmp_path / "gait.yaml"
    assert old in GAIT_TEXT
    path.write_text(GAIT_TEXT.replace(old, new, 1))
    return str(path)


#: (what is wrong, scenario YAML or a callable making it from tmp_path, the message's core).
BAD_SCENARIO_FILES = [
    ("unknown key", "prosthesis: {epsilonn: 0.1}\n", "unknown key 'prosthesis.epsilonn'"),
    ("wrong type", "steps: many\n", "'steps' must be an integer"),
    ("truncated YAML", "prosthesis: {rate_hz: 10", "not valid YAML"),
    ("not a mapping", "- 1\n- 2\n", "expected a mapping"),
    ("model error out of range", "model_error: {human_mass_scale: 3.0}\n",
     "model_error.human_mass_scale = 3.0 is outside 0.5-2.0"),
    ("unknown fault", "faults: {events: [{kind: gremlin}]}\n",
     "unknown faults.events[0].kind 'gremlin'"),
    ("fault on a joint without an encoder",
     "prosthesis: {sensors: hardware}\n"
     "faults: {events: [{kind: encoder-nan, joint: left_knee}]}\n",
     "unknown faults.events[0].joint 'left_knee'"),
    ("negative fault time", "faults: {events: [{kind: missed-tick, start_s: -1}]}\n",
     "faults.events[0].start_s must be a finite number >= 0"),
    ("sensor fault without hardware sensors", "faults: {events: [{kind: imu-nan}]}\n",
     "'imu-nan' is a hardware sensor fault; it needs prosthesis.sensors: hardware"),
    ("push phase out of range", "push: {force_n: 50, at_phase: 1.5}\n",
     "push.at_phase must lie in [0, 1)"),
    ("a second rate, the old key", "sensors: hardware\nhardware: {rate_hz: 200}\n",
     "'hardware.rate_hz' has moved: the prosthesis has one rate"),
    ("a second rate inside the prosthesis", "prosthesis: {hardware: {rate_hz: 200}}\n",
     "'prosthesis.hardware.rate_hz' has moved: the prosthesis has one rate"),
    ("sensors at the top, the old key", "sensors: hardware\n",
     "'sensors' has moved: it is part of the prosthesis now: write it as "
     "'prosthesis.sensors'"),
    ("hardware at the top, the old key", "hardware: {seed: 3}\n",
     "write it as 'prosthesis.hardware'"),
    ("zero prosthesis rate", "prosthesis: {sensors: hardware, rate_hz: 0}\n",
     "prosthesis.rate_hz must be positive"),
    ("negative encoder counts",
     "prosthesis: {hardware: {encoder_counts_per_rev: -8192}}\n",
     "prosthesis.hardware.encoder_counts_per_rev must be a positive integer"),
    ("latency longer than a step", "prosthesis: {hardware: {latency_ticks: 2}}\n",
     "prosthesis.hardware.latency_ticks must be 0 or 1"),
    ("negative fault hold", "prosthesis: {fault_hold_s: -0.1}\n",
     "prosthesis.fault_hold_s must be a finite number >= 0"),
    ("missing gait file", "gait_file: /nonexistent/gait.yaml\n", "gait file /nonexistent"),
    ("gait joint not in the model",
     lambda tmp: "gait_file: " + _gait_with(tmp, "pitch, left_hip", "pitch, left_elbow") + "\n",
     "gait joint 'left_elbow' is not in the model"),
    ("gait truncated", lambda tmp: _truncated_gait(tmp), "truncated.yaml: not valid YAML"),
    ("missing parameter file", "params_file: /nonexistent/params.yaml\n",
     "cannot read /nonexistent/params.yaml"),
    ("bad parameter file", lambda tmp: _bad_params(tmp), "subject.mass_kg must be positive"),
]


def _truncated_gait(tmp: Path) -> str:
    path = tmp / "truncated.yaml"
    path.write_text(GAIT_TEXT[: len(GAIT_TEXT) // 3])
    return f"gait_file: {path}\n"


def _bad_params(tmp: Path) -> str:
    path = tmp / "params.yaml"
    path.write_text("subject: {mass_kg: -70}\n")
    return f"params_file: {path}\n"


@pytest.mark.parametrize("what, content, message", BAD_SCENARIO_FILES,
                         ids=[case[0] for case in BAD_SCENARIO_FILES])
def test_bad_scenario_input_is_one_line_exit_2(tmp_path, capsys, what, content, message):
    text = content(tmp_path) if callable(content) else content
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(text)
    summary = tmp_path / "summary.json"
    code = main(["simulate", "--scenario", "paper-sim", "--config", str(cfg), "--steps", "1",
                 "--summary", str(summary), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert code == 2, (what, err)
    assert err.startswith("error:") and len(err.splitlines()) == 1, err
    assert message in err, err
    assert not summary.exists()


def test_config_from_a_pipe_is_read_once_and_applied(tmp_path):
    """``--config /dev/stdin`` (a pipe can be read only once): the override and the
    moved-key check see the same text; the defaults do not load silently."""
    import threading

    fifo = tmp_path / "config.fifo"
    os.mkfifo(fifo)
    text = "prosthesis: {epsilon: 0.0625}\nmax_sim_time_s: 1.25\n"

    def write() -> None:
        with open(fifo, "w") as f:
            f.write(text)
        # A second reader, if any, gets an empty pipe (what /dev/stdin gives it).
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            try:
                os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
            except OSError:
                time.sleep(0.01)

    writer = threading.Thread(target=write, daemon=True)
    writer.start()
    config = load_scenario("paper-sim", fifo)
    writer.join(timeout=10)
    assert (config.prosthesis.epsilon, config.max_sim_time_s) == (0.0625, 1.25)


BAD_COMMAND_LINES = [
    (["simulate", "--scenario", "moon-walk"], "unknown scenario 'moon-walk'"),
    (["simulate", "--scenario", "paper-hardware", "--controller", "id-clf-qp-ff"],
     "unknown controller 'id-clf-qp-ff' for scenario 'paper-hardware'"),
    (["simulate", "--scenario", "paper-sim", "--config", "/nonexistent.yaml"],
     "cannot read /nonexistent.yaml"),
    (["robustness", "--cases", "earthquake"], "unknown case 'earthquake'"),
    (["robustness", "--controllers", "magic"], "unknown controller 'magic'"),
    (["robustness", "--steps", "0"], "--steps must be >= 1"),
]


@pytest.mark.parametrize("argv, message", BAD_COMMAND_LINES,
                         ids=[" ".join(a[:3]) for a, _ in BAD_COMMAND_LINES])
def test_bad_command_line_is_one_line_exit_2(capsys, argv, message):
    assert main(argv + ["--no-progress"] if argv[0] == "robustness" else argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and len(err.splitlines()) == 1 and message in err, err


# --- 2. controller faults: the torque stays finite and inside its limits ------------------
T_HW = 0.005
FAULTS = [
    {"kind": "encoder-nan", "start_s": 0.20, "duration_s": 0.03},   # ticks 0.200-0.225
    {"kind": "encoder-stuck", "start_s": 0.30, "duration_s": 0.02},
    {"kind": "encoder-dropped", "start_s": 0.35, "duration_s": 0.01},
    {"kind": "missed-tick", "start_s": 0.40, "duration_s": 0.015},  # 0.400, 0.405, 0.410
    {"kind": "imu-nan", "start_s": 0.50},
]


def _faulted_run(controller: str):
    from drake_prosthesis.hardware.faults import Fault

    config = load_scenario("paper-hardware", controller=controller, steps=2)
    config.max_sim_time_s = 0.7
    config.faults.events = [Fault(**f) for f in FAULTS]
    return simulate(config)


@pytest.fixture(scope="module")
def faulted_pd():
    return _faulted_run("pd")


def _ticks(logs) -> np.ndarray:
    """The time of the controller update each tick log row holds (row time − T)."""
    return np.round(logs["t_ticks"] - T_HW, 6)


def test_nan_readings_hold_the_torque_then_zero_it(faulted_pd):
    s, logs = faulted_pd.summary, faulted_pd.logs
    assert not faulted_pd.fell, s["fall_message"]
    # 6 NaN ticks of the encoder, 1 of the IMU; hold 0.02 s = 4 ticks, then zero.
    assert s["sensor_invalid_ticks"] == 7
    assert s["torque_held_ticks"] == 4 + 1 and s["torque_zeroed_ticks"] == 2
    t, u = _ticks(logs), logs["u_s"][:, 0]
    diag = logs["diagnostics"]
    for i in np.flatnonzero(diagnostic(diag, "torque_held") > 0):
        assert u[i] == u[i - 1]
    zeroed = diagnostic(diag, "torque_zeroed") > 0
    np.testing.assert_array_equal(t[zeroed], [0.22, 0.225])
    np.testing.assert_array_equal(u[zeroed], 0.0)
    invalid = sorted(e["t"] for e in s["fault_events"] if e["event"] == "sensor_invalid")
    assert invalid == pytest.approx([0.2, 0.205, 0.21, 0.215, 0.22, 0.225, 0.5])


def test_missed_ticks_hold_every_output(faulted_pd):
    s, logs = faulted_pd.summary, faulted_pd.logs
    assert s["missed_tick_ticks"] == 3
    missed = sorted(e["t"] for e in s["fault_events"] if e["event"] == "missed_tick")
    assert missed == pytest.approx([0.4, 0.405, 0.41])
    rows = np.flatnonzero(diagnostic(logs["diagnostics"], "missed_tick") > 0)
    for i in rows:
        np.testing.assert_array_equal(logs["u_s"][i], logs["u_s"][i - 1])


@pytest.mark.parametrize("controller", ["pd", "id-clf-qp-fest"])
def test_torque_is_finite_and_inside_its_limits_on_every_tick(faulted_pd, controller):
    result = faulted_pd if controller == "pd" else _faulted_run(controller)
    u = result.logs["u_s"]
    assert np.all(np.isfinite(u))
    assert np.max(np.abs(u)) <= ModelParams().prosthesis.knee_torque_limit * (1 + 1e-12)
    assert result.summary["torque_nonfinite_ticks"] == 0


def test_a_qp_posed_with_a_nan_force_is_not_solved_and_sends_no_torque():
    """Drake aborts on non-finite QP coefficients: the QP must not reach it."""
    from drake_prosthesis.control.id_clf_qp import NOT_FINITE
    from drake_prosthesis.plant.subsystem import subsystem_state_from_full
    from drake_prosthesis.sim.simulation import gait_initial_state

    built = build_diagram(load_scenario("paper-sim", controller="id-clf-qp-fest"))
    q0, v0, _ = gait_initial_state(built.plant, built.gait)
    ctrl = built.controller
    s = subsystem_state_from_full(built.plant.model, ctrl.model, q0, v0)
    ok = ctrl.qp.solve(s.q, s.v, ctrl.gait_ps, np.zeros(ctrl.nv))
    bad = ctrl.qp.solve(s.q, s.v, ctrl.gait_ps, np.full(ctrl.nv, np.nan))
    assert ok.success and np.all(np.isfinite(ok.u))
    assert not bad.success and bad.status == NOT_FINITE
    again = ctrl.qp.solve(s.q, s.v, ctrl.gait_ps, np.zeros(ctrl.nv))  # still usable
    np.testing.assert_allclose(again.u, ok.u, rtol=1e-6, atol=1e-6)


def test_estimator_skips_a_nan_sample_and_differences_over_the_gap():
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    from conftest import load
    from drake_prosthesis.estimation.force_estimator import ForceEstimator

    sub = load("prosthesis", "sim")
    T = 0.01
    n = sub.nq + sub.nv
    rng = np.random.default_rng(3)
    x0, a = rng.normal(size=n) * 0.3, rng.normal(size=n) * 0.5
    times = np.arange(6) * T
    samples = np.array([x0 + a * t for t in times])
    faulty = samples.copy()
    faulty[2] = np.nan

    def run(xs):
        builder = DiagramBuilder()
        src = builder.AddSystem(TrajectorySource(PiecewisePolynomial.ZeroOrderHold(
            np.append(times, 1.0), np.vstack([xs, xs[-1]]).T)))
        est = builder.AddSystem(ForceEstimator(sub, T, 1))
        builder.Connect(src.get_output_port(), est.GetInputPort("x_bar"))
        for port, size in (("u_s", sub.B.shape[1]), ("Jh_T_lambda", sub.nv), ("domain", 1)):
            zero = builder.AddSystem(ConstantVectorSource(np.zeros(size)))
            builder.Connect(zero.get_output_port(), est.GetInputPort(port))
        sim = Simulator(builder.Build())
        out = []
        for t in times:
            sim.AdvanceTo(t)
            ctx = est.GetMyContextFromRoot(sim.get_context())
            out.append(est.GetOutputPort("F_hat").Eval(ctx).copy())
        return np.array(out)

    clean, bad = run(samples), run(faulty)
    assert np.all(np.isfinite(bad))
    np.testing.assert_array_equal(bad[2], bad[1])  # the NaN tick: the last estimate holds
    # Tick 3 differences tick 3 against tick 1: on a constant-acceleration input the
    # average acceleration is the same, so only the linearization point differs (tick 1).
    from drake_prosthesis.estimation.force_estimator import residual_dynamics
    q1, v1 = samples[1][:sub.nq], samples[1][sub.nq:]
    expected = residual_dynamics(sub, q1, v1, samples[3][sub.nq:], 2 * T,
                                 np.zeros(sub.B.shape[1]), np.zeros(sub.nv))
    np.testing.assert_allclose(bad[3], expected, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(bad[4:], clean[4:], rtol=1e-12, atol=1e-12)


# --- 3. model error and pushes ------------------------------------------------------------
def test_model_error_scales_the_true_plant_and_not_the_controllers_model():
    error = ModelError(prosthesis_mass_scale=1.2, prosthesis_inertia_scale=0.8,
                       human_mass_scale=0.8)
    nominal = ModelParams()
    config = load_scenario("paper-sim", controller="id-clf-qp-fest")
    config.model_error = error
    def total_mass(model) -> float:
        return model.plant.CalcTotalMass(model.context)

    built = build_diagram(config)
    m0 = total_mass(build_diagram(load_scenario("paper-sim")).plant.model)
    m_p = nominal.prosthesis.mass_kg
    assert total_mass(built.plant.model) == pytest.approx(0.8 * (m0 - m_p) + 1.2 * m_p,
                                                          rel=1e-9)
    assert total_mass(built.controller.model) == pytest.approx(m_p, rel=1e-9)
    true = true_plant_params(nominal, error)
    # Inertia m (r L)²: the shank's inertia scales by mass × inertia scale.
    ratio = (true.prosthesis.shank_mass_kg * true.prosthesis.radius_of_gyration_fraction ** 2
             / (nominal.prosthesis.shank_mass_kg
                * nominal.prosthesis.radius_of_gyration_fraction ** 2))
    assert ratio == pytest.approx(1.2 * 0.8, rel=1e-12)


def test_push_is_the_shoulder_jacobian_transpose_times_the_force_in_its_window():
    from conftest import load

    model = load("human_prosthesis", "sim")
    gait = load_gait()
    push = TorsoPush(model, gait, PushConfig(force_n=80.0, duration_s=0.1))
    context = push.CreateDefaultContext()
    q, v = np.zeros(model.nq), np.zeros(model.nv)
    push.GetInputPort("x").FixValue(context, np.concatenate([q, v]))
    push.GetInputPort("domain").FixValue(context, [float(PS)])
    push.GetInputPort("steps").FixValue(context, [4.0])
    assert np.all(push.GetOutputPort("external_force").Eval(context) == 0.0)
    context.get_mutable_discrete_state(0).SetAtIndex(0, 0.5)
    for t, on in ((0.49, False), (0.5, True), (0.55, True), (0.6, False)):
        context.SetTime(t)
        out = push.GetOutputPort("external_force").Eval(context)
        J = model.point_jacobian(q, PUSH_FRAME, "xz")
        np.testing.assert_allclose(out, J.T @ [80.0, 0.0] if on else 0.0, atol=1e-12)


def test_push_comes_mid_stance_and_changes_the_walk_only_from_then_on():
    base = load_scenario("paper-sim", controller="id-clf-qp-ff", steps=3)
    pushed = load_scenario("paper-sim", controller="id-clf-qp-ff", steps=3)
    pushed.push = PushConfig(force_n=150.0, duration_s=0.1, step=2, at_phase=0.5)
    a, b = simulate(base), simulate(pushed)
    t0 = b.summary["push_start_s"]
    assert t0 is not None
    t, steps = a.logs["t"], a.logs["steps"][:, 0]
    assert steps[np.searchsorted(t, t0)] == 2          # in the stance after 2 steps
    k = int(np.searchsorted(t, t0 - 1e-9))         # samples before the push
    np.testing.assert_array_equal(a.logs["x"][:k], b.logs["x"][:k])
    n = min(len(a.logs["x"]), len(b.logs["x"]))
    after = slice(int(np.searchsorted(t, t0 + 0.05)), n)
    assert np.max(np.abs(a.logs["x"][after] - b.logs["x"][after])) > 1e-3


# --- 4-5. falls and failures keep their outputs; nothing is lost --------------------------
def test_a_fall_ends_cleanly_with_exit_1_and_every_output_written(tmp_path, capsys):
    out = {k: tmp_path / f"run.{k}" for k in ("json", "npz", "html")}
    code = main(["simulate", "--scenario", "paper-sim", "--controller", "id-clf-qp",
                 "--steps", "4", "--summary", str(out["json"]), "--log", str(out["npz"]),
                 "--html", str(out["html"]), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1
    assert err[-1].startswith("fell at t = ") and ", step 0" in err[-1], err
    summary = json.loads(out["json"].read_text())
    assert summary["fell"] and summary["fall_time_s"] > 0
    logs = np.load(out["npz"])
    assert logs["t"][-1] == pytest.approx(summary["fall_time_s"], abs=0.01)
    assert out["html"].stat().st_size > 10_000


def test_a_failed_run_keeps_its_partial_outputs_beside_the_old_ones(tmp_path, capsys):
    summary, log = tmp_path / "s.json", tmp_path / "l.npz"
    summary.write_text('{"previous": "run"}\n')
    cfg = tmp_path / "crash.yaml"
    cfg.write_text("faults: {events: [{kind: software-exception, start_s: 0.2}]}\n")
    code = main(["simulate", "--scenario", "paper-sim", "--controller", "pd", "--config",
                 str(cfg), "--summary", str(summary), "--log", str(log), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert code == 1 and len(err.splitlines()) == 1
    assert "the simulation failed at t = 0.2000 s: InjectedSoftwareFault" in err
    assert summary.read_text() == '{"previous": "run"}\n'   # not overwritten
    assert not log.exists()
    partial = json.loads(failed_path(summary).read_text())
    assert partial["stop_reason"] == "error" and partial["sim_time_s"] == pytest.approx(0.2)
    assert np.load(failed_path(log))["t"][-1] == pytest.approx(0.2, abs=2e-3)


def test_atomic_write_leaves_the_old_file_and_no_temporary_on_failure(tmp_path):
    target = tmp_path / "out.json"
    atomic_write_bytes(target, b"old")
    blocker = tmp_path / "dir"
    blocker.mkdir()
    (blocker / "x").write_text("keep")  # a non-empty directory cannot be replaced
    with pytest.raises(OSError):
        atomic_write_bytes(blocker, b"new")
    assert target.read_bytes() == b"old" and (blocker / "x").read_text() == "keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir", "out.json"]


def test_ctrl_c_keeps_the_run_so_far(tmp_path):
    summary, log = tmp_path / "s.json", tmp_path / "l.npz"
    cmd = [sys.executable, "-m", "drake_prosthesis", "simulate", "--scenario", "paper-sim",
           "--controller", "id-clf-qp-ff", "--steps", "20", "--summary", str(summary),
           "--log", str(log)]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    deadline = time.monotonic() + 120
    seen = ""
    while time.monotonic() < deadline and proc.poll() is None:
        seen += proc.stderr.read(64)  # the progress bar: "... | 0.25/30.0 [..."
        shown = re.findall(r"\| ([0-9.]+)/30\.0 \[", seen)
        if shown and float(shown[-1]) >= 0.2:
            break
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-500:]
    assert "interrupted" in err
    s = json.loads(summary.read_text())
    assert s["interrupted"] and s["stop_reason"] == "interrupted" and 0 < s["sim_time_s"] < 20
    assert np.load(log)["t"][-1] == pytest.approx(s["sim_time_s"], abs=2e-3)
