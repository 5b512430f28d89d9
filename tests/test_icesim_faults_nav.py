"""Navigation and clock faults of a real dive (icesim.nav_faults, icesim.faults step 4b): GPS fix
errors and a gross fix, an INS position jump, an aborted mission, a DVL-to-INS clock offset and
drift. Each: its size and count, where it lands in the records, determinism, and off = unchanged."""

import functools
import math
import re

import numpy as np
import pytest

from estimator.io import read_survey, write_survey
from icesim import simulate
from icesim.fault_sections import Faults
from icesim.faults import fault_rngs
from icesim.nav_faults import draw_nav_faults
from icesim.scenario import ScenarioError, preset
from icesim.survey import read_truth, write_truth

SC = preset("small").with_overrides({"multibeam.enabled": False})
SEED = 5
NAV = {"faults.gps_fix_sigma_m": 5.0, "faults.gps_gross_fix_m": 40.0, "faults.gps_gross_fix": "end",
       "faults.ins_jump_m": 12.0, "faults.ins_jump_at_fraction": 0.4}
CLOCK = {"faults.dvl_clock_offset_s": 0.5, "faults.dvl_clock_drift_ppm": 200.0}


@functools.cache
def _run(items: tuple = ()):
    return simulate(SC.with_overrides(dict(items)), SEED)


def run(overrides: dict | None = None):
    return _run(tuple(sorted((overrides or {}).items())))


def rngs(seed: int):
    return fault_rngs(np.random.SeedSequence(seed))


def test_gps_fix_errors_have_the_stated_sigma_and_the_gross_fix_its_size():
    n = 4000
    t = np.arange(101.0)
    faults = Faults(gps_fix_sigma_m=5.0)
    g = np.stack([draw_nav_faults(faults, t, rngs(i)).gps_error_ned_m for i in range(n)])  # (n, 2, 3)
    assert np.all(g[:, :, 2] == 0.0)  # horizontal only
    # the sample σ of 4n normals: relative standard error 1/√(2 · 4n) ≈ 0.56 %; 5 of them
    assert np.std(g[:, :, :2]) == pytest.approx(5.0, rel=5 / math.sqrt(8 * n))
    assert abs(np.mean(g[:, :, :2])) < 5 * 5.0 / math.sqrt(4 * n)
    for where, row in (("end", 1), ("start", 0)):
        gross = draw_nav_faults(Faults(gps_gross_fix_m=40.0, gps_gross_fix=where), t, rngs(1)).gps_error_ned_m
        assert np.linalg.norm(gross[row]) == pytest.approx(40.0, rel=1e-12)
        assert np.all(gross[1 - row] == 0.0)
    assert np.all(draw_nav_faults(Faults(), t, rngs(1)).gps_error_ned_m == 0.0)


def test_nav_faults_are_spread_by_the_back_smoothing():
    base, _ = run()
    survey, truth = run(NAV)
    g0, g1 = truth.gps_fix_error_ned_m
    assert np.linalg.norm(g1[:2]) > 20.0  # the gross fix is on the recovery fix
    (t_j,), (jump,) = truth.ins_jump_t_s, truth.ins_jump_ned_m
    assert np.linalg.norm(jump) == pytest.approx(12.0, rel=1e-12) and jump[2] == 0.0
    t = survey.nav.t_s
    assert t_j == t[np.searchsorted(t, 0.4 * t[-1] - 1e-9)]
    big_t = t[-1] - t[0]
    frac = ((t - t[0]) / big_t)[:, None]
    after = (t >= t_j)[:, None]
    # positions are O(1 km): a few ulp
    np.testing.assert_allclose(survey.nav.pos_ned_m - base.nav.pos_ned_m,
                               g0 + frac * (g1 - g0) + after * jump - frac * jump, rtol=0, atol=1e-9)
    np.testing.assert_allclose(survey.nav.vel_ned_m_s - base.nav.vel_ned_m_s,
                               np.broadcast_to((g1 - g0 - jump) / big_t, (*t.shape, 3)), rtol=0, atol=1e-12)
    np.testing.assert_allclose(survey.nav.pos_raw_ned_m - base.nav.pos_raw_ned_m, g0 + after * jump,
                               rtol=0, atol=1e-9)
    # the record's fixes are the erroneous ones, and the smoothed track passes through them
    np.testing.assert_allclose(survey.nav.gps_pos_ned_m, base.nav.gps_pos_ned_m + truth.gps_fix_error_ned_m,
                               rtol=0, atol=1e-9)
    np.testing.assert_allclose(survey.nav.pos_ned_m[[0, -1]], survey.nav.gps_pos_ned_m, rtol=0, atol=1e-9)
    # the survey states the receiver's σ, not the draw; the old survey states nothing
    assert survey.nav.gps_sigma_m == 5.0 and base.nav.gps_sigma_m is None
    # nothing else changes
    np.testing.assert_array_equal(survey.nav.rpy_rad, base.nav.rpy_rad)
    np.testing.assert_array_equal(survey.dvl.t_s, base.dvl.t_s)
    np.testing.assert_array_equal(survey.dvl.vel_v_m_s, base.dvl.vel_v_m_s)


def test_nav_faults_are_deterministic_and_survive_the_files(tmp_path, assert_records_equal):
    survey, truth = run(NAV)
    again, truth2 = simulate(SC.with_overrides(NAV), SEED)
    assert_records_equal(survey.nav, again.nav)
    np.testing.assert_array_equal(truth.gps_fix_error_ned_m, truth2.gps_fix_error_ned_m)
    back = read_survey(write_survey(survey, tmp_path / "s.nc"))
    assert back.nav.gps_sigma_m == 5.0
    t_back = read_truth(write_truth(truth, tmp_path / "s.truth.nc"))
    for name in ("gps_fix_error_ned_m", "ins_jump_t_s", "ins_jump_ned_m"):
        np.testing.assert_allclose(getattr(t_back, name), getattr(truth, name), rtol=0, atol=1e-9)
    assert t_back.attrs["planned_duration_s"] == truth.attrs["duration_s"]


def test_dvl_clock_offset_and_drift_shift_the_logged_times():
    base, base_truth = run()
    survey, truth = run(CLOCK)
    t_true = truth.dvl_t_true_s
    want = t_true + 0.5 + 200e-6 * t_true
    np.testing.assert_allclose(survey.dvl.t_s, want, rtol=0, atol=1e-9)
    # pings stamped after the nav record's end are lost; the others are the same pings
    lost = base_truth.dvl_t_true_s + 0.5 + 200e-6 * base_truth.dvl_t_true_s > base.nav.t_s[-1]
    assert lost.sum() >= 1
    assert survey.dvl.t_s.size == base.dvl.t_s.size - lost.sum()
    np.testing.assert_array_equal(survey.dvl.vel_v_m_s, base.dvl.vel_v_m_s[~lost])
    np.testing.assert_array_equal(truth.dvl_t_true_s, base_truth.dvl_t_true_s[~lost])
    np.testing.assert_array_equal(survey.nav.pos_ned_m, base.nav.pos_ned_m)


def test_an_aborted_mission_ends_early_without_overlap():
    survey, truth = run({"faults.abort_fraction": 0.6, "faults.loop_closures": True})
    _, full = run({"faults.loop_closures": True})
    planned = full.attrs["duration_s"]
    rate = SC.nav.rate_hz
    assert truth.attrs["planned_duration_s"] == planned
    assert truth.attrs["duration_s"] == math.floor(0.6 * planned * rate + 1e-9) / rate
    assert survey.nav.t_s[-1] == truth.attrs["duration_s"]
    assert survey.nav.gps_t_s[-1] == truth.attrs["duration_s"]  # the recovery fix where it surfaced
    assert survey.dvl.t_s[-1] < truth.attrs["duration_s"]
    # the vehicle did not come round: the loop does not close, no pair is emitted
    assert truth.attrs["distance_m"] < truth.attrs["loop_length_m"]
    assert survey.loop_closure is not None and survey.loop_closure.t_late_s.size == 0
    # the flown part is the same mission
    n = survey.nav.t_s.size
    np.testing.assert_allclose(truth.vehicle_pos_b_m, full.vehicle_pos_b_m[:n], rtol=0, atol=1e-9)


@pytest.mark.parametrize(("key", "value", "why"), [
    ("gps_gross_fix", "middle", "'start' or 'end'"),
    ("gps_fix_sigma_m", -1.0, ">= 0"),
    ("false_pair_max_offset_m", 20.0, "false_pair_min_offset_m"),
    ("abort_fraction", 1.0, "[0, 1)"),
    ("ins_jump_at_fraction", 0.0, "(0, 1)"),
    ("dvl_clock_offset_s", math.nan, "finite"),
    ("dvl_clock_drift_ppm", 1e5, "ppm"),
])
def test_bad_fault_keys_are_refused_by_name(key, value, why):
    with pytest.raises(ScenarioError, match=f"faults\\.{key}.*{re.escape(why)}"):
        Faults(**{key: value})


def test_an_abort_too_early_is_refused():
    with pytest.raises(ScenarioError, match=r"faults\.abort_fraction"):
        simulate(SC.with_overrides({"faults.abort_fraction": 1e-4}), SEED)
