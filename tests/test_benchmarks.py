"""Smoke test of ``python -m benchmarks`` (issue 7): the table prints, and the QP updated
in place gives the same torque as the same QP rebuilt from scratch. No timing assertions."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TICK_ROWS = ("tick: id-clf-qp-fest, QP updated in place (workspace)",
             "tick: same, this thread's CPU time",
             "tick: QP by Drake's OsqpSolver (drake-osqp), CPU", "tick: same QP rebuilt every tick",
             "tick: ratio rebuild/update (paired)",
             "tick: as in the loop, estimator sharing the QP's model, CPU",
             "tick: ratio separate/shared model CPU (paired)",
             "tick: |u_drake-osqp - u_rebuilt|")


def test_quick_tick_table_prints():
    run = subprocess.run([sys.executable, "-m", "benchmarks", "--quick", "--only", "tick"],
                         cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    assert any(line.startswith("benchmark") and "median" in line and "target" in line
               for line in lines)
    for name in TICK_ROWS:
        row = next((line for line in lines if line.startswith(name)), None)
        assert row is not None, f"row '{name}' missing:\n{run.stdout}"
        assert row.split()[-1] in ("PASS", "FAIL", "—")
    assert not any(line.startswith(("sim:", "gait:", "memory:", "scaling:")) for line in lines)
    torque_row = next(line for line in lines if line.startswith(TICK_ROWS[-1]))
    assert torque_row.split()[-1] == "PASS"


def test_update_in_place_equals_rebuilt_qp():
    sys.path.insert(0, str(ROOT))
    from benchmarks import tick

    s = tick.setup(steps=1, max_states=12)
    assert len(s.inputs) >= 10
    for i in s.inputs:
        # The rebuilt program is independent of the updated one: fresh variables,
        # constraints and matrices; the same state and interaction term.
        _, updated = tick.tick(s, "drake", i)   # the program updated in place
        _, rebuilt = tick.tick(s, "rebuild", i)
        assert updated.success and rebuilt.success
        np.testing.assert_allclose(updated.u, rebuilt.u, rtol=0, atol=1e-6)
        np.testing.assert_allclose(updated.qdd, rebuilt.qdd, rtol=0, atol=1e-5)
        assert np.all(np.abs(updated.u) <= s.update_qp.u_max + 1e-9)
