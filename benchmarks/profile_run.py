"""cProfile of one second of paper-sim walking (id-clf-qp-ff) and of the control tick.

    python -m benchmarks.profile_run [--sim-time 1.0] [--top 25] [--out DIR]

Prints the top functions by cumulative and by own (tottime) time; with ``--out`` also
writes the ``.prof`` files (for snakeviz / pstats).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
from pathlib import Path


def report(prof: cProfile.Profile, title: str, top: int, out: Path | None) -> None:
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        prof.dump_stats(str(out / f"{title}.prof"))
    for key in ("cumulative", "tottime"):
        stream = io.StringIO()
        pstats.Stats(prof, stream=stream).strip_dirs().sort_stats(key).print_stats(top)
        text = stream.getvalue()
        start = text.find("   ncalls")
        head = [line for line in text[:start].splitlines() if "function calls" in line]
        print(f"### {title}, by {key}")
        print("\n".join(head))
        print(text[start:].rstrip())
        print()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sim-time", type=float, default=1.0)
    p.add_argument("--top", type=int, default=25)
    p.add_argument("--ticks", type=int, default=5, help="passes over the stance states")
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)

    from benchmarks import tick
    from benchmarks.sim import walk

    walk(0.05)  # imports and first-use costs out of the profile
    prof = cProfile.Profile()
    prof.enable()
    summary = walk(args.sim_time)
    prof.disable()
    print(f"sim (under cProfile): {summary['sim_time_s']:.2f} s simulated, AdvanceTo "
          f"{summary['wall_time_s']:.2f} s, whole simulate() {summary['total_wall_s']:.2f} s\n")
    report(prof, "sim", args.top, args.out)

    s = tick.setup(steps=1, max_states=200)
    for i in s.inputs:
        tick.tick(s, "update", i)
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(args.ticks):
        for i in s.inputs:
            tick.tick(s, "update", i)
    prof.disable()
    print(f"tick: {args.ticks * len(s.inputs)} update-in-place ticks\n")
    report(prof, "tick", args.top, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
