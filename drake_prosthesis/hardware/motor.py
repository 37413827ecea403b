"""The motor drive between the controller's command and the joint (paper §V, AMPRO3).

Each AMPRO3 joint has a MOOG BN23 motor of about 1 Nm peak torque behind a
reduction of 120 (knee) or 175 (ankle); the BeagleBone Black sends a torque
command to the ELMO motion controllers at 200 Hz. The drive here:

* saturates each joint torque at motor peak × reduction
  (``ProsthesisParams.knee_torque_limit``, ``ankle_torque_limit``): the
  prosthesis's one torque-limit definition (``torque_limits``, also the
  bound of the ID-CLF-QP, eq. 9) and its one clip (``saturate``, also the
  prosthesis controller's);
* optionally delays the command by one controller tick
  (``HardwareConfig.latency_ticks = 1``): a command computed at t_k acts
  on [t_{k+1}, t_{k+2}), held in between (the ZOH);
* counts, per actuator, the ticks on which the applied torque is at its
  limit (a command at or beyond the peak: the prosthesis controller clips to
  the same limits, so its saturated commands arrive exactly at the limit).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_prosthesis.hardware.hardware_config import HardwareConfig
from drake_prosthesis.models.params import ProsthesisParams
from drake_prosthesis.plant.planar_model import PlanarModel

#: A command within this fraction of the limit counts as saturated.
_AT_LIMIT = 1e-9


def torque_limits(params: ProsthesisParams, actuators: list[str]) -> np.ndarray:
    """u_max per prosthesis actuator: motor peak torque × reduction (§V; the
    ``−u_max ≤ u_s ≤ u_max`` of eq. 9)."""
    limits = {"prosthesis_knee": params.knee_torque_limit,
              "prosthesis_ankle": params.ankle_torque_limit}
    return np.array([limits[a] for a in actuators])


def saturate(u: np.ndarray, u_max: np.ndarray) -> np.ndarray:
    """u clipped to [−u_max, u_max], per actuator."""
    return np.clip(u, -u_max, u_max)


class MotorDrive(LeafSystem):
    """Input ``u_command`` (the controller's u_s); outputs ``u_s`` and ``saturated``.

    ``u_s`` is the torque at the joints: the saturated command, now
    (``latency_ticks = 0``, a feedthrough) or one tick later
    (``latency_ticks = 1``, a discrete delay every ``period_s`` sampling the
    command at each tick). ``saturated`` counts, per actuator, the ticks on
    which the applied torque was at the limit, the current tick included.
    """

    def __init__(self, sub: PlanarModel, params: ProsthesisParams, config: HardwareConfig,
                 period_s: float):
        super().__init__()
        config.validate("prosthesis.hardware.")
        self.actuators = sub.actuator_names()
        self.u_max = torque_limits(params, self.actuators)
        self.latency = config.latency_ticks
        n = len(self.actuators)
        self.n = n
        self.command_port = self.DeclareVectorInputPort("u_command", n)
        # Discrete state: [applied torque (latency 1) | saturated-tick counts | started].
        self._state = self.DeclareDiscreteState(np.zeros(2 * n + 1))
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self._update)
        if self.latency == 0:
            self.DeclareVectorOutputPort("u_s", n, self._u_now)
            self.DeclareVectorOutputPort("saturated", n, self._count_now)
        else:
            self.DeclareVectorOutputPort("u_s", n, self._u_held, {self.xd_ticket()})
            self.DeclareVectorOutputPort("saturated", n, self._count_held, {self.xd_ticket()})

    def at_limit(self, u: np.ndarray) -> np.ndarray:
        """1 where |u| reaches the motor's peak, else 0."""
        return (np.abs(u) >= self.u_max * (1.0 - _AT_LIMIT)).astype(float)

    def _xd(self, context) -> np.ndarray:
        return context.get_discrete_state(int(self._state)).get_value()

    def _update(self, context, discrete_state) -> None:
        # The input at t_k, read before the controller's update at t_k takes
        # effect: the command that acted on [t_{k−1}, t_k) (latency 0), or the
        # one that acts on [t_k, t_{k+1}) (latency 1).
        u = self.command_port.Eval(context)
        xd = self._xd(context)
        n = self.n
        counts = xd[n:2 * n].copy()
        if self.latency == 1 or xd[-1] > 0:
            counts += self.at_limit(u)
        discrete_state.get_mutable_vector(int(self._state)).SetFromVector(
            np.concatenate([saturate(u, self.u_max), counts, [1.0]]))

    def _u_now(self, context, output: BasicVector) -> None:
        output.SetFromVector(saturate(self.command_port.Eval(context), self.u_max))

    def _count_now(self, context, output: BasicVector) -> None:
        counts = self._xd(context)[self.n:2 * self.n]
        output.SetFromVector(counts + self.at_limit(self.command_port.Eval(context)))

    def _u_held(self, context, output: BasicVector) -> None:
        output.SetFromVector(self._xd(context)[:self.n])

    def _count_held(self, context, output: BasicVector) -> None:
        output.SetFromVector(self._xd(context)[self.n:2 * self.n])
