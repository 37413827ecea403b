"""The interaction force F_f of two runs side by side, step by step (docs/contact_plant.md).

    python -m tools.contact_compare hybrid.npz contact.npz [--names hybrid contact] [--steps N]

Each argument is a ``simulate --log`` file. Per run: the step durations, and over the
prosthesis stance (ps) the mean and the extreme of each F_f component (F_x, F_z, M_y: the
wrench on the prosthesis at the socket, socket frame) and the peak of |F_f| in the first
50 ms after each strike. Then the difference of the two runs' F_f with each step's time
normalized to [0, 1] (so that a step that lasts 3 ms longer does not count as a force
error): the RMS over all steps both runs completed, per component.
"""

from __future__ import annotations

import argparse

import numpy as np

from drake_prosthesis.models.names import PS

COMPONENTS = ("F_x [N]", "F_z [N]", "M_y [N m]")
#: Samples per step for the phase-normalized comparison.
PHASE_SAMPLES = 200
#: The window after a strike for the impact peak (s).
IMPACT_WINDOW_S = 0.05


def steps_of(log) -> list[tuple[float, float, int]]:
    """(start, end, domain) of each completed step, from the logged step counter."""
    t, steps = log["t"], log["steps"][:, 0]
    domain = np.round(log["domain"][:, 0]).astype(int)
    edges = np.flatnonzero(np.diff(steps) > 0) + 1
    starts = np.concatenate([[0], edges])
    return [(float(t[a]), float(t[b]), int(domain[a])) for a, b in zip(starts[:-1], edges,
                                                                       strict=True)]


def summary(log) -> dict:
    t, F = log["t"], log["F_f"]
    domain = np.round(log["domain"][:, 0]).astype(int)
    ps = domain == PS
    steps = steps_of(log)
    peaks = []
    for start, _, _ in steps[1:]:
        window = (t >= start) & (t < start + IMPACT_WINDOW_S)
        peaks.append(float(np.linalg.norm(F[window, :2], axis=1).max()))
    return {"steps": len(steps),
            "step_s": [round(b - a, 4) for a, b, _ in steps],
            "ps_mean": F[ps].mean(axis=0), "ps_min": F[ps].min(axis=0),
            "ps_max": F[ps].max(axis=0),
            "strike_peak_N": float(np.median(peaks)) if peaks else float("nan")}


def phase_difference(a, b, max_steps: int | None = None
                     ) -> tuple[np.ndarray, np.ndarray, int]:
    """RMS of F_f(b) − F_f(a) and RMS of F_f(a), per component, at matching step phases
    (over the first ``max_steps`` steps both completed, or all of them)."""
    sa, sb = steps_of(a), steps_of(b)
    n = min(len(sa), len(sb), max_steps or len(sa))
    diffs, refs = [], []
    phase = np.linspace(0.0, 1.0, PHASE_SAMPLES, endpoint=False)
    for k in range(n):
        fa = _at_phase(a, sa[k], phase)
        fb = _at_phase(b, sb[k], phase)
        diffs.append(fb - fa)
        refs.append(fa)
    d, r = np.vstack(diffs), np.vstack(refs)
    return np.sqrt(np.mean(d ** 2, axis=0)), np.sqrt(np.mean(r ** 2, axis=0)), n


def _at_phase(log, step: tuple[float, float, int], phase: np.ndarray) -> np.ndarray:
    start, end, _ = step
    times = start + phase * (end - start)
    return np.column_stack([np.interp(times, log["t"], log["F_f"][:, i]) for i in range(3)])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("logs", nargs=2)
    parser.add_argument("--names", nargs=2, default=("first", "second"))
    parser.add_argument("--steps", type=int, default=None,
                        help="compare over the first N steps only")
    args = parser.parse_args(argv)
    logs = [np.load(path, allow_pickle=True) for path in args.logs]
    for name, log in zip(args.names, logs, strict=True):
        s = summary(log)
        print(f"{name}: {s['steps']} steps, durations {s['step_s']} s")
        for i, c in enumerate(COMPONENTS):
            print(f"  ps {c:10s} mean {s['ps_mean'][i]:9.2f}  min {s['ps_min'][i]:9.2f}  "
                  f"max {s['ps_max'][i]:9.2f}")
        print(f"  |F_f| (x, z) peak in the {IMPACT_WINDOW_S * 1e3:.0f} ms after a strike "
              f"(median over strikes): {s['strike_peak_N']:.1f} N")
    rms_d, rms_a, n = phase_difference(*logs, args.steps)
    print(f"{args.names[1]} − {args.names[0]}, F_f at matching step phases over {n} steps:")
    for i, c in enumerate(COMPONENTS):
        print(f"  {c:10s} RMS difference {rms_d[i]:8.2f}  (RMS of {args.names[0]}: "
              f"{rms_a[i]:8.2f}, ratio {rms_d[i] / rms_a[i]:.3f})")


if __name__ == "__main__":
    main()
