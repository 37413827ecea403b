"""Mutation testing of the physics modules (issue 20): ``python -m benchmarks.mutation``.

Two parts, both on the quick test subset of ``[tool.mutmut]`` in pyproject.toml
(the control, dynamics, estimator, independent-check and controller-unit tests:
seconds, no walking simulation):

* ``--issue``: the six deliberate bugs of issue 20, each applied to a copy of
  the tree and the quick tests run on it; prints which tests kill each.
* ``--mutmut`` (the default): ``mutmut run`` over ``[tool.mutmut] only_mutate``
  (control/, estimation/, gait/outputs.py, gait/phase_variable.py,
  plant/dynamics.py), then the score per module: killed / (all − equivalent),
  where the equivalent mutants are those listed, each with its reason, in
  ``benchmarks/mutation_equivalent.txt``. Every other survivor is listed.

mutmut is not a dependency of the package: install the ``mutation`` extra into
a virtual environment of its own and run this module with that environment's
Python (``.venv-mut/bin/python -m benchmarks.mutation``; docs/mutation.md).
Not in CI (about 10 minutes on 2 shared cores). Exit code 0 whatever the
score: it is a measurement; ``--min-score`` makes it a gate.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from collections import Counter, defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
EQUIVALENT_FILE = Path(__file__).with_name("mutation_equivalent.txt")

#: Issue 20's six mutations: (what, file, text, replacement).
ISSUE_MUTATIONS = (
    ("drop −y_d′ J̇_τ q̇ from the outputs' bias", "drake_prosthesis/gait/outputs.py",
     "Jdot_v = -ddyd * ph.tau_dot**2 - dyd * ph.Jdot_v", "Jdot_v = -ddyd * ph.tau_dot**2"),
    ("flip the sign of the phase variable's θ̈ bias", "drake_prosthesis/gait/phase_variable.py",
     "return theta, theta_dot, J, float(bias)", "return theta, theta_dot, J, float(-bias)"),
    ("zero the phase part of J_y", "drake_prosthesis/gait/outputs.py",
     "J = np.outer(-dyd, ph.J)", "J = np.outer(0.0 * dyd, ph.J)"),
    ("eq. 12's N-sample average → the newest residual",
     "drake_prosthesis/estimation/force_estimator.py",
     "return np.mean(residuals, axis=0)", "return np.mean(residuals[-1:], axis=0)"),
    ("the RES-CLF's γ ten times smaller", "drake_prosthesis/control/res_clf.py",
     "self.gamma = float(", "self.gamma = 0.1 * float("),
    ("drop the Coriolis term from H in the estimator",
     "drake_prosthesis/estimation/force_estimator.py",
     "model.mass_matrix(q_prev) @ qdd_est + model.bias(q_prev, v_prev)",
     "model.mass_matrix(q_prev) @ qdd_est"
     " - model.plant.CalcGravityGeneralizedForces(model.context_at(q_prev))"),
)


def _config() -> dict:
    import tomllib
    return tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["mutmut"]


def quick_tests() -> list[str]:
    return list(_config()["pytest_add_cli_args_test_selection"])


def run_issue_mutations() -> list[dict]:
    """Each of the six on a copy of the tree; the tests that fail on it."""
    rows = []
    for what, path, old, new in ISSUE_MUTATIONS:
        with tempfile.TemporaryDirectory(prefix="mutation-") as tmp:
            root = Path(tmp)
            for item in ("drake_prosthesis", "models", "tests", "tools", "pyproject.toml"):
                src = REPO / item
                (shutil.copytree if src.is_dir() else shutil.copy2)(src, root / item)
            target = root / path
            text = target.read_text()
            if text.count(old) != 1:
                raise SystemExit(f"mutation '{what}': the text is not once in {path}")
            target.write_text(text.replace(old, new))
            proc = subprocess.run(
                [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *quick_tests()],
                cwd=root, capture_output=True, text=True, env=_env(root))
        failed = re.findall(r"^FAILED (\S+)", proc.stdout, re.M)
        rows.append({"mutation": what, "file": path, "killed": bool(failed), "failed": failed})
        print(f"{'KILLED ' if failed else 'SURVIVED'} {what}: {len(failed)} failing tests")
        for name in _group(failed):
            print(f"    {name}")
    return rows


def _commit() -> str:
    """HEAD, with "+dirty" when the mutated source or the tests differ from it."""
    def git(*args):
        return subprocess.run(["git", *args], cwd=REPO, capture_output=True,
                              text=True).stdout.strip()
    dirty = git("status", "--porcelain", "--", "drake_prosthesis", "tests", "pyproject.toml")
    return git("rev-parse", "HEAD") + ("+dirty" if dirty else "")


def _env(root: Path) -> dict:
    import os
    env = dict(os.environ)
    env["PYTHONPATH"] = str(root)
    return env


def _group(tests: list[str]) -> list[str]:
    """Failing tests with their parameter sets counted: 'test_x[...] × 12'."""
    counts = Counter(t.split("[")[0] for t in tests)
    return [f"{name} × {n}" if n > 1 else name for name, n in counts.items()]


def read_equivalent() -> dict[str, str]:
    """Mutant name → why it is equivalent (``name  # reason`` lines)."""
    if not EQUIVALENT_FILE.exists():
        return {}
    out = {}
    for line in EQUIVALENT_FILE.read_text().splitlines():
        name, _, reason = line.partition("#")
        if name.strip():
            out[name.strip()] = reason.strip()
    return out


def module_of(mutant: str) -> str:
    """The module of a mutant: 'pkg.gait.outputs.x_output_terms__mutmut_3' → 'pkg.gait.outputs'."""
    return re.sub(r"\.x(ǁ|_).*$", "", mutant.split("__mutmut_")[0])


def run_mutmut(max_children: int) -> dict[str, str]:
    """``mutmut run`` in the repository, then every mutant's status."""
    mutmut = [sys.executable, "-m", "mutmut"]
    subprocess.run([*mutmut, "run", "--max-children", str(max_children)], cwd=REPO, check=True,
                   stdout=subprocess.DEVNULL)
    listing = subprocess.run([*mutmut, "results", "--all", "true"], cwd=REPO, check=True,
                             capture_output=True, text=True).stdout
    return {m.group(1): m.group(2) for m in re.finditer(r"^\s*(\S+): (.+)$", listing, re.M)}


def score(statuses: dict[str, str], equivalent: dict[str, str]) -> dict:
    """Killed / non-equivalent per module and in all; the surviving non-equivalent names."""
    per_module: dict[str, Counter] = defaultdict(Counter)
    survivors = []
    for name, status in sorted(statuses.items()):
        kind = "equivalent" if name in equivalent else status
        per_module[module_of(name)][kind] += 1
        if kind not in ("killed", "equivalent"):
            survivors.append((name, status))
    total = sum(per_module.values(), Counter())

    def frac(c: Counter) -> float:
        counted = sum(c.values()) - c["equivalent"]
        return c["killed"] / counted if counted else 1.0

    return {"modules": {m: {**c, "score": frac(c)} for m, c in sorted(per_module.items())},
            "total": {**total, "score": frac(total)}, "survivors": survivors}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.mutation", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--issue", action="store_true", help="only issue 20's six mutations")
    p.add_argument("--max-children", type=int, default=1, help="mutmut's parallel workers")
    p.add_argument("--json", type=Path, default=None, help="write the result here")
    p.add_argument("--min-score", type=float, default=None,
                   help="exit 1 when the total score is below this (e.g. 0.9)")
    args = p.parse_args(argv)
    result: dict = {"commit": _commit(), "issue_mutations": run_issue_mutations()}
    if not args.issue:
        s = score(run_mutmut(args.max_children), read_equivalent())
        result["mutmut"] = s
        for module, c in s["modules"].items():
            print(f"{module:50} {c['score']:6.1%}  " + "  ".join(
                f"{k} {v}" for k, v in sorted(c.items()) if k != "score"))
        t = s["total"]
        print(f"{'total':50} {t['score']:6.1%}  killed {t.get('killed', 0)} of "
              f"{sum(v for k, v in t.items() if k not in ('score', 'equivalent'))} "
              f"non-equivalent ({t.get('equivalent', 0)} equivalent)")
        for name, status in s["survivors"]:
            print(f"    {status:12} {name}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=1, ensure_ascii=False) + "\n")
    killed_all = all(r["killed"] for r in result["issue_mutations"])
    low = (args.min_score is not None and "mutmut" in result
           and result["mutmut"]["total"]["score"] < args.min_score)
    return 0 if killed_all and not low else 1


if __name__ == "__main__":
    sys.exit(main())
