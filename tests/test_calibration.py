"""Sensor calibration in the fit (estimator.calibration): a DVL scale factor, a DVL yaw misalignment
and an INS heading bias injected into one simulated survey are recovered within their stated σ's,
and the map improves; with calibration off nothing changes.

One `paper` survey (multibeam off) is simulated once; the sensor errors are injected into copies of
it directly, as the simulator would make them: the DVL reports (1 + k) × the velocity in a frame
yawed by δ from the vehicle's (``R_vd = Rz(δ)``, so ``u_reported = Rz(−δ) u``, ranges likewise), and
the INS's recorded yaw is the true one + β.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from estimator import calibration, fit, method_preset
from estimator.config import CalibrationConfig, ConfigError, FitConfig
from estimator.errors import EstimatorError
from estimator.observations import build_observations

SCALE = 0.01                    # 1 % DVL scale-factor error
YAW_RAD = np.radians(1.0)       # 1° DVL yaw misalignment
BIAS_RAD = np.radians(0.5)      # 0.5° INS heading bias
# an estimate must lie within this many of its own σ's of the injected value (4σ: a 1-in-16 000
# chance per parameter for a Gaussian estimate; the INS error's bias on κ is part of the test)
N_SIGMA = 4.0


@pytest.fixture(scope="module")
def simulated():
    from icesim import simulate
    from icesim.scenario import load

    scenario = load("paper").with_overrides({"multibeam.enabled": False})
    return simulate(scenario, 3)


def _inject(survey, scale=0.0, yaw_rad=0.0, bias_rad=0.0):
    dvl, nav = survey.dvl, survey.nav
    to_d = Rotation.from_euler("z", -yaw_rad)
    dvl = dataclasses.replace(dvl, vel_v_m_s=(1.0 + scale) * to_d.apply(dvl.vel_v_m_s),
                              range_v_m=to_d.apply(dvl.range_v_m))
    rpy = nav.rpy_rad.copy()
    rpy[:, 2] = np.angle(np.exp(1j * (rpy[:, 2] + bias_rad)))
    return dataclasses.replace(survey, dvl=dvl, nav=dataclasses.replace(nav, rpy_rad=rpy))


def _rms_warp(est, truth) -> float:
    from experiments.metrics import evaluate

    return evaluate(est, truth)["rms_warp_m"]


def _within(diag, name, true_value):
    value, sigma = diag[name]["value"], diag[name]["sigma"]
    assert np.isfinite(sigma) and sigma > 0
    assert abs(value - true_value) <= N_SIGMA * sigma, (name, value, sigma, true_value)


def test_config_is_checked_and_off_by_default():
    config = FitConfig()
    assert config.calibration == CalibrationConfig()
    assert calibration.enabled(config) == ()
    for preset in ("paper", "matched", "full", "baseline", "baseline-icp"):
        assert calibration.enabled(method_preset(preset)) == ()
    with pytest.raises(ConfigError, match=r"calibration.dvl_scale = 'yes'"):
        FitConfig().replace(**{"calibration.dvl_scale": "yes"})
    with pytest.raises(ConfigError, match=r"iterations = 0"):
        FitConfig().replace(**{"calibration.iterations": 0})
    assert "calibration.ins_heading_bias" in FitConfig.names()


def test_zero_calibration_reproduces_the_observations(simulated):
    survey, _ = simulated
    obs = build_observations(survey, 2.0)
    same = calibration.calibrated_observations(obs, {})
    for name in ("pos_ned_m", "vel_ned_m_s", "neg_u_ned_ping", "range_ned_ping", "literal_h",
                 "distance_ice_m", "vehicle_yaw_rad"):
        np.testing.assert_allclose(getattr(same, name), getattr(obs, name), rtol=0, atol=1e-9,
                                   err_msg=name)
    with pytest.raises(EstimatorError, match=r"dvl_scale = -1\.5"):
        calibration.calibrated_observations(obs, {"dvl_scale": -1.5})
    with pytest.raises(EstimatorError, match="'dvl_roll' is unknown"):
        calibration.calibrated_observations(obs, {"dvl_roll": 0.1})
    with pytest.raises(EstimatorError, match="dvl_yaw = nan"):
        calibration.calibrated_observations(obs, {"dvl_yaw": float("nan")})


def test_injected_errors_undone_exactly(simulated):
    """Calibrating an injected survey by the injected values gives the clean observations back."""
    survey, _ = simulated
    clean = build_observations(survey, 2.0, None)
    bad = build_observations(_inject(survey, SCALE, YAW_RAD, BIAS_RAD), 2.0, None)
    fixed = calibration.calibrated_observations(
        bad, {"dvl_scale": SCALE, "dvl_yaw": YAW_RAD, "ins_heading_bias": BIAS_RAD})
    for name in ("pos_ned_m", "vel_ned_m_s", "neg_u_ned_ping", "range_ned_ping", "distance_ice_m"):
        np.testing.assert_allclose(getattr(fixed, name), getattr(clean, name), rtol=0, atol=1e-8,
                                   err_msg=name)


def test_off_leaves_the_fit_unchanged(simulated):
    survey, _ = simulated
    config = method_preset("paper").replace(**{"uncertainty.covariance": False})
    a = fit(survey, config)
    b = fit(survey, config.replace(**{"calibration.iterations": 2}))
    assert "calibration" not in a.diagnostics
    np.testing.assert_array_equal(a.sounding_b_m, b.sounding_b_m)


def test_scale_and_yaw_recovered_and_the_map_improves(simulated):
    survey, truth = simulated
    bad = _inject(survey, SCALE, YAW_RAD)
    config = method_preset("paper").replace(**{"uncertainty.covariance": False})
    calibrated = config.replace(**{"calibration.dvl_scale": True, "calibration.dvl_yaw": True})
    plain = fit(bad, config)
    est = fit(bad, calibrated)
    diag = est.diagnostics["calibration"]
    _within(diag, "dvl_scale", SCALE)
    _within(diag, "dvl_yaw", YAW_RAD)
    assert diag["cost_after"] < diag["cost_before"]
    assert _rms_warp(plain, truth) > 2.0 * _rms_warp(est, truth)
    # equivariance: the calibrated fit of the injected survey is that of the clean survey, with the
    # injected errors composed onto its own calibration ((1 + k) multiplies, yaws add); what the
    # calibration gets wrong on the clean survey (other sensor errors alias into κ) stays wrong
    ref = fit(survey, calibrated)
    own = ref.diagnostics["calibration"]
    sig_k, sig_d = diag["dvl_scale"]["sigma"], diag["dvl_yaw"]["sigma"]
    assert abs((1 + diag["dvl_scale"]["value"]) - (1 + SCALE) * (1 + own["dvl_scale"]["value"])) < 0.1 * sig_k
    assert abs(diag["dvl_yaw"]["value"] - (YAW_RAD + own["dvl_yaw"]["value"])) < 0.1 * sig_d
    assert abs(_rms_warp(est, truth) - _rms_warp(ref, truth)) < 0.05 * _rms_warp(ref, truth)


def test_heading_bias_recovered_alone_and_under_known_heading(simulated):
    survey, truth = simulated
    bad = _inject(survey, bias_rad=BIAS_RAD)
    config = method_preset("matched").replace(**{"uncertainty.covariance": False,
                                                  "calibration.ins_heading_bias": True})
    est = fit(bad, config)
    _within(est.diagnostics["calibration"], "ins_heading_bias", BIAS_RAD)
    # the estimate's vehicle yaw in b is the calibrated one: the same as the clean survey's fit
    # up to the rotation gauge (the recovered bias's error is ≤ 4σ; the heading's σ is larger)
    heading = (truth.motion_t_s, truth.motion_heading_rad, truth.motion_rate_rad_s)
    known = fit(bad, config, heading=heading)
    _within(known.diagnostics["calibration"], "ins_heading_bias", BIAS_RAD)
    assert known.diagnostics["heading_source"] == "given"


def test_yaw_and_heading_bias_together_warn(simulated):
    """With a near-level vehicle the DVL yaw and the INS heading bias rotate the same vectors:
    only their sum is seen, and the fit says so."""
    survey, _ = simulated
    config = method_preset("paper").replace(**{"uncertainty.covariance": False,
                                                "calibration.dvl_yaw": True,
                                                "calibration.ins_heading_bias": True})
    bad = _inject(survey, yaw_rad=YAW_RAD)
    est = fit(bad, config)
    diag = est.diagnostics["calibration"]
    assert abs(diag["correlation"][0][1]) > calibration.CORRELATION_WARNING
    assert any("only a combination" in w for w in est.diagnostics["warnings"])
    # R_Iv Rz(δ) = Rz(δ) R_Iv for a level vehicle: δ − β is what the data see, as well as δ alone
    alone = fit(bad, config.replace(**{"calibration.ins_heading_bias": False}))
    sigma = alone.diagnostics["calibration"]["dvl_yaw"]["sigma"]
    difference = diag["dvl_yaw"]["value"] - diag["ins_heading_bias"]["value"]
    assert abs(difference - YAW_RAD) <= N_SIGMA * sigma


def test_sandwich_sigma_white_and_correlated():
    """White residuals: the sandwich gives the white covariance back, to its sampling error.
    AR(1) residuals of correlation ρ = 0.9 along a slowly varying score: the variance grows
    towards (1 + ρ)/(1 − ρ) = 19 times the white one (Bartlett weights take part of it)."""
    rng = np.random.default_rng(5)
    n = 4000
    t = np.arange(n) * 2.0
    owner = np.repeat(np.arange(n), 2)
    slow = np.repeat(np.cos(2 * np.pi * t / t[-1]), 2)
    jac = np.column_stack([rng.standard_normal(2 * n), slow, 1.0 + 0.5 * slow])
    white = rng.standard_normal(2 * n)
    ref = np.linalg.inv(jac.T @ jac)[1:, 1:]
    cov, _ = calibration.correlated_covariance(jac, white, owner, t, 2)
    # Bartlett, bandwidth L ≈ 2: relative sampling error of a variance ≈ √(2 (2L + 1) / n) ≈ 0.05
    np.testing.assert_allclose(np.diag(cov), np.diag(ref), rtol=0.25)
    ar = np.zeros(n)
    for i in range(1, n):
        ar[i] = 0.9 * ar[i - 1] + np.sqrt(1 - 0.81) * rng.standard_normal()
    cov, bandwidth = calibration.correlated_covariance(jac, np.repeat(ar, 2), owner, t, 2)
    assert bandwidth > 10 * 2.0
    assert np.all(np.diag(cov) > 5.0 * np.diag(ref))


def test_multibeam_cast_with_the_estimated_heading_bias(simulated):
    """A fit that estimated an INS heading bias β casts the multibeam at the recorded yaw − β: the
    biased survey then maps exactly as the clean one does under the same motion."""
    from estimator.io import MultibeamRecord
    from estimator.mapping import map_multibeam

    survey, _ = simulated
    rng = np.random.default_rng(3)
    t_mb = survey.nav.t_s[50:-50:200]
    mb = MultibeamRecord(t_s=t_mb, beam_angle_rad=np.linspace(-1.0, 1.0, 8),
                         range_m=rng.uniform(20.0, 60.0, (t_mb.size, 8)), range_noise_m=0.05)
    clean = dataclasses.replace(survey, multibeam=mb)
    biased = _inject(clean, bias_rad=BIAS_RAD)
    est = fit(survey, method_preset("paper").replace(**{"uncertainty.covariance": False}))
    told = dataclasses.replace(est, diagnostics={
        **est.diagnostics, "calibration": {"ins_heading_bias": {"value": BIAS_RAD, "sigma": 1e-3}}})
    want = map_multibeam(est, clean, screen=False).points_b_m
    np.testing.assert_allclose(map_multibeam(told, biased, screen=False).points_b_m, want, atol=1e-6)
    assert np.abs(map_multibeam(est, biased, screen=False).points_b_m - want).max() > 0.1
