"""How the prosthesis ankle under the varying-set-point PD tracked (issue 18, item 1).

With ``prosthesis.ankle: pd`` (paper §IV-V: the hardware's ankle runs "a PD
controller with varying set point") the ankle is not an output of the knee's
law, so ``rms_stance_knee_deg`` says nothing about it. Two numbers per domain
(ps: the prosthesis in stance; pns: in swing), over the ticks with a measurement:

* against its **set-point curve** θ_sp(τ) (``ankle_pd``): how far the PD's spring
  is stretched (u ≈ −K_p (θ − θ_sp) − K_d θ̇: on the gait's orbit the set points are
  chosen so that this stretch *is* the gait's ankle torque, so it is not an error);
* against the **gait's ankle output** B_a(τ) (the optimized knee–ankle gait): the
  tracking error proper.

The angle is the plant's at the tick's measurement time (a tick row at t holds what
the tick at t − T computed, ``metrics.tick_mean_nrmse``), τ and the domain the
controller's own (its diagnostics).
"""

from __future__ import annotations

import math

import numpy as np

from drake_prosthesis.control.ankle_pd import ANKLE, AnklePDConfig
from drake_prosthesis.control.prosthesis_controller import diagnostic
from drake_prosthesis.gait.gait_file import Gait
from drake_prosthesis.models.names import PNS, PS
from drake_prosthesis.sim.metrics import measured_rows


def _rms_deg(err: np.ndarray) -> float | None:
    return math.degrees(float(np.sqrt(np.mean(np.square(err))))) if len(err) else None


def ankle_tracking_metrics(logs: dict[str, np.ndarray], pd: AnklePDConfig, gait: Gait,
                           ankle_q_index: int, period_s: float) -> dict:
    """``prosthesis_ankle_rms_vs_set_point_deg`` and ``prosthesis_ankle_rms_vs_gait_deg``,
    each ``{"stance": ..., "swing": ...}`` (None for a domain with no tick)."""
    diag = logs["diagnostics"]
    if len(diag) == 0 or len(logs["t"]) == 0:
        return {}
    pd = pd.with_gait(gait.domain("ps"), gait.domain("pns"))
    measured = measured_rows(diag)
    domain = np.round(diagnostic(diag, "domain")).astype(int)
    tau = np.clip(diagnostic(diag, "tau"), 0.0, 1.0)
    theta = np.interp(logs["t_ticks"] - period_s, logs["t"], logs["x"][:, ankle_q_index])
    vs_sp, vs_gait = {}, {}
    for key, dom, name in (("stance", PS, "ps"), ("swing", PNS, "pns")):
        rows = np.flatnonzero(measured & (domain == dom) & np.isfinite(tau))
        dg = gait.domain(name)
        sp = np.array([pd.schedule(dom).set_point(float(tau[i])) for i in rows])
        if ANKLE in dg.outputs:
            j = dg.outputs.index(ANKLE)
            ref = np.array([dg.curves.evaluate(float(tau[i]))[0][j] for i in rows])
            vs_gait[key] = _rms_deg(theta[rows] - ref)
        else:
            vs_gait[key] = None
        vs_sp[key] = _rms_deg(theta[rows] - sp)
    return {"prosthesis_ankle_rms_vs_set_point_deg": vs_sp,
            "prosthesis_ankle_rms_vs_gait_deg": vs_gait}
