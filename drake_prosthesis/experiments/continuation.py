"""Continuation of a stride-map fixed point in one parameter (beyond the paper).

``follow`` walks a one-parameter family of closed loops (a dotted config field,
e.g. ``human.kd``, at the listed values), each fixed point the next Newton's
start and each Jacobian its first Newton matrix (``stability.certify`` with
``initial_jacobian``), and records |λ_max| of ∂P/∂ξ at every fixed point. Newton
converges to unstable fixed points as well as to stable ones (it solves
P(ξ) − ξ = 0, it does not iterate P), so the family can be followed through
|λ_max| = 1 as long as the fixed point exists. At the first value beyond the
crossing the prediction check (``stability.validate``) runs: the deviation along
the dominant mode should grow at |λ_max| per stride, and the run ``simulate``
makes should drift away (and fall) when the eigenvalue says.
"""

from __future__ import annotations

import copy
import dataclasses as dc
import math
import time

import numpy as np

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.experiments.return_map import ReturnMap, WalkerFell
from drake_prosthesis.experiments.stability import StabilityOptions, certify, validate
from drake_prosthesis.sim.scenarios import ScenarioConfig


def set_parameter(config: ScenarioConfig, path: str, value: float) -> None:
    """Sets the dotted field ``path`` (e.g. ``human.kd``) of ``config`` to ``value``."""
    *parents, leaf = path.split(".")
    node = config
    for name in parents:
        if not dc.is_dataclass(node) or not hasattr(node, name):
            raise UserError(f"--parameter {path}: no field '{name}' here")
        node = getattr(node, name)
    if not dc.is_dataclass(node) or not hasattr(node, leaf):
        raise UserError(f"--parameter {path}: no field '{leaf}' here")
    if not isinstance(getattr(node, leaf), (int, float)) or isinstance(getattr(node, leaf), bool):
        raise UserError(f"--parameter {path}: not a number field")
    setattr(node, leaf, float(value))


def follow(config: ScenarioConfig, parameter: str, values: list[float],
           options: StabilityOptions, log=print, start_from: np.ndarray | None = None,
           initial_jacobian: np.ndarray | None = None, beyond: int = 1) -> dict:
    """The fixed point and |λ_max| at each value of ``parameter`` (module doc).

    The first value starts from ``start_from`` (or the run from the gait's orbit,
    ``options.steps_to_converge`` steps); each later one from the last fixed point
    and its Jacobian. After the first value with |λ_max| > 1 the family goes on for
    ``beyond`` − 1 more values; the check runs at the first one (``options.validate_strides``).
    A value whose Newton or Jacobian falls ends the family there.
    """
    if not values:
        raise UserError("--values: at least one value")
    points: list[dict] = []
    xi, J = start_from, initial_jacobian
    crossed = 0
    check = None
    for k, value in enumerate(values):
        cfg = copy.deepcopy(config)
        set_parameter(cfg, parameter, value)
        opts = dc.replace(options, validate_strides=0,
                          steps_to_converge=0 if xi is not None else options.steps_to_converge)
        cpu0 = time.process_time()
        log(f"{parameter} = {value:g}: Newton from "
            f"{'the last fixed point' if k else 'the start'}")
        P = ReturnMap(cfg, options.prior)
        try:
            cert = certify(cfg, opts, log=log, start_from=xi, initial_jacobian=J, return_map=P)
        except WalkerFell as e:
            log(f"  {parameter} = {value:g}: {e}")
            points.append({"value": value, "fell": str(e),
                           "cpu_s": time.process_time() - cpu0})
            break
        lam = cert.eigenvalues
        point = {"value": value, "xi_star": cert.xi_star.tolist(),
                 "residual0_scaled": cert.residual0, "residual_scaled": cert.residual,
                 "newton_iterations": cert.newton_iterations,
                 "step_noise": (cert.newton.get("jacobian_step_noise") or [math.nan])[-1],
                 "moved_scaled": cert.newton.get("moved_scaled"),
                 "eigenvalues_re": lam.real.tolist(), "eigenvalues_im": lam.imag.tolist(),
                 "lambda_max": cert.lambda_max, "stride_s": cert.stride_s,
                 "step_s": list(cert.step_s), "jacobian": cert.jacobian.tolist(),
                 "map_evaluations": P.evaluations, "cpu_s": time.process_time() - cpu0}
        points.append(point)
        log(f"  {parameter} = {value:g}: |lambda| {np.round(np.abs(lam[:3]), 4).tolist()}, "
            f"residual {cert.residual:.3g}, stride {cert.stride_s:.4f} s, "
            f"{point['cpu_s']:.0f} s CPU")
        xi, J = cert.xi_star, cert.jacobian
        if cert.lambda_max > 1:
            crossed += 1
            if crossed == 1 and options.validate_strides:
                cpu1 = time.process_time()
                check = validate(P, cert, options)
                check["value"] = value
                check["cpu_s"] = time.process_time() - cpu1
                log(f"  check at {parameter} = {value:g}: measured "
                    f"{check.get('measured_ratio', math.nan):.3f} per stride against "
                    f"{cert.lambda_max:.3f}; fell: {check.get('fell')}")
            if crossed >= beyond:
                break
    return {"parameter": parameter, "values": values, "points": points,
            "crossing": crossing(points), "check": check}


def crossing(points: list[dict]) -> dict | None:
    """Where |λ_max| crosses 1 between two followed values (linear in the value)."""
    ok = [p for p in points if "lambda_max" in p]
    for a, b in zip(ok, ok[1:], strict=False):
        la, lb = a["lambda_max"], b["lambda_max"]
        if (la - 1) * (lb - 1) <= 0 and la != lb:
            s = (1 - la) / (lb - la)
            return {"between": [a["value"], b["value"]],
                    "lambda_max": [a["lambda_max"], b["lambda_max"]],
                    "value_interpolated": a["value"] + s * (b["value"] - a["value"])}
    return None


def format_table(result: dict) -> str:
    """The family's table (Markdown)."""
    lines = [f"| {result['parameter']} | \\|λ\\| largest three | residual (step noise) | "
             "Newton | stride s | CPU s |", "|---|---|---|---|---|---|"]
    for p in result["points"]:
        if "fell" in p:
            lines.append(f"| {p['value']:g} | fell: {p['fell']} | | | | {p['cpu_s']:.0f} |")
            continue
        lam = np.array(p["eigenvalues_re"]) + 1j * np.array(p["eigenvalues_im"])
        top = ", ".join(f"{abs(x):.3f}" for x in lam[:3])
        lines.append(f"| {p['value']:g} | {top} | {p['residual_scaled']:.2g} "
                     f"({p['step_noise']:.2g}) | {p['newton_iterations']} | "
                     f"{p['stride_s']:.4f} | {p['cpu_s']:.0f} |")
    c = result.get("crossing")
    if c:
        lines.append(f"\n|λ_max| = 1 between {result['parameter']} = {c['between'][0]:g} and "
                     f"{c['between'][1]:g} (linear: {c['value_interpolated']:.3g}).")
    return "\n".join(lines) + "\n"
