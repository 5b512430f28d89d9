"""A burst of GPS fixes per surfacing (icesim.nav, icesim.nav_faults) and the check that flags a
gross fix in it (estimator.gps_check): the simulator's bursts, their errors and the naive on-board
smoother; the check's flags on gross and clean bursts, and across the mission; the noise model's
one anchor per surfacing."""

import functools
import importlib
import math

import numpy as np
import pytest

from estimator import gps_check
from estimator.io import read_survey, write_survey
from estimator.robust_inputs import prepare_survey
from estimator.weights import stated_noise_model
from icesim import simulate
from icesim.fault_sections import Faults
from icesim.faults import fault_rngs
from icesim.nav_faults import draw_nav_faults
from icesim.scenario import ScenarioError, preset

SC = preset("small").with_overrides({"multibeam.enabled": False, "dvl.rate_hz": 0.5})
BURST = {"nav.gps_fixes_per_surfacing": 10, "faults.gps_fix_sigma_m": 5.0}
GROSS = {**BURST, "faults.gps_gross_fix_m": 50.0}


@functools.cache
def _run(items: tuple, seed: int):
    return simulate(SC.with_overrides(dict(items)), seed)


def run(overrides: dict, seed: int = 0):
    return _run(tuple(sorted(overrides.items())), seed)


def fix_errors(survey, truth) -> np.ndarray:
    """Each recorded fix minus the true vehicle position at its time (n_fix, 3) m."""
    rows = np.searchsorted(truth.motion_t_s, survey.nav.gps_t_s)
    assert np.array_equal(truth.motion_t_s[rows], survey.nav.gps_t_s)
    return survey.nav.gps_pos_ned_m - truth.vehicle_pos_ned_m[rows]


# ---- the simulator ---------------------------------------------------------------------------------
def test_bursts_add_fix_rows_and_change_nothing_else(assert_records_equal):
    base, _ = run({})
    survey, truth = run({"nav.gps_fixes_per_surfacing": 10, "nav.gps_fix_interval_s": 2.0})
    t = survey.nav.t_s
    np.testing.assert_array_equal(survey.nav.gps_t_s, np.concatenate([t[:200:20], t[-181::20]]))
    np.testing.assert_array_equal(fix_errors(survey, truth), 0.0)       # exact fixes without faults
    for name in ("t_s", "pos_ned_m", "vel_ned_m_s", "rpy_rad", "pos_raw_ned_m"):
        np.testing.assert_array_equal(getattr(survey.nav, name), getattr(base.nav, name))
    assert_records_equal(survey.dvl, base.dvl)
    # one fix per surfacing, said explicitly, is the old survey bit for bit
    again, _ = run({"nav.gps_fixes_per_surfacing": 1, "nav.gps_fix_interval_s": 1.0,
                    "faults.gps_fix_jitter_m": 0.0})
    assert_records_equal(again.nav, base.nav)


@pytest.mark.parametrize("where, burst", [("end", 1), ("start", 0)])
def test_the_gross_fix_is_on_exactly_one_fix_of_its_burst(where, burst):
    survey, truth = run({"nav.gps_fixes_per_surfacing": 10, "faults.gps_gross_fix_m": 50.0,
                         "faults.gps_gross_fix": where}, seed=3)
    size = np.linalg.norm(fix_errors(survey, truth), axis=1).reshape(2, 10)
    assert np.count_nonzero(size) == 1
    assert size[burst].max() == pytest.approx(50.0, rel=1e-9)
    # the vehicle's back-smoothing used the burst's mean: biased by gross / k at that burst's anchor
    anchor = truth.gps_fix_error_ned_m
    assert np.linalg.norm(anchor[burst]) == pytest.approx(5.0, rel=1e-9) and np.all(anchor[1 - burst] == 0)
    base, _ = run({"nav.gps_fixes_per_surfacing": 10}, seed=3)
    shift = survey.nav.pos_ned_m - base.nav.pos_ned_m
    np.testing.assert_allclose(shift[[0, -1]], anchor, rtol=0, atol=1e-9)
    np.testing.assert_allclose(survey.nav.pos_raw_ned_m - base.nav.pos_raw_ned_m,
                               np.broadcast_to(anchor[0], shift.shape), rtol=0, atol=1e-9)


def test_same_seed_same_survey_and_the_stated_sigmas_survive_the_file(tmp_path, assert_records_equal):
    keys = {**GROSS, "faults.gps_fix_jitter_m": 1.5}
    survey, truth = run(keys, seed=2)
    again, truth2 = simulate(SC.with_overrides(keys), 2)
    assert_records_equal(survey.nav, again.nav)
    np.testing.assert_array_equal(truth.gps_fix_error_ned_m, truth2.gps_fix_error_ned_m)
    assert survey.nav.gps_sigma_m == 5.0 and survey.nav.gps_jitter_sigma_m == 1.5
    back = read_survey(write_survey(survey, tmp_path / "s.nc"))
    assert back.nav.gps_jitter_sigma_m == 1.5 and back.nav.gps_t_s.size == 20


def test_jitter_and_common_error_have_their_sigmas_and_the_anchor_is_the_mean():
    n, k = 600, 10
    t = np.arange(101.0)
    faults = Faults(gps_fix_sigma_m=5.0, gps_fix_jitter_m=2.0)
    draws = [draw_nav_faults(faults, t, fault_rngs(np.random.SeedSequence(i)), k) for i in range(n)]
    fix = np.stack([d.fix_error_ned_m for d in draws])                  # (n, 2, k, 3)
    anchor = np.stack([d.gps_error_ned_m for d in draws])
    np.testing.assert_allclose(anchor, fix.mean(axis=2), rtol=0, atol=1e-12)
    jitter = (fix - fix.mean(axis=2, keepdims=True))[..., :2] * math.sqrt(k / (k - 1))
    # sample σ's of 2n·k·2 and 4n normals: relative standard errors ≈ 1/√(2N); 5 of them
    assert np.std(jitter) == pytest.approx(2.0, rel=5 / math.sqrt(2 * 4 * n * k))
    common = anchor[..., :2]                                             # σ² = 25 + 4 / k
    assert np.std(common) == pytest.approx(math.sqrt(25 + 4 / k), rel=5 / math.sqrt(8 * n))
    assert all(d.gross_fix_index is None for d in draws)
    gross = draw_nav_faults(Faults(gps_gross_fix_m=50.0, gps_gross_fix="start"), t,
                            fault_rngs(np.random.SeedSequence(1)), k)
    assert gross.gross_fix_index[0] == 0 and 0 <= gross.gross_fix_index[1] < k


@pytest.mark.parametrize("key, value", [
    ("nav.gps_fixes_per_surfacing", 0), ("nav.gps_fixes_per_surfacing", 2.5),
    ("nav.gps_fixes_per_surfacing", True), ("nav.gps_fix_interval_s", 0.0),
    ("nav.gps_fix_interval_s", float("nan")), ("faults.gps_fix_jitter_m", -1.0)])
def test_bad_keys_are_refused_by_name_and_value(key, value):
    with pytest.raises(ScenarioError, match=rf"'{key}' = {value!r}"):
        burst = {} if key == "nav.gps_fixes_per_surfacing" else {"nav.gps_fixes_per_surfacing": 3}
        SC.with_overrides({key: value, **burst})


def test_a_burst_shorter_than_a_nav_sample_or_longer_than_the_mission_is_refused():
    with pytest.raises(ScenarioError, match=r"'nav.gps_fix_interval_s' = 0.05: must be at least one nav"):
        SC.with_overrides({"nav.gps_fixes_per_surfacing": 3, "nav.gps_fix_interval_s": 0.05})
    with pytest.raises(ScenarioError, match=r"'nav.gps_fixes_per_surfacing' = 400: bursts"):
        simulate(SC.with_overrides({"nav.gps_fixes_per_surfacing": 400, "nav.gps_fix_interval_s": 1.0}), 0)


# ---- the check ----------------------------------------------------------------------------------------
def test_a_50_m_gross_fix_in_a_10_fix_burst_is_flagged_on_20_seeds():
    for seed in range(20):
        survey, truth = run(GROSS, seed)
        gross = int(np.argmax(np.linalg.norm(fix_errors(survey, truth)[:, :2] - truth.gps_fix_error_ned_m[
            np.repeat([0, 1], 10), :2], axis=1)))
        rejected, diag, warnings = gps_check.check_fixes(survey.nav)
        assert np.flatnonzero(rejected).tolist() == [gross], seed      # that fix, and no clean one
        assert len(warnings) == 1 and warnings[0].startswith("GPS fix rejected")
        assert diag["deviation_m"][gross] == pytest.approx(50.0, abs=1.0)   # INS drift over a burst: cm
        assert diag["burst_check"] == "ok" and diag["mission"] and not diag["mission"][0]["fails"]


def test_clean_bursts_are_not_flagged():
    for seed in range(5):
        survey, _ = run({**BURST, "faults.gps_fix_jitter_m": 1.0}, seed)
        rejected, diag, warnings = gps_check.check_fixes(survey.nav)
        assert not rejected.any() and warnings == []
        assert diag["sigma_source"] == "stated nav.gps_jitter_sigma_m"
        # the cut is 4.8 σ of a stated 1 m jitter: the largest clean deviation is well inside it
        worst = max(d / s for d, s in zip(diag["deviation_m"], diag["sigma_m"], strict=True))
        assert worst < diag["cut_sigma"]


def test_single_fixes_say_not_observable_and_a_km_gross_fix_is_flagged_across_the_mission():
    survey, _ = run({"faults.gps_fix_sigma_m": 5.0, "faults.gps_gross_fix_m": 50.0})
    rejected, diag, warnings = gps_check.check_fixes(survey.nav)
    assert not rejected.any() and warnings == [] and diag["burst_check"].startswith("not observable")
    survey, _ = run({"faults.gps_fix_sigma_m": 5.0, "faults.gps_gross_fix_m": 1000.0})
    rejected, diag, warnings = gps_check.check_fixes(survey.nav)
    assert rejected.tolist() == [False, True]
    assert len(warnings) == 1 and warnings[0].startswith("GPS fix rejected: the surfacing at")
    assert diag["mission"][0]["misfit_m"] > diag["mission"][0]["limit_m"]


def test_mid_mission_surfacings_keep_one_fix_and_the_gross_one_in_the_last_burst_is_found():
    loops = {"vehicle.loops": 3, "vehicle.surface_between_loops": True, "nav.gps_fixes_per_surfacing": 5,
             "faults.gps_fix_sigma_m": 3.0, "faults.gps_gross_fix_m": 40.0}
    survey, truth = run(loops, 1)
    assert [g.size for g in gps_check.surfacings(survey.nav.gps_t_s)] == [5, 1, 1, 5]
    size = np.linalg.norm(fix_errors(survey, truth), axis=1)
    rejected, diag, warnings = gps_check.check_fixes(survey.nav)
    assert np.flatnonzero(rejected).tolist() == [7 + int(np.argmax(size[7:] - np.median(size[7:])))]
    assert len(warnings) == 1 and not any(m["fails"] for m in diag["mission"])


def test_prepare_survey_flags_and_the_estimate_keeps_the_flags(tmp_path):
    from estimator import fit
    from estimator.fit import resolve_config

    survey, _ = run(GROSS, 0)
    prepared = prepare_survey(survey, resolve_config("paper"))
    assert prepared.flags["gps_fix_rejected"].sum() == 1
    assert prepared.warnings[0].startswith("GPS fix rejected")
    est = fit(survey, "paper")
    assert est.flags["gps_fix_rejected"].tolist() == prepared.flags["gps_fix_rejected"].tolist()
    assert est.diagnostics["gps_fixes"]["n_surfacings"] == 2
    assert any(w.startswith("GPS fix rejected") for w in est.diagnostics["warnings"])
    est.write_netcdf(tmp_path / "e.nc")


# ---- one anchor per surfacing in the noise model -----------------------------------------------------
def test_a_burst_is_one_anchor_and_single_fixes_are_unchanged():
    single = np.array([0.0, 1234.5, 2497.9])
    np.testing.assert_array_equal(gps_check.anchor_times(single), single)
    burst = np.concatenate([np.arange(10.0), [1234.5], 2488.9 + np.arange(10.0)])
    np.testing.assert_array_equal(gps_check.anchor_times(burst), [0.0, 1234.5, 2497.9])
    inner = np.concatenate([[0.0], 1000.0 + np.arange(4.0), [2000.0]])
    np.testing.assert_array_equal(gps_check.anchor_times(inner), [0.0, 1002.0, 2000.0])
    assert [g.size for g in gps_check.surfacings(burst)] == [10, 1, 10]


def test_the_sampled_covariance_anchors_the_back_smoothing_once_per_surfacing(monkeypatch):
    fit_module = importlib.import_module("estimator.fit")      # the module (estimator.fit is the function)
    seen = []

    def spy(*args):
        noise = stated_noise_model(*args)
        seen.append(noise.gps_t_s)
        return noise

    monkeypatch.setattr(fit_module, "stated_noise_model", spy)
    survey, _ = run({"nav.gps_fixes_per_surfacing": 10}, 1)
    burst = fit_module.fit(survey, "full")
    t = survey.nav.gps_t_s
    assert seen and all(s == (t[0], t[-1]) for s in seen)
    # the same survey with one fix per surfacing: the same covariance, bit for bit
    single, _ = run({}, 1)
    assert np.array_equal(single.nav.pos_ned_m, survey.nav.pos_ned_m)
    one = fit_module.fit(single, "full")
    np.testing.assert_array_equal(burst.sounding_shape_cov_b_m2, one.sounding_shape_cov_b_m2)
    np.testing.assert_array_equal(burst.position_control_cov_m2, one.position_control_cov_m2)
