"""Probes behind docs/compliant_socket.md's cost and 20-step sections (issue 18, item 2).

    python -m tools.socket_probe cost [--config configs/socket_literature.yaml]
        [--controller id-clf-qp-ff] [--t 0.05] [--scheme runge_kutta3] [--accuracy 1e-3]
        [--fixed-step H] [--save x.npy] [--against ref.npy]
    python -m tools.socket_probe modes LOG.npz T [T ...] [--config ...]
    python -m tools.socket_probe steps LOG.npz [--config ...]
    python -m tools.socket_probe detail LOG.npz [--config ...]

``cost``: one paper-sim run of ``--t`` simulated seconds with the integrator given (Drake's
scheme name; ``--fixed-step H`` runs it at the fixed step H without error control), printing
its CPU time, derivative evaluations and integrator steps; ``--save`` keeps the 1 ms state
log, ``--against`` prints the largest |Δq|, |Δq̇| against a saved one (a reference run at a
tight accuracy). ``modes``: the true plant's own fastest eigenvalues (zero torque; central
differences of the plant's derivatives) at the logged states nearest the times T, with the
explicit RK3 step they allow (2.51/|λ|, its real-axis stability bound). ``steps``: per
step of a ``simulate --log`` log: its duration, the hip's mean forward speed and its speed at
the step's end, the energy each axis of the socket's damper took (∫ C q̇_f² dt), the
largest piston deflection and, with the human's speed regulation on, the torso lean it set.
``detail``: per step, the prosthesis knee's tracking, the human's, the hip's lowest height,
the torso's pitch and the ticks at the knee's torque limit (``detail``'s docstring).
"""

import argparse
import json
import time

import numpy as np
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

from drake_prosthesis.gait.gait_file import DEFAULT_GAIT_FILE, load_gait
from drake_prosthesis.gait.outputs import output_terms
from drake_prosthesis.models.generation import model_path
from drake_prosthesis.models.names import DOMAINS
from drake_prosthesis.models.params import load_model_params
from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.plant.socket import SOCKET_AXES
from drake_prosthesis.sim import simulation
from drake_prosthesis.sim.diagram import build_diagram
from drake_prosthesis.sim.scenarios import load_scenario

SOCKET_JOINTS = tuple(f"socket_{a}" for a in SOCKET_AXES)
#: The real-axis stability bound of Drake's RK3 (|h λ| for real λ < 0).
RK3_REAL_BOUND = 2.51


def _fixed_step_simulator(scheme: str, step: float):
    """``simulation._simulator`` with the scheme at a fixed step (no error control)."""
    def make(built, config) -> Simulator:
        sim = Simulator(built.diagram)
        root = sim.get_mutable_context()
        plant = built.plant
        q0, v0, domain = simulation.gait_initial_state(plant, built.gait)
        plant.set_initial_state(plant.GetMyMutableContextFromRoot(root), q0, v0, domain)
        integrator = ResetIntegratorFromFlags(sim, scheme, step)
        if scheme != "runge_kutta2":      # RK2 is fixed-step already
            integrator.set_fixed_step_mode(True)
        return sim
    return make


def cost(args: argparse.Namespace) -> None:
    config = load_scenario("paper-sim", args.config, args.controller, 20)
    config.max_sim_time_s = args.t
    config.integrator.scheme = args.scheme
    config.integrator.accuracy = args.accuracy
    if args.fixed_step:
        simulation._simulator = _fixed_step_simulator(args.scheme, args.fixed_step)
    t0 = time.process_time()
    result = simulation.simulate(config)
    cpu = time.process_time() - t0
    d = result.summary["diagnostics"]
    out = {"scheme": args.scheme, "accuracy": None if args.fixed_step else args.accuracy,
           "fixed_step_s": args.fixed_step, "sim_s": args.t, "cpu_s": round(cpu, 2),
           "derivative_evaluations": d["derivative_evaluations"],
           "integrator_steps": d["integrator_steps"], "fell": result.fell}
    x = result.logs["x"]
    if args.save:
        np.save(args.save, x)
    if args.against:
        ref = np.load(args.against)
        n, nq = min(len(x), len(ref)), x.shape[1] // 2
        diff = np.abs(x[:n] - ref[:n])
        out["max_dq"], out["max_dv"] = float(diff[:, :nq].max()), float(diff[:, nq:].max())
    print(json.dumps(out))


def modes(args: argparse.Namespace) -> None:
    config = load_scenario("passive", args.config, None, 2)
    config.initial.from_gait = False
    built = build_diagram(config, None, None, detail="loop")
    sim = simulation._simulator(built, config)
    root, diagram, plant = sim.get_mutable_context(), built.diagram, built.plant
    context = plant.GetMyMutableContextFromRoot(root)
    log = np.load(args.log, allow_pickle=True)
    nq = plant.model.nq
    derivatives = diagram.AllocateTimeDerivatives()

    def f(x: np.ndarray) -> np.ndarray:
        root.SetContinuousState(x)
        diagram.CalcTimeDerivatives(root, derivatives)
        return derivatives.CopyToVector()

    for t in args.times:
        i = int(np.argmin(np.abs(log["t"] - t)))
        x0, domain = log["x"][i], int(log["domain"][i, 0])
        plant.set_initial_state(context, x0[:nq], x0[nq:], domain)
        n, h = len(x0), 1e-6
        J = np.column_stack([(f(x0 + h * e) - f(x0 - h * e)) / (2 * h) for e in np.eye(n)])
        w = np.linalg.eigvals(J)
        w = w[np.argsort(-np.abs(w))]
        print(f"t = {log['t'][i]:.3f} s, domain {domain}: fastest "
              + " ".join(f"{z:.4g}" for z in w[:3])
              + f"; RK3 step bound {RK3_REAL_BOUND / abs(w[0]) * 1e6:.0f} us")


def steps(args: argparse.Namespace) -> None:
    config = load_scenario("paper-sim", args.config, None, 2)
    C = np.array(config.plant.socket.damping)
    log = np.load(args.log, allow_pickle=True)
    t, x, count = log["t"], log["x"], log["steps"][:, 0]
    names = list(log["joint_names"])
    nq = len(names)
    socket = [names.index(j) for j in SOCKET_JOINTS]
    v_hip = x[:, nq + names.index("base_x")]
    v_f = x[:, [nq + i for i in socket]]
    dt = np.diff(t, prepend=t[0])
    bounds = [0, *(np.flatnonzero(np.diff(count) > 0) + 1), len(t) - 1]
    # The human's speed regulator (human.speed_regulation), when on: the lean it blended
    # to in each step, its state's lean_to (control/speed_regulation.STATE_SIZE's layout).
    lean = log["speed_regulator"][:, 4] if "speed_regulator" in log else None
    print("step  t0 s   dur s  mean v_x  end v_x   damper J (x, z, pitch)   max z mm"
          + ("   lean deg" if lean is not None else ""))
    for k in range(len(bounds) - 1):
        a, b = bounds[k], bounds[k + 1]
        if b <= a:      # the log ends at the last step's impact: no samples after it
            continue
        energy = (C * v_f[a:b] ** 2 * dt[a:b, None]).sum(axis=0)
        z = np.abs(x[a:b, socket[1]]).max() * 1e3
        print(f"{k:3d}  {t[a]:6.3f} {t[b] - t[a]:6.3f}  {v_hip[a:b].mean():7.3f}  "
              f"{v_hip[b - 1]:7.3f}   {energy[0]:6.2f} {energy[1]:6.2f} {energy[2]:6.2f}"
              f"      {z:6.2f}"
              + (f"   {np.degrees(lean[b - 1]):6.2f}" if lean is not None else ""))


def detail(args: argparse.Namespace) -> None:
    """Per step of a ``simulate --log`` log: the prosthesis knee's output error (rms and
    largest, against the gait's curve in the step's phase variable, every 5th sample), the
    human's outputs' rms, the hip's lowest height, the torso's mean pitch and the ticks of
    the prosthesis knee's torque at its limit (|u_s| within 0.1 % of it)."""
    config = load_scenario("paper-sim", args.config, None, 2)
    log = np.load(args.log, allow_pickle=True)
    t, x, count, domain = log["t"], log["x"], log["steps"][:, 0], log["domain"][:, 0]
    names = list(log["joint_names"])
    nq = len(names)
    model = PlanarModel(model_path(load_model_params(config.params_file or None),
                                   "human_prosthesis", config.model_config))
    gait = load_gait(config.gait_file or DEFAULT_GAIT_FILE)
    parts = {i: gait.domain(n).prosthesis_part() for i, n in enumerate(DOMAINS)}
    limit = load_model_params(config.params_file or None).prosthesis.knee_torque_limit
    t_ticks, u_s = log["t_ticks"], np.abs(log["u_s"][:, 0])
    bounds = [0, *(np.flatnonzero(np.diff(count) > 0) + 1), len(t) - 1]
    print("step  domain  knee rms deg  max deg   human rms deg (l hip, l knee, r hip)"
          "   hip z min m   torso pitch deg   ticks at torque limit")
    for k in range(len(bounds) - 1):
        a, b = bounds[k], bounds[k + 1]
        if b <= a:
            continue
        d = int(domain[a])
        y = np.array([output_terms(model, x[i, :nq], x[i, nq:], parts[d]).y[0]
                      for i in range(a, b, 5)])
        human = np.degrees(np.sqrt((log["human_y"][a:b] ** 2).mean(axis=0)))
        pitch = np.degrees(x[a:b, names.index("base_pitch")]).mean()
        sel = (t_ticks >= t[a]) & (t_ticks < t[b])
        at_limit = int((u_s[sel] >= limit * (1 - 1e-3)).sum())
        print(f"{k:3d}   {DOMAINS[d]:4s}  {np.degrees(np.sqrt((y ** 2).mean())):8.2f}"
              f"  {np.degrees(np.abs(y).max()):7.2f}    "
              + " ".join(f"{h:5.2f}" for h in human)
              + f"        {x[a:b, names.index('base_z')].min():6.3f}        {pitch:6.2f}"
              f"         {at_limit:5d}")


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m tools.socket_probe")
    sub = parser.add_subparsers(dest="command", required=True)
    c = sub.add_parser("cost")
    c.add_argument("--config", default="configs/socket_literature.yaml")
    c.add_argument("--controller", default="id-clf-qp-ff")
    c.add_argument("--t", type=float, default=0.05)
    c.add_argument("--scheme", default="runge_kutta3")
    c.add_argument("--accuracy", type=float, default=1e-3)
    c.add_argument("--fixed-step", type=float, default=0.0)
    c.add_argument("--save", default="")
    c.add_argument("--against", default="")
    m = sub.add_parser("modes")
    m.add_argument("log")
    m.add_argument("times", type=float, nargs="+")
    m.add_argument("--config", default="configs/socket_literature.yaml")
    s = sub.add_parser("steps")
    s.add_argument("log")
    s.add_argument("--config", default="configs/socket_literature.yaml")
    d = sub.add_parser("detail")
    d.add_argument("log")
    d.add_argument("--config", default="configs/socket_literature.yaml")
    args = parser.parse_args()
    {"cost": cost, "modes": modes, "steps": steps, "detail": detail}[args.command](args)


if __name__ == "__main__":
    main()
