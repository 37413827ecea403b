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
        self.xi_star = np.array([0.1, -0.2, 1.5, 3.0])
        self.coords = _Coords(4)

    def __call__(self, xi):
        d = xi - self.xi_star
        return self.xi_star + self.A @ d + 0.05 * (d @ d) * np.ones(4)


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
