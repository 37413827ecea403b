"""Where a walk's momentum goes, strike by strike, from ``simulate --log`` files
(docs/contact_plant.md, "What differs, and why").

    python -m tools.contact_analysis strikes LOG [--pre-ms 3 --post-ms 10]
    python -m tools.contact_analysis momentum HYBRID_LOG CONTACT_LOG [--t0 0 --t1 1.05 --dt 0.04]
    python -m tools.contact_analysis outputs LOG [LOG ...]
    python -m tools.contact_analysis double-support CONTACT_LOG

``strikes``: at each strike (the logged step counter's increments), the kinetic energy
``pre-ms`` before and ``post-ms`` after against the rigid impact map of the pre-strike state
(``plant.impact_map``), the angular momentum about the new stance foot before and after (the
rigid map keeps it), and just before the strike the momentum about the stance foot, the linear
momentum and the momentum about the striking foot. ``momentum``: the angular momentum about
the stance foot and the kinetic energy of two runs side by side. ``outputs``: the largest human
and prosthesis-knee output errors in the 50 ms after each strike. ``double-support`` (a log
with ``foot_forces``, the contact plant's): how long both feet carry load at each strike and the
angular impulse of the trailing foot's ground force about the new stance foot. The default
subject's model (``ModelParams()``, paper-sim configuration) is the one the logs must be of.
"""

import argparse

import numpy as np

from drake_prosthesis.control.prosthesis_controller import diagnostic
from drake_prosthesis.models.generation import model_path
from drake_prosthesis.models.names import PNS, PS
from drake_prosthesis.models.params import ModelParams
from drake_prosthesis.plant.constraints import InterfaceConstraint, PointContact
from drake_prosthesis.plant.impact_map import impact_map
from drake_prosthesis.plant.planar_model import PlanarModel

FEET = {PS: "prosthesis_sole", PNS: "left_sole"}
DOMAIN_NAMES = {PS: "ps ", PNS: "pns"}
#: The window after a strike for the output errors (s).
AFTER_STRIKE_S = 0.05


def _model() -> PlanarModel:
    return PlanarModel(model_path(ModelParams(), "human_prosthesis", "sim"))


def _strike_rows(log) -> np.ndarray:
    """The log rows at which the step counter has just increased."""
    return np.flatnonzero(np.diff(log["steps"][:, 0]) > 0) + 1


def _qv(model: PlanarModel, log, row: int) -> tuple[np.ndarray, np.ndarray]:
    return log["x"][row, :model.nq], log["x"][row, model.nq:]


def _momentum_about(model: PlanarModel, q, v, frame: str) -> np.ndarray:
    """(L_y, p_x, p_z) about the origin of ``frame``."""
    return model.spatial_momentum_about(q, v, model.point_position(q, frame))


def strikes(log, pre_ms: int, post_ms: int, count: int) -> None:
    m = _model()
    domain = np.round(log["domain"][:, 0]).astype(int)
    period_ms = 1e3 * float(np.diff(log["t"]).mean())
    a_off, b_off = round(pre_ms / period_ms), round(post_ms / period_ms)
    for e in _strike_rows(log)[:count]:
        new = int(domain[e])
        q, v = _qv(m, log, e - a_off)
        qb, vb = _qv(m, log, e + b_off)
        anchor = m.point_position(q, FEET[new])
        v_rigid = impact_map(m, [InterfaceConstraint(), PointContact(FEET[new], tuple(anchor))],
                             q, v).v_plus
        ke, ke_rigid, ke_after = (m.kinetic_energy(q, v), m.kinetic_energy(q, v_rigid),
                                  m.kinetic_energy(qb, vb))
        new_foot = m.point_position(qb, FEET[new])
        L_before = m.spatial_momentum_about(q, v, new_foot)[0]
        L_after = m.spatial_momentum_about(qb, vb, new_foot)[0]
        L_st, p_x, p_z = _momentum_about(m, q, v, FEET[1 - new])
        print(f"strike into {DOMAIN_NAMES[new]} at {log['t'][e]:.3f} s: KE {ke:6.1f} J "
              f"({pre_ms} ms before) -> rigid map x{ke_rigid / ke:.3f}, logged ({post_ms} ms "
              f"after) x{ke_after / ke:.3f}; L about the new foot {L_before:7.2f} -> "
              f"{L_after:7.2f} N m s")
        print(f"    before it: L about the stance foot {L_st:7.2f} N m s, p_x {p_x:6.1f}, p_z "
              f"{p_z:6.1f} kg m/s, the hip at x = {m.point_position(q, 'torso')[0]:.3f} m, "
              f"the striking sole at x = {m.point_position(qb, FEET[new])[0]:.3f} m")


def momentum(logs, t0: float, t1: float, dt: float) -> None:
    m = _model()
    for t in np.arange(t0, t1, dt):
        row = [f"{t:6.3f}"]
        for log in logs:
            i = int(np.searchsorted(log["t"], t))
            q, v = _qv(m, log, i)
            d = int(round(log["domain"][i, 0]))
            L = _momentum_about(m, q, v, FEET[d])[0]
            row.append(f"{DOMAIN_NAMES[d]} L {L:7.2f} N m s, KE {m.kinetic_energy(q, v):6.1f} J")
        print("  |  ".join(row))


def outputs(paths: list[str], count: int) -> None:
    for path in paths:
        log = np.load(path, allow_pickle=True)
        t, y = log["t"], np.degrees(np.abs(log["human_y"]))
        ticks = log["t_ticks"]
        knee = np.degrees(np.abs(diagnostic(log["diagnostics"], "y")))
        rows = []
        for e in _strike_rows(log)[:count]:
            w = (t >= t[e]) & (t < t[e] + AFTER_STRIKE_S)
            wk = (ticks >= t[e]) & (ticks < t[e] + AFTER_STRIKE_S)
            rows.append(f"{y[w].max():4.1f}/{knee[wk].max():4.1f}")
        print(f"{path}: largest |human output| / |knee output| error (deg) in the "
              f"{AFTER_STRIKE_S * 1e3:.0f} ms after strikes 1-{len(rows)}: {', '.join(rows)}")


def double_support(log, count: int) -> None:
    if "foot_forces" not in log.files:
        raise SystemExit("this log has no foot_forces (a contact-plant run logs them)")
    m = _model()
    t = log["t"]
    domain = np.round(log["domain"][:, 0]).astype(int)
    force = {PS: log["foot_forces"][:, :2], PNS: log["foot_forces"][:, 2:]}
    dt = float(np.diff(t).mean())
    for e in (np.flatnonzero(np.diff(domain) != 0) + 1)[:count]:
        new, old = int(domain[e]), 1 - int(domain[e])
        a = e
        while a > 0 and force[new][a - 1, 1] > 0:
            a -= 1                     # the new foot's first contact
        b = e
        while b < len(t) and force[old][b, 1] > 0:
            b += 1                     # the trailing foot's lift-off
        impulse = 0.0
        for i in range(a, b):
            q, _ = _qv(m, log, i)
            r = m.point_position(q, FEET[old]) - m.point_position(q, FEET[new])
            f_x, f_z = force[old][i]
            impulse += (r[1] * f_x - r[0] * f_z) * dt
        print(f"strike into {DOMAIN_NAMES[new]} at {t[e]:.3f} s: both feet loaded "
              f"{1e3 * (t[b] - t[a]):4.1f} ms, the trailing foot's angular impulse about the "
              f"new foot {impulse:+6.2f} N m s, the new foot's peak F_z "
              f"{force[new][a:b + 5, 1].max():6.0f} N")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("strikes")
    p.add_argument("log")
    p.add_argument("--pre-ms", type=float, default=3.0)
    p.add_argument("--post-ms", type=float, default=10.0)
    p.add_argument("--count", type=int, default=6)
    p = sub.add_parser("momentum")
    p.add_argument("logs", nargs="+")
    p.add_argument("--t0", type=float, default=0.0)
    p.add_argument("--t1", type=float, default=1.05)
    p.add_argument("--dt", type=float, default=0.04)
    p = sub.add_parser("outputs")
    p.add_argument("logs", nargs="+")
    p.add_argument("--count", type=int, default=6)
    p = sub.add_parser("double-support")
    p.add_argument("log")
    p.add_argument("--count", type=int, default=6)
    args = parser.parse_args(argv)
    if args.command == "strikes":
        strikes(np.load(args.log, allow_pickle=True), args.pre_ms, args.post_ms, args.count)
    elif args.command == "momentum":
        momentum([np.load(p, allow_pickle=True) for p in args.logs], args.t0, args.t1, args.dt)
    elif args.command == "outputs":
        outputs(args.logs, args.count)
    else:
        double_support(np.load(args.log, allow_pickle=True), args.count)


if __name__ == "__main__":
    main()
