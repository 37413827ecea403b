"""Shared fixtures: the generated models, loaded once per test session, and the runs of
``compare`` that several modules read (each run once per session)."""

from __future__ import annotations

import contextlib
import dataclasses as dc
import io
import os
from pathlib import Path

import numpy as np
import pytest

from drake_prosthesis.models.generation import model_path
from drake_prosthesis.models.params import ModelParams
from drake_prosthesis.plant.planar_model import PlanarModel


def in_ci() -> bool:
    """Under CI (``CI=true``, as ``.ci/run`` runs): a test that needs a system tool
    (Chromium, Graphviz) must run there, never skip."""
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


def load(model: str, config: str) -> PlanarModel:
    return PlanarModel(model_path(ModelParams(), model, config))


@pytest.fixture(scope="session")
def full_sim() -> PlanarModel:
    return load("human_prosthesis", "sim")


@pytest.fixture(scope="session")
def full() -> PlanarModel:
    return load("human_prosthesis", "full")


@pytest.fixture(scope="session")
def sub_sim() -> PlanarModel:
    return load("prosthesis", "sim")


@pytest.fixture(scope="session")
def sub_full() -> PlanarModel:
    return load("prosthesis", "full")


def random_state(model: PlanarModel, seed: int, interface_rigid: bool = True):
    """A random (q, q̇) with the interface at rest (q_f = 0, q̇_f = 0)."""
    rng = np.random.default_rng(seed)
    q = rng.normal(scale=0.4, size=model.nq)
    v = rng.normal(scale=1.0, size=model.nv)
    if interface_rigid:
        for j in ("socket_x", "socket_z", "socket_pitch"):
            q[model.q_index(j)] = 0.0
            v[model.v_index(j)] = 0.0
    return q, v


def care_by_hand(q1: float, q2: float) -> np.ndarray:
    """P of the CARE Fᵀ P + P F − P G Gᵀ P + Q = 0 for one output ÿ = ν (RES-CLF, paper
    §III-A), Q = diag(q1, q2), entrywise: p12² = q1, p11 = p12 p22, p22² = 2 p12 + q2."""
    p12 = np.sqrt(q1)
    p22 = np.sqrt(q2 + 2 * p12)
    return np.array([[p12 * p22, p12], [p12, p22]])


def mid_stance_walk():
    """The gait, a plant and a mid-stance state (τ ≈ 0.4) of a paper-sim id-clf-qp-ff walk
    with the continuous human: (gait, plant, q, v), 0.17 s after the gait's initial state."""
    from pydrake.systems.analysis import Simulator

    from drake_prosthesis.sim.diagram import build_diagram
    from drake_prosthesis.sim.scenarios import load_scenario
    from drake_prosthesis.sim.simulation import gait_initial_state

    config = load_scenario("paper-sim", controller="id-clf-qp-ff")
    config.human.rate_hz = 0.0
    built = build_diagram(config)
    simulator = Simulator(built.diagram)
    context = built.plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    built.plant.set_initial_state(context, *gait_initial_state(built.plant, built.gait))
    simulator.AdvanceTo(0.17)
    return built.gait, built.plant, *built.plant.qv(context)


@dc.dataclass
class CompareRun:
    """``drake-prosthesis compare`` as a user runs it: its exit code, what it printed,
    the folder it wrote (``<out>/<scenario>``) and the runs ``simulate_variants``
    returned inside it (in memory, before they were saved)."""

    code: int
    printed: str
    folder: Path
    results: dict


def run_compare_cli(root: Path, scenario: str, steps: int) -> CompareRun:
    """``compare --scenario SCENARIO --steps STEPS --out ROOT --no-progress`` through the
    CLI; ``compare.simulate_variants`` is passed through unchanged, its answer kept."""
    import drake_prosthesis.experiments.compare as compare
    from drake_prosthesis.cli import main

    returned: dict = {}
    simulate_variants = compare.simulate_variants

    def kept(*args, **kwargs):
        results = simulate_variants(*args, **kwargs)
        returned.update(results)
        return results

    with pytest.MonkeyPatch.context() as patch, \
            contextlib.redirect_stdout(io.StringIO()) as printed:
        patch.setattr(compare, "simulate_variants", kept)
        code = main(["compare", "--scenario", scenario, "--steps", str(steps),
                     "--out", str(root), "--no-progress"])
    return CompareRun(code, printed.getvalue(), root / scenario, returned)


#: The steps of the shared ``compare`` runs: paper-sim's 2 (the figures' and the
#: notebook's runs), paper-hardware's 1.
COMPARE_STEPS = {"paper-sim": 2, "paper-hardware": 1}


@pytest.fixture(scope="session")
def compare_paper_sim(tmp_path_factory) -> CompareRun:
    """Every paper-sim variant over 2 steps, once per session: test_commands checks the
    command, test_figures draws from its runs, test_notebooks' paper_reproduction
    reads its saved runs, test_paper_sim the runs that fall before their 2nd step."""
    return run_compare_cli(tmp_path_factory.mktemp("compare"), "paper-sim",
                           COMPARE_STEPS["paper-sim"])


@pytest.fixture(scope="session")
def compare_paper_hardware(tmp_path_factory) -> CompareRun:
    """Every paper-hardware variant and the N table's runs over 1 step, once per session:
    test_commands checks the command, test_performance compares 2 workers against it."""
    return run_compare_cli(tmp_path_factory.mktemp("compare"), "paper-hardware",
                           COMPARE_STEPS["paper-hardware"])
