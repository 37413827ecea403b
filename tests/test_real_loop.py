"""The real loop's stride map (experiments.real_loop).

Known answers: an analytic hybrid map with a hidden tick phase (the phase a
restart fixes and the real loop carries) — the regression over its real-loop
strides recovers the eigenvalues, its bootstrap covers them, and its affine
fixed point is the real loop's (the mean over the phase), not the restarted
map's; and on the closed loop (paper-hardware, id-clf-qp-mo-ri) a restart from a
real-loop crossing with its carried state gives the run's next crossing, while
``ReturnMap``'s restart, and the carried restart with its tick phase moved, miss
the stance prior the stride captures and the stride's time.
"""

import numpy as np
import pytest

from drake_prosthesis.experiments.real_loop import real_loop_jacobian


class PhasedMap:
    """ξ_{k+1} = ξ* + A (ξ_k − ξ*) + g(φ_k) s, φ_{k+1} = frac(φ_k + ω + κ ‖ξ_k − ξ*‖):
    a stride map with a hidden phase φ (the tick's, against the strike), which moves by
    a stride's length mod the tick and enters through a sawtooth g(φ) = σ (2φ − 1)
    along s (the first tick at φ holds the last one's torque for φ). Eigenvalues of A:
    λ_max, 0.5 ± 0.3i, −0.2 (scaled coordinates: scales 1, 1, 10, 10)."""

    def __init__(self, lam_max: float = 0.9, sigma: float = 0.02):
        rng = np.random.default_rng(3)
        block = np.zeros((4, 4))
        block[0, 0], block[3, 3] = lam_max, -0.2
        block[1:3, 1:3] = np.array([[0.5, 0.3], [-0.3, 0.5]])
        Q, _ = np.linalg.qr(rng.normal(size=(4, 4)))
        self.scales = np.array([1.0, 1.0, 10.0, 10.0])
        S = np.diag(self.scales)
        self.A = S @ Q @ block @ Q.T @ np.linalg.inv(S)
        self.lam = np.array([lam_max, 0.5 + 0.3j, 0.5 - 0.3j, -0.2])
        self.xi_star = np.array([0.1, -0.2, 1.5, 3.0])
        self.s = np.array([1.0, -0.5, 3.0, 5.0])
        self.sigma, self.omega, self.kappa = sigma, 0.37, 41.0

    def step(self, xi, phi):
        d = xi - self.xi_star
        g = self.sigma * (2 * phi - 1)
        nxt = self.xi_star + self.A @ d + g * self.s
        phi = (phi + self.omega + self.kappa * np.linalg.norm(d / self.scales)) % 1.0
        return nxt, phi

    def walk(self, phi0: float):
        """The real loop from x0 with the carried phase φ0 (a converged crossing's)."""
        def walk(x0, strides):
            xi, phi, out = np.asarray(x0, float), phi0, []
            for _ in range(strides):
                xi, phi = self.step(xi, phi)
                out.append(xi)
            return out, None
        return walk

    def fixed_point(self, mean_g: float) -> np.ndarray:
        """ξ* + (I − A)⁻¹ g s: the restarted map's with g(0), the real loop's mean with E g."""
        return self.xi_star + np.linalg.solve(np.eye(4) - self.A, mean_g * self.s)


def test_real_loop_regression_recovers_the_eigenvalues_through_the_hidden_phase():
    """20 starts at radius 0.2 around the real loop's mean crossing, 5 strides each (the
    phase free): |λ| within 0.05 of 0.9, 0.58, 0.58, 0.2; the bootstrap's 5-95 % range
    contains 0.9 and its 95 % bound is below 1 (seeds 0-4: |λ_max| 0.885-0.913; at seed
    1 the 5-95 % range ends 0.002 below 0.9, a 90 % range); the residual is the sawtooth's size;
    the affine fixed point is the real loop's (E g = 0), not the restarted map's (g(0))."""
    M = PhasedMap()
    centre = M.fixed_point(0.0)
    logs = []
    out = real_loop_jacobian(M.walk(0.3), centre, M.scales, 0.2, 20, 5, seed=0,
                             log=logs.append)
    fit = out["fit"]
    lam = np.sort(np.abs(fit["eigenvalues"]))
    assert lam == pytest.approx(np.sort(np.abs(M.lam)), abs=0.05)
    assert np.abs(np.linalg.eigvals(fit["J"])).max() == pytest.approx(0.9, abs=0.05)
    lo, _, hi = out["bootstrap_5_50_95"]
    assert lo < 0.9 < hi < 1.0
    # the sawtooth along s (scaled): σ |s/scales| / √3 rms
    saw = M.sigma * np.linalg.norm(M.s / M.scales) / np.sqrt(3)
    assert 0.6 * saw < fit["residual_rms_scaled"] < 1.4 * saw
    restarted = M.fixed_point(-M.sigma)  # every restart's first tick at the strike: φ = 0
    real_err = np.linalg.norm((out["affine_fixed_point"] - centre) / M.scales)
    restart_gap = np.linalg.norm((restarted - centre) / M.scales)
    assert real_err < 0.3 * restart_gap, (real_err, restart_gap)
    assert len(logs) == 20 and fit["pairs"] == 100 and fit["groups"] == 20


def test_real_loop_fit_bootstrap_resamples_whole_runs():
    """A run's pairs are resampled together: with six runs that are copies of one run
    (no new information between runs) every bootstrap sample is the same data and the
    bootstrap has no spread; the same rows as six different runs have one."""
    from drake_prosthesis.experiments.real_loop import fit_affine

    M = PhasedMap()
    rng = np.random.default_rng(0)
    Js = np.diag(1 / M.scales) @ M.A @ np.diag(M.scales)
    X0 = rng.normal(size=(8, 4)) * 0.1
    Y0 = X0 @ Js.T + 0.01 * rng.normal(size=(8, 4))
    X, Y = np.tile(X0, (6, 1)), np.tile(Y0, (6, 1))
    copies = fit_affine(X, Y, np.repeat(np.arange(6), 8), M.scales, np.random.default_rng(1))
    assert copies["pairs"] == 48 and copies["groups"] == 6
    assert np.ptp(copies["bootstrap"]) < 1e-9
    once = fit_affine(X0, Y0, np.zeros(8, int), M.scales, np.random.default_rng(1))
    assert np.allclose(copies["J"], once["J"], atol=1e-10)   # copies add no information
    X1 = rng.normal(size=(48, 4)) * 0.1
    Y1 = X1 @ Js.T + 0.01 * rng.normal(size=(48, 4))
    distinct = fit_affine(X1, Y1, np.repeat(np.arange(6), 8), M.scales, np.random.default_rng(1))
    assert np.ptp(distinct["bootstrap"]) > 1e-3


@pytest.fixture(scope="module")
def hardware_run():
    from drake_prosthesis.experiments.real_loop import carried_state
    from drake_prosthesis.experiments.return_map import ReturnMap
    from drake_prosthesis.sim.scenarios import load_scenario
    from drake_prosthesis.sim.simulation import gait_initial_state

    P = ReturnMap(load_scenario("paper-hardware", controller="id-clf-qp-mo-ri"))
    q, v, _ = gait_initial_state(P.plant, P.built.gait)
    P.start_state(q, v, None)
    P.advance_strides(3)
    c0 = P.advance_strides(1)[0]
    s0 = carried_state(P, c0)
    c1 = P.advance_strides(1)[0]
    return P, c0, s0, c1


def _next(P, c0, s0, **kw):
    from drake_prosthesis.experiments.real_loop import restart

    restart(P, c0.xi, s0, **kw)
    return P.advance_strides(1)[0]


def _split_error(P, xi, target):
    """(the plant coordinates' scaled error, the stance prior's) of a crossing."""
    plant, prior = P.coords.split((xi - target) / P.coords.scales())
    return float(np.linalg.norm(plant)), float(np.linalg.norm(prior))


def test_carried_restart_reproduces_the_real_loop_where_the_plain_restart_does_not(
        hardware_run):
    """From the run's 4th crossing (its tick phase 4 ms, the strike on the 1 kHz grid):
    the carried restart (tick phase, held state, QP warm start; the run's own (q, q̇))
    gives the same crossing twice, and the run's next crossing within 0.02 (scaled) in
    the plant's coordinates, within 1 N in the stance prior the stride captures and
    within 0.1 ms. ``ReturnMap``'s restart (every first tick at the strike, all fresh),
    and the carried restart with its tick phase moved by a half tick (2.5 ms), miss the
    captured prior by more than 300 N (0.3 scaled) and the stride time by more than
    0.5 ms; the moved phase misses the plant's coordinates by more than 5 times the
    carried restart (in the plant's coordinates the plain restart is within the real
    loop's own roughness, 0.003-0.04: ``docs/stability.md``)."""
    P, c0, s0, c1 = hardware_run
    assert P.coords.n_prior == 4   # -mo-ri carries the last-stance prior
    carried = _next(P, c0, s0, exact_state=(c0.q, c0.v))
    again = _next(P, c0, s0, exact_state=(c0.q, c0.v))
    assert np.array_equal(carried.xi, again.xi) and carried.t == again.t
    plant, prior = _split_error(P, carried.xi, c1.xi)
    assert plant < 0.02 and prior < 1e-3, (plant, prior)
    assert abs(carried.t - c1.t) < 1e-4
    P._memo.clear()
    plain = P(c0.xi)
    plain_plant, plain_prior = _split_error(P, plain, c1.xi)
    assert plain_prior > 0.3, plain_prior
    assert abs(P.last_crossing.t - (c1.t - c0.t)) > 5e-4
    shifted = _next(P, c0, s0, exact_state=(c0.q, c0.v), phase_shift=2.5e-3)
    shifted_plant, shifted_prior = _split_error(P, shifted.xi, c1.xi)
    assert shifted_prior > 0.3 and abs(shifted.t - c1.t) > 5e-4
    assert shifted_plant > 5 * plant, (shifted_plant, plant)
    print(f"carried {plant:.3g} / {prior:.3g}, plain {plain_plant:.3g} / {plain_prior:.3g}, "
          f"phase moved {shifted_plant:.3g} / {shifted_prior:.3g}")


def test_real_loop_options_refuse_bad_input():
    """One-line UserErrors: no strides per start, a restart check of no strides."""
    from drake_prosthesis.common.errors import UserError
    from drake_prosthesis.experiments.real_loop import check_restart_args
    from drake_prosthesis.experiments.stability import StabilityOptions

    with pytest.raises(UserError, match="real-loop-strides"):
        StabilityOptions(real_loop_strides=0).validate()
    with pytest.raises(UserError, match="restart-check"):
        check_restart_args(0, 2)


def test_carried_restart_is_the_run_to_integrator_accuracy_on_paper_sim():
    """paper-sim -mo-ri (1 kHz prosthesis, a continuous human), the run's 3rd crossing:
    the carried restart from the run's exact state reaches its next crossing within
    1e-5 (scaled; the integrator's accuracy is 1e-5), the plain restart misses it by more
    than 1e-3 (its first tick at the strike, the run's φ after it), and the carried
    restart with the tick phase moved by half a tick by more than 1e-3."""
    from drake_prosthesis.experiments.real_loop import carried_state
    from drake_prosthesis.experiments.return_map import ReturnMap
    from drake_prosthesis.sim.scenarios import load_scenario
    from drake_prosthesis.sim.simulation import gait_initial_state

    P = ReturnMap(load_scenario("paper-sim", controller="id-clf-qp-mo-ri"))
    q, v, _ = gait_initial_state(P.plant, P.built.gait)
    P.start_state(q, v, None)
    P.advance_strides(2)   # the 2nd crossing's strike is on the 1 kHz grid (φ = 0)
    c0 = P.advance_strides(1)[0]
    s0 = carried_state(P, c0)
    c1 = P.advance_strides(1)[0]
    phase = s0.phase(P.config.prosthesis.period_s)
    assert 1e-4 < phase < P.config.prosthesis.period_s - 1e-4, phase
    scales = P.coords.scales()
    carried = _next(P, c0, s0, exact_state=(c0.q, c0.v))
    err = np.linalg.norm((carried.xi - c1.xi) / scales)
    assert err < 1e-5, err
    P.start_state(c0.q, c0.v, None)
    plain = P.advance_strides(1)[0]
    plain_err = np.linalg.norm((plain.xi - c1.xi) / scales)
    assert plain_err > 1e-3, plain_err
    shifted = _next(P, c0, s0, exact_state=(c0.q, c0.v), phase_shift=5e-4)
    shifted_err = np.linalg.norm((shifted.xi - c1.xi) / scales)
    assert shifted_err > 1e-3, shifted_err
    print(f"paper-sim: phase {1e3 * phase:.3f} ms, carried {err:.3g}, plain {plain_err:.3g}, "
          f"phase moved {shifted_err:.3g}")
