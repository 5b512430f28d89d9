"""experiments.faults_study: the case table, resume-safe run files and the summary's ratios."""

import pytest

from experiments import faults_study
from experiments.run import normalise_spec, validate_spec


def test_every_case_is_a_valid_run_spec():
    for name, spec in faults_study.specs(seeds=[0], nees_seeds=[0, 1]):
        validate_spec(spec)
        assert spec["seed"] >= 0, name
    counts = {}
    for name, _ in faults_study.specs(seeds=range(3), nees_seeds=range(5)):
        counts[name] = counts.get(name, 0) + 1
    assert counts[faults_study.NEES_CASE] == 5 and counts["paper"] == 3
    assert set(faults_study.specs([0], [0], cases=["paper"])[0][1]) >= {"scenario", "method", "seed"}


def test_known_heading_is_a_boolean_spec_key():
    assert normalise_spec({"known_heading": True})["known_heading"] is True
    with pytest.raises(ValueError, match="known_heading"):
        normalise_spec({"known_heading": "yes"})


def _row(case, seed, warp, nees=2.0):
    return {"case": case, "seed": seed, "status": "ok", "rms_warp_m": warp, "nees_mean": nees,
            "predicted_rms_m": warp}


def test_summary_reports_medians_ratios_and_the_nees_verdict():
    rows = [_row("paper", s, 1.0) for s in range(3)] + [_row("full", s, 0.5, nees=2.2) for s in range(4)]
    rows += [_row("full_floor", s, 0.4) for s in range(3)]
    rows.append({"case": "robust_clean", "seed": 0, "status": "error", "error": "EstimatorError: x",
                 "rms_warp_m": None})
    text = faults_study.summary_markdown(rows, seeds=range(3))
    assert "| full / paper (same surveys) | 0.500 | <= 0.6 | yes |" in text
    assert "| full / true-heading floor, paper DVL noise | 1.250 | <= 1.5 | yes |" in text
    assert "over 4 seeds" in text and "1.10 x dof" in text and "holds" in text
    assert "robust_clean seed 0: EstimatorError: x" in text


def test_scenario_set_reaches_every_case_and_the_case_keys_win():
    keys = {"vehicle.standoff_m": 40.0, "faults.dvl_outlier_sigma": 99.0}
    planned = faults_study.specs([0], (), ["rpreset_clean", "rpreset_outliers_3sigma"], keys)
    by_case = {name: spec for name, spec in planned}
    assert by_case["rpreset_clean"]["scenario_overrides"] == keys
    three = by_case["rpreset_outliers_3sigma"]["scenario_overrides"]
    assert three["vehicle.standoff_m"] == 40.0
    assert three["faults.dvl_outlier_sigma"] == 3.0          # the case's own fault size wins
    for _, spec in planned:
        validate_spec(normalise_spec(spec))


def _fault_row(case, seed, rms, warnings="", status="ok"):
    return {"case": case, "seed": seed, "rms_warp_m": rms, "warnings": warnings, "status": status,
            "error": "" if status == "ok" else "EstimatorError: no loop-closure pairs found"}


def test_flag_table_counts_refusals_flags_and_the_worst_unflagged_ratio_per_seed():
    rows = [_fault_row("rpreset_clean", s, 1.0 + s) for s in range(3)]
    rows += [_fault_row("rpreset_abort", 0, 0.0, status="error"),
             _fault_row("rpreset_abort", 1, 90.0, "the map ... do not trust this map"),
             _fault_row("rpreset_abort", 2, 6.0)]                       # unflagged: 6 / 3 = 2.0
    text = faults_study.summary_markdown(rows, range(3), ())
    line = next(ln for ln in text.splitlines() if ln.startswith("| rpreset_abort | 1 |"))
    assert line == "| rpreset_abort | 1 | 1 | 1 | 2.00 |"
    assert "rpreset_outliers_3sigma" not in text                 # cases not run are left out
