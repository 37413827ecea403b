"""The paper's claims as numbers, computed from a run's logs (issue: summary keys).

All controller metrics are over the controller's ticks; "stance" is the ps
domain. ``diagnostics`` rows are read by field name through the controller's
public accessor ``diagnostic(rows, name)`` (the columns: ``diagnostics_fields()``).
"""

from __future__ import annotations

import math

import numpy as np

from drake_prosthesis.control.id_clf_qp import FALLBACK_SOLVED
from drake_prosthesis.control.prosthesis_controller import UNMEASURED_FLAGS, diagnostic
from drake_prosthesis.plant.hybrid_plant import PNS, PS

CLF_TOLERANCE = 1e-6
#: Fault responses listed with their times in the summary (Diagnostics flags).
FAULT_EVENTS = ("sensor_invalid", "torque_zeroed", "missed_tick", "qp_failed")
#: At most this many timed fault events in a summary (the logs hold them all).
MAX_FAULT_EVENTS = 500


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else math.nan


def closed_loop_clf_fraction(diag: np.ndarray, period_s: float) -> float | None:
    """Fraction of consecutive QP stance ticks whose *measured* V decrease meets
    the RES-CLF rate: V_{k+1} ≤ V_k e^(−(γ/ε) Δt) (+ tolerance).

    The QP's V̇ is its own prediction from the model; this checks what the
    closed loop actually did, tick to tick (beyond the paper's Fig. 6).
    """
    V, bound = diagnostic(diag, "V"), diagnostic(diag, "bound")
    ok = (diagnostic(diag, "qp_solved") > 0) & (np.round(diagnostic(diag, "domain")) == PS)
    pairs = ok[:-1] & ok[1:]
    if not pairs.any():
        return None
    V0, V1 = V[:-1][pairs], V[1:][pairs]
    with np.errstate(divide="ignore", invalid="ignore"):
        rate = np.where(V0 > 0, -bound[:-1][pairs] / V0, 0.0)
    return float(np.mean(V1 <= V0 * np.exp(-rate * period_s) + CLF_TOLERANCE))


def stance_slices(diag: np.ndarray, min_ticks: int = 5) -> list[slice]:
    """The rows of each stance phase (contiguous ps ticks), in order; shorter ones
    (fewer than ``min_ticks``) are left out."""
    ps = (np.round(diagnostic(diag, "domain")) == PS).astype(int)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], ps, [0]])))
    return [slice(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)
            if b - a >= min_ticks]


def stance_recovery(diag: np.ndarray, threshold_rad: float = math.radians(1.0)) -> dict:
    """Per stance phase that starts off the trajectory (error ≥ ``threshold_rad``
    after the first tick): the fraction of the stance elapsed before the knee
    error first falls below the threshold (the paper's "recovers from this
    disturbance"); 1 when it never gets there. Empty when no stance starts off.
    """
    domain = np.round(diagnostic(diag, "domain"))
    y = np.abs(diagnostic(diag, "y"))
    ps = (domain == PS).astype(int)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], ps, [0]])))
    fractions = []
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        if b - a < 5 or y[a + 1] < threshold_rad:
            continue
        inside = np.flatnonzero(y[a + 1:b] < threshold_rad)  # skip the fallback tick
        fractions.append(float(inside[0] + 1) / (b - a) if len(inside) else 1.0)
    starts = [y[a + 1] for a in edges[::2] if a + 1 < len(y)]
    result = {"stance_start_error_deg_median":
              float(np.degrees(np.median(starts))) if starts else None,
              "stances_starting_off_trajectory": len(fractions)}
    if fractions:
        result["stance_recovery_fraction_median"] = float(np.median(fractions))
        result["stance_recovery_fraction_max"] = float(np.max(fractions))
    return result


def fault_metrics(diag: np.ndarray, t_ticks: np.ndarray, u_s: np.ndarray, period_s: float
                  ) -> dict:
    """Counts of the controller's fault responses, and each with its tick's time.

    A tick log row at t holds the outputs of the update made at t − T (the
    logger publishes before that instant's update), so an event's time is
    its row's time minus one period.
    """
    counts = {f"{name}_ticks": int(np.nansum(diagnostic(diag, name)))
              for name in ("sensor_invalid", "torque_held", "torque_zeroed", "missed_tick")}
    events = sorted((float(t_ticks[i]) - period_s, name) for name in FAULT_EVENTS
                    for i in np.flatnonzero(diagnostic(diag, name) > 0))
    return {**counts,
            "torque_nonfinite_ticks": int(np.sum(~np.isfinite(u_s).all(axis=1))),
            "torque_max_abs_nm": float(np.max(np.abs(u_s))) if len(u_s) else 0.0,
            "fault_events": [{"t": round(t, 6), "event": name}
                             for t, name in events[:MAX_FAULT_EVENTS]],
            "fault_events_total": len(events)}


#: The friction ratio |F_x| / F_z is reported over samples that carry at least
#: this fraction of body weight (near lift-off the ratio of two small forces
#: says nothing about slipping).
FRICTION_LOAD_FRACTION = 0.1


def ground_contact_metrics(lambda_g: np.ndarray, log_period_s: float, weight_n: float
                           ) -> dict:
    """How far a run relied on a bilateral ground (beyond the paper).

    The hybrid plant holds the stance foot with a holonomic constraint (eq. 1-2):
    its multiplier ``lambda_g`` (world x, z on the stance foot) may pull
    (F_z < 0) or exceed any friction cone, where a real floor would let the
    foot lift or slip. Counted over the logged samples: the least normal force,
    the pulls (maximal runs of samples with F_z < 0) and their total time
    (samples × log period), and the largest |F_x| / F_z and its 95th percentile
    over the samples that carry at least ``FRICTION_LOAD_FRACTION`` of
    ``weight_n``. The first sample
    is left out: the loggers publish at t = 0 before the controllers' first
    ticks update their torques, so its force acts for no time.
    """
    if len(lambda_g) < 2:
        return {}
    fx, fz = lambda_g[1:, 0], lambda_g[1:, 1]
    pulling = fz < 0
    starts = np.flatnonzero(pulling & ~np.r_[False, pulling[:-1]])
    loaded = fz >= FRICTION_LOAD_FRACTION * weight_n
    ratio = np.abs(fx[loaded]) / fz[loaded]
    return {
        "ground_normal_force_min_N": float(fz.min()),
        "ground_pull_events": int(len(starts)),
        "ground_pull_time_s": float(pulling.sum() * log_period_s),
        "ground_friction_ratio_max": float(ratio.max()) if len(ratio) else None,
        "ground_friction_ratio_p95": float(np.percentile(ratio, 95)) if len(ratio) else None,
    }


def measured_rows(diag: np.ndarray) -> np.ndarray:
    """Ticks on which the controller used a measurement (no NaN reading, not missed)."""
    flags = np.stack([diagnostic(diag, name) for name in UNMEASURED_FLAGS])
    return ~(flags > 0).any(axis=0)


def controller_metrics(logs: dict[str, np.ndarray], steps: int, u_max: np.ndarray,
                       period_s: float, human_outputs: list[str], estimator_n: int = 1
                       ) -> dict:
    """rms tracking, effort, CLF condition, QP statistics, force-estimate accuracy,
    fault responses. Tracking is over the ticks with a measurement."""
    diag = logs["diagnostics"]
    if len(diag) == 0:
        return {}
    measured = measured_rows(diag)
    domain = np.round(diagnostic(diag, "domain"))
    stance, swing = (domain == PS) & measured, (domain == PNS) & measured
    y = diagnostic(diag, "y")
    solved = diagnostic(diag, "qp_solved") > 0
    clf_ticks = stance & solved
    vdot, bound = diagnostic(diag, "Vdot"), diagnostic(diag, "bound")
    u_s = logs["u_s"]
    u_raw = diagnostic(diag, "u_raw")
    human = logs.get("human_y", np.zeros((0, len(human_outputs))))
    rms_tracking = {"prosthesis_knee_stance": math.degrees(_rms(y[stance])),
                    "prosthesis_knee_swing": math.degrees(_rms(y[swing]))}
    for i, name in enumerate(human_outputs):
        rms_tracking[name] = math.degrees(_rms(human[:, i])) if len(human) else math.nan
    solve_us = diagnostic(diag, "qp_solve_us")[solved]
    metrics = {
        "rms_stance_knee_deg": math.degrees(_rms(y[stance])),
        "rms_swing_knee_deg": math.degrees(_rms(y[swing])),
        "rms_tracking_deg": rms_tracking,
        "torque_effort": float(np.sum(np.square(u_s)) * period_s / max(steps, 1)),
        "clf_condition_met_fraction": (
            float(np.mean(vdot[clf_ticks] <= bound[clf_ticks] + CLF_TOLERANCE))
            if clf_ticks.any() else None),
        "relaxation_max": float(diagnostic(diag, "delta")[solved].max()) if solved.any() else 0.0,
        "qp_solves": int(solved.sum() + diagnostic(diag, "qp_failed").sum()),
        "qp_failures": int(diagnostic(diag, "qp_failed").sum()),
        "qp_fallback_solver_ticks": int(np.sum(diagnostic(diag, "qp_status") == FALLBACK_SOLVED)),
        "qp_solve_us_median": float(np.median(solve_us)) if len(solve_us) else None,
        "fallback_ticks": int(diagnostic(diag, "fallback").sum()),
        "torque_limit_violations": int(np.sum(np.abs(u_raw) > u_max[0] * (1 + 1e-6))
                                       + np.sum(np.abs(u_s) > u_max * (1 + 1e-9))),
        "stance_ticks": int(stance.sum()),
        "swing_clf_condition_met_fraction": (
            float(np.mean(vdot[swing & solved] <= bound[swing & solved] + CLF_TOLERANCE))
            if (swing & solved).any() else None),
        "clf_closed_loop_met_fraction": closed_loop_clf_fraction(diag, period_s),
        **stance_recovery(diag[measured]),
        **fault_metrics(diag, logs["t_ticks"], u_s, period_s),
    }
    # The physical socket force (Fig. 4b): for -fest-ri not the residual its QP used.
    estimated = logs["Jh_T_lambda"] + logs.get("F_socket", logs["F_used"])
    true = logs.get("force_truth.joint_space_force")   # no tap: a PD stance (sim.diagram)
    used = stance & (diagnostic(diag, "estimate_available") > 0)
    if used.any() and true is not None:
        err = estimated[used] - true[used]
        metrics["force_estimate_nrmse"] = _rms(err.ravel()) / _rms(true[used].ravel())
        metrics["force_estimate_nrmse_same_tick"] = same_tick_nrmse(estimated, true, used,
                                                                    stance)
        if "force_truth.tick_mid_force" in logs:
            metrics["force_estimate_nrmse_tick_mean"] = tick_mean_nrmse(
                estimated, logs["force_truth.tick_mid_force"], used, estimator_n)
    return metrics


def tick_mean_nrmse(estimated: np.ndarray, mid: np.ndarray, used: np.ndarray, n: int
                    ) -> float | None:
    """NRMSE of the estimate against the true force averaged over the ticks it measured.

    The loggers sample at the end of a simulator step, before that instant's
    updates: row j of a tick signal is what the tick t_{j−1} computed (its
    estimate: the residuals of eq. 11 over the N ticks ending at t_{j−1},
    averaged by eq. 12), and row j of ``mid`` (``ForceTruth.tick_mid_force``)
    the true force at t_{j−1} + T/2. So rows j−N..j−1 of ``mid`` are the
    middles of the N ticks row j's estimate averages, and their mean is the
    true force over those ticks, to second order in T. Rows whose window
    does not lie wholly in estimated ticks (the start of a stance, where eq.
    12 averages fewer) are left out.
    """
    windows = np.convolve(used.astype(float), np.ones(n), mode="full")[:len(used)]
    rows = used & (windows >= n - 0.5)
    rows[0] = False
    if not rows.any():
        return None
    kernel = np.ones(n) / n
    mean_mid = np.stack([np.convolve(mid[:, i], kernel, mode="full")[:len(mid)]
                         for i in range(mid.shape[1])], axis=1)
    # row j's window of mid ends at row j − 1
    ref = np.vstack([np.zeros((1, mid.shape[1])), mean_mid[:-1]])
    err = estimated[rows] - ref[rows]
    return _rms(err.ravel()) / _rms(ref[rows].ravel())


def same_tick_nrmse(estimated: np.ndarray, true: np.ndarray, used: np.ndarray,
                    stance: np.ndarray) -> float | None:
    """NRMSE of the estimate against the force of the tick it was measured over.

    ``force_estimate_nrmse`` compares the force the QP used at tick k (eq. 9:
    𝓕_{k−1}, measured over the previous tick, under the previous torque) with
    the force at k: between ticks that differ by the torque's own step, which
    at 1 kHz dominates. Here the estimate completed at tick k+1 (row k+1)
    meets the true force at the end of that tick (row k): the estimator's
    accuracy, without the one-tick lag that eq. 9 then adds.
    """
    pairs = used[1:] & stance[:-1]
    if not pairs.any():
        return None
    est, ref = estimated[1:][pairs], true[:-1][pairs]
    return _rms((est - ref).ravel()) / _rms(ref.ravel())


#: What the prosthesis's x̄ is, by its sensors and IMU (``swing_summary``).
BASE_STATE_SEEN = {
    "ideal": "full state (ideal sensors: the true subsystem state)",
    "hardware": "encoders; base pitch and rate from the IMU pitch channel; swing base "
                "velocity zero (unobserved)",
    "hardware+imu": "encoders; base pitch, rate and swing base velocity from the socket "
                    "IMU's filter (imu_filter)",
}


def swing_summary(prosthesis) -> dict:
    """Which swing law ran, with which interaction term, and what state it saw
    (``prosthesis``: the scenario's ``ProsthesisConfig``). τ in swing is read off the
    human's stance leg in every case (no prosthesis sensor sees it)."""
    sensors = prosthesis.sensors
    if sensors == "hardware" and prosthesis.hardware.imu.enabled:
        sensors = "hardware+imu"
    uses_force = prosthesis.swing in ("feedback-linearization", "clf-qp")
    return {"law": prosthesis.swing,
            "force": prosthesis.swing_force if uses_force else "none (model-free)",
            "saw": BASE_STATE_SEEN[sensors],
            "swing_phase": "from the full state (the human's stance leg)"}
