"""Fault combinations (hypothesis): whatever mix of faults a scenario sets, the simulator gives a
survey that the format accepts, whose records are finite where they must be and ordered, with a
truth aligned to them — or refuses the scenario naming a key. Never a crash, never a NaN."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from icesim import simulate
from icesim.scenario import ScenarioError, preset

SC = preset("small").with_overrides({"multibeam.n_beams": 4, "multibeam.rate_hz": 0.5})

FAULTS = {
    "faults.gps_fix_sigma_m": st.sampled_from([0.0, 2.0, 10.0]),
    "faults.gps_gross_fix_m": st.sampled_from([0.0, 80.0]),
    "faults.gps_gross_fix": st.sampled_from(["start", "end"]),
    "faults.gps_fix_jitter_m": st.sampled_from([0.0, 1.0]),
    "nav.gps_fixes_per_surfacing": st.sampled_from([1, 10]),
    "nav.gps_fix_interval_s": st.sampled_from([1.0, 2.5]),
    "faults.dvl_clock_offset_s": st.sampled_from([0.0, -1.0, 0.05, 1.0]),
    "faults.dvl_clock_drift_ppm": st.sampled_from([0.0, -50.0, 100.0]),
    "faults.abort_fraction": st.sampled_from([0.0, 0.3, 0.9]),
    "faults.ins_jump_m": st.sampled_from([0.0, 5.0, 30.0]),
    "faults.ins_jump_at_fraction": st.sampled_from([0.1, 0.5, 0.95]),
    "faults.multibeam_water_column_fraction": st.sampled_from([0.0, 0.05]),
    "faults.multibeam_second_side_fraction": st.sampled_from([0.0, 0.05]),
    "faults.loop_closures": st.booleans(),
    "faults.false_pair_fraction": st.sampled_from([0.0, 0.2]),
    "faults.false_pair_min_offset_m": st.sampled_from([3.0, 50.0]),
    "faults.false_pair_max_offset_m": st.sampled_from([0.0, 60.0]),
    "faults.dvl_outlier_fraction": st.sampled_from([0.0, 0.05]),
    "faults.dvl_dropout_count": st.sampled_from([0, 1]),
    "faults.time_jitter_s": st.sampled_from([0.0, 0.01]),
    "faults.duplicate_fraction": st.sampled_from([0.0, 0.02]),
}


@settings(max_examples=4, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.fixed_dictionaries(FAULTS), st.integers(0, 3))
def test_any_fault_combination_simulates_or_is_refused_by_name(overrides, seed):
    try:
        sc = SC.with_overrides(overrides)
        survey, truth = simulate(sc, seed)
    except ScenarioError as err:
        assert "scenario key 'faults." in str(err) or "scenario key 'nav.gps_" in str(err)
        return
    nav, dvl, mb = survey.nav, survey.dvl, survey.multibeam
    assert np.all(np.diff(nav.t_s) > 0)
    for a in (nav.pos_ned_m, nav.vel_ned_m_s, nav.gps_pos_ned_m, truth.gps_fix_error_ned_m):
        assert np.isfinite(a).all()
    assert dvl.t_s[0] >= nav.t_s[0] and dvl.t_s[-1] <= nav.t_s[-1]
    assert truth.dvl_t_true_s.size == dvl.t_s.size == truth.dvl_point_b_m.shape[0]
    assert mb.range_m.shape == truth.multibeam_fault_flags.shape
    finite = np.isfinite(mb.range_m)
    assert np.all(mb.range_m[finite] > 0)
    assert truth.attrs["duration_s"] <= truth.attrs["planned_duration_s"]
    assert abs(nav.t_s[-1] - truth.attrs["duration_s"]) < 1e-9
    if survey.loop_closure is not None and survey.loop_closure.t_late_s.size:
        lc = survey.loop_closure
        assert np.all(lc.t_early_s < lc.t_late_s)
        assert lc.t_early_s.min() >= dvl.t_s[0] - 1e-9 or sc.faults.clock_error
    assert (truth.ins_jump_t_s.size == 1) == (sc.faults.ins_jump_m > 0)
    assert nav.gps_t_s.size == 2 * sc.nav.gps_fixes_per_surfacing and np.all(np.diff(nav.gps_t_s) > 0)
