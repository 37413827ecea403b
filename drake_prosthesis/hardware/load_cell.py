"""A socket load cell: the planar components of the interaction wrench F_f (beyond the paper).

The class modelled: a 6-axis strain-gauge force/torque cell of the kind
mounted in a prosthesis pylon under the socket (Gehlhar & Ames, RA-L 2022,
sense the socket force this way): ranges of ±2–4 kN in the axial force,
±1–2 kN shear, ±50–150 Nm moments; noise 0.5–2 N RMS (0.02–0.1 Nm) at
its output bandwidth; internal sampling 1–2 kHz behind an analog/digital
anti-alias low-pass of a few hundred Hz; a zero that drifts (temperature,
creep). It is mounted at the socket, its frame the socket frame, so it
reads the planar (F_x, F_z, M_y) of F_f of eq. 3 (the plant's interface
multiplier, the wrench the human applies to the prosthesis).

Each sample (every 1/``rate_hz``), per component:

    s_k = s_{k−1} + a (F_k − s_{k−1}),     a = 1 − exp(−2π f_bw / f_s)   (the low-pass)
    b_k = b_{k−1} + σ_b √(1/f_s) n'_k                                    (bias random walk)
    m_k = clip(s_k + b_k + σ n_k, −range, range)                          (noise, saturation)

n, n' standard normal, drawn from (seed, k) only. The output is m of the
last sample, held (a zero-order hold): the controller's tick reads the
newest sample the cell has sent, one cell period old at most (a sample at
the tick's own instant is not yet out).
"""


import dataclasses as dc
import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_prosthesis.common.config_io import require_positive
from drake_prosthesis.common.errors import UserError


@dc.dataclass
class LoadCellConfig:
    """The socket load cell (``id-clf-qp-lc``); defaults: the
    middle of the class in the module docstring."""

    #: The cell's own sampling rate (Hz); its output is held between samples.
    rate_hz: float = 2000.0
    #: First-order low-pass bandwidth of the cell's output (Hz).
    bandwidth_hz: float = 200.0
    #: White noise, standard deviation per sample: forces (N), moment (Nm).
    noise_force_n: float = 1.0
    noise_moment_nm: float = 0.05
    #: Bias random walk: standard deviation after one second (N/√s, Nm/√s).
    bias_walk_force_n: float = 0.2
    bias_walk_moment_nm: float = 0.01
    #: Saturation: |F_x|, |F_z| ≤ range_force_n, |M_y| ≤ range_moment_nm. Rated above
    #: the walk's socket wrench (paper-hardware, -fest-ri, 4 steps: |F_z| up to 2753 N,
    #: |M_y| up to 221 Nm in stance): a ±2.5 kN / ±150 Nm cell clips every stance.
    range_force_n: float = 4000.0
    range_moment_nm: float = 300.0
    #: Seed of the draws; sample k's depend only on (seed, k).
    seed: int = 0

    def validate(self, path: str) -> None:
        for name in ("rate_hz", "bandwidth_hz", "range_force_n", "range_moment_nm"):
            require_positive(path, name, getattr(self, name))
        for name in ("noise_force_n", "noise_moment_nm", "bias_walk_force_n",
                     "bias_walk_moment_nm"):
            value = getattr(self, name)
            if not (value >= 0 and math.isfinite(value)):
                raise UserError(f"{path}{name} must be a finite number >= 0, got {value}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise UserError(f"{path}seed must be an integer >= 0, got {self.seed}")

    @property
    def noise_std(self) -> np.ndarray:
        return np.array([self.noise_force_n, self.noise_force_n, self.noise_moment_nm])

    @property
    def bias_walk_std(self) -> np.ndarray:
        return np.array([self.bias_walk_force_n, self.bias_walk_force_n,
                         self.bias_walk_moment_nm])

    @property
    def range(self) -> np.ndarray:
        return np.array([self.range_force_n, self.range_force_n, self.range_moment_nm])


class LoadCell(LeafSystem):
    """Input ``F_f`` (the true wrench at the socket); outputs ``F_measured`` (held)
    and ``samples`` (how many the cell has sent: 0, nothing yet).

    Discrete state: the low-pass ``s``, the bias ``b``, the last measurement
    ``m`` and the sample index.
    """

    def __init__(self, config: LoadCellConfig):
        super().__init__()
        self.config = config
        self.period = 1.0 / config.rate_hz
        self._alpha = 1.0 - math.exp(-2 * math.pi * config.bandwidth_hz * self.period)
        self.F_port = self.DeclareVectorInputPort("F_f", 3)
        # s, b, m (3 each) and k; s starts from the first sample (no start-up transient).
        self._state = self.DeclareDiscreteState(np.concatenate([np.zeros(9), [-1.0]]))
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self.DeclareVectorOutputPort("F_measured", 3, self._output,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("samples", 1, lambda c, o: o.SetFromVector(
            [c.get_discrete_state(self._state).get_value()[9] + 1]),
            prerequisites_of_calc={self.xd_ticket()})

    def step_deficit(self, period_s: float) -> float:
        """β: the fraction of a step in F_f at a controller tick (every ``period_s``, on
        the cell's sample grid) that the reading the next tick reads still lacks. The
        sample at the tick's own instant sees the old force and the tick reads the one
        before its instant: n = f_s T − 1 samples of the new force, β = (1 − a)^n."""
        n = max(int(round(period_s * self.config.rate_hz)) - 1, 0)
        return (1.0 - self._alpha) ** n

    def draws(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Sample ``k``'s white noise and bias increment (standard deviations applied)."""
        c = self.config
        if not (np.any(c.noise_std) or np.any(c.bias_walk_std)):
            return np.zeros(3), np.zeros(3)
        n = np.random.default_rng((c.seed, k)).standard_normal(6)
        return n[:3] * c.noise_std, n[3:] * c.bias_walk_std * math.sqrt(self.period)

    def _update(self, context, discrete_state) -> None:
        x = context.get_discrete_state(self._state).get_value()
        s, b, k = x[:3], x[3:6], int(x[9]) + 1
        F = self.F_port.Eval(context)
        noise, step = self.draws(k)
        s = F.copy() if k == 0 else s + self._alpha * (F - s)
        b = b + step
        m = np.clip(s + b + noise, -self.config.range, self.config.range)
        discrete_state.get_mutable_vector(self._state).SetFromVector(
            np.concatenate([s, b, m, [k]]))

    def _output(self, context, output) -> None:
        output.SetFromVector(context.get_discrete_state(self._state).get_value()[6:9])
