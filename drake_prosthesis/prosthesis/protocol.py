"""What a prosthesis controller is: the ports, the rate and the force it needs.

A controller of your own goes into the ``Prosthesis`` (and so into
``build_diagram`` and ``simulate``) through a factory,
``factory(subsystem, gait, u_max, config)`` — the arguments of
``ProsthesisController``, so a class with that constructor is a factory:

* ``subsystem``: a ``ProsthesisSubsystem`` with the controller's own
  ``PlanarModel`` of the prosthesis (eq. 4-5: q̄ = (base x, z, pitch, knee…));
* ``gait``: the ``Gait`` (``gait.domain("ps").prosthesis_part()`` is the
  stance reference);
* ``u_max``: the torque limit per actuator (``hardware.motor.torque_limits``);
* ``config``: the scenario's ``ProsthesisConfig``.

The system it returns is a Drake ``LeafSystem`` that

* updates every ``config.period_s`` (a periodic discrete update at the
  prosthesis's one rate) and holds its outputs between ticks;
* has the inputs ``x_bar`` (q̄, q̄̇: nq + nv, from the sensors), ``domain``
  (1: 0 = prosthesis stance ps, 1 = swing pns, the foot switch),
  ``swing_phase`` (2: τ, τ̇ in swing), ``F_hat`` (nv: the estimator's
  𝓕^avg, eq. 12) and, only when ``force_source == "oracle"``, ``F_f`` (3:
  the exact interaction force of eq. 3, a simulation-only signal) and, if it
  declares one, ``F_f_affine`` (F_f as the affine function of u_s it is,
  ``control.interaction_force_oracle.AffineForce``);
* has the outputs ``u_s`` (nu: the torque command), ``Jh_T_lambda`` (nv:
  J̄_hᵀλ̄_h of its QP, which the estimator's eq. 11 subtracts; zero without
  one), ``F_used`` (nv: the interaction term its law assumed, zero if none)
  and ``diagnostics`` (a ``Diagnostics`` row per tick, for the metrics);
* declares ``force_source``, one of ``FORCE_SOURCES``: "none", "estimator"
  or "oracle" (the Prosthesis exposes an ``F_f`` input, and ``build_diagram``
  adds the oracle, only for "oracle");
* has ``u_max`` (the limits it was given).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.control.prosthesis_controller import FORCE_SOURCES
from drake_prosthesis.gait.gait_file import Gait
from drake_prosthesis.plant.subsystem import ProsthesisSubsystem
from drake_prosthesis.prosthesis.config import ProsthesisConfig

#: Ports every prosthesis controller has (and ``F_f`` when its source is "oracle").
CONTROLLER_INPUTS = ("x_bar", "domain", "swing_phase", "F_hat")
CONTROLLER_OUTPUTS = ("u_s", "Jh_T_lambda", "F_used", "diagnostics")


@runtime_checkable
class ProsthesisControllerProtocol(Protocol):
    """A prosthesis controller (see the module docstring for its ports and rate)."""

    force_source: str
    u_max: np.ndarray


ControllerFactory = Callable[[ProsthesisSubsystem, Gait, np.ndarray, ProsthesisConfig],
                             LeafSystem]


def check_controller(controller: LeafSystem) -> None:
    """A UserError naming what a controller of one's own lacks of the protocol."""
    name = type(controller).__name__
    source = getattr(controller, "force_source", None)
    if source not in FORCE_SOURCES:
        raise UserError(f"prosthesis controller {name}: force_source must be one of "
                        f"{', '.join(FORCE_SOURCES)}, got {source!r}")
    inputs = CONTROLLER_INPUTS + (("F_f",) if source == "oracle" else ())
    for kind, names, has in (("input", inputs, controller.HasInputPort),
                             ("output", CONTROLLER_OUTPUTS, controller.HasOutputPort)):
        missing = [n for n in names if not has(n)]
        if missing:
            raise UserError(f"prosthesis controller {name} has no {kind} port "
                            f"{', '.join(missing)}")
    if getattr(controller, "u_max", None) is None:
        raise UserError(f"prosthesis controller {name} has no u_max")
