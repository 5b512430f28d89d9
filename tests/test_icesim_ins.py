"""The INS error models (icesim.nav, icesim.ins_grades): the legacy model unchanged when a scenario
sets a legacy key, the grade model's loop and statistics, what the survey states, the switches."""

from __future__ import annotations

import math

import numpy as np
import pytest

from icesim.ins_grades import GRADES, grade
from icesim.nav import (
    aided_loop,
    draw_grade_error,
    draw_nav_error,
    gauss_markov,
    grade_stated,
    make_nav_record,
    path_length_m,
)
from icesim.scenario import ScenarioError, from_toml, preset
from icesim.simulate import simulate, streams


def _small(**nav):
    overrides = {f"nav.{k}": v for k, v in nav.items()}
    return preset("small").with_overrides({"multibeam.enabled": False, **overrides})


def test_model_resolution_and_validation():
    assert preset("small").nav.resolved_model == "grade"
    for key, value in (("drift_fraction", 0.035), ("schuler_ratio", 1.0), ("random_error_ratio", 0.1),
                       ("error_correlation_s", 600.0)):
        assert _small(**{key: value}).nav.resolved_model == "legacy"
    assert _small(model="legacy").nav.legacy_drift_fraction == 0.035
    with pytest.raises(ScenarioError, match=r"nav\.drift_fraction.*legacy"):
        _small(model="grade", drift_fraction=0.02)
    with pytest.raises(ScenarioError, match=r"'nav\.grade' = 'nope'"):
        _small(grade="nope")
    with pytest.raises(ScenarioError, match=r"'nav\.model' = 'kalman'"):
        _small(model="kalman")
    with pytest.raises(ScenarioError, match=r"'nav\.current_model' = 'gm3'"):
        _small(current_model="gm3")
    with pytest.raises(ScenarioError, match=r"nav\.current_sigma_m_s"):
        _small(current_sigma_m_s=-1.0)
    # None ("not set") is left out of the TOML, and the round trip keeps the model
    for sc in (_small(), _small(drift_fraction=0.02)):
        text = sc.to_toml()
        assert ("drift_fraction" in text) == (sc.nav.drift_fraction is not None)
        assert from_toml(text).nav == sc.nav


def test_legacy_model_runs_exactly_as_before_when_a_toml_sets_drift_fraction():
    """A TOML written for the old code (it sets nav.drift_fraction) simulates today's INS error
    bit for bit: the same draws from the nav stream, the true attitude recorded."""
    sc = from_toml('[nav]\ndrift_fraction = 0.035\n[multibeam]\nenabled = false\n', base="small")
    survey, truth = simulate(sc, 3)
    t = survey.nav.t_s
    rng = streams(3)["nav"]
    distance = path_length_m(t, truth.vehicle_vel_ned_m_s)
    err = draw_nav_error(t, distance, 0.035, rng, schuler_ratio=1.0, random_error_ratio=0.1,
                         correlation_s=600.0)
    ref = make_nav_record(t, truth.vehicle_pos_ned_m, truth.vehicle_vel_ned_m_s, truth.vehicle_rpy_rad,
                          err, 0.035)
    np.testing.assert_array_equal(survey.nav.pos_ned_m, ref.pos_ned_m)
    np.testing.assert_array_equal(survey.nav.vel_ned_m_s, ref.vel_ned_m_s)
    np.testing.assert_array_equal(survey.nav.rpy_rad, truth.vehicle_rpy_rad)
    raw_end = np.linalg.norm(survey.nav.pos_raw_ned_m[-1] - truth.vehicle_pos_ned_m[-1])
    assert raw_end == pytest.approx(0.035 * distance, rel=1e-9)
    # the statement is nominal: drift × nominal speed, not the drawn (rescaled) amplitude
    assert survey.nav.schuler_velocity_m_s == pytest.approx(0.035 * sc.vehicle.speed_m_s)
    assert survey.nav.schuler_velocity_m_s != pytest.approx(err.schuler_velocity_m_s, rel=1e-6)


@pytest.mark.parametrize("legacy", [False, True])
def test_stated_nav_is_identical_across_seeds(legacy):
    sc = _small(drift_fraction=0.02) if legacy else _small(grade="kvh1775")
    names = ("drift_fraction", "schuler_velocity_m_s", "velocity_error_m_s", "velocity_error_tau_s",
             "ins_grade", "heading_sigma_rad", "heading_drift_rad_s")
    navs = [simulate(sc, seed)[0].nav for seed in (0, 1)]
    assert [getattr(navs[0], n) for n in names] == [getattr(navs[1], n) for n in names]
    assert not np.array_equal(navs[0].pos_ned_m, navs[1].pos_ned_m)
    if not legacy:
        assert navs[0].ins_grade == "kvh1775"
        assert navs[0].heading_sigma_rad == pytest.approx(GRADES["kvh1775"].heading_sigma_rad(70.0))


def test_aided_loop_is_critically_damped_with_unit_dc_gain():
    tau, dt = 20.0, 0.1
    phi, gamma = aided_loop(tau, dt)
    # a triple pole at exp(−dt/τ): the characteristic polynomial is (z − p)³ (its roots are
    # ill-conditioned, its coefficients are not: 1e-12 is rounding of expm on O(1) entries)
    p = math.exp(-dt / tau)
    np.testing.assert_allclose(np.poly(phi), [1.0, -3 * p, 3 * p * p, -p**3], atol=1e-12)
    # a constant aiding error e_a passes to the velocity error exactly (steady state, DC gain 1),
    # an accelerometer bias is held by the tilt φ = b_a / g with no velocity error
    for u, want in (([0.01, 0.0, 0.0], 0.01), ([0.0, 5e-4, 0.0], 0.0)):
        x = np.linalg.solve(np.eye(3) - phi, gamma @ np.array(u))
        assert x[0] == pytest.approx(want, abs=1e-12)
    x = np.linalg.solve(np.eye(3) - phi, gamma @ np.array([0.0, 5e-4, 0.0]))
    assert x[1] == pytest.approx(5e-4 / 9.80665, rel=1e-9)


def test_heading_error_statistics_follow_the_grade():
    """δψ(0) ~ N(0, heading σ sec lat); δψ(T) − δψ(0) = ε_z T + ARW walk: their sample σ's over
    N draws match within 4 standard errors (σ √(1/(2N)))."""
    g = grade("hg1700")
    t = np.arange(0.0, 600.0, 5.0)
    vel = np.zeros((t.size, 3))
    vel[:, 0] = 1.5
    n = 150
    d0, dd = np.empty(n), np.empty(n)
    for k in range(n):
        err = draw_grade_error(t, vel, g, np.random.default_rng(k), latitude_deg=60.0)
        d0[k] = err.heading_err_rad[0]
        dd[k] = err.heading_err_rad[-1] - err.heading_err_rad[0]
    big_t = t[-1]
    want0 = math.radians(g.heading_deg) / math.cos(math.radians(60.0))
    want_d = math.hypot(g.gyro_bias_rad_s * big_t, g.arw_rad_rt_s * math.sqrt(big_t))
    tol = 4 / math.sqrt(2 * n)
    assert np.std(d0) == pytest.approx(want0, rel=tol)
    assert np.std(dd) == pytest.approx(want_d, rel=tol)


def test_heading_error_rotates_the_aided_velocity():
    """With every other error source negligible, the velocity error follows δψ J v (the loop
    passes the aiding error at DC): east error ≈ δψ v_north for a vehicle heading north."""
    g = grade("hg1700")
    t = np.arange(0.0, 300.0, 0.1)
    vel = np.zeros((t.size, 3))
    vel[:, 0] = 1.5
    err = draw_grade_error(t, vel, g, np.random.default_rng(1), current_sigma_m_s=0.0)
    late = t >= 100.0
    # 100-s block means: the water-track noise averages to σ_wt / √100 s; the loop's lag
    # (≈ 3τ dδψ/dt v ≈ 1e-6 m/s) is negligible; the scale error lies along north. Within 4σ.
    got = err.vel_err_ned_m_s[late, 1].reshape(-1, 1000).mean(axis=1)
    want = (err.heading_err_rad[late] * 1.5).reshape(-1, 1000).mean(axis=1)
    np.testing.assert_allclose(got, want, atol=4 * g.water_track_noise_m_s / 10.0)
    assert np.abs(want).min() > 0.01


def test_grade_survey_position_velocity_and_attitude():
    sc = _small(grade="hg1700")
    survey, truth = simulate(sc, 5)
    nav = survey.nav
    err = nav.pos_ned_m - truth.vehicle_pos_ned_m
    assert np.abs(err[[0, -1]]).max() < 1e-9          # exact fixes (rounding: measured 0)
    assert np.abs(err[:, :2]).max() > 0.1
    dv = nav.vel_ned_m_s - truth.vehicle_vel_ned_m_s
    steps = 0.5 * (dv[1:] + dv[:-1]) * np.diff(nav.t_s)[:, None]
    integ = np.concatenate([[np.zeros(3)], np.cumsum(steps, axis=0)])
    np.testing.assert_allclose(integ, err, atol=1e-8)  # trapezoid of the same samples: rounding
    yaw_err = np.angle(np.exp(1j * (nav.yaw_rad - truth.vehicle_rpy_rad[:, 2])))
    bound = 6 * math.hypot(nav.heading_sigma_rad, nav.heading_drift_rad_s * nav.t_s[-1])
    assert 0 < np.abs(yaw_err).max() < bound
    off, _ = simulate(sc.with_overrides({"nav.attitude_error": False}), 5)
    np.testing.assert_array_equal(off.nav.rpy_rad, truth.vehicle_rpy_rad)
    # a perfect heading: the same draws without δψ (the rest of the error is unchanged)
    ref = draw_grade_error(nav.t_s, truth.vehicle_vel_ned_m_s, grade("hg1700"), streams(5)["nav"],
                           current_sigma_m_s=sc.nav.current_sigma_m_s, current_order=2,
                           current_correlation_s=sc.nav.current_correlation_s, heading_error=False)
    assert not ref.heading_err_rad.any()
    end = ref.pos_err_ned_m[-1]
    frac = ((nav.t_s - nav.t_s[0]) / (nav.t_s[-1] - nav.t_s[0]))[:, None]
    np.testing.assert_allclose(off.nav.pos_ned_m, truth.vehicle_pos_ned_m + ref.pos_err_ned_m - frac * end,
                               atol=1e-9)
    clean, clean_truth = simulate(sc, 5, noise_free=True)
    np.testing.assert_array_equal(clean.nav.pos_ned_m, clean_truth.vehicle_pos_ned_m)
    np.testing.assert_array_equal(clean.nav.rpy_rad, clean_truth.vehicle_rpy_rad)
    assert clean.nav.ins_grade == "hg1700"


def test_stated_grade_figures_are_nominal():
    g = grade("phins")
    s0 = grade_stated(g, 1.5, 70.0, 0.0, 1800.0)
    s1 = grade_stated(g, 1.5, 70.0, 0.02, 1800.0)
    assert s0.schuler_velocity_m_s == 0.0 and s0.velocity_error_tau_s == 1800.0
    # each part as what it is: the current's Gauss-Markov sigma and order, the aiding scale factor
    assert s0.velocity_error_m_s == 0.0 and s1.velocity_error_m_s == 0.02
    assert s1.velocity_error_order == 1 and s1.velocity_scale_sigma == g.water_track_scale
    assert grade_stated(g, 1.5, 70.0, 0.02, 1800.0, 2).velocity_error_order == 2
    # the drift fraction: all parts together, sqrt(2) sigma_all / v
    heading = g.heading_sigma_rad(70.0)
    sigma_all = math.sqrt(0.02**2 + 0.5 * (g.water_track_scale * 1.5) ** 2 + 0.5 * (heading * 1.5) ** 2)
    assert s1.drift_fraction == pytest.approx(math.sqrt(2) * sigma_all / 1.5)


def test_new_nav_fields_round_trip_netcdf(tmp_path):
    from estimator.io import read_survey, write_survey

    survey, _ = simulate(_small(grade="kvh1775"), 0)
    back = read_survey(write_survey(survey, tmp_path / "s.nc"))
    for name in ("ins_grade", "heading_sigma_rad", "heading_drift_rad_s", "drift_fraction",
                 "velocity_error_m_s", "schuler_velocity_m_s"):
        assert getattr(back.nav, name) == getattr(survey.nav, name)
    np.testing.assert_array_equal(back.nav.rpy_rad, survey.nav.rpy_rad)


@pytest.mark.parametrize(("order", "rho"), [(1, math.exp(-1.0)), (2, 2 * math.exp(-1.0))])
def test_current_gauss_markov_is_stationary_with_its_autocorrelation(order, rho):
    """Unit σ at the first and the last sample, and the autocorrelation at lag τ of the
    continuous process (order 1: e⁻¹; order 2: (1 + 1) e⁻¹), over N = 4000 paths: within 4
    standard errors (σ: √(1/(2N)); a correlation: ≈ √((1 + ρ²)/N))."""
    rng = np.random.default_rng(0)
    n_paths, tau, dt = 4000, 50.0, 1.0
    z = gauss_markov(rng.standard_normal((300, n_paths)), rng.standard_normal(n_paths), dt, tau, order)
    tol = 4 * math.sqrt(1 / (2 * n_paths))
    assert np.std(z[0]) == pytest.approx(1.0, abs=tol)
    assert np.std(z[-1]) == pytest.approx(1.0, abs=tol)
    lag = round(tau / dt)
    # the discrete process's lag-τ correlation differs from the continuous one by O(dt/τ) = 0.02
    for start in (0, 200):
        got = np.mean(z[start] * z[start + lag])
        assert got == pytest.approx(rho, abs=4 * math.sqrt((1 + rho**2) / n_paths) + 0.02)
