"""Fault injection: what goes wrong on a prosthesis, scheduled in time.

A scenario's ``faults.events`` lists faults, each active on the controller
ticks t with start_s ≤ t < start_s + duration_s (a duration of 0 is one
tick). The kinds and who sees them:

* ``encoder-nan`` — the joint's encoder reading is not a number (a corrupted
  value); it reaches x̄ through the velocity and the base kinematics.
* ``encoder-stuck`` — the reading freezes at its last value before the fault
  (a silent fault: the joint looks still).
* ``encoder-dropped`` — the reading does not arrive; the sensor layer knows
  the read failed, holds the last reading and differences the next one over
  the whole gap.
* ``imu-nan`` — the IMU's socket pitch and rate are not numbers.
* ``missed-tick`` — the controller does not run (an overrun): its torque
  is held for another tick.
* ``software-exception`` — the controller's code raises (a crash of the
  simulation, for testing what a failed run leaves behind, not a fault the
  controller can handle).

The sensor kinds need the hardware sensors (``prosthesis.sensors: hardware``). What the
prosthesis controller does about each is in ``prosthesis_controller``: a
non-finite x̄ holds the last torque for ``fault_hold_s``, then commands zero.
"""


import dataclasses as dc
import math

from drake_prosthesis.common.errors import UserError

SENSOR_FAULTS = ("encoder-nan", "encoder-stuck", "encoder-dropped", "imu-nan")
CONTROLLER_FAULTS = ("missed-tick", "software-exception")
FAULT_KINDS = SENSOR_FAULTS + CONTROLLER_FAULTS
ENCODER_JOINTS = ("prosthesis_knee", "prosthesis_ankle")


class InjectedSoftwareFault(RuntimeError):
    """Raised by a ``software-exception`` fault."""


@dc.dataclass
class Fault:
    kind: str = "missed-tick"
    start_s: float = 0.0
    #: How long the fault lasts (s); 0 = the one tick at start_s.
    duration_s: float = 0.0
    #: The encoder of the encoder faults.
    joint: str = "prosthesis_knee"

    def validate(self, path: str) -> None:
        if self.kind not in FAULT_KINDS:
            raise UserError(f"unknown {path}kind '{self.kind}' (valid: {', '.join(FAULT_KINDS)})")
        for name in ("start_s", "duration_s"):
            value = getattr(self, name)
            if not (value >= 0 and math.isfinite(value)):
                raise UserError(f"{path}{name} must be a finite number >= 0, got {value}")
        if self.kind.startswith("encoder-") and self.joint not in ENCODER_JOINTS:
            raise UserError(f"unknown {path}joint '{self.joint}' "
                            f"(valid: {', '.join(ENCODER_JOINTS)})")

    def active(self, t: float, period_s: float) -> bool:
        """Whether the tick at ``t`` lies in this fault's window."""
        end = self.start_s + max(self.duration_s, period_s)
        return self.start_s - 1e-9 <= t < end - 1e-9


@dc.dataclass
class FaultConfig:
    events: list[Fault] = dc.field(default_factory=list)

    def active(self, kind: str, t: float, period_s: float) -> bool:
        """Whether a fault of ``kind`` is active at the tick at t."""
        return any(f.kind == kind and f.active(t, period_s) for f in self.events)

    def encoder_fault(self, t: float, period_s: float, joint: str) -> str | None:
        """The encoder fault active on ``joint`` at t (the first listed), or None."""
        for f in self.events:
            if f.kind.startswith("encoder-") and f.joint == joint and f.active(t, period_s):
                return f.kind
        return None

    def of_kinds(self, kinds: tuple[str, ...]) -> list[Fault]:
        return [f for f in self.events if f.kind in kinds]
