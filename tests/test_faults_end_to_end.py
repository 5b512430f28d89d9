"""Fault combinations through the whole chain (hypothesis): whatever mix of the simulator's faults a
survey carries, the ``robust`` fit gives a finite map, or refuses with an error that says why —
never a NaN, never a crash, and never a silently wrong map. "Silently wrong" is a map more than 2 ×
as far off as the same seed's clean survey maps (and more than 1 m worse), without one of the
fit's warnings that say not to trust it (issue 21's bound for faults the fit must flag).

Every key of the scenario's ``[faults]`` is drawn (a test below holds that). Whether the multibeam
is simulated is drawn too (a sparse one: 32 beams at 0.25 Hz; its faults are no-ops without it);
with it the fit pairs by ICP, as ``robust``'s ``pairs.source = "auto"`` does; without it a survey
with a place-recognition record (``faults.loop_closures``) is paired from it (``pairs.source =
"survey"``), else from the DVL track. The clean reference of a draw is the same seed and the same
fit on the same survey without its faults (the keys that only place or size a fault that is off are
kept: they draw nothing).
"""

import dataclasses
from functools import cache

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from estimator import fit
from estimator.errors import EstimatorError
from experiments.faults_study import FLAG_WARNINGS
from experiments.metrics import evaluate
from icesim import simulate
from icesim.scenario import Faults, ScenarioError, preset

# the small iceberg (800 m waterline), DVL only: about 2 s to simulate and 2 s to fit
SC = preset("small").with_overrides({"multibeam.enabled": False})
SPARSE_MULTIBEAM = {"multibeam.enabled": True, "multibeam.n_beams": 32, "multibeam.rate_hz": 0.25}

FAULTS = {
    "faults.gps_fix_sigma_m": st.sampled_from([0.0, 5.0]),
    "faults.gps_gross_fix_m": st.sampled_from([0.0, 50.0]),
    "faults.gps_gross_fix": st.sampled_from(["end", "start"]),
    "faults.gps_fix_jitter_m": st.sampled_from([0.0, 1.0]),
    "faults.dvl_clock_offset_s": st.sampled_from([0.0, 0.5]),
    "faults.dvl_clock_drift_ppm": st.sampled_from([0.0, 100.0]),
    "faults.abort_fraction": st.sampled_from([0.0, 0.0, 0.0, 0.85]),   # 1 in 4: it ends most fits
    "faults.ins_jump_m": st.sampled_from([0.0, 10.0]),
    "faults.ins_jump_at_fraction": st.sampled_from([0.5, 0.3]),
    "faults.dvl_outlier_fraction": st.sampled_from([0.0, 0.05]),
    "faults.dvl_outlier_sigma": st.sampled_from([3.0, 5.0, 10.0]),
    "faults.dvl_dropout_count": st.sampled_from([0, 1]),
    "faults.dvl_dropout_duration_s": st.sampled_from([60.0, 20.0]),
    "faults.dvl_dropout_start_s": st.sampled_from([(), (300.0,)]),
    "faults.dvl_dropout_mode": st.sampled_from(["missing", "lock_loss"]),
    "faults.dvl_sentinel_fraction": st.sampled_from([0.0, 0.02]),
    "faults.time_jitter_s": st.sampled_from([0.0, 0.02]),
    "faults.duplicate_fraction": st.sampled_from([0.0, 0.02]),
    "faults.multibeam_spike_fraction": st.sampled_from([0.0, 0.01]),
    "faults.multibeam_spike_m": st.sampled_from([5.0, 20.0]),
    "faults.multibeam_water_column_fraction": st.sampled_from([0.0, 0.02]),
    "faults.multibeam_second_side_fraction": st.sampled_from([0.0, 0.02]),
    "faults.loop_closures": st.booleans(),
    "faults.loop_closure_spacing_s": st.sampled_from([10.0, 30.0]),
    "faults.false_pair_fraction": st.sampled_from([0.0, 0.1]),
    "faults.false_pair_min_offset_m": st.sampled_from([50.0, 3.0]),
    "faults.false_pair_max_offset_m": st.sampled_from([0.0, 60.0]),   # ≥ either min: always valid
}

#: the navigation's own keys drawn beside the faults: a burst of fixes per surfacing makes a gross fix
#: observable (estimator.gps_check)
NAV = {"nav.gps_fixes_per_surfacing": st.sampled_from([1, 10])}

#: keys that only place or size a fault: kept in the clean reference (they draw nothing when it is off)
SHAPING = {"faults.gps_gross_fix", "faults.ins_jump_at_fraction", "faults.dvl_outlier_sigma",
           "faults.dvl_dropout_duration_s", "faults.dvl_dropout_mode", "faults.multibeam_spike_m",
           "faults.loop_closures", "faults.loop_closure_spacing_s", "faults.false_pair_min_offset_m",
           "faults.false_pair_max_offset_m"}


def test_every_fault_key_is_drawn():
    assert set(FAULTS) == {f"faults.{f.name}" for f in dataclasses.fields(Faults)}
    assert SHAPING < set(FAULTS)


def survey_keys(overrides: dict, multibeam: bool) -> tuple[dict, dict]:
    """The scenario's overrides (the faults, and the sparse multibeam if ``multibeam``) and the
    fit's pair source for them."""
    keys = dict(overrides) | (SPARSE_MULTIBEAM if multibeam else {})
    source = "auto" if multibeam else ("survey" if overrides["faults.loop_closures"] else "track")
    return keys, {"pairs.source": source}


def method_config(fit_overrides: dict):
    from estimator.config import method_preset

    return method_preset("robust").with_overrides(fit_overrides)


@cache
def clean_rms_m(seed: int, clean_keys: tuple, fit_keys: tuple) -> float:
    survey, truth = simulate(SC.with_overrides(dict(clean_keys)), seed)
    return float(evaluate(fit(survey, method_config(dict(fit_keys))), truth)["rms_warp_m"])


@settings(max_examples=10, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.fixed_dictionaries(FAULTS | NAV), st.booleans(), st.integers(0, 2))
def test_any_fault_combination_maps_finite_or_flagged_or_refused(overrides, multibeam, seed):
    keys, fit_keys = survey_keys(overrides, multibeam)
    try:
        survey, truth = simulate(SC.with_overrides(keys), seed)
    except ScenarioError as err:
        assert "scenario key 'faults." in str(err) or "scenario key 'nav.gps_" in str(err)
        return
    try:
        est = fit(survey, method_config(fit_keys))
    except EstimatorError as err:
        assert len(str(err)) > 20          # a reason, not a bare exception
        return
    assert np.isfinite(est.sounding_b_m).all()
    rms = float(evaluate(est, truth)["rms_warp_m"])
    assert np.isfinite(rms)
    warnings = " ".join(est.diagnostics.get("warnings", []))
    flagged = any(w in warnings for w in FLAG_WARNINGS)
    if not flagged:
        clean_keys = {k: v for k, v in keys.items() if k in SHAPING or not k.startswith("faults.")}
        clean = clean_rms_m(seed, tuple(sorted(clean_keys.items())), tuple(sorted(fit_keys.items())))
        assert rms <= max(2.0 * clean, clean + 1.0), (overrides, seed, rms, clean, warnings)
