"""The knee-ankle flat-foot gait's program (issue 18 item 1): its pieces against the
plant's own flat-foot physics (``plant.flat_foot``), without solving.

* the pinned chain's ground-moment input is the moment of the flat foot's heel and
  toe forces about the sole: with it, the pinned dynamics hold the foot still and
  give the full model's flat-foot accelerations (the signs of the centre of pressure);
* the knot constraint's Jacobian (with the centre-of-pressure rows) by finite differences;
* the impact constraint is the plant's flat-foot impact map.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff

from drake_prosthesis.gait_design.ankle_gait import (
    ANKLE_OUTPUTS,
    KNEE_ANKLE_GAIT_FILE,
    AnkleGaitProblem,
)
from drake_prosthesis.gait_design.mocap import load_human_gait
from drake_prosthesis.gait_design.optimization import human_targets
from drake_prosthesis.plant.constraints import InterfaceConstraint
from drake_prosthesis.plant.dynamics import solve_constrained
from drake_prosthesis.plant.flat_foot import flat_foot_contact
from drake_prosthesis.plant.impact_map import impact_map
from drake_prosthesis.plant.stance_pinned import PIN


@pytest.fixture(scope="module")
def problem():
    return AnkleGaitProblem(load_human_gait())


def _flat_pinned_state(d, rng):
    """A pinned state with the stance foot flat and still (pin q = v = 0)."""
    m = d.model
    q, v = rng.normal(scale=0.3, size=m.nq), rng.normal(size=m.nv)
    q[m.q_index(PIN)] = 0.0
    v[m.plant.GetJointByName(PIN).velocity_start()] = 0.0
    return q, v


def test_ground_moment_input_is_the_flat_foots_heel_and_toe_moment(full, problem):
    names = full.joint_names()
    rng = np.random.default_rng(7)
    for d in problem.domains:
        m = d.model
        side = d.spec.stance_sole.removesuffix("_sole")
        assert m.actuated[:-1] == full.actuator_names() and m.actuated[-1] == PIN
        for _ in range(3):
            q, v = _flat_pinned_state(d, rng)
            u = 40 * rng.normal(size=len(full.actuator_names()))
            qf, vf = m.to_full(names, q, v)
            foot = flat_foot_contact(full, side, full.point_position(qf, d.spec.stance_sole))
            sol = solve_constrained(full, [InterfaceConstraint(), foot], qf, vf, u)
            lam = sol.multiplier("lambda_g")              # heel x, heel z, toe z
            xs = full.point_position(qf, d.spec.stance_sole)[0]
            xh, xt = (full.point_position(qf, p)[0] for p in (foot.heel, foot.toe))
            moment = -(xh - xs) * lam[1] - (xt - xs) * lam[2]   # about +y on the foot
            up = np.append(u, moment)
            t = m.knot_terms(np.concatenate([q, v]), ())
            vdot = np.linalg.solve(t.M, m.B @ up + t.rhs)
            assert abs(vdot[m.plant.GetJointByName(PIN).velocity_start()]) < 1e-8
            for j in ANKLE_OUTPUTS:
                assert vdot[m.plant.GetJointByName(j).velocity_start()] == pytest.approx(
                    sol.vdot[full.v_index(j)], abs=1e-8)
            assert np.allclose(m.ground_force(q, v, up), [lam[0], lam[1] + lam[2]],
                               rtol=1e-9, atol=1e-7)
            # The knot constraint's centre-of-pressure rows read the same sign:
            # −toe F_z ≤ M ≤ heel F_z ⟺ heel ≤ x_cop − x_sole ≤ toe (x_cop = −M / F_z + x_sole).
            x_cop = xs - moment / (lam[1] + lam[2])
            assert x_cop == pytest.approx((xh * lam[1] + xt * lam[2]) / (lam[1] + lam[2]))


def test_held_foot_dynamics_are_the_full_models_flat_foot_dynamics(full, problem):
    """The collocation's dynamics (the stance foot held) and the ground moment that holds
    it against an independent computation: the full model's KKT solve with the plant's
    flat-foot constraint (eq. 1-2), for the same joint torques."""
    from drake_prosthesis.gait_design.ankle_gait import _HeldDynamics
    names = full.joint_names()
    rng = np.random.default_rng(8)
    for d in problem.domains:
        m = d.model
        dyn = _HeldDynamics(m)
        side = d.spec.stance_sole.removesuffix("_sole")
        for _ in range(3):
            q, v = _flat_pinned_state(d, rng)
            u = 40 * rng.normal(size=len(full.actuator_names()))
            qf, vf = m.to_full(names, q, v)
            foot = flat_foot_contact(full, side, full.point_position(qf, d.spec.stance_sole))
            sol = solve_constrained(full, [InterfaceConstraint(), foot], qf, vf, u)
            lam = sol.multiplier("lambda_g")
            xs = full.point_position(qf, d.spec.stance_sole)[0]
            xh, xt = (full.point_position(qf, p)[0] for p in (foot.heel, foot.toe))
            moment = -(xh - xs) * lam[1] - (xt - xs) * lam[2]
            f, _, _, tau, _, _ = dyn(np.concatenate([q, v]))(np.append(u, 0.0))
            assert tau == pytest.approx(moment, abs=1e-7)
            assert f[m.nq + dyn.pin] == 0.0
            for j in ANKLE_OUTPUTS:
                assert f[m.nq + m.plant.GetJointByName(j).velocity_start()] == pytest.approx(
                    sol.vdot[full.v_index(j)], abs=1e-8)


def test_held_foot_collocation_gradients_and_its_pin_rows(problem):
    """HeldFootCollocation's and GroundMomentConstraint's Jacobians by finite differences;
    and why they replace Drake's collocation: with the ground moment holding the foot at
    both knots, Drake's explicit collocation still asks the pin to accelerate at the
    midpoint (the mean of the knots' moments is not the midpoint's)."""
    from drake_prosthesis.gait_design.ankle_gait import HeldFootCollocation, _HeldDynamics
    x0 = problem.prog.GetInitialGuess(problem.prog.decision_variables())
    rng = np.random.default_rng(9)
    d = problem.domains[0]
    m = d.model
    pq, pv = m.q_index(PIN), m.nq + m.plant.GetJointByName(PIN).velocity_start()
    nx, nu = 2 * m.nq, m.B.shape[1]
    checked = 0
    for b in problem.prog.GetAllConstraints():
        c = b.evaluator()
        desc = c.get_description()
        if desc not in ("ps collocation constraint for segment 5 (foot held)",
                        "ps_ground_moment_5"):
            continue
        z = x0[problem.prog.FindDecisionVariableIndices(b.variables())]
        z = z + 0.01 * rng.normal(size=len(z))
        for off in ((1, 1 + nx) if "held" in desc else (0,)):
            z[off + pq] = z[off + pv] = 0.0
        J = ExtractGradient(c.Eval(InitializeAutoDiff(z)))
        Jn = np.array([(c.Eval(z + e) - c.Eval(z - e)) / 2e-6
                       for e in 1e-6 * np.eye(len(z))]).T
        assert np.abs(J - Jn).max() < 1e-6 * max(1.0, np.abs(J).max())
        checked += 1
        if "held" in desc:
            dyn, i_m = _HeldDynamics(m), m.actuated.index(PIN)
            for xo, uo in ((1, 1 + 2 * nx), (1 + nx, 1 + 2 * nx + nu)):
                z[uo + i_m] = dyn(z[xo:xo + nx])(z[uo:uo + nu])[3]
            drake = next(o for o in problem.unscaled_collocation
                         if o.evaluator().get_description().endswith("segment 5"))
            r = drake.evaluator().Eval(z)
            assert abs(r[pv]) > 1.0            # Drake's: the pin accelerates mid-segment
            held = HeldFootCollocation(m)
            assert pv not in held.keep and pq not in held.keep
    assert checked == 2


def test_knot_constraint_gradient_matches_finite_differences(problem):
    x0 = problem.prog.GetInitialGuess(problem.prog.decision_variables())
    rng = np.random.default_rng(5)
    checked = 0
    for b in problem.prog.GetAllConstraints():
        c = b.evaluator()
        if not any(c.get_description().endswith(f"knot_{k}") for k in (0, 6, 12)):
            continue
        z = x0[problem.prog.FindDecisionVariableIndices(b.variables())]
        z = z + 0.01 * rng.normal(size=len(z))
        J = ExtractGradient(c.Eval(InitializeAutoDiff(z)))
        Jn = np.array([(c.Eval(z + e) - c.Eval(z - e)) / 2e-6
                       for e in 1e-6 * np.eye(len(z))]).T
        assert np.abs(J - Jn).max() < 1e-5 * max(1.0, np.abs(J).max())
        checked += 1
    assert checked == 6


def test_impact_constraint_is_the_plants_flat_foot_impact_map(full, problem):
    names = full.joint_names()
    rng = np.random.default_rng(6)
    for a, b in ((problem.domains[0], problem.domains[1]),
                 (problem.domains[1], problem.domains[0])):
        q, v = _flat_pinned_state(a, rng)
        side = b.spec.stance_sole.removesuffix("_sole")
        row, ankle = a.model.swing_pitch_row, a.model.q_index(f"{side}_ankle")
        q[ankle] -= (row @ q) / row[ankle]      # the swing foot level: a flat strike
        assert abs(row @ q) < 1e-12
        qf, vf = a.model.to_full(names, q, v)
        foot = flat_foot_contact(full, side, full.point_position(qf, b.spec.stance_sole))
        res = impact_map(full, [InterfaceConstraint(), foot], qf, vf)
        qb, vb = b.model.from_full(full, qf, res.v_plus)
        assert abs(vb[b.model.plant.GetJointByName(PIN).velocity_start()]) < 1e-10
        lam = res.impulse[res.rows["lambda_g"]]
        xs = full.point_position(qf, b.spec.stance_sole)[0]
        xh, xt = (full.point_position(qf, p)[0] for p in (foot.heel, foot.toe))
        assert np.allclose(qb, problem.position_map(a, b) @ q, atol=1e-12)
        # Heel and toe impulses as the foot's (Λ_x, Λ_z, Λ_M about the sole).
        Lam = [lam[0], lam[1] + lam[2], -(xh - xs) * lam[1] - (xt - xs) * lam[2]]
        z = np.concatenate([q, v, vb, Lam])
        assert np.abs(problem.impact_residual(a, b, z)).max() < 1e-9


# --- the committed knee-ankle gait (models/gait/knee_ankle.yaml) ------------------------
TOL = 1e-6


@pytest.fixture(scope="module")
def knee_ankle_gait():
    from drake_prosthesis.gait.gait_file import load_gait
    if not KNEE_ANKLE_GAIT_FILE.exists():
        pytest.skip("models/gait/knee_ankle.yaml does not exist: the knee-ankle gait has not "
                    "converged (docs/knee_ankle.md)")
    return load_gait(KNEE_ANKLE_GAIT_FILE)


def _feet(side):
    return f"{side}_heel", f"{side}_toe"


def test_knee_ankle_gait_contract_and_flat_foot_guards(full, knee_ankle_gait):
    from drake_prosthesis.gait_design.verification import outputs_on_curve
    from drake_prosthesis.plant.flat_foot import foot_pitch
    gait = knee_ankle_gait
    assert gait.model == full.urdf.name and gait.joint_names == full.joint_names()
    for d in gait.domains:
        assert d.outputs == list(ANKLE_OUTPUTS)
        q, v = np.array(d.guard_q), np.array(d.guard_v)
        stance = d.stance_foot.removesuffix("_sole")
        swing = "left" if stance == "prosthesis" else "prosthesis"
        z0 = full.point_position(q, d.stance_foot)[1]
        for p in _feet(stance):        # the stance foot flat and still
            assert abs(full.point_position(q, p)[1] - z0) < TOL
            assert np.abs(full.point_velocity(q, v, p)).max() < TOL
        for p in _feet(swing):         # the flat-foot strike: heel and toe on the ground
            assert abs(full.point_position(q, p)[1] - z0) < TOL, p
            assert full.point_velocity(q, v, p)[1] < 0.0, p
        assert abs(foot_pitch(full, q, swing)) < TOL
        y, y_dot = outputs_on_curve(full, q, v, d)
        assert np.abs(y).max() < TOL and np.abs(y_dot).max() < TOL


def test_knee_ankle_gait_is_impact_invariant_through_the_plants_flat_foot_impacts(
        full, knee_ankle_gait):
    """Guard state → the hybrid plant's flat-foot impact map → the next domain starts on
    its outputs (y = ẏ = 0 at τ = 0), the trailing foot lifts off, the impulse's centre
    of pressure is on the foot."""
    from drake_prosthesis.gait.phase_variable import phase
    from drake_prosthesis.gait_design.verification import outputs_on_curve
    from drake_prosthesis.plant.hybrid_plant import HumanProsthesisPlant, PlantConfig
    plant = HumanProsthesisPlant(full, PlantConfig(foot="flat"))
    gait = knee_ankle_gait
    for a, b in ((0, 1), (1, 0)):
        da, db = gait.domains[a], gait.domains[b]
        q, v = np.array(da.guard_q), np.array(da.guard_v)
        anchor = full.point_position(q, db.stance_foot)
        res = impact_map(full, plant.constraints(b, anchor), q, v)
        ph = phase(full, q, res.v_plus, db.stance_foot, db.theta_plus, db.theta_minus)
        assert abs(ph.tau) < TOL and ph.tau_dot > 0
        y, y_dot = outputs_on_curve(full, q, res.v_plus, db)
        assert np.abs(y).max() < TOL and np.abs(y_dot).max() < 1e-5
        lam = res.impulse[res.rows["lambda_g"]]        # heel x, heel z, toe z
        assert lam[1] >= -TOL and lam[2] >= -TOL        # no pull: CoP on the foot
        assert abs(lam[0]) <= 0.6 * (lam[1] + lam[2])
        trailing = da.stance_foot.removesuffix("_sole")
        for p in _feet(trailing):
            assert full.point_velocity(q, res.v_plus, p)[1] >= -TOL, p


def test_knee_ankle_gait_follows_the_data_ankle_within_5_deg_rms(knee_ankle_gait):
    """Both ankles' Bézier outputs against the data's ankle angle (τ taken as the
    domain's share of the cycle, as the cost's knots are): RMS ≤ 5°."""
    from drake_prosthesis.gait_design.optimization import DOMAINS
    human = load_human_gait()
    tau = np.linspace(0.0, 1.0, 51)
    for joint in ("prosthesis_ankle", "left_ankle"):
        err = []
        for d, spec in zip(knee_ankle_gait.domains, DOMAINS, strict=True):
            data = human_targets(human, spec, tau, (joint,))[:, 0]
            row = d.outputs.index(joint)
            err.extend(d.curves.evaluate(t)[0][row] - data[k] for k, t in enumerate(tau))
        rms = np.degrees(np.sqrt(np.mean(np.square(err))))
        assert rms <= 5.0, (joint, rms)
