"""Probes behind docs/compliant_socket.md's cost and 20-step sections (issue 18, item 2).

    python -m tools.socket_probe cost [--config configs/socket_literature.yaml]
        [--controller id-clf-qp-ff] [--t 0.05] [--scheme runge_kutta3] [--accuracy 1e-3]
        [--fixed-step H] [--save x.npy] [--against ref.npy]
    python -m tools.socket_probe modes LOG.npz T [T ...] [--config ...]
    python -m tools.socket_probe steps LOG.npz [--config ...]

``cost``: one paper-sim run of ``--t`` simulated seconds with the integrator given (Drake's
scheme name; ``--fixed-step H`` runs it at the fixed step H without error control), printing
its CPU time, derivative evaluations and integrator steps; ``--save`` keeps the 1 ms state
log, ``--against`` prints the largest |Δq|, |Δq̇| against a saved one (a reference run at a
tight accuracy). ``modes``: the true plant's own fastest eigenvalues (zero torque; central
differences of the plant's derivatives) at the logged states nearest the times T, with the
explicit RK3 step they allow (2.51/|λ|, its real-axis stability bound). ``steps``: per
step of a ``simulate --log`` log: its duration, the hip's mean forward speed and its speed at
the step's end, the energy each axis of the socket's damper took (∫ C q̇_f² dt) and the
largest piston deflection.
"""

import argparse
import json
import time

import numpy as np
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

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
    print("step  t0 s   dur s  mean v_x  end v_x   damper J (x, z, pitch)   max z mm")
    for k in range(len(bounds) - 1):
        a, b = bounds[k], bounds[k + 1]
        energy = (C * v_f[a:b] ** 2 * dt[a:b, None]).sum(axis=0)
        z = np.abs(x[a:b, socket[1]]).max() * 1e3
        print(f"{k:3d}  {t[a]:6.3f} {t[b] - t[a]:6.3f}  {v_hip[a:b].mean():7.3f}  "
              f"{v_hip[b - 1]:7.3f}   {energy[0]:6.2f} {energy[1]:6.2f} {energy[2]:6.2f}"
              f"      {z:6.2f}")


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
    args = parser.parse_args()
    {"cost": cost, "modes": modes, "steps": steps}[args.command](args)


if __name__ == "__main__":
    main()
