"""Uncertainty (estimator.uncertainty), the known-heading fit, DVL screening and IRLS in fit()."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.linalg import cholesky_banded

from benchmarks.problems import exact_pairs, make_survey, rigid_rms
from estimator import fit, method_preset, noise_draws
from estimator import uncertainty as unc
from estimator.dvl_screen import ScreenConfig, bridge_gaps, bridge_sigma_m, flag_velocity_outliers
from estimator.errors import EstimatorError
from estimator.fit import prepare
from estimator.io import DvlRecord, Survey
from estimator.observations import build_observations
from estimator.outer import outer_search

CLEAN = make_survey()
NOISY = make_survey(nav_error_m=5.0, vel_error_m_s=0.01, dvl_vel_noise_m_s=0.01, seed=3, dvl_rate_hz=1.0)


@given(n=st.integers(3, 40), u=st.integers(0, 6), seed=st.integers(0, 2**16))
def test_band_inverse_diagonals_equal_the_dense_inverse(n, u, seed):
    rng = np.random.default_rng(seed)
    u = min(u, n - 1)
    a = rng.standard_normal((n, n)) * (np.abs(np.subtract.outer(np.arange(n), np.arange(n))) <= u)
    m = a @ a.T + n * np.eye(n)      # SPD with half-bandwidth 2u; keep only the band of m itself
    m = m * (np.abs(np.subtract.outer(np.arange(n), np.arange(n))) <= u) + n * np.eye(n)
    band = np.zeros((u + 1, n))
    for k in range(u + 1):
        band[k, : n - k] = np.diagonal(m, -k)
    diag, sub = unc.band_inverse_diagonals(cholesky_banded(band, lower=True))
    inv = np.linalg.inv(m)
    # m is diagonally dominant (κ ≤ ~10): the band recursion and the dense inverse agree to ≈ κ ε
    # (measured ≤ 1e-15 relative, 1/10⁵ of the tolerance)
    assert np.allclose(diag, np.diagonal(inv), rtol=1e-10, atol=1e-14)
    if n > 1 and u > 0:
        assert np.allclose(sub[:-1], np.diagonal(inv, -1), rtol=1e-9, atol=1e-14)


@pytest.fixture(scope="module")
def noisy_solution():
    config = method_preset("paper")
    pairs = exact_pairs(NOISY, build_observations(NOISY.survey, config.sounding_interval_s).t_s)
    prep = prepare(NOISY.survey, config, pairs)
    psi_basis, problem, search = prep.psi_basis, prep.problem, prep.search
    result = outer_search(search, config, np.zeros(search.n_free))
    return search, result.c_free, psi_basis, problem


def test_sounding_blocks_equal_the_dense_normal_inverse(noisy_solution):
    search, c_free, _, problem = noisy_solution
    sol, _ = search.evaluate(c_free)
    dense = sol.solve_normal(np.eye(problem.n_unknowns))
    blocks, s_inv = unc.normal_inverse_blocks(sol.system)
    want = np.stack([dense[2 * i:2 * i + 2, 2 * i:2 * i + 2] for i in range(problem.n)])
    # selected and full inverse of the same factor: ≈ κ(N) ε ≈ 1e-11 relative (measured ≤ 1e-11,
    # 1/1000 of the tolerance)
    assert np.allclose(blocks, want, rtol=1e-8, atol=1e-12 * np.abs(want).max())
    nb = 2 * problem.n
    assert np.allclose(s_inv, dense[nb:, nb:], rtol=1e-8, atol=1e-12 * np.abs(s_inv).max())


def test_heading_propagation_uses_the_derivative_of_the_inner_solution(noisy_solution, check_derivatives):
    """∂θ*/∂c from the factorisation equals central differences of θ*(c): θ* comes out of a solve,
    so the step and tolerance come from its measured noise and third derivative (conftest.py)."""
    search, c_free, _, _ = noisy_solution
    check = check_derivatives(lambda c: search.evaluate(c)[0].internal_theta,
                              lambda c: search.jacobian_and_dtheta(c)[1], c_free, smooth=1e-2)
    check.assert_agrees("∂θ*/∂c")
    assert check.resolution <= 1e-6          # measured ≈ 4e-8


def test_covariance_adds_the_heading_term_and_is_positive(noisy_solution):
    search, c_free, psi_basis, _ = noisy_solution
    sol, _ = search.evaluate(c_free)
    jac, dtheta = search.jacobian_and_dtheta(c_free)
    with_heading = unc.fit_covariance(sol, jac, dtheta, psi_basis.n_basis, "mu")
    without = unc.fit_covariance(sol, None, None, psi_basis.n_basis, "mu")
    tr_with = np.trace(with_heading.sounding_b_m2, axis1=1, axis2=2)
    tr_without = np.trace(without.sounding_b_m2, axis1=1, axis2=2)
    # the heading term adds ≥ 0.3 m² to traces of ≈ 0.5 m² (measured); 1e-12 m² only absorbs rounding
    assert np.all(tr_with >= tr_without - 1e-12)
    assert tr_with.sum() > tr_without.sum()
    assert np.all(np.linalg.eigvalsh(with_heading.sounding_shape_b_m2) > 0)
    assert with_heading.heading_control_rad2[0, 0] == 0.0       # the gauge ψ(t_1) = 0
    assert np.all(np.linalg.eigvalsh(with_heading.heading_control_rad2[1:, 1:]) > 0)


def test_integrated_correlation_time():
    rng = np.random.default_rng(0)
    white = rng.standard_normal((20000, 2))
    assert unc.integrated_correlation_s(white, 0.2) == pytest.approx(0.2, rel=0.3)
    blocks = np.repeat(rng.standard_normal((2000, 2)), 10, axis=0)    # one draw per 10 rows
    assert unc.integrated_correlation_s(blocks, 0.2) == pytest.approx(2.0, rel=0.25)


def test_estimate_exposes_covariance_and_writes_it(tmp_path):
    est = fit(NOISY.survey, "paper", pairs=exact_pairs(NOISY, build_observations(NOISY.survey, 2.0).t_s))
    assert est.sounding_cov_b_m2.shape == (est.n, 2, 2)
    sig = est.heading_sigma_rad(est.t_s)
    # σ_ψ(t₁) is the gauge's: its variance row is exactly zero, so only rounding (≈ ε σ) is allowed
    assert sig[0] == pytest.approx(0.0, abs=1e-12) and np.all(np.isfinite(sig)) and sig.max() > 0
    from estimator.estimate import read_estimate

    back = read_estimate(est.write_netcdf(tmp_path / "e.nc"))
    assert np.array_equal(back.sounding_shape_cov_b_m2, est.sounding_shape_cov_b_m2)
    assert np.array_equal(back.heading_control_cov_rad2, est.heading_control_cov_rad2)


def test_known_heading_fit_recovers_the_noise_free_map():
    t = np.linspace(0, CLEAN.loop_period_s * 1.3, 4000)
    heading = (t, CLEAN.motion.heading(t), CLEAN.motion.rate(t))
    est = fit(CLEAN.survey, "paper", pairs=exact_pairs(CLEAN, build_observations(CLEAN.survey, 2.0).t_s),
              heading=heading)
    assert rigid_rms(est.sounding_b_m[:, :2], CLEAN.point_b_m[est.ping_index]) < 1e-3
    assert est.diagnostics["heading_source"] == "given"
    bad = (t, np.where(np.arange(t.size) == 7, np.nan, heading[1]), heading[2])
    with pytest.raises(EstimatorError, match=r"heading_rad\[7\] = nan"):
        fit(CLEAN.survey, "paper", heading=bad)


# ---- DVL screening -----------------------------------------------------------------------------
def test_hampel_flags_injected_outliers_only():
    rng = np.random.default_rng(1)
    m = 5000
    vel = np.column_stack([1.5 + 0.1 * np.sin(np.arange(m) / 300), np.zeros(m), np.zeros(m)])
    vel += 0.015 * np.repeat(rng.standard_normal((m // 10, 3)), 10, axis=0)   # block noise
    bad = rng.choice(m, 250, replace=False)
    vel[bad, 0] += 0.15 * rng.choice([-1, 1], bad.size)
    flags, _ = flag_velocity_outliers(vel, 0.015)
    assert flags[bad].mean() >= 0.95
    assert np.delete(flags, bad).mean() <= 0.005


def test_bridge_is_exact_for_a_straight_constant_velocity_run():
    t = np.r_[np.arange(0, 100, 0.2), np.arange(160, 260, 0.2)]
    vel = np.tile([1.5, 0.0, 0.0], (t.size, 1))
    rng_v = np.tile([0.0, 30.0, 0.0], (t.size, 1))
    tb, rb, vb, synthetic, gaps = bridge_gaps(t, rng_v, vel, ScreenConfig())
    assert gaps == [(pytest.approx(99.8), pytest.approx(160.0))]
    assert synthetic.sum() == pytest.approx(300, abs=1) and np.all(np.diff(tb) > 0)
    assert np.allclose(vb, [1.5, 0, 0]) and np.allclose(rb, [0, 30, 0])
    assert bridge_sigma_m(t, vel, 60.0) == pytest.approx(0.0, abs=1e-9)


def _with_dvl(syn_survey, t, rng_v, vel):
    d = syn_survey.dvl
    dvl = DvlRecord(t_s=t, range_v_m=rng_v, vel_v_m_s=vel, noise_model=d.noise_model,
                    displacement_noise_fraction=d.displacement_noise_fraction,
                    velocity_noise_m_s=d.velocity_noise_m_s, range_noise_m=d.range_noise_m)
    return Survey(nav=syn_survey.nav, dvl=dvl)


def test_sentinels_and_duplicates_are_flagged_and_the_map_unchanged():
    d = CLEAN.survey.dvl
    vel, rng_v, t = d.vel_v_m_s.copy(), d.range_v_m.copy(), d.t_s.copy()
    vel[[40, 300]] = -32768.0
    dup = 500
    t2 = np.insert(t, dup + 1, t[dup])
    survey = _with_dvl(CLEAN.survey, t2, np.insert(rng_v, dup + 1, rng_v[dup], axis=0),
                       np.insert(vel, dup + 1, vel[dup], axis=0))
    est = fit(survey, "paper")
    scr = est.diagnostics["screening"]
    assert scr["sentinel_pings"] == [40, 300] and scr["duplicate_time_pings"] == [dup + 1]
    assert 40 not in est.ping_index and dup + 1 not in est.ping_index
    truth = np.insert(CLEAN.point_b_m, dup + 1, CLEAN.point_b_m[dup], axis=0)
    assert np.all(np.isfinite(est.sounding_b_m))
    assert rigid_rms(est.sounding_b_m[:, :2], truth[est.ping_index]) < 0.05


def test_a_dropout_is_bridged_and_a_span_without_data_raises():
    d = CLEAN.survey.dvl
    keep = (d.t_s < 200) | (d.t_s > 240)
    survey = _with_dvl(CLEAN.survey, d.t_s[keep], d.range_v_m[keep], d.vel_v_m_s[keep])
    est = fit(survey, "paper")
    assert len(est.diagnostics["screening"]["bridged_gaps_s"]) == 1
    raw = np.flatnonzero(keep)
    # noise-free, a 40 s gap in a 600 s loop of tight turns: the bridge is off by decimetres at most
    assert rigid_rms(est.sounding_b_m[:, :2], CLEAN.point_b_m[raw[est.ping_index]]) < 0.25
    keep = (d.t_s < 100) | (d.t_s > 500)
    survey = _with_dvl(CLEAN.survey, d.t_s[keep], d.range_v_m[keep], d.vel_v_m_s[keep])
    with pytest.raises(EstimatorError, match="span"):
        fit(survey, method_preset("paper").replace(position_elements=8))


# ---- robust losses in the fit ------------------------------------------------------------------
def test_robust_fit_rejects_false_pairs_and_keeps_the_flags():
    obs = build_observations(NOISY.survey, 2.0)
    pairs = exact_pairs(NOISY, obs.t_s)
    rng = np.random.default_rng(4)
    false = rng.choice(pairs.shape[0], max(2, pairs.shape[0] // 10), replace=False)
    bad = pairs.copy()
    bad[false, 1] = np.clip(bad[false, 1] - 40, 0, obs.n - 2)          # 40 soundings off: far away
    clean = fit(NOISY.survey, "paper", pairs=pairs)
    plain = fit(NOISY.survey, "paper", pairs=bad)
    robust = fit(NOISY.survey, method_preset("paper").replace(**{"robust.loss": "cauchy"}), pairs=bad)
    w_clean = rigid_rms(clean.sounding_b_m[:, :2], NOISY.point_b_m[clean.ping_index])
    w_plain = rigid_rms(plain.sounding_b_m[:, :2], NOISY.point_b_m[plain.ping_index])
    w_robust = rigid_rms(robust.sounding_b_m[:, :2], NOISY.point_b_m[robust.ping_index])
    assert w_plain > 3 * w_clean
    assert w_robust < 1.2 * w_clean
    rejected = robust.flags["A4_rejected"]
    assert rejected[false].all() and rejected.sum() <= false.size + 2
    assert robust.diagnostics["rejected"]["A4_rejected"] == int(rejected.sum())
    assert robust.config.replace(**{"robust.loss": "linear"}) == method_preset("paper")


def test_sampled_covariance_matches_the_analytic_one_for_white_noise():
    """White noise at the fit's own weights: sampling the linearised estimator reproduces
    N⁻¹ + D Σ_c Dᵀ to sampling error; the same seed gives the same covariance."""
    config = method_preset("paper").replace(objectives=("A1", "A2", "A4", "A5"), weights={
        "scheme": "sigma", "sigma_position_m": 5.0, "sigma_velocity_m_s": 0.01, "sigma_loop_m": 0.05,
        "variance_iterations": 0})
    pairs = exact_pairs(NOISY, build_observations(NOISY.survey, 2.0).t_s)
    prep = prepare(NOISY.survey, config, pairs)
    psi_basis, search = prep.psi_basis, prep.search
    c_free = outer_search(search, config, np.zeros(search.n_free)).c_free
    sol, _ = search.evaluate(c_free)
    jac, dtheta = search.jacobian_and_dtheta(c_free)
    analytic = unc.fit_covariance(sol, jac, dtheta, psi_basis.n_basis, "sigma")
    white = unc.NoiseModel(dvl_model="paper", dvl_fraction=0.0, dvl_block_s=1.0, dvl_scale_sigma=0.0,
                           dvl_white_m_s=0.0, ins_position_m=5.0, ins_position_tau_s=1e-9,
                           ins_velocity_m_s=0.01, ins_velocity_tau_s=1e-9)
    sampled = unc.sampled_covariance(search, c_free, white, samples=3000, seed=1)
    a = np.trace(analytic.sounding_shape_b_m2, axis1=1, axis2=2)
    b = np.trace(sampled.sounding_shape_b_m2, axis1=1, axis2=2)
    assert np.median(np.abs(b / a - 1)) < 0.1
    assert abs(b.mean() / a.mean() - 1) < 0.05
    again = unc.sampled_covariance(search, c_free, white, samples=3000, seed=1)
    assert np.array_equal(again.sounding_shape_b_m2, sampled.sounding_shape_b_m2)


def test_stated_ins_error_draws_are_back_smoothed_and_consistent():
    """The stated INS velocity error (Schuler + Gauss–Markov): its integral is the position error,
    zero at the GPS fixes (linear back-smoothing), and the velocity error the position's derivative."""
    t = np.linspace(0.0, 2500.0, 2501)
    noise = unc.NoiseModel(dvl_model="paper", dvl_fraction=0.0, dvl_block_s=1.0, dvl_scale_sigma=0.0,
                           dvl_white_m_s=0.0, ins_position_m=0.0, ins_position_tau_s=1.0,
                           ins_velocity_m_s=0.0, ins_velocity_tau_s=1.0, ins_schuler_velocity_m_s=0.05,
                           ins_gm_velocity_m_s=0.005, ins_gm_tau_s=600.0, gps_t_s=(0.0, 2500.0))
    pos, vel = noise_draws.smoothed_ins_error(np.random.default_rng(3), t, noise, 64)
    assert pos.shape == vel.shape == (t.size, 2, 64)
    # the smoothing line pins the error at the fixes: ≈ ε |pos| ≤ 1e-13 m for |pos| < 200 m; the
    # trapezoid identity holds to ≈ ε |pos| / Δt ≤ 1e-13 m/s
    assert np.abs(pos[[0, -1]]).max() < 1e-9                           # zero at both fixes
    # the position is the trapezoid integral of the velocity (the smoothing line's slope included)
    steps = np.diff(pos, axis=0) / np.diff(t)[:, None, None]
    assert np.abs(steps - 0.5 * (vel[1:] + vel[:-1])).max() < 1e-9
    assert 0.5 < np.abs(pos).max() < 200                                # metres, not mm or km
    # no stated error: nothing drawn
    plain = dataclasses.replace(noise, ins_schuler_velocity_m_s=0.0, ins_gm_velocity_m_s=0.0)
    zero_pos, zero_vel = noise_draws.smoothed_ins_error(np.random.default_rng(3), t, plain, 4)
    assert not zero_pos.any() and not zero_vel.any()


def test_stated_ins_error_widens_the_sampled_covariance():
    """A survey that states its INS velocity error gets a larger predicted map error than one that
    does not (the stated error enters A1 and A2; the fit itself is unchanged)."""
    base = NOISY.survey
    stated = dataclasses.replace(base, nav=dataclasses.replace(
        base.nav, schuler_velocity_m_s=0.5, velocity_error_m_s=0.05, velocity_error_tau_s=60.0))
    config = method_preset("full").replace(**{"sounding_interval_s": 2.0, "uncertainty.samples": 100,
                                              "weights.variance_iterations": 1})
    pairs = exact_pairs(NOISY, build_observations(base, 2.0).t_s)
    plain_est, stated_est = (fit(s, config, pairs=pairs) for s in (base, stated))
    assert np.allclose(plain_est.sounding_b_m, stated_est.sounding_b_m)
    a = np.trace(plain_est.sounding_shape_cov_b_m2, axis1=1, axis2=2).mean()
    b = np.trace(stated_est.sounding_shape_cov_b_m2, axis1=1, axis2=2).mean()
    assert b > 1.2 * a



def test_mu_fit_without_degrees_of_freedom_warns_and_has_no_covariance():
    """A μ-weighted fit with no more rows than unknowns (the baseline on a loop of short overlap:
    few loop-pair rows against two unknowns per sounding) still maps; its covariance, whose
    variance factor r'r / (rows - unknowns) is undefined, is left out with a warning, not a crash."""
    from icesim import simulate
    from icesim.scenario import load

    scenario = load("small").with_overrides({"vehicle.overlap_m": 25.0, "multibeam.enabled": False})
    survey, _ = simulate(scenario, 0)
    config = method_preset("baseline")
    one_pair = fit(survey, config).pairs[:1]  # 2 loop rows + 2 centring rows against 5 extra unknowns
    est = fit(survey, config, pairs=one_pair)
    assert np.all(np.isfinite(est.sounding_b_m))
    assert est.sounding_cov_b_m2 is None
    assert any("no residual degrees of freedom" in w for w in est.diagnostics["warnings"])
