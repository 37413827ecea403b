"""The stride-map stability certificate (experiments.stability, return_map).

Known answers: an analytic map with known fixed point and eigenvalues (the
Jacobian, Newton and the eigen-decomposition of the certificate), and on the
real closed loop (paper-sim, ID-CLF-QP+F_f) the section's coordinates (lift ∘
project is the identity on Σ) and the restarted map against the run it
restarts (one stride of the continuous run = P of its previous crossing).
"""

import numpy as np
import pytest

from drake_prosthesis.experiments.stability import (
    StabilityOptions,
    jacobian,
    newton_fixed_point,
    regression_jacobian,
    scaled_residual,
)


class _Coords:
    def __init__(self, n):
        self.n = n

    def scales(self):
        return np.concatenate([np.ones(2), np.full(self.n - 2, 10.0)])


class AnalyticMap:
    """P(ξ) = ξ* + A (ξ − ξ*) + c ((ξ − ξ*)·(ξ − ξ*)) 1: fixed point ξ*, ∂P/∂ξ(ξ*) = A."""

    def __init__(self, lam_max: float = 0.9):
        rng = np.random.default_rng(3)
        self.lam = np.array([lam_max, 0.5 + 0.3j, 0.5 - 0.3j, -0.2])
        block = np.zeros((4, 4))
        block[0, 0], block[3, 3] = lam_max, -0.2
        block[1:3, 1:3] = np.array([[0.5, 0.3], [-0.3, 0.5]])
        T = rng.normal(size=(4, 4)) + 3 * np.eye(4)
        self.A = T @ block @ np.linalg.inv(T)
        self.T = T
        self.xi_star = np.array([0.1, -0.2, 1.5, 3.0])
        self.c = 0.05
        self.coords = _Coords(4)

    def __call__(self, xi):
        d = xi - self.xi_star
        return self.xi_star + self.A @ d + self.c * (d @ d) * np.ones(4)


def test_newton_and_jacobian_recover_a_known_fixed_point_and_eigenvalues():
    P = AnalyticMap()
    xi0 = P.xi_star + np.array([0.05, -0.03, 0.2, -0.1])
    options = StabilityOptions(step=1e-4, newton_iterations=12, tolerance=1e-10)
    xi, image, r, it, J, at, _ = newton_fixed_point(P, xi0, P(xi0), options, log=lambda s: None)
    assert r < 1e-10 and np.allclose(xi, P.xi_star, atol=1e-9)
    assert scaled_residual(P, xi, P(xi)) < 1e-10
    assert at == "xi_star"
    lam = np.linalg.eigvals(jacobian(P, xi, options.step))
    assert np.sort_complex(lam) == pytest.approx(np.sort_complex(P.lam), abs=1e-6)
    assert np.abs(lam).max() == pytest.approx(0.9, abs=1e-6)


@pytest.fixture(scope="module")
def closed_loop():
    from drake_prosthesis.experiments.return_map import ReturnMap
    from drake_prosthesis.sim.scenarios import load_scenario
    from drake_prosthesis.sim.simulation import gait_initial_state

    P = ReturnMap(load_scenario("paper-sim", controller="id-clf-qp-ff"))
    q, v, _ = gait_initial_state(P.plant, P.built.gait)
    P.start_state(q, v, None)
    return P, P.advance_strides(2)


def test_section_coordinates_lift_the_crossing_they_project(closed_loop):
    P, crossings = closed_loop
    c = crossings[-1]
    q, v = P.coords.lift(c.xi)
    # On Σ: socket rigid, both soles on the ground, stance sole at rest (to the
    # plant's constraint drift, Baumgarte-held).
    assert P.coords.constraint_residual(c.q, c.v) < 1e-4
    assert P.coords.constraint_residual(q, v) < 1e-10
    assert np.allclose(P.coords.project(q, v, None), c.xi, atol=1e-12)
    m = P.plant.model
    # The solved joint (left_hip) and the base's rates agree with the run's state.
    assert abs(q[m.q_index("left_hip")] - c.q[m.q_index("left_hip")]) < 1e-3
    assert np.allclose(v, c.v, atol=2e-3)


def test_restarted_map_reproduces_the_continuous_stride(closed_loop):
    """P(ξ₁), restarted on Σ (clocks, estimator, held torque reset), against the
    continuous run's next crossing ξ₂: the section state carries the gait."""
    P, (c1, c2) = closed_loop
    image = P(c1.xi)
    scaled = np.abs(image - c2.xi) / P.coords.scales()
    assert scaled.max() < 5e-3, scaled
    assert P.last_crossing.t == pytest.approx(c2.t - c1.t, abs=2e-3)


@pytest.mark.parametrize("lam_max", [0.9, 1.3])
def test_broyden_newton_converges_where_the_chord_stalls(lam_max):
    """Far from ξ* (the quadratic term matters) the chord on ∂P/∂ξ(ξ₀) converges
    linearly; Broyden's secant update reaches the tolerance in fewer map
    evaluations, for a stable and for an unstable (|λ| > 1) fixed point."""
    P = AnalyticMap(lam_max)
    xi0 = P.xi_star + np.array([0.3, -0.2, 1.0, -0.8])
    calls = {}
    for broyden in (False, True):
        counted = _Counted(P)
        options = StabilityOptions(step=1e-4, newton_iterations=8, tolerance=1e-8,
                                   broyden=broyden, polish=0)
        xi, _, r, *_ = newton_fixed_point(counted, xi0, P(xi0), options, log=lambda s: None)
        calls[broyden] = (r, counted.calls)
    r_chord, _ = calls[False]
    r_broyden, _ = calls[True]
    assert r_broyden < 1e-8
    assert r_broyden < r_chord


def test_jacobian_step_noise_is_the_central_difference_second_order_term():
    """For P = ξ* + A d + c (d·d) 1, (P(ξ+he) + P(ξ−he))/2 − P(ξ) = c h² 1 exactly."""
    P = AnalyticMap()
    xi = P.xi_star + np.array([0.01, 0.02, -0.1, 0.3])
    noise = []
    step = 1e-2
    jacobian(P, xi, step, P(xi), noise)
    h = step * P.coords.scales()
    expected = max(0.05 * hi**2 * np.linalg.norm(1 / P.coords.scales()) for hi in h)
    assert noise == [pytest.approx(expected, rel=1e-6)]


class _Counted:
    def __init__(self, P):
        self.P, self.coords, self.calls = P, P.coords, 0

    def __call__(self, xi):
        self.calls += 1
        return self.P(xi)


class RoughMap(AnalyticMap):
    """The analytic map plus a piecewise-constant offset: constant on cells of side
    ``cell`` (scaled units) with a pseudo-random value in ±``size`` per coordinate —
    the shape of a sampled controller's roughness (an impact crossing a tick moves
    the held torque by a period: the map jumps, and is flat between the jumps)."""

    def __init__(self, lam_max: float = 0.9, size: float = 0.02, cell: float = 0.02):
        super().__init__(lam_max)
        self.size, self.cell = size, cell
        self.c = 0.005  # mildly curved: the jumps, not the curvature, are the test
        # An orthogonal change of basis in scaled units: the eigenvalues as
        # sensitive to J's scaled entries as the entries are to the noise (a
        # non-normal A would amplify them).
        block = np.linalg.solve(self.T, self.A @ self.T)
        Q, _ = np.linalg.qr(np.random.default_rng(5).normal(size=(4, 4)))
        S = np.diag(self.coords.scales())
        self.A = S @ Q @ block @ Q.T @ np.linalg.inv(S)

    def __call__(self, xi):
        cell = np.floor(np.asarray(xi) / self.coords.scales() / self.cell).astype(np.int64)
        seed = int(abs(hash(tuple(cell.tolist()))) % (2**32))
        jump = np.random.default_rng(seed).uniform(-1, 1, len(xi)) * self.size
        return super().__call__(xi) + jump * self.coords.scales()


def test_regression_jacobian_recovers_eigenvalues_through_piecewise_constant_noise():
    """At ξ* of a map that jumps by up to 0.02 (scaled) every 0.02: central
    differences at h = 0.01 straddle a jump in every column and their eigenvalues
    are wrong by more than 0.3; the least-squares fit over 48 samples at radius
    0.2 recovers them within 0.05 and its residual measures the jumps."""
    P = RoughMap()
    xi = P.xi_star
    true = np.sort(np.abs(P.lam))
    central = np.sort(np.abs(np.linalg.eigvals(jacobian(P, xi, 1e-2))))
    assert np.abs(central - true).max() > 0.3, central
    info, noise = {}, []
    J = regression_jacobian(P, xi, 0.2, samples=48, seed=1, image=P(xi), noise=noise,
                            info=info)
    lam = np.linalg.eigvals(J)
    assert np.sort(np.abs(lam)) == pytest.approx(true, abs=0.05)
    assert np.sort_complex(lam) == pytest.approx(np.sort_complex(P.lam), abs=0.06)
    # The fit's residual is the jumps' size (uniform in ±0.02 per coordinate: rms
    # 0.02 / √3 each, 4 coordinates), and the fitted P(ξ*) is ξ* within it.
    assert 0.5 * 0.023 < info["fit_residual_rms_scaled"] < 1.5 * 0.023
    assert noise == [info["fit_residual_rms_scaled"]]
    assert info["fitted_residual_scaled"] < 0.03
    lo, _, hi = info["lambda_max_bootstrap_5_50_95"]
    assert lo < 0.9 + 0.05 and hi > 0.9 - 0.05


def test_regression_jacobian_leaves_out_samples_that_fall():
    from drake_prosthesis.experiments.return_map import WalkerFell

    class Falling(AnalyticMap):
        def __call__(self, xi):
            if (xi - self.xi_star)[0] > 0.15:
                raise WalkerFell("fell")
            return super().__call__(xi)

    P = Falling()
    P.c = 0.0  # affine: any cloud that walks gives A exactly
    info = {}
    J = regression_jacobian(P, P.xi_star, 0.2, samples=40, seed=2, info=info)
    assert info["samples_fell"] > 0
    assert info["samples_used"] == 40 - info["samples_fell"]
    assert np.allclose(J, P.A, atol=1e-9)
    assert info["fit_residual_rms_scaled"] < 1e-9


@pytest.mark.parametrize("trust", [np.inf, 0.3])
def test_newton_trust_radius_and_falling_trials_from_a_wrong_cached_jacobian(trust):
    """A cached Jacobian whose dominant eigenvalue is 0.99 where the map's is 0.9
    sends the first Newton step 10x too far (2.5 scaled from 0.2), into a region
    where the stride falls: without a trust radius the fallen trials count as
    failed ones (halved: 2.5, 1.3 fall, 0.6 walks); with a trust radius of 0.3 no
    step is longer and none falls. Either way Broyden's updates reach ξ*."""
    from drake_prosthesis.experiments.return_map import WalkerFell

    class Falling(AnalyticMap):
        def __call__(self, xi):
            if np.linalg.norm((xi - self.xi_star) / self.coords.scales()) > 0.6:
                raise WalkerFell("fell")
            return super().__call__(xi)

    P = Falling()
    lam, V = np.linalg.eig(P.A)
    k = int(np.argmax(np.abs(lam)))
    W = np.linalg.inv(V)
    wrong = P.A + (0.99 - 0.9) * np.real(np.outer(V[:, k], W[k]))
    assert np.abs(np.linalg.eigvals(wrong)).max() == pytest.approx(0.99)
    v = np.real(V[:, k])
    xi0 = P.xi_star + 0.2 * v / np.linalg.norm(v / P.coords.scales())
    options = StabilityOptions(step=1e-4, newton_iterations=12, tolerance=1e-8,
                               max_newton_step=trust, polish=0)
    logs = []
    xi, _, r, *_ = newton_fixed_point(P, xi0, P(xi0), options, log=logs.append,
                                      initial_jacobian=wrong)
    assert r < 1e-8 and np.allclose(xi, P.xi_star, atol=1e-7)
    fell = [s for s in logs if "fell" in s]
    steps = [float(s.split(", step ")[1].split()[0]) if ", step " in s
             else float(s.split(": step ")[1].split()[0]) for s in logs
             if s.startswith("  Newton ") and "step " in s]
    if np.isinf(trust):
        assert len(fell) == 2 and steps[0] > 2.0
    else:
        assert not fell and max(steps) <= trust + 1e-9


def test_continuation_parameter_and_crossing():
    """``set_parameter`` sets a dotted config field (a bad path is a UserError), and
    the crossing of |λ_max| = 1 is interpolated between the two values around it."""
    from drake_prosthesis.common.errors import UserError
    from drake_prosthesis.experiments.continuation import crossing, set_parameter
    from drake_prosthesis.sim.scenarios import load_scenario

    config = load_scenario("paper-sim", controller="id-clf-qp-ff")
    set_parameter(config, "human.kd", 2.5)
    assert config.human.kd == 2.5
    for bad in ("human.kdx", "nothing.kd", "human"):
        with pytest.raises(UserError):
            set_parameter(config, bad, 1.0)
    points = [{"value": 4.0, "lambda_max": 0.8}, {"value": 2.0, "lambda_max": 0.9},
              {"value": 1.0, "lambda_max": 1.1}]
    c = crossing(points)
    assert c["between"] == [2.0, 1.0] and c["value_interpolated"] == pytest.approx(1.5)
    assert crossing(points[:2]) is None


def test_newton_recovers_from_a_cached_jacobian_whose_slow_eigenvalue_is_past_one():
    """A cached slow eigenvalue of 1.01 where the map's is 0.9 reverses Newton's
    step along that mode: halving the reversed step never lowers the residual;
    recomputing the step from the Broyden-updated model after a failed trial (the
    secant along the failed step has the map's slope) turns it around."""
    P = AnalyticMap()
    lam, V = np.linalg.eig(P.A)
    k = int(np.argmax(np.abs(lam)))
    W = np.linalg.inv(V)
    wrong = P.A + (1.01 - 0.9) * np.real(np.outer(V[:, k], W[k]))
    v = np.real(V[:, k])
    xi0 = P.xi_star + 0.2 * v / np.linalg.norm(v / P.coords.scales())
    options = StabilityOptions(step=1e-4, newton_iterations=12, tolerance=1e-8,
                               max_newton_step=0.3, polish=0)
    xi, _, r, *_ = newton_fixed_point(P, xi0, P(xi0), options, log=lambda s: None,
                                      initial_jacobian=wrong)
    assert r < 1e-8 and np.allclose(xi, P.xi_star, atol=1e-7)
