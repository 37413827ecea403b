"""Performance work (issue 15) that must not change the physics or the results.

The plant's fast path (Drake's C++ on the stance-pinned chain) against the eq. 1-3
KKT reference; ``compare`` in parallel against one after another. No timing is
asserted here (benchmarks/ measures it).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import COMPARE_STEPS, random_state
from drake_prosthesis.common.errors import UserError
from drake_prosthesis.plant.constraints import stack
from drake_prosthesis.plant.hybrid_plant import (
    DYNAMICS,
    PNS,
    PS,
    HumanProsthesisPlant,
    PlantConfig,
)


def _on_manifold(model, plant, domain: int, seed: int):
    """A random state of ``domain`` on its constraint manifold (h = 0, J_h q̇ = 0), with the
    stance foot anchored where it is, and random torques and external generalized force."""
    rng = np.random.default_rng(1000 + seed)
    q, v = random_state(model, seed)
    anchor = model.point_position(q, plant.feet[domain])
    J = stack(model, plant.constraints(domain, anchor), q, v).J
    N = np.linalg.svd(J)[2][J.shape[0]:].T          # a basis of J_h's null space
    return q, N @ (N.T @ v), rng.normal(scale=30, size=model.B.shape[1]), \
        rng.normal(scale=10, size=model.nv)


def _plant_answer(plant, q, v, u, domain, external):
    ctx = plant.CreateDefaultContext()
    plant.set_initial_state(ctx, q, v, domain)
    u_r, u_s = plant.model.actuator_split()
    plant.GetInputPort("u_r").FixValue(ctx, u[u_r])
    plant.GetInputPort("u_s").FixValue(ctx, u[u_s])
    if external is not None:
        plant.GetInputPort("external_force").FixValue(ctx, external)
    xdot = plant.EvalTimeDerivatives(ctx).CopyToVector()
    return (xdot[plant.nq:], plant.GetOutputPort("F_f").Eval(ctx),
            plant.GetOutputPort("lambda_g").Eval(ctx))


@pytest.mark.parametrize("config", ["sim", "full"])
@pytest.mark.parametrize("domain", [PS, PNS])
def test_drake_stance_pinned_path_equals_the_eq3_reference(request, config, domain):
    """The plant's fast path (Drake's forward dynamics and joint reactions on the
    stance-pinned chain) gives eq. 1-3's q̈, F_f and λ_g of the KKT reference, on random
    states of the domain, with torques and a push (external generalized force) or not."""
    model = request.getfixturevalue("full_sim" if config == "sim" else "full")
    plants = [HumanProsthesisPlant(model, PlantConfig(dynamics=d)) for d in DYNAMICS]
    for seed in range(4):
        q, v, u, external = _on_manifold(model, plants[0], domain, seed)
        for ext in (None, external):
            drake, reference = (_plant_answer(p, q, v, u, domain, ext) for p in plants)
            for a, b in zip(drake, reference, strict=True):
                assert np.abs(a - b).max() < 1e-8 * max(1.0, np.abs(b).max())
            assert np.abs(reference[1]).max() > 1.0   # F_f is not trivially zero


@pytest.mark.parametrize("which", ["plant's model", "own model", "model-error model"])
def test_human_law_on_the_stance_pinned_path_equals_the_kkt_reference(full_sim, which):
    """The human's feedback-linearizing law with eq. 1-2 from Drake's stance-pinned chain
    (``dynamics="drake"``) gives the u_r, and the affine law u_r = K u_s + k the oracle
    reads, of the law on the KKT system assembled in Python (``"reference"``), to 1e-8, on
    random states of both domains: on the manifold and off it (a random q̇ with the foot
    sliding: the chain's answer is exact whenever the interface is at rest, since the
    base's translation enters neither D, H nor J̇_h q̇). The law's model is the plant's own
    ``PlanarModel``, a model of its own, or a model-error plant's (human 1.2×, prosthesis
    0.8× in mass: the human knows the true body)."""
    from drake_prosthesis.control.human_controller import HumanControlConfig, HumanController
    from drake_prosthesis.gait.gait_file import load_gait
    from drake_prosthesis.models.generation import model_path
    from drake_prosthesis.models.model_error import ModelError, true_plant_params
    from drake_prosthesis.models.params import ModelParams
    from drake_prosthesis.plant.planar_model import PlanarModel

    if which == "model-error model":
        error = ModelError(prosthesis_mass_scale=0.8, human_mass_scale=1.2)
        plant_model = PlanarModel(model_path(true_plant_params(ModelParams(), error),
                                             "human_prosthesis", "sim"))
    else:
        plant_model = full_sim
    plant = HumanProsthesisPlant(plant_model)
    gait, config = load_gait(), HumanControlConfig(rate_hz=0.0)

    def law(dynamics):
        model = plant_model if which == "plant's model" else PlanarModel(plant_model.urdf)
        return HumanController(model, plant.constraints_per_domain(), gait, config, dynamics)

    fast, reference = law("drake"), law("reference")
    assert set(fast._pinned) == {PS, PNS} and not reference._pinned
    rng = np.random.default_rng(7)
    for domain in (PS, PNS):
        for seed in range(6):
            q, v, _, _ = _on_manifold(plant_model, plant, domain, seed)
            if seed % 2:      # off the manifold: the stance foot sliding
                v = random_state(plant_model, seed)[1]
            u_s = rng.normal(scale=30, size=len(fast._s))
            a, b = fast.torque(q, v, u_s, domain)[0], reference.torque(q, v, u_s, domain)[0]
            assert np.abs(a - b).max() <= 1e-8 * max(1.0, np.abs(b).max())
            assert np.abs(b).max() > 1.0
            for x, y in zip(fast.torque_response(q, v, domain),
                            reference.torque_response(q, v, domain), strict=True):
                assert np.abs(x - y).max() <= 1e-8 * max(1.0, np.abs(y).max())
            # q̈ = A u + a itself, every row (the law's outputs do not read the base's
            # translation rows: J_y's columns there are zero)
            for x, y in zip(fast.affine_response(q, v, domain),
                            reference.affine_response(q, v, domain), strict=True):
                assert np.abs(x - y).max() <= 1e-8 * max(1.0, np.abs(y).max())


def test_unknown_human_dynamics_is_a_user_error(full_sim):
    from drake_prosthesis.control.human_controller import HumanControlConfig, HumanController
    from drake_prosthesis.gait.gait_file import load_gait

    plant = HumanProsthesisPlant(full_sim)
    with pytest.raises(UserError, match="dynamics must be one of drake, reference"):
        HumanController(full_sim, plant.constraints_per_domain(), load_gait(),
                        HumanControlConfig(), "fast")


@pytest.mark.parametrize("law", ["id-clf-qp-fest", "id-clf-qp-fest-ri"])
def test_estimator_sharing_the_controllers_model_gives_the_same_logs(monkeypatch, law):
    """The force estimator on the stance QP's own model (reusing its D̄, H̄ of the last
    tick) against the estimator on a model of its own, as before: every log bit for bit
    over 0.3 s of walking (the model memoizes exactly per state)."""
    from drake_prosthesis.control.prosthesis_controller import Diagnostics
    from drake_prosthesis.prosthesis.prosthesis import Prosthesis
    from drake_prosthesis.sim.scenarios import load_scenario
    from drake_prosthesis.sim.simulation import simulate

    config = load_scenario("paper-sim", controller=law, steps=1)
    config.max_sim_time_s = 0.3
    timing = Diagnostics._fields.index("qp_solve_us")  # wall-clock, not state

    def logs():
        out = dict(simulate(config).logs)
        out["diagnostics"] = np.delete(out["diagnostics"], timing, axis=1)
        return out

    shared = logs()
    stance_model = Prosthesis._stance_model
    monkeypatch.setattr(Prosthesis, "_controller_model", Prosthesis._sub)
    monkeypatch.setattr(Prosthesis, "_stance_model", lambda self, gait: (
        setattr(self, "_stance", None), stance_model(self, gait))[1])
    separate = logs()
    assert shared.keys() == separate.keys()
    for key in shared:
        assert np.array_equal(shared[key], separate[key]), key


def test_unknown_tick_mean_truth_is_a_user_error():
    from drake_prosthesis.sim.scenarios import load_scenario

    config = load_scenario("paper-sim")
    config.tick_mean_truth = "sometimes"
    with pytest.raises(UserError, match="tick_mean_truth must be one of auto, on, off"):
        config.validate("")


def test_unknown_plant_dynamics_is_a_user_error():
    with pytest.raises(UserError, match="dynamics must be one of drake, reference"):
        PlantConfig(dynamics="fast").validate("plant.")


#: Summary fields that are wall-clock measurements, not results.
WALL_CLOCK = ("wall_time_s", "real_time_factor", "qp_solve_us_median")


def _results(summary: dict) -> str:
    """The summary as its JSON file holds it (NaN compares equal there), wall clock out."""
    return json.dumps({k: v for k, v in summary.items() if k not in WALL_CLOCK},
                      sort_keys=True)


def test_compare_on_two_workers_gives_the_runs_of_one_after_another(compare_paper_hardware):
    """``compare --workers 2``: every variant's summary and logs as with one worker
    (bit for bit, but for the wall-clock fields), in the same order. One worker's runs
    are those the session's ``compare --scenario paper-hardware --steps 1`` made
    (``conftest.compare_paper_hardware``: ``simulate_variants`` on one worker, then the
    N table's runs, which stay out of this comparison)."""
    from drake_prosthesis.control.prosthesis_controller import Diagnostics
    from drake_prosthesis.experiments.compare import VARIANTS, is_n_variant, simulate_variants

    timing = Diagnostics._fields.index("qp_solve_us")
    serial = {k: r for k, r in compare_paper_hardware.results.items() if not is_n_variant(k)}
    parallel = simulate_variants("paper-hardware", COMPARE_STEPS["paper-hardware"], workers=2,
                                 progress=False)
    assert list(serial) == list(parallel) == list(VARIANTS["paper-hardware"])
    for name, a in serial.items():
        b = parallel[name]
        assert _results(a.summary) == _results(b.summary), name
        assert a.summary["steps_completed"] >= 1 or a.fell
        for key, log in a.logs.items():
            other = b.logs[key]
            if key == "diagnostics":
                log, other = np.delete(log, timing, axis=1), np.delete(other, timing, axis=1)
            assert np.array_equal(log, other), (name, key)


def test_compare_workers_below_one_is_a_user_error():
    from drake_prosthesis.experiments.compare import simulate_variants

    with pytest.raises(UserError, match="--workers must be at least 1"):
        simulate_variants("paper-sim", 1, workers=0, progress=False)


@pytest.fixture(scope="module")
def stance_ticks():
    """The controller's QP objects and 60 stance states, in order, of a 1-step walk."""
    from benchmarks import tick

    return tick.setup(steps=1, max_states=60)


@pytest.mark.parametrize("settings", ["fest", "fest-ri"])
def test_osqp_workspace_gives_the_torque_of_drakes_osqpsolver(stance_ticks, settings):
    """The controller's QP on one persistent OSQP workspace (``osqp-workspace``) against
    Drake's ``OsqpSolver`` on the same program (``drake-osqp``, the reference), on the
    stance states of a short walk, in order, with -fest's OSQP settings and with -fest-ri's
    (``REFLECTED_QP``: rows scaled, a fixed adaptive-ρ interval, ρ_ADMM).

    Restarted as a new workspace every tick (x = y = 0, the initial ρ: the same ADMM on
    the same data): the same torque to 1e-6 wherever OsqpSolver's is within 1e-6 of the
    program's exact optimum u* (Clarabel at 1e-12; at least 90 % of the states), and
    elsewhere no further from it than OsqpSolver is from u* (+1e-6): on a few ticks of
    this ill-conditioned QP (σ = 1e-7) OsqpSolver stops up to 6e-6 (-fest) and 7.5e-5
    (-fest-ri, the last stance tick) short of u*, where the workspace reaches it.
    Warm-started tick after tick, as in the loop: u* to 1e-5 relative (OSQP's
    tolerances are relative, eps_rel = 1e-7, on residuals, not on u; measured on two
    walks ≤ 1.1e-6 of |u*|, 5.7e-5 Nm, as far as OsqpSolver's own torque is from u*)."""
    import dataclasses as dc

    from pydrake.solvers import ClarabelSolver, SolverOptions

    from drake_prosthesis.control.id_clf_qp import IDCLFQP
    from drake_prosthesis.control.prosthesis_controller import REFLECTED_QP

    s = stance_ticks
    base = s.update_qp
    extra = REFLECTED_QP if settings == "fest-ri" else {}
    assert base.weights.backend == "osqp-workspace"      # the controller's default

    def qp(backend):
        return IDCLFQP(base.sub, base.clf, base.u_max,
                       dc.replace(base.weights, backend=backend, **extra))

    warm, cold, reference = qp("osqp-workspace"), qp("osqp-workspace"), qp("drake-osqp")
    assert reference.workspace is None
    exact, tight = ClarabelSolver(), SolverOptions()
    for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas", "tol_ktratio"):
        tight.SetOption(exact.id(), key, 1e-12)
    nv, nu, _ = base.sizes
    agree = 0
    for i in s.inputs:
        expected = reference.solve(i.q, i.v, s.gait, i.force)
        optimum = exact.Solve(reference.prog, None, tight)   # the program holds this tick
        assert optimum.is_success()
        got = warm.solve(i.q, i.v, s.gait, i.force)
        cold.workspace.reset()
        restarted = cold.solve(i.q, i.v, s.gait, i.force)
        assert expected.success and got.success and restarted.success
        u_star = optimum.get_x_val()[nv:nv + nu]
        off = np.abs(expected.u - u_star).max()          # OsqpSolver's own error
        agree += off <= 1e-6
        np.testing.assert_allclose(restarted.u, expected.u, rtol=0, atol=1e-6 + off)
        np.testing.assert_allclose(got.u, u_star, rtol=1e-5, atol=1e-6)
    assert len(s.inputs) >= 50 and agree >= 0.9 * len(s.inputs)


@pytest.mark.parametrize("stance, systems, mid_tick, rate_hz, tick_mean", [
    ("pd", set(), False, 1000.0, "auto"),
    ("id-clf-qp-ff", {"force_truth", "true_state"}, False, 1000.0, "auto"),
    ("id-clf-qp-fest-ri", {"force_truth", "true_state"}, True, 1000.0, "auto"),
    ("id-clf-qp-fest", {"force_truth", "true_state"}, True, 5000.0, "auto"),
    ("id-clf-qp-fest", {"force_truth", "true_state"}, False, 20000.0, "auto"),
    ("id-clf-qp-fest", {"force_truth", "true_state"}, True, 20000.0, "on"),
    ("id-clf-qp-fest-ri", {"force_truth", "true_state"}, False, 1000.0, "off"),
])
def test_force_truth_tap_only_where_a_metric_reads_it(stance, systems, mid_tick, rate_hz,
                                                      tick_mean):
    """The true-force tap (and its ideal sensors) only for a QP stance law, whose
    ``force_estimate_nrmse`` reads it; its mid-tick sample (a periodic event every tick)
    only for an estimated-force law (``force_estimate_nrmse_tick_mean``), and there as
    ``tick_mean_truth`` asks ("auto": up to 5 kHz). The exact-F_f oracle only where a law
    asks for it: paper-sim's swing law does, for every stance law."""
    from drake_prosthesis.sim.diagram import TICK_LOGS, build_diagram
    from drake_prosthesis.sim.scenarios import load_scenario

    config = load_scenario("paper-sim", controller=stance)
    config.prosthesis.rate_hz, config.tick_mean_truth = rate_hz, tick_mean
    built = build_diagram(config)
    names = {s.get_name() for s in built.diagram.GetSystems()}
    assert names & {"force_truth", "true_state"} == systems
    assert "interaction_force_oracle" in names
    logged = {k for k in TICK_LOGS if k.startswith("force_truth")} & set(built.loggers)
    expected = ({"force_truth.joint_space_force"} if systems else set()) | (
        {"force_truth.tick_mid_force"} if mid_tick else set())
    assert logged == expected


def test_ctrl_c_during_an_osqp_workspace_solve_reaches_python():
    """OSQP catches SIGINT inside its solve ("Solver interrupted") and returns; the
    workspace hands it back as KeyboardInterrupt, so Ctrl-C stops a run wherever it
    lands (the simulation stops cleanly on KeyboardInterrupt). A problem whose solves
    are most of the loop's time: the signal lands inside one."""
    import os
    import signal
    import threading
    import time

    from pydrake.solvers import MathematicalProgram

    from drake_prosthesis.control.osqp_workspace import OsqpWorkspace

    n, rng = 300, np.random.default_rng(0)
    M = rng.standard_normal((n, n))
    prog = MathematicalProgram()
    x = prog.NewContinuousVariables(n)
    prog.AddQuadraticCost(M @ M.T + n * np.eye(n), rng.standard_normal(n), x, is_convex=True)
    prog.AddLinearConstraint(rng.standard_normal((n, n)), -np.ones(n), np.ones(n), x)
    ws = OsqpWorkspace(prog, {"eps_abs": 1e-12, "eps_rel": 1e-12, "max_iter": 4000,
                              "verbose": False})
    timer = threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        while time.monotonic() - t0 < 3.0:
            ws.solve(warm=False)
    timer.join()
