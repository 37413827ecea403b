"""Human gait data: motion-capture markers or a joint-angle CSV → one stride of
sagittal hip, knee and ankle angles (paper §IV "Human-Like Gait Generation").

Two inputs give the same :class:`HumanGait`:

* **Winter's marker table** (``data/winter_table_a1_markers.txt``): 2-D
  coordinates (cm) of rib cage, hip, knee, fibula, ankle, heel, 5th
  metatarsal and toe of the right side. The markers are low-pass filtered
  (zero-lag Butterworth, 6 Hz, Winter's choice for walking), the walking
  direction is found from the hip, and the gait events come from the data
  (velocity thresholds, interpolated between frames): a **heel strike** is
  where the heel's forward speed, after a swing, falls through a tenth of
  its peak; a **toe-off** is where the toe's forward speed rises through a
  fifth of its peak before a swing. One stride runs from the first heel
  strike to the next. (On Winter's table: frames 28.2 and 97.3, toe-off
  69.0 — the frames the table's notes give.)
* **A joint-angle CSV** with header
  ``percent_gait_cycle,hip_flexion_deg,knee_flexion_deg,ankle_dorsiflexion_deg``
  (0 % = heel strike; degrees, flexion / dorsiflexion positive). Optional
  ``# key: value`` comment lines carry what angles cannot: ``stride_time_s``,
  ``stride_length_m``, ``leg_length_m``, ``toe_off_percent``,
  ``trunk_lean_deg`` (see :func:`write_angle_csv`).

Angles (radians inside the package): hip flexion is the thigh (hip → knee)
ahead of the trunk line (hip → rib cage), knee flexion the shank (knee →
ankle) behind the thigh, ankle dorsiflexion the foot (heel → MT5) above the
perpendicular of the shank. The trunk line is its mean over the stride: the
hip marker sits on the greater trochanter and rides on the femur, so the
per-frame hip → rib-cage line swings ±9° with the thigh (one side's line
cannot be the trunk of both legs); the per-frame lean is kept in
``HumanGait.trunk_lean`` for reference. The stride is resampled on 0-100 % and made
periodic by removing the small end-to-end drift; the other leg is the same
stride half a cycle later.
"""

from __future__ import annotations

import csv
import dataclasses as dc
import math
from importlib import resources
from pathlib import Path

import numpy as np

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.common.files import write_text

MARKERS = ("RIB CAGE", "RIGHT HIP", "RIGHT KNEE", "RIGHT FIBULA", "RIGHT ANKLE", "RIGHT HEEL",
           "RIGHT MT5", "RIGHT TOE")
CSV_COLUMNS = ("percent_gait_cycle", "hip_flexion_deg", "knee_flexion_deg",
               "ankle_dorsiflexion_deg")
#: Optional ``# key: value`` metadata of a joint-angle CSV.
CSV_METADATA = ("stride_time_s", "stride_length_m", "leg_length_m", "toe_off_percent",
                "trunk_lean_deg")
#: Marker low-pass cut-off (Hz): Winter's for walking.
CUTOFF_HZ = 6.0
#: Samples of a resampled stride: 0, 1, ..., 100 %.
PERCENT = np.linspace(0.0, 100.0, 101)
MIN_FRAMES = 30
MIN_CSV_SAMPLES = 20
#: Event thresholds, fractions of the peak forward speed of heel / toe.
SWING_FRACTION = 0.5
HEEL_STRIKE_FRACTION = 0.1
TOE_OFF_FRACTION = 0.2


def default_marker_file() -> Path:
    return Path(str(resources.files("drake_prosthesis") / "data" /
                    "winter_table_a1_markers.txt"))


@dc.dataclass
class MarkerTable:
    """Marker trajectories: ``time`` (s) and per marker an (frames, 2) array (x, z) in m."""

    time: np.ndarray
    markers: dict[str, np.ndarray]
    source: str

    @property
    def rate_hz(self) -> float:
        return 1.0 / float(np.mean(np.diff(self.time)))


@dc.dataclass(frozen=True)
class GaitEvents:
    """Right heel strikes and toe-offs, in seconds (fractional frames)."""

    heel_strikes_s: tuple[float, ...]
    toe_offs_s: tuple[float, ...]


@dc.dataclass
class HumanGait:
    """One stride of right-leg sagittal angles (rad) on ``PERCENT``; 0 % = heel strike."""

    percent: np.ndarray
    hip: np.ndarray
    knee: np.ndarray
    ankle: np.ndarray
    source: str
    #: Trunk lean (forward positive, rad) over the stride, when known.
    trunk_lean: np.ndarray | None = None
    stride_time_s: float | None = None
    #: Forward travel of the heel over the stride, in the subject's size (m).
    stride_length_m: float | None = None
    #: The subject's hip-marker-to-floor leg length (m), for reference.
    leg_length_m: float | None = None
    toe_off_percent: float | None = None
    events: GaitEvents | None = None
    #: Largest end-to-end mismatch removed to make the stride periodic (rad).
    periodic_drift: float = 0.0

    def angles(self, percent) -> np.ndarray:
        """(hip, knee, ankle) at ``percent`` (periodic), shape (3, len)."""
        p = np.mod(np.atleast_1d(np.asarray(percent, float)), 100.0)
        return np.array([np.interp(p, self.percent, y, period=100.0)
                         for y in (self.hip, self.knee, self.ankle)])

    def trunk_lean_mean(self) -> float:
        return float(np.mean(self.trunk_lean)) if self.trunk_lean is not None else 0.0


# --- reading ------------------------------------------------------------------
def _first_line(path: Path) -> str:
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            return f.readline()
    except OSError as e:
        raise UserError(f"cannot read gait data {path}: {e.strerror}") from None


def _lines(path: Path, what: str) -> list[str]:
    """The lines of a text file; a UserError naming ``what`` when it cannot be read."""
    try:
        return path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as e:
        raise UserError(f"cannot read {what} {path}: {e.strerror}") from None


def load_human_gait(path: Path | str | None = None) -> HumanGait:
    """Reads a marker table or a joint-angle CSV (told apart by the first line)."""
    path = Path(path) if path is not None else default_marker_file()
    first = _first_line(path)
    if first.lstrip().startswith(("'FRAME'", "FRAME")):
        return gait_from_markers(read_marker_table(path))
    if "percent_gait_cycle" in first or first.lstrip().startswith("#"):
        return read_angle_csv(path)
    raise UserError(f"{path}: not a marker table (header 'FRAME' 'TIME' ...) nor a joint-angle "
                    f"CSV (header {','.join(CSV_COLUMNS)})")


def read_marker_table(path: Path | str) -> MarkerTable:
    """Winter's Table A.1 format: two header lines, then FRAME TIME X Y per marker (cm)."""
    path = Path(path)
    lines = _lines(path, "marker table")
    names = _quoted(lines[0] if lines else "")
    missing = [m for m in ("FRAME", "TIME", *MARKERS) if m not in names]
    if missing:
        raise UserError(f"{path}: marker table lacks column(s) {', '.join(missing)}")
    rows = []
    for i, line in enumerate(lines[2:], start=3):
        if not line.strip():
            continue
        try:
            rows.append([float(t) for t in line.split()])
        except ValueError:
            raise UserError(f"{path}:{i}: not a number in '{line.strip()[:40]}'") from None
    width = 2 + 2 * (len(names) - 2)
    if any(len(r) != width for r in rows):
        bad = next(i for i, r in enumerate(rows) if len(r) != width)
        raise UserError(f"{path}: data row {bad + 1} has {len(rows[bad])} values, "
                        f"expected {width}")
    data = np.array(rows, dtype=float).reshape(-1, width)
    if not np.all(np.isfinite(data)):
        raise UserError(f"{path}: marker table contains NaN or infinite values")
    if len(data) < MIN_FRAMES:
        raise UserError(f"{path}: {len(data)} frames, need at least {MIN_FRAMES}")
    time = data[:, names.index("TIME")]
    if np.any(np.diff(time) <= 0):
        raise UserError(f"{path}: TIME must increase from frame to frame")
    uniform = time[0] + np.arange(len(time)) * (time[-1] - time[0]) / (len(time) - 1)
    if np.abs(time - uniform).max() < 1e-3:  # a fixed frame rate, TIME rounded to ms
        time = uniform
    markers = {}
    for m in MARKERS:
        c = 2 + 2 * (names.index(m) - 2)
        markers[m] = data[:, c:c + 2] / 100.0
    return MarkerTable(time, markers, path.name)


def _quoted(line: str) -> list[str]:
    """Names in a header like ``'FRAME' 'TIME' 'RIB CAGE'`` (quotes optional)."""
    return line.split("'")[1::2] if "'" in line else line.split()


# --- signal processing ------------------------------------------------------------
def lowpass(x: np.ndarray, rate_hz: float, cutoff_hz: float = CUTOFF_HZ) -> np.ndarray:
    """Zero-lag 2nd-order Butterworth run forward and backward (columns of ``x``)."""
    x = np.asarray(x, float)
    k = math.tan(math.pi * cutoff_hz / rate_hz)
    norm = 1.0 / (1.0 + math.sqrt(2.0) * k + k * k)
    b = np.array([k * k, 2 * k * k, k * k]) * norm
    a = np.array([2.0 * (k * k - 1.0), 1.0 - math.sqrt(2.0) * k + k * k]) * norm
    pad = min(len(x) - 1, 3 * int(round(rate_hz / cutoff_hz)))

    def run(y: np.ndarray) -> np.ndarray:
        out = np.empty_like(y)
        x1 = x2 = y1 = y2 = y[0]
        for n, xn in enumerate(y):
            yn = b[0] * xn + b[1] * x1 + b[2] * x2 - a[0] * y1 - a[1] * y2
            x2, x1, y2, y1 = x1, xn, y1, yn
            out[n] = yn
        return out

    def filt(col: np.ndarray) -> np.ndarray:
        head = 2 * col[0] - col[pad:0:-1]
        tail = 2 * col[-1] - col[-2:-pad - 2:-1]
        y = np.concatenate([head, col, tail])
        y = run(run(y)[::-1])[::-1]
        return y[pad:pad + len(col)]

    if x.ndim == 1:
        return filt(x)
    return np.column_stack([filt(x[:, j]) for j in range(x.shape[1])])


def _crossings_up(y: np.ndarray, level: float) -> list[float]:
    """Fractional indices where ``y`` rises through ``level``."""
    i = np.nonzero((y[:-1] < level) & (y[1:] >= level))[0]
    return [float(k + (level - y[k]) / (y[k + 1] - y[k])) for k in i]


def _crossings_down(y: np.ndarray, level: float) -> list[float]:
    return _crossings_up(-y, -level)


def _at(index: float, time: np.ndarray) -> float:
    return float(np.interp(index, np.arange(len(time)), time))


def detect_events(table: MarkerTable) -> GaitEvents:
    """Right heel strikes and toe-offs from the heel and toe markers (see module doc)."""
    fs = table.rate_hz
    m = {k: lowpass(v, fs) for k, v in table.markers.items()}
    direction = 1.0 if m["RIGHT HIP"][-1, 0] >= m["RIGHT HIP"][0, 0] else -1.0
    heel_v = direction * np.gradient(m["RIGHT HEEL"][:, 0]) * fs
    toe_v = direction * np.gradient(m["RIGHT TOE"][:, 0]) * fs
    peak = float(heel_v.max())
    if peak <= 0.0:
        return GaitEvents((), ())
    swing = heel_v > SWING_FRACTION * peak
    starts = [i for i in range(len(swing)) if swing[i] and (i == 0 or not swing[i - 1])]
    ends = [i for i in range(len(swing)) if swing[i] and (i == len(swing) - 1 or not swing[i + 1])]
    strikes, offs = [], []
    for s, e in zip(starts, ends, strict=True):
        slow = [c for c in _crossings_down(heel_v, HEEL_STRIKE_FRACTION * peak) if c > e]
        if slow:
            strikes.append(_at(slow[0], table.time))
        toe_peak = float(toe_v[s:e + 1].max())
        rise = [c for c in _crossings_up(toe_v, TOE_OFF_FRACTION * toe_peak) if c <= s]
        if rise and s > 0:
            offs.append(_at(rise[-1], table.time))
    return GaitEvents(tuple(strikes), tuple(offs))


def _angle_from_down(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle of a → b from the downward vertical, forward positive."""
    d = b - a
    return np.arctan2(d[:, 0], -d[:, 1])


def joint_angles(table: MarkerTable) -> dict[str, np.ndarray]:
    """Per-frame hip, knee, ankle angles and trunk lean (rad) of the filtered markers."""
    m = {k: lowpass(v, table.rate_hz) for k, v in table.markers.items()}
    if m["RIGHT HIP"][-1, 0] < m["RIGHT HIP"][0, 0]:
        m = {k: v * np.array([-1.0, 1.0]) for k, v in m.items()}
    hip, knee, ankle = m["RIGHT HIP"], m["RIGHT KNEE"], m["RIGHT ANKLE"]
    trunk = m["RIB CAGE"] - hip
    lean = np.arctan2(trunk[:, 0], trunk[:, 1])
    thigh = _angle_from_down(hip, knee)
    shank = _angle_from_down(knee, ankle)
    foot = m["RIGHT MT5"] - m["RIGHT HEEL"]
    foot_pitch = np.arctan2(foot[:, 1], foot[:, 0])
    return {"thigh": thigh, "knee": thigh - shank, "ankle": foot_pitch - shank,
            "trunk_lean": lean}


def _periodic(percent: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float]:
    """y on PERCENT with the end-to-end drift removed (y(100) = y(0))."""
    yi = np.interp(PERCENT, percent, y)
    drift = yi[-1] - yi[0]
    return yi - drift * PERCENT / 100.0, abs(float(drift))


def gait_from_markers(table: MarkerTable) -> HumanGait:
    """One stride (first right heel strike to the next) of joint angles."""
    events = detect_events(table)
    hs = events.heel_strikes_s
    if len(hs) < 2:
        raise UserError(f"{table.source}: no complete stride detected (found {len(hs)} right "
                        "heel strike(s); need two)")
    t0, t1 = hs[0], hs[1]
    offs = [t for t in events.toe_offs_s if t0 < t < t1]
    if not offs:
        raise UserError(f"{table.source}: no right toe-off detected between the heel strikes "
                        f"at {t0:.3f} s and {t1:.3f} s")
    angles = joint_angles(table)
    percent = (table.time - t0) / (t1 - t0) * 100.0
    inside = (percent >= -5.0) & (percent <= 105.0)
    out, drift = {}, 0.0
    for name, y in angles.items():
        out[name], d = _periodic(percent[inside], y[inside])
        if name != "trunk_lean":
            drift = max(drift, d)
    out["hip"] = out.pop("thigh") + float(np.mean(out["trunk_lean"]))
    m = {k: lowpass(v, table.rate_hz) for k, v in table.markers.items()}
    heel_x = m["RIGHT HEEL"][:, 0]
    stride = abs(float(np.interp(t1, table.time, heel_x) - np.interp(t0, table.time, heel_x)))
    return HumanGait(PERCENT.copy(), out["hip"], out["knee"], out["ankle"], table.source,
                     trunk_lean=out["trunk_lean"], stride_time_s=t1 - t0,
                     stride_length_m=stride, leg_length_m=leg_length(table, m),
                     toe_off_percent=(offs[0] - t0) / (t1 - t0) * 100.0, events=events,
                     periodic_drift=drift)


def leg_length(table: MarkerTable, filtered: dict[str, np.ndarray] | None = None) -> float:
    """Hip marker to floor along the leg: thigh + shank + ankle height (medians, m).

    The floor is the lowest of the foot markers over the record.
    """
    m = filtered or {k: lowpass(v, table.rate_hz) for k, v in table.markers.items()}
    thigh = np.linalg.norm(m["RIGHT KNEE"] - m["RIGHT HIP"], axis=1)
    shank = np.linalg.norm(m["RIGHT ANKLE"] - m["RIGHT KNEE"], axis=1)
    floor = min(float(m[k][:, 1].min()) for k in ("RIGHT HEEL", "RIGHT MT5", "RIGHT TOE"))
    ankle_height = float(np.min(m["RIGHT ANKLE"][:, 1])) - floor
    return float(np.median(thigh) + np.median(shank) + ankle_height)


# --- joint-angle CSV ----------------------------------------------------------------
def _csv_metadata(path: Path, lines: list[str]) -> tuple[dict[str, float], list[str]]:
    """The ``# key: value`` metadata of a joint-angle CSV, and its other non-empty lines."""
    meta: dict[str, float] = {}
    body = []
    for line in lines:
        if line.lstrip().startswith("#"):
            key, sep, value = line.lstrip()[1:].partition(":")
            if sep and key.strip() in CSV_METADATA:
                try:
                    meta[key.strip()] = float(value)
                except ValueError:
                    raise UserError(f"{path}: metadata '{key.strip()}' is not a number") from None
        elif line.strip():
            body.append(line)
    return meta, body


def read_angle_csv(path: Path | str) -> HumanGait:
    """A stride of joint angles in degrees (see module doc); UserError on bad input."""
    path = Path(path)
    meta, body = _csv_metadata(path, _lines(path, "joint-angle CSV"))
    rows = list(csv.reader(body))
    if not rows:
        raise UserError(f"{path}: empty joint-angle CSV")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in CSV_COLUMNS if c not in header]
    if missing:
        raise UserError(f"{path}: missing column(s) {', '.join(missing)} (header must be "
                        f"{','.join(CSV_COLUMNS)})")
    cols = [header.index(c) for c in CSV_COLUMNS]
    values = []
    for i, r in enumerate(rows[1:], start=2):
        try:
            values.append([float(r[c]) for c in cols])
        except (IndexError, ValueError):
            raise UserError(f"{path}: row {i} is not {len(cols)} numbers") from None
    data = np.array(values, dtype=float).reshape(-1, len(cols))
    if not np.all(np.isfinite(data)):
        raise UserError(f"{path}: joint-angle CSV contains NaN or infinite values")
    if len(data) < MIN_CSV_SAMPLES:
        raise UserError(f"{path}: {len(data)} samples, need at least {MIN_CSV_SAMPLES} over "
                        "the gait cycle")
    p = data[:, 0]
    if np.any(np.diff(p) <= 0):
        raise UserError(f"{path}: percent_gait_cycle must increase from row to row")
    spacing = float(np.median(np.diff(p)))
    if p[0] < 0.0 or p[-1] > 100.0 or 100.0 - p[-1] + p[0] > max(2.0 * spacing, 5.0):
        raise UserError(f"{path}: no full gait cycle: percent_gait_cycle runs {p[0]:g} to "
                        f"{p[-1]:g}, need 0 (heel strike) to 100")
    if np.abs(data[:, 1:]).max() > 180.0:
        raise UserError(f"{path}: joint angles beyond ±180°: are they in degrees?")
    if p[-1] < 100.0:  # close the cycle with the first sample
        p = np.append(p, p[0] + 100.0)
        data = np.vstack([data, data[0]])
    out, drift = [], 0.0
    for j in range(1, 4):
        y, d = _periodic(p, np.radians(data[:, j]))
        out.append(y)
        drift = max(drift, d)
    for key in ("stride_time_s", "stride_length_m", "leg_length_m"):
        if key in meta and not meta[key] > 0:
            raise UserError(f"{path}: metadata {key} must be positive, got {meta[key]}")
    lean = meta.get("trunk_lean_deg")
    return HumanGait(PERCENT.copy(), *out, source=path.name,
                     trunk_lean=None if lean is None else np.full(len(PERCENT), math.radians(lean)),
                     stride_time_s=meta.get("stride_time_s"),
                     stride_length_m=meta.get("stride_length_m"),
                     leg_length_m=meta.get("leg_length_m"),
                     toe_off_percent=meta.get("toe_off_percent"), periodic_drift=drift)


def angle_csv_text(gait: HumanGait) -> str:
    """The CSV form of ``gait`` (degrees), with its metadata as ``# key: value`` lines."""
    lines = [f"# joint angles of one stride from {gait.source}; 0 % = heel strike"]
    meta = {"stride_time_s": gait.stride_time_s, "stride_length_m": gait.stride_length_m,
            "leg_length_m": gait.leg_length_m, "toe_off_percent": gait.toe_off_percent,
            "trunk_lean_deg": (math.degrees(gait.trunk_lean_mean())
                               if gait.trunk_lean is not None else None)}
    lines += [f"# {k}: {v:.9g}" for k, v in meta.items() if v is not None]
    lines.append(",".join(CSV_COLUMNS))
    for i, p in enumerate(gait.percent):
        lines.append(f"{p:.6g},{math.degrees(gait.hip[i]):.9g},"
                     f"{math.degrees(gait.knee[i]):.9g},{math.degrees(gait.ankle[i]):.9g}")
    return "\n".join(lines) + "\n"


def write_angle_csv(gait: HumanGait, path: Path | str) -> Path:
    return write_text(path, angle_csv_text(gait))
