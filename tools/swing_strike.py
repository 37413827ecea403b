"""Where and when the prosthesis's swing ends, stride by stride (docs/swing.md, issue 17).

    python -m tools.swing_strike --scenario paper-hardware --config F.yaml --steps 8
    python -m tools.swing_strike --scenario paper-sim --config F.yaml --hold-ticks 5

For each prosthesis strike: the knee and the prosthesis-side hip there (deg), the
swing phase τ at the swing's last controller tick, the swing's duration (s), and at
the last logged sample of the swing with τ ≤ 0.98 (the true state, τ from it) the
swing foot's height above the stance foot (mm) beside the height it would have with
every output on its desired (mm), and the knee's error q − y_d(τ) there (deg);
then the summary's steps, rms_swing_knee_deg and rms_stance_knee_deg. The default
gait's swing foot reaches the ground grazing, so the strike's τ (and with it the
hip and the knee there, the step's length) moves with tenths of a degree of knee.

``--hold-ticks N`` (an experiment, not a setting: the one variable changed) holds
the swing law's command for N controller ticks — on paper-sim (1 kHz) N = 5 is the
200 Hz zero-order hold of the swing torque alone, the stance and the human
unchanged.
"""

import argparse
import math
from pathlib import Path

import numpy as np

from drake_prosthesis.control import prosthesis_controller as pc
from drake_prosthesis.control.prosthesis_controller import diagnostic
from drake_prosthesis.gait.bezier import desired_outputs
from drake_prosthesis.gait.gait_file import load_gait
from drake_prosthesis.gait.phase_variable import phase
from drake_prosthesis.models.generation import REPO_MODELS_DIR
from drake_prosthesis.models.names import PNS
from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.sim.scenarios import load_scenario
from drake_prosthesis.sim.simulation import simulate


def hold_swing_commands(ticks: int) -> None:
    """Patches ``ProsthesisController._swing`` to compute its command every ``ticks``
    ticks of a swing and hold it in between (the experiment of ``--hold-ticks``)."""
    law = pc.ProsthesisController._swing

    def held(self, context, q, v, d):
        k = int(round(context.get_time() / self.config.period_s))
        last = getattr(self, "_experiment_held", None)
        if last is not None and last[0] == k - 1 and k % ticks != 0:
            self._experiment_held = (k, *last[1:])
            d.tau, d.y, d.y_dot, d.y_desired = last[2]
            return last[1]
        cmd = law(self, context, q, v, d)
        self._experiment_held = (k, cmd, (d.tau, d.y, d.y_dot, d.y_desired))
        return cmd

    pc.ProsthesisController._swing = held


def late_swing(model: PlanarModel, pns, x: np.ndarray, nq: int) -> tuple[float, float, float]:
    """Foot height (mm), its height with every output on its desired (mm), knee error
    (deg) at the full state ``x`` in pns (``pns``: the gait's pns domain)."""
    q, v = x[:nq], x[nq:]
    idx = [model.q_index(j) for j in pns.outputs]
    tau = phase(model, q, v, "left_sole", pns.theta_plus, pns.theta_minus).tau
    yd, _, _ = desired_outputs(pns.curves, tau)

    def height(qq):
        return 1e3 * (model.point_position(qq, "prosthesis_sole")[1]
                      - model.point_position(qq, "left_sole")[1])

    on = q.copy()
    on[idx] = yd
    knee = pns.outputs.index("prosthesis_knee")
    return height(q), height(on), math.degrees(q[idx[knee]] - yd[knee])


def strikes(logs: dict, model: PlanarModel | None = None, pns=None) -> list[dict]:
    """Each prosthesis strike: knee, hip (deg), τ at the swing's last tick, duration;
    with ``model`` and ``pns`` also ``late_swing`` at τ ≤ 0.98."""
    t, x, dom = logs["t"], logs["x"], np.round(logs["domain"][:, 0])
    names = list(logs["joint_names"])
    knee, hip = names.index("prosthesis_knee"), names.index("right_hip")
    ticks, tick_domain = logs["t_ticks"], np.round(diagnostic(logs["diagnostics"], "domain"))
    tau = diagnostic(logs["diagnostics"], "tau")
    rows = []
    for i in np.flatnonzero((dom[:-1] == PNS) & (dom[1:] != PNS)):
        toe_off = np.flatnonzero(dom[:i] != PNS)[-1] + 1
        last = np.flatnonzero((ticks <= t[i]) & (tick_domain == PNS))
        row = {"t": float(t[i]), "knee_deg": math.degrees(x[i, knee]),
               "hip_deg": math.degrees(x[i, hip]),
               "tau_last_tick": float(tau[last[-1]]) if len(last) else math.nan,
               "swing_s": float(t[i] - t[toe_off])}
        if model is not None:
            for j in range(i, toe_off, -1):
                q, v = x[j, :model.nq], x[j, model.nq:]
                if phase(model, q, v, "left_sole", pns.theta_plus, pns.theta_minus).tau <= 0.98:
                    row["foot_mm"], row["foot_on_desired_mm"], row["knee_err_deg"] = (
                        late_swing(model, pns, x[j], model.nq))
                    break
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper-hardware")
    parser.add_argument("--config", type=Path, default=None)
    parser.add_argument("--steps", type=int, default=8)
    parser.add_argument("--hold-ticks", type=int, default=1)
    args = parser.parse_args(argv)
    if args.hold_ticks > 1:
        hold_swing_commands(args.hold_ticks)
    config = load_scenario(args.scenario, args.config, steps=args.steps)
    if config.gait_file or config.params_file or config.model_config != "sim":
        raise SystemExit("swing_strike reads the default gait and sim model only")
    result = simulate(config)
    model = PlanarModel(REPO_MODELS_DIR / "human_prosthesis_sim.urdf")
    pns = load_gait().domain("pns")
    for row in strikes(result.logs, model, pns):
        late = (f"  at tau<=0.98: foot {row['foot_mm']:5.2f} mm (on desired "
                f"{row['foot_on_desired_mm']:5.2f}), knee err {row['knee_err_deg']:+.3f} deg"
                if "foot_mm" in row else "")
        print(f"strike t={row['t']:7.3f}  knee {row['knee_deg']:5.2f}  hip {row['hip_deg']:5.2f}"
              f"  tau(last tick) {row['tau_last_tick']:.3f}  swing {row['swing_s']:.3f} s{late}")
    s = result.summary
    print(f"steps {s['steps_completed']}  fell {s['fell']}  rms_swing_knee_deg "
          f"{s['rms_swing_knee_deg']:.3f}  rms_stance_knee_deg {s['rms_stance_knee_deg']:.3f}")


if __name__ == "__main__":
    main()
