"""Fault combinations through the whole chain (hypothesis): whatever mix of the simulator's faults a
survey carries, the ``robust`` fit gives a finite map, or refuses with an error that says why —
never a NaN, never a crash, and never a silently wrong map. "Silently wrong" is a map more than 2 ×
as far off as the same seed's clean survey maps (and more than 1 m worse), without one of the
fit's warnings that say not to trust it (issue 21's bound for faults the fit must flag).
"""

from functools import cache

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from estimator import fit
from estimator.errors import EstimatorError
from experiments.faults_study import FLAG_WARNINGS
from experiments.metrics import evaluate
from icesim import simulate
from icesim.scenario import ScenarioError, preset

# the small iceberg (800 m waterline), DVL only: about 2 s to simulate and 2 s to fit
SC = preset("small").with_overrides({"multibeam.enabled": False})
FIT = {"pairs.source": "track"}

FAULTS = {
    "faults.gps_fix_sigma_m": st.sampled_from([0.0, 5.0]),
    "faults.gps_gross_fix_m": st.sampled_from([0.0, 50.0]),
    "faults.dvl_clock_offset_s": st.sampled_from([0.0, 0.5]),
    "faults.abort_fraction": st.sampled_from([0.0, 0.85]),
    "faults.ins_jump_m": st.sampled_from([0.0, 10.0]),
    "faults.dvl_outlier_fraction": st.sampled_from([0.0, 0.05]),
    "faults.dvl_outlier_sigma": st.sampled_from([3.0, 5.0, 10.0]),
    "faults.dvl_dropout_count": st.sampled_from([0, 1]),
    "faults.dvl_sentinel_fraction": st.sampled_from([0.0, 0.02]),
    "faults.duplicate_fraction": st.sampled_from([0.0, 0.02]),
}


@cache
def clean_rms_m(seed: int) -> float:
    survey, truth = simulate(SC, seed)
    return float(evaluate(fit(survey, method_config()), truth)["rms_warp_m"])


def method_config():
    from estimator.config import method_preset

    return method_preset("robust").with_overrides(FIT)


@settings(max_examples=6, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.fixed_dictionaries(FAULTS), st.integers(0, 2))
def test_any_fault_combination_maps_finite_or_flagged_or_refused(overrides, seed):
    try:
        survey, truth = simulate(SC.with_overrides(overrides), seed)
    except ScenarioError as err:
        assert "scenario key 'faults." in str(err)
        return
    try:
        est = fit(survey, method_config())
    except EstimatorError as err:
        assert len(str(err)) > 20          # a reason, not a bare exception
        return
    assert np.isfinite(est.sounding_b_m).all()
    rms = float(evaluate(est, truth)["rms_warp_m"])
    assert np.isfinite(rms)
    warnings = " ".join(est.diagnostics.get("warnings", []))
    flagged = any(w in warnings for w in FLAG_WARNINGS)
    clean = clean_rms_m(seed)
    if not flagged:
        assert rms <= max(2.0 * clean, clean + 1.0), (overrides, seed, rms, clean, warnings)
