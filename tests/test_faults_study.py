"""experiments.faults_study: the case table, resume-safe run files and the summary's ratios."""

import pytest

from experiments import faults_cases, faults_study
from experiments.run import normalise_spec, validate_spec


def test_every_case_is_a_valid_run_spec():
    for name, spec in faults_study.specs(seeds=[0], nees_seeds=[0, 1]):
        if name in faults_cases.BURST_CASES:    # valid once the GPS-burst keys exist (icesim/nav.py)
            try:
                validate_spec(spec)
            except ValueError as exc:
                assert "gps_fixes_per_surfacing" in str(exc), (name, exc)
            continue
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
    rows += [_fault_row("rpreset_abort_85pct", 0, 0.0, status="error"),
             _fault_row("rpreset_abort_85pct", 1, 90.0, "the map ... do not trust this map"),
             _fault_row("rpreset_abort_85pct", 2, 6.0)]                 # unflagged: 6 / 3 = 2.0
    rows += [_fault_row("rpreset_gps_burst", s, 1.0) for s in range(3)]
    rows += [_fault_row("rpreset_gps_gross_burst", 0, 5.0, "GPS fix rejected: fix 3 of the recovery"),
             _fault_row("rpreset_gps_gross_burst", 1, 2.5), _fault_row("rpreset_gps_gross_burst", 2, 1.0)]
    text = faults_study.summary_markdown(rows, range(3), ())
    line = next(ln for ln in text.splitlines() if ln.startswith("| rpreset_abort_85pct | 1 |"))
    assert line == "| rpreset_abort_85pct | 1 | 1 | 1 | 2.00 (2) | yes |"
    # the burst's gross fix is compared with the same bursts without it; "GPS fix rejected" flags
    line = next(ln for ln in text.splitlines() if ln.startswith("| rpreset_gps_gross_burst | 0 |"))
    assert line == "| rpreset_gps_gross_burst | 0 | 1 | 2 | 2.50 (1) | NO |"
    assert ("Worst unflagged map over every case: 2.50 x its reference (rpreset_gps_gross_burst, seed 1)"
            in text)
    assert "rpreset_outliers_3sigma" not in text                 # cases not run are left out


def test_the_size_table_makes_every_fault_size_of_issue_21():
    cases = faults_study.CASES
    for fit in ("paper", "rpreset"):
        for size in ("outliers_3sigma", "outliers_5sigma", "outliers_10sigma", "gps_sigma2", "gps_sigma5",
                     "gps_sigma10", "gps_gross", "gps_gross_burst", "ins_jump_2m", "ins_jump_10m",
                     "ins_jump_50m", "abort_70pct", "abort_85pct",
                     "clock_drift" + "_given" * (fit != "paper")):
            assert f"{fit}_{size}" in cases, (fit, size)
        for offset in (0.05, 0.2, 0.5, 1.0):
            case = cases[f"{fit}_clock_{offset}s" + ("_given" if fit == "rpreset" else "")]
            assert case["scenario_overrides"] == {"faults.dvl_clock_offset_s": offset}
            # the robust preset is told the offset; paper is told nothing
            assert case.get("method_overrides", {}) == ({} if fit == "paper" else
                                                        {"robust.dvl_clock_offset_s": offset})
    # auto at the issue's own size of each fault only
    autos = {name for name, case in cases.items() if case["method"] == "auto"}
    assert autos == {"auto_clean", "auto_loops_clean", "auto_loops_false_near", "auto_outliers_3sigma",
                     "auto_outliers_5sigma", "auto_outliers_10sigma", "auto_gps_sigma5", "auto_gps_burst",
                     "auto_gps_gross_burst", "auto_clock_0.5s_given", "auto_ins_jump_10m", "auto_abort_85pct"}
    assert cases["paper_outliers_5sigma"]["scenario_overrides"] == {
        "faults.dvl_outlier_fraction": 0.05, "faults.dvl_outlier_sigma": 5.0}
    assert cases["icp_mb_second_side_10pct"]["scenario_overrides"] == {
        "faults.multibeam_second_side_fraction": 0.1}
    gross = cases["auto_gps_gross_burst"]["scenario_overrides"]
    assert gross["nav.gps_fixes_per_surfacing"] == 10 and gross["faults.gps_fix_sigma_m"] == 5.0
    assert gross["faults.gps_gross_fix_m"] == 50.0
    # every ratio compares two cases that exist, and the acceptance bounds are the issue's
    bounds = {case: (ref, bound) for _, case, ref, bound in faults_study.RATIOS}
    assert all(case in cases and ref in cases for case, (ref, _) in bounds.items())
    assert bounds["auto_gps_gross_burst"] == ("auto_gps_burst", None)
    assert bounds["rpreset_clock_0.5s_given"] == ("rpreset_clean", 1.10)
    assert bounds["auto_outliers_3sigma"] == ("auto_clean", 1.15)
    assert bounds["paper_gps_sigma5"] == ("paper", 1.20) and bounds["paper_gps_sigma2"][1] is None


def test_case_groups_cover_every_case_and_expand_with_exclusions():
    groups = faults_study.CASE_GROUPS
    assert set().union(*groups.values()) == set(faults_study.CASES)
    assert set(groups["burst"]) == {f"{fit}_{fault}" for fit in ("paper", "rpreset", "auto")
                                    for fault in ("gps_burst", "gps_gross_burst")}
    # the issue's own sizes: every auto case with its paper and robust-preset siblings, one size each
    issue = set(groups["issue_sizes"])
    assert {c for c in faults_study.CASES if c.startswith("auto_")} <= issue
    assert {"paper_clock_0.5s", "rpreset_clock_0.5s_given", "rpreset_ins_jump_10m", "paper_gps_gross",
            "robust_loops_false_near"} <= issue
    assert not issue & {"paper_clock_0.2s", "rpreset_ins_jump_50m", "paper_abort_70pct", "icp_clean"}
    assert set(groups["auto"]) == {c for c in faults_study.CASES if c.startswith("auto_")}
    assert faults_study.expand_cases(None) is None
    chosen = faults_study.expand_cases(["hard", "multibeam"], ["burst"])
    assert "paper" in chosen and "icp_clean" in chosen and "full" not in chosen
    assert not set(chosen) & set(groups["burst"]) and len(chosen) == len(set(chosen))
    assert faults_study.expand_cases(["paper", "summary"]) == list(groups["summary"])   # once each, in order
    assert faults_study.expand_cases(None, ["summary"]) == [c for c in faults_study.CASES
                                                            if c not in groups["summary"]]


def test_cases_that_leave_nothing_to_run_are_refused(tmp_path, capsys):
    assert faults_study.entry(["--out", str(tmp_path), "--cases", "burst", "--exclude", "burst"]) == 2
    assert "leaves no case to run" in capsys.readouterr().err


def test_acceptance_table_has_one_column_per_fit_with_ratio_or_flag_counts():
    rows = [_fault_row(case, s, 1.0) for case in ("paper", "rpreset_clean", "auto_clean") for s in range(4)]
    rows += [_fault_row("rpreset_outliers_5sigma", s, v) for s, v in enumerate((1.0, 1.1, 1.1, 1.9))]
    rows += [_fault_row("auto_outliers_5sigma", s, 1.2) for s in range(4)]
    rows += [_fault_row("auto_ins_jump_10m", 0, 0.0, status="error"),
             _fault_row("auto_ins_jump_10m", 1, 3.0, "INS position jump of 10 m at t = 1000 s"),
             _fault_row("auto_ins_jump_10m", 2, 1.7), _fault_row("auto_ins_jump_10m", 3, 1.1)]
    text = faults_study.summary_markdown(rows, range(4), ())
    line = next(ln for ln in text.splitlines() if ln.startswith("| 5 % DVL outliers at 5 sigma |"))
    assert line == ("| 5 % DVL outliers at 5 sigma | <= 1.15 | — | 1.100 (yes, 4/4 ok) "
                    "| 1.200 (NO, 4/4 ok) |")
    line = next(ln for ln in text.splitlines() if ln.startswith("| an INS jump of 10 m |"))
    assert line == ("| an INS jump of 10 m | flag or refuse | — | — "
                    "| 2/4 flagged or refused, worst unflagged 1.70 |")
    assert faults_cases.acceptance_case("paper", "loops_false_near") == "robust_loops_false_near"
    assert faults_cases.acceptance_case("auto", "clock_0.5s") == "auto_clock_0.5s_given"
    assert faults_cases.acceptance_case("auto", "gps_gross") is None


def test_a_case_run_on_fewer_seeds_is_compared_with_the_same_seeds_of_its_reference():
    rows = [_fault_row("auto_clean", s, v) for s, v in enumerate((1.0, 1.0, 3.0, 3.0))]
    rows += [_fault_row("auto_outliers_3sigma", s, 1.1) for s in (0, 1)]      # seeds 2, 3 not run
    text = faults_study.summary_markdown(rows, range(4), ())
    assert "| 5 % DVL outliers at 3 sigma, auto / clean | 1.100 | <= 1.15 | yes |" in text
    assert "| 5 % DVL outliers at 3 sigma | <= 1.15 | — | — | 1.100 (yes, 2/2 ok) |" in text
