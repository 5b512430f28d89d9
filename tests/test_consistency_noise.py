"""Honest uncertainty (issue 18 point 4): the noise the sampled covariance draws is the noise the
survey states, each part as what it is (estimator.noise_draws, estimator.weights.stated_noise_model,
icesim.nav.grade_stated), and the NEES spread of the draws (estimator.noise_draws.draw_nees_quantiles)."""

import dataclasses
import math
import re

import numpy as np
import pytest

from estimator import noise_draws
from estimator import uncertainty as unc
from estimator.errors import EstimatorError, SurveyError
from estimator.io import NavRecord

K = 4000  # draws: a sample variance has relative σ √(2/K_eff)


def _noise(**kw):
    base = dict(dvl_model="paper", dvl_fraction=0.0, dvl_block_s=1.0, dvl_scale_sigma=0.0,
                dvl_white_m_s=0.0, ins_position_m=0.0, ins_position_tau_s=1.0, ins_velocity_m_s=0.0,
                ins_velocity_tau_s=1.0)
    return unc.NoiseModel(**(base | kw))


def test_second_order_gauss_markov_has_its_variance_and_autocorrelation():
    """σ² at every time and ρ(Δ) = (1 + Δ/τ) e^(−Δ/τ) (the smooth process), on an uneven clock."""
    tau = 50.0
    t = np.cumsum(np.r_[0.0, np.random.default_rng(0).uniform(1.0, 9.0, 80)])
    x = noise_draws.gm2_draws(np.random.default_rng(1), t, 0.3, tau, K)     # (n, 2, K)
    var = (x**2).mean(axis=2)                                               # per time and axis
    # each of the 2n variances has relative σ √(2/K) = 2.2 %; 5σ
    assert np.abs(var / 0.09 - 1).max() < 5 * math.sqrt(2 / K)
    for j in (10, 25, 40):
        lag = t[j:] - t[:-j]
        rho = (x[j:] * x[:-j]).mean(axis=2).mean(axis=1) / 0.09
        want = (1 + lag / tau) * np.exp(-lag / tau)
        # a correlation estimate's σ ≤ 1/√K = 1.6 % per lag and axis, averaged over 2 axes; 5σ
        assert np.abs(rho - want).max() < 5 / math.sqrt(2 * K)
    # the first-order process of the same pole is far rougher: its ρ(Δ) = e^(−Δ/τ) < the smooth one
    y = noise_draws.ar1_draws(np.random.default_rng(1), t, 0.3, tau, K)
    lag = t[1:] - t[:-1]
    assert (y[1:] * y[:-1]).mean() / 0.09 < ((1 + lag / tau) * np.exp(-lag / tau)).mean() - 0.005


def test_aiding_scale_factor_draws_a_scaled_back_smoothed_path():
    """The aiding velocity's scale factor: one s per draw times the vehicle's velocity, so the
    position error is s × the vehicle's path less the smoothing line (zero at both fixes)."""
    t = np.linspace(0.0, 1000.0, 501)
    vel = np.stack([1.5 * np.cos(t / 150.0), 1.5 * np.sin(t / 150.0)], axis=1)
    noise = _noise(ins_scale_sigma=0.002, vehicle_vel_ned_m_s=vel, gps_t_s=(0.0, 1000.0))
    k = 800
    pos, dvel = noise_draws.smoothed_ins_error(np.random.default_rng(2), t, noise, k)
    path = np.zeros_like(vel)
    path[1:] = np.cumsum(0.5 * (vel[1:] + vel[:-1]) * np.diff(t)[:, None], axis=0)
    smoothed = path - (t / 1000.0)[:, None] * path[-1]
    s = dvel[0, 0] / (vel[0, 0] - path[-1, 0] / 1000.0)          # (K,) the drawn scale factors
    # the velocity error is s (v − the smoothing line's slope), to rounding
    np.testing.assert_allclose(dvel, s[None, None, :] * (vel - path[-1] / 1000.0)[:, :, None], atol=1e-12)
    # every draw is s_k × the same back-smoothed path (rank one), to rounding (ε × 1 km)
    np.testing.assert_allclose(pos, s[None, None, :] * smoothed[:, :, None], atol=1e-9)
    # s has the stated σ: relative σ of a sample σ is 1/√(2k) = 2.5 %; 5σ
    assert abs(s.std() / 0.002 - 1) < 5 / math.sqrt(2 * k)
    # a survey that states no scale factor draws exactly as before (nothing new drawn)
    a = noise_draws.smoothed_ins_error(np.random.default_rng(2), t, _noise(ins_gm_velocity_m_s=0.01), 8)
    b = noise_draws.smoothed_ins_error(np.random.default_rng(2), t, _noise(
        ins_gm_velocity_m_s=0.01, ins_scale_sigma=0.0, vehicle_vel_ned_m_s=vel), 8)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_nees_quantiles_of_the_draws_follow_the_correlation_of_the_errors():
    """Independent errors per sounding: the map's mean NEES is ≈ 2 in every draw. One error shared
    by every sounding: it is a χ²₂ (median 2 ln 2, 5 % and 95 % points 0.103 and 5.99)."""
    rng = np.random.default_rng(4)
    n = 500
    cov = np.tile(np.diag([0.04, 0.01]), (n, 1, 1))
    scale = np.sqrt(np.array([0.04, 0.01]))[None, :, None]
    white = scale * rng.standard_normal((n, 2, K))
    q = noise_draws.draw_nees_quantiles(white, cov)
    # the mean of 2n unit χ²₁ / n: σ = √(4/n) ≈ 0.09; the 5–95 % points lie within 2 ± 2σ
    assert 2 - 2.5 * math.sqrt(4 / n) < q["p05"] < q["p50"] < q["p95"] < 2 + 2.5 * math.sqrt(4 / n)
    shared = np.repeat(scale * rng.standard_normal((1, 2, K)), n, axis=0)
    q = noise_draws.draw_nees_quantiles(shared, cov)
    # a quantile of K draws: σ ≈ √(p(1−p)/K) / density; generous 15 % on each
    assert q["p50"] == pytest.approx(2 * math.log(2), rel=0.15)
    assert q["p05"] == pytest.approx(-2 * math.log(0.95), rel=0.15)
    assert q["p95"] == pytest.approx(-2 * math.log(0.05), rel=0.15)
    assert noise_draws.draw_nees_quantiles(white[:, :, :1], cov) is None


def test_unknown_noise_source_is_refused():
    with pytest.raises(EstimatorError, match=r"unknown noise source.*'gps'"):
        unc.sampled_covariance(None, np.zeros(0), _noise(), samples=2, sources=("dvl", "gps"))


def _nav(**kw):
    t = np.arange(3.0)
    return NavRecord(t_s=t, pos_ned_m=np.zeros((3, 3)), vel_ned_m_s=np.zeros((3, 3)),
                     rpy_rad=np.zeros((3, 3)), **kw)


@pytest.mark.parametrize("bad", [0, 3, 1.5, True, "2"])
def test_nav_record_refuses_a_bad_gauss_markov_order(bad):
    with pytest.raises(SurveyError, match=re.escape(f"nav.velocity_error_order = {bad!r}")):
        _nav(velocity_error_order=bad)
    with pytest.raises(SurveyError, match=r"nav\.velocity_scale_sigma"):
        _nav(velocity_scale_sigma=-0.1)
    assert _nav(velocity_error_order=np.int64(2)).velocity_error_order == 2


def test_grade_survey_states_each_part_and_the_fit_draws_it(tmp_path):
    """A grade survey states the current's σ, integral time scale and order, and the aiding scale
    factor; they round-trip the NetCDF file; the noise model draws the second-order process with
    the pole's time (half the integral scale) and the scale factor. An old survey that states
    neither gets the first-order process of before."""
    from estimator.io import read_survey, write_survey
    from estimator.observations import build_observations
    from estimator.weights import stated_noise_model
    from icesim import simulate
    from icesim.ins_grades import grade
    from icesim.scenario import load

    scenario = load("small").with_overrides({"multibeam.enabled": False, "nav.current_model": "gm2",
                                             "nav.current_sigma_m_s": 0.03})
    survey, _ = simulate(scenario, 0)
    nav = survey.nav
    assert nav.velocity_error_order == 2 and nav.velocity_error_m_s == 0.03
    assert nav.velocity_error_tau_s == 2 * scenario.nav.current_correlation_s
    assert nav.velocity_scale_sigma == grade(scenario.nav.grade).water_track_scale
    back = read_survey(write_survey(survey, tmp_path / "s.nc")).nav
    assert (back.velocity_error_order, back.velocity_scale_sigma) == (2, nav.velocity_scale_sigma)

    obs = build_observations(survey, 2.0)

    @dataclasses.dataclass
    class Sol:                      # what stated_noise_model reads of a solution: its residuals
        rows: dict
        residual: np.ndarray

    n = obs.n
    sol = Sol({"A1": slice(0, 2 * n), "A2": slice(2 * n, 4 * n)},
              np.random.default_rng(0).standard_normal(4 * n))
    weights = dataclasses.make_dataclass("W", ["w1", "w2"])(np.ones(n), np.ones(n))
    noise = stated_noise_model(survey, obs, sol, weights)
    assert noise.ins_gm_order == 2 and noise.ins_gm_tau_s == scenario.nav.current_correlation_s
    assert noise.ins_scale_sigma == nav.velocity_scale_sigma
    assert noise.vehicle_vel_ned_m_s.shape == (n, 2)
    old = dataclasses.replace(survey, nav=dataclasses.replace(nav, velocity_error_order=None,
                                                              velocity_scale_sigma=None))
    noise = stated_noise_model(old, obs, sol, weights)
    assert noise.ins_gm_order == 1 and noise.ins_gm_tau_s == nav.velocity_error_tau_s
    assert noise.ins_scale_sigma == 0.0 and noise.vehicle_vel_ned_m_s is None


def test_ins_check_compares_the_realised_error_with_the_statement():
    """experiments.ins_check: the realised unfollowed INS error, and the statements' draws; the
    first-order statement of the old survey is far rougher than the smooth current it described."""
    from experiments import ins_check

    (row,) = ins_check.check("small", [0], draws=40)
    assert 0 < row["actual_unfollowed_m"] < row["actual_m"]
    assert 0 < row["stated_unfollowed_m"] < row["old_unfollowed_m"]
    assert "| RMS |" in ins_check.markdown([row])
    assert ins_check.entry(["--elements", "0"]) == 2
