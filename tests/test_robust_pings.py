"""The ping screen (estimator.ping_robust, ``robust.pings``): DVL velocity outliers of any size, found
on the inertial velocity of the ice, so that they no longer reach the map through Eq. 10's integral.

The surveys are the analytic ones of benchmarks.problems (an elliptical loop, 2 Hz DVL, white DVL
velocity noise σ = 0.01 m/s on the two horizontal axes, stated as such); outliers are injected as the
simulator does (``icesim.faults``): k σ with a random sign on each axis of 5 % of the pings.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from benchmarks.problems import exact_pairs, make_survey, rigid_rms
from estimator import fit, method_preset, read_estimate
from estimator.config import ConfigError, RobustConfig
from estimator.errors import EstimatorError
from estimator.observations import build_observations
from estimator.ping_robust import screen_pings, threshold
from estimator.robust_inputs import prepare_survey

SIGMA = 0.01
SYN = make_survey(nav_error_m=5.0, vel_error_m_s=0.01, dvl_vel_noise_m_s=SIGMA, seed=3, dvl_rate_hz=2.0)
PAIRS = exact_pairs(SYN, build_observations(SYN.survey, 2.0).t_s)
BASE = method_preset("paper").replace(**{"uncertainty.covariance": False})
ON = BASE.replace(**{"robust.pings": True})


def _inject(survey, fraction: float, k: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    u = np.array(survey.dvl.vel_v_m_s)
    idx = rng.choice(u.shape[0], round(fraction * u.shape[0]), replace=False)
    u[idx, :2] += k * SIGMA * np.where(rng.random((idx.size, 2)) < 0.5, -1.0, 1.0)
    return dataclasses.replace(survey, dvl=dataclasses.replace(survey.dvl, vel_v_m_s=u)), idx


def _warp(est) -> float:
    return rigid_rms(est.sounding_b_m[:, :2], SYN.point_b_m[est.ping_index])


def test_defaults_pass_the_survey_through_untouched():
    # every preset but "robust" leaves robust.pings off and no clock offset: the same object, so
    # the fit is bit for bit what it was
    for name in ("paper", "matched", "full", "baseline", "baseline-icp"):
        assert prepare_survey(SYN.survey, method_preset(name)).survey is SYN.survey
    robust = method_preset("robust")
    assert robust.robust.pings and robust.robust.loss == "cauchy"


def test_threshold_is_the_chi_quantile():
    # 2-D: P(|z| > k) = exp(-k²/2), k(1e-3) = 3.717; 3-D (the screen's): P(|z| > k) = 1e-3 at 4.033
    assert threshold(1e-3, dims=2) == pytest.approx(np.sqrt(-2 * np.log(1e-3)), rel=1e-12)
    assert np.exp(-threshold(0.05, dims=2) ** 2 / 2) == pytest.approx(0.05, rel=1e-12)
    assert threshold(1e-3) == pytest.approx(4.0331422, rel=1e-7)


@pytest.mark.parametrize(("k", "min_hit"), [(5.0, 0.95), (10.0, 0.99)])
def test_screen_finds_outliers_the_hampel_screen_misses(k, min_hit):
    survey, idx = _inject(SYN.survey, 0.05, k)
    screen = screen_pings(survey)
    # a 5σ outlier on both axes has |z| ≈ 7.1 against the threshold 4.03: it is missed only where
    # noise pulls it 3.1σ back (P ≈ 1e-3); the 95 % bound leaves room for the MAD's inflation
    assert screen.rejected[idx].mean() >= min_hit
    # clean pings flagged: at most p = 1e-3 per pass and ping, 2 passes → mean ≤ 2.8 of 1381;
    # 10 is beyond its Poisson 99.9 % point
    assert np.count_nonzero(screen.rejected) - np.count_nonzero(screen.rejected[idx]) <= 10
    # the Hampel screen in v (5 × max(σ, MAD)) lets most of them through
    hampel = set(build_observations(survey, 2.0).screening["velocity_outlier_pings"])
    if k == 5.0:
        assert len(hampel & set(idx.tolist())) < 0.5 * idx.size


def test_clean_survey_is_nearly_untouched():
    screen = screen_pings(SYN.survey)
    assert np.count_nonzero(screen.rejected) <= 10           # as above
    moved = np.abs(screen.survey.dvl.vel_v_m_s - SYN.survey.dvl.vel_v_m_s).max(axis=1)
    # a flagged clean ping moves by its own residual, ≤ a few σ
    assert moved.max() <= 6 * SIGMA


def test_outliers_of_5_sigma_no_longer_reach_the_map():
    clean = _warp(fit(SYN.survey, BASE, pairs=PAIRS))
    survey, _ = _inject(SYN.survey, 0.05, 5.0, seed=3)
    unscreened = _warp(fit(survey, BASE, pairs=PAIRS))
    screened = _warp(fit(survey, ON, pairs=PAIRS))
    # measured: clean 0.177 m, unscreened 0.235 m, screened 0.168 m (seed 3). The target is
    # 1.15 × clean; without the screen the same survey is 1.4 × the screened map, so both fail if
    # the screen does nothing
    assert screened <= 1.15 * clean
    assert unscreened >= 1.3 * screened


def test_flags_are_kept_and_the_survey_is_not_altered(tmp_path):
    survey, idx = _inject(SYN.survey, 0.05, 10.0)
    before = survey.dvl.vel_v_m_s.copy()
    est = fit(survey, ON, pairs=PAIRS)
    np.testing.assert_array_equal(survey.dvl.vel_v_m_s, before)
    flags = est.flags["dvl_ping_rejected"]
    assert flags.shape == (survey.dvl.t_s.size,) and flags.dtype == bool
    assert flags[idx].all()
    assert est.diagnostics["ping_screen"]["n_rejected"] == int(flags.sum())
    back = read_estimate(est.write_netcdf(tmp_path / "est.nc"))
    np.testing.assert_array_equal(back.flags["dvl_ping_rejected"], flags)


def test_sentinel_pings_are_left_alone():
    u = np.array(SYN.survey.dvl.vel_v_m_s)
    u[[5, 50, 500]] = -32768.0
    survey = dataclasses.replace(SYN.survey, dvl=dataclasses.replace(SYN.survey.dvl, vel_v_m_s=u))
    screen = screen_pings(survey)
    assert np.isnan(screen.z[[5, 50, 500]]).all() and not screen.rejected[[5, 50, 500]].any()
    np.testing.assert_array_equal(screen.survey.dvl.vel_v_m_s[[5, 50, 500]], u[[5, 50, 500]])


def test_bad_settings_name_field_and_value():
    with pytest.raises(ConfigError, match=r"RobustConfig\.pings = 1"):
        RobustConfig(pings=1)
    with pytest.raises(ConfigError, match=r"RobustConfig\.dvl_clock_offset_s = nan"):
        RobustConfig(dvl_clock_offset_s=float("nan"))
    with pytest.raises(ConfigError, match=r"RobustConfig\.dvl_clock_offset_s = 20"):
        RobustConfig(dvl_clock_offset_s=20)
    with pytest.raises(EstimatorError, match=r"false_flag_probability = 0"):
        threshold(0)
    with pytest.raises(EstimatorError, match=r"window = 0"):
        screen_pings(SYN.survey, window=0)


@settings(max_examples=6, deadline=None)
@given(fraction=st.sampled_from([0.0, 0.02, 0.1, 0.3]), k=st.sampled_from([1.0, 3.0, 5.0, 50.0, 1e4]),
       offset=st.sampled_from([0.0, 0.3, -0.7]), sentinels=st.sampled_from([0, 20]),
       jump_m=st.sampled_from([0.0, 8.0]), seed=st.integers(0, 3))
def test_fault_combinations_give_a_finite_map_or_a_clear_error(fraction, k, offset, sentinels, jump_m,
                                                               seed):
    survey, _ = _inject(SYN.survey, fraction, k, seed)
    if jump_m:
        pos = np.array(survey.nav.pos_ned_m)
        pos[survey.nav.t_s >= 400.0, 0] += jump_m
        survey = dataclasses.replace(survey, nav=dataclasses.replace(survey.nav, pos_ned_m=pos))
    if sentinels:
        u = np.array(survey.dvl.vel_v_m_s)
        u[np.random.default_rng(seed).choice(u.shape[0], sentinels, replace=False)] = -32768.0
        survey = dataclasses.replace(survey, dvl=dataclasses.replace(survey.dvl, vel_v_m_s=u))
    config = method_preset("robust").replace(**{"uncertainty.covariance": False,
                                                "robust.dvl_clock_offset_s": offset})
    try:
        est = fit(survey, config, pairs=PAIRS)
    except EstimatorError as exc:          # a refusal must say what is wrong
        assert str(exc)
        return
    assert np.isfinite(est.sounding_b_m).all() and np.isfinite(est.total_cost)
    if jump_m:                                   # flagged, and taken out by the robust preset
        assert len(est.diagnostics["nav_jumps"]) == 1
