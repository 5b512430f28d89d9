"""The cases of the faults study (:mod:`experiments.faults_study`) and the ratios its summary reports.

A case is a partial :func:`experiments.run.run_one` spec (``method``, ``method_overrides``,
``scenario_overrides``, ``known_heading``; scenario ``paper`` unless named); the study adds the seed.

Two groups. The older study (``reports/faults/summary.md``): ``paper`` and ``full`` on the same
surveys, ``full`` with the true heading given (the floor), also on ``paper-physical``, the robust fit
(``paper`` + Cauchy IRLS on A2/A4 + DVL screening) on clean data and with 5 % DVL outliers at 10 σ, a
dropout, sentinels + duplicated + jittered timestamps and survey loop closures with 10 % false pairs,
and the same without robustness.

The hard faults of issue 21 (``reports/faults/hard/``), as real missions have them (the keys:
``docs/simulation.md``, "Faults as real missions have them"), each at every size the issue lists and
generated from :data:`FAULT_SIZES`: a fault case ``<fit>_<fault>`` for each fit it names, ``paper``
(the `paper` method), ``rpreset`` (the ``robust`` preset: the ping screen, INS jumps removed, Cauchy
loss on A2 and A4) and ``auto`` (the recommended method, at the issue's own size of each fault, since
a fit takes seconds). A fault the fit can be told of (the DVL clock offset) is given to ``rpreset`` and
``auto`` through ``robust.dvl_clock_offset_s`` (case name ``..._given``), never to ``paper``. Each fault
case is compared with the same fit on the clean survey (``paper``, ``rpreset_clean``, ``auto_clean``);
the gross fix in a burst of GPS fixes with the same burst without the gross fix. The survey's loop
closures (10 % false pairs 3–20 m along the wall) are fitted with the pair source ``survey`` and the
Cauchy loss; the multibeam's faults reach the fit through ICP pairs (``pairs.source = "icp"``; a
DVL-track fit simulates no multibeam).
"""

from __future__ import annotations

from typing import Any

ROBUST = {"robust.loss": "cauchy"}
PLAIN = {"screening.dvl": False}
OUTLIERS = {"faults.dvl_outlier_fraction": 0.05, "faults.dvl_outlier_sigma": 10.0}
DROPOUT = {"faults.dvl_dropout_count": 1, "faults.dvl_dropout_duration_s": 60.0}
DIRTY_TIME = {"faults.dvl_sentinel_fraction": 0.02, "faults.duplicate_fraction": 0.02,
              "faults.time_jitter_s": 0.01, "faults.dvl_dropout_count": 1,
              "faults.dvl_dropout_mode": "lock_loss"}
LOOPS = {"faults.loop_closures": True}
FALSE_LOOPS = {"faults.loop_closures": True, "faults.false_pair_fraction": 0.1}
DENSE = {"faults.loop_closure_spacing_s": 2.0}   # ≈ 65 detections over the overlap instead of ≈ 13
NEAR_FALSE_LOOPS = FALSE_LOOPS | {"faults.false_pair_min_offset_m": 3.0,
                                  "faults.false_pair_max_offset_m": 20.0}
SURVEY_PAIRS = ROBUST | {"pairs.source": "survey"}
ICP = {"pairs.source": "icp"}
# a burst of 10 fixes per surfacing, 5 m common error (keys of the GPS-burst work, icesim/nav.py)
GPS_BURST = {"nav.gps_fixes_per_surfacing": 10, "faults.gps_fix_sigma_m": 5.0}
GPS_GROSS = {"faults.gps_gross_fix_m": 50.0, "faults.gps_gross_fix": "end"}

# the fits of the fault cases: case-name prefix -> the spec's method
FITS = {"paper": "paper", "rpreset": "robust", "auto": "auto"}
FIT_WORDS = {"paper": "paper", "rpreset": "robust preset", "auto": "auto"}

# (fault, scenario keys, fits, the fault's size given to the fit as method keys, reference fault,
#  ratio bound of issue 21's acceptance or None, the fault in words, the reference in words). The
# reference is the same fit's case of that fault ("clean": the fit on the clean survey). ``auto``
# runs only at the issue's own size of a fault.
FAULT_SIZES: list[tuple[str, dict[str, Any], str, dict[str, Any], str, float | None, str, str]] = [
    *((f"outliers_{s}sigma", {"faults.dvl_outlier_fraction": 0.05, "faults.dvl_outlier_sigma": float(s)},
       "paper rpreset auto", {}, "clean", 1.15, f"5 % DVL outliers at {s} sigma", "clean")
      for s in (3, 5, 10)),
    *((f"gps_sigma{s}", {"faults.gps_fix_sigma_m": float(s)}, "paper rpreset" + " auto" * (s == 5), {},
       "clean", 1.20 if s == 5 else None, f"GPS fixes with sigma {s} m", "exact fixes") for s in (2, 5, 10)),
    ("gps_gross", GPS_GROSS, "paper rpreset", {}, "clean", None,
     "one gross GPS fix (50 m) among single fixes (not observable)", "clean"),
    ("gps_burst", GPS_BURST, "paper rpreset auto", {}, "clean", None,
     "bursts of 10 GPS fixes, sigma 5 m", "exact single fixes"),
    ("gps_gross_burst", GPS_BURST | GPS_GROSS, "paper rpreset auto", {}, "gps_burst", None,
     "one gross fix (50 m) in a burst of 10", "the same bursts without it (flag or refuse; else <= 2)"),
    *((f"clock_{s}s", {"faults.dvl_clock_offset_s": s}, "paper rpreset" + " auto" * (s == 0.5),
       {"robust.dvl_clock_offset_s": s}, "clean", 1.10 if s == 0.5 else None, f"DVL clock {s} s late",
       "clean") for s in (0.05, 0.2, 0.5, 1.0)),
    ("clock_drift", {"faults.dvl_clock_offset_s": 0.1, "faults.dvl_clock_drift_ppm": 100.0}, "paper rpreset",
     {"robust.dvl_clock_offset_s": 0.1}, "clean", None, "DVL clock 0.1 s + 100 ppm (the drift not given)",
     "clean"),
    *((f"ins_jump_{s}m", {"faults.ins_jump_m": float(s), "faults.ins_jump_at_fraction": 0.5},
       "paper rpreset" + " auto" * (s == 10), {}, "clean", None, f"INS jump of {s} m",
       "clean (flag or refuse; else <= 2)") for s in (2, 10, 50)),
    *((f"abort_{p}pct", {"faults.abort_fraction": p / 100}, "paper rpreset" + " auto" * (p == 85), {},
       "clean", None, f"aborted at {p} %, no overlap", "clean (flag or refuse)") for p in (70, 85)),
]
# the faults at the issue's own size (where auto runs), and the single-fix gross GPS fix
ISSUE_FAULTS = {"clean", "loops_clean", "loops_false_near", "gps_gross",
                *(fault for fault, _, fits, *_ in FAULT_SIZES if "auto" in fits.split())}
GIVEN_TO = ("rpreset", "auto")   # the fits a fault's size is given to (``paper`` is told nothing)

CASES: dict[str, dict[str, Any]] = {
    "paper": {"method": "paper"},
    "full": {"method": "full"},
    "full_floor": {"method": "full", "known_heading": True},
    # what the DVL alone permits: the INS made perfect, the true heading given
    "full_floor_nav_off": {"method": "full", "known_heading": True,
                           "scenario_overrides": {"nav.noise_enabled": False}},
    "matched": {"method": "matched"},
    # the consistency check where the noise model is complete: the DVL's stated noise only
    "full_nav_off": {"method": "full", "scenario_overrides": {"nav.noise_enabled": False}},
    "full_physical": {"method": "full", "scenario": "paper-physical"},
    "full_physical_floor": {"method": "full", "scenario": "paper-physical", "known_heading": True},
    "robust_clean": {"method": "paper", "method_overrides": ROBUST},
    "robust_outliers": {"method": "paper", "method_overrides": ROBUST, "scenario_overrides": OUTLIERS},
    "plain_clean": {"method": "paper", "method_overrides": PLAIN},
    "plain_outliers": {"method": "paper", "method_overrides": PLAIN, "scenario_overrides": OUTLIERS},
    "robust_dropout": {"method": "paper", "method_overrides": ROBUST, "scenario_overrides": DROPOUT},
    "plain_dropout": {"method": "paper", "method_overrides": PLAIN, "scenario_overrides": DROPOUT},
    "robust_sentinels_dups": {"method": "paper", "method_overrides": ROBUST,
                              "scenario_overrides": DIRTY_TIME},
    "robust_loops_clean": {"method": "paper", "method_overrides": SURVEY_PAIRS, "scenario_overrides": LOOPS},
    "robust_loops_false": {"method": "paper", "method_overrides": SURVEY_PAIRS,
                           "scenario_overrides": FALSE_LOOPS},
    "plain_loops_false": {"method": "paper", "method_overrides": {"pairs.source": "survey"},
                          "scenario_overrides": FALSE_LOOPS},
    "robust_loops_clean_dense": {"method": "paper", "method_overrides": SURVEY_PAIRS,
                                 "scenario_overrides": LOOPS | DENSE},
    "robust_loops_false_dense": {"method": "paper", "method_overrides": SURVEY_PAIRS,
                                 "scenario_overrides": FALSE_LOOPS | DENSE},
}
SUMMARY_CASES = tuple(CASES)   # the older study's (reports/faults/summary.md)
CASES |= {   # the hard faults: the clean references, the survey's loop closures, then FAULT_SIZES
    "rpreset_clean": {"method": "robust"},
    "auto_clean": {"method": "auto"},
    "robust_loops_false_near": {"method": "paper", "method_overrides": SURVEY_PAIRS,
                                "scenario_overrides": NEAR_FALSE_LOOPS},
    "rpreset_loops_clean": {"method": "robust", "method_overrides": SURVEY_PAIRS,
                            "scenario_overrides": LOOPS},
    "rpreset_loops_false_near": {"method": "robust", "method_overrides": SURVEY_PAIRS,
                                 "scenario_overrides": NEAR_FALSE_LOOPS},
    "auto_loops_clean": {"method": "auto", "method_overrides": SURVEY_PAIRS, "scenario_overrides": LOOPS},
    "auto_loops_false_near": {"method": "auto", "method_overrides": SURVEY_PAIRS,
                              "scenario_overrides": NEAR_FALSE_LOOPS},
}
REFERENCE = {"paper": "paper", "rpreset": "rpreset_clean", "auto": "auto_clean"}   # a fit's clean case

# (label, case, reference case, requirement as a ratio bound or None)
RATIOS: list[tuple[str, str, str, float | None]] = [
    ("full / paper (same surveys)", "full", "paper", 0.6),
    ("full / true-heading floor, paper DVL noise", "full", "full_floor", 1.5),
    ("true-heading floor with a perfect INS (DVL noise only) / paper", "full_floor_nav_off", "paper", None),
    ("matched (2 s) / paper", "matched", "paper", None),
    ("full / true-heading floor, physical DVL noise", "full_physical", "full_physical_floor", 1.5),
    ("5 % outliers at 10 sigma, robust / clean", "robust_outliers", "robust_clean", 1.10),
    ("5 % outliers at 10 sigma, non-robust / clean", "plain_outliers", "plain_clean", None),
    ("one 60 s dropout, robust / clean", "robust_dropout", "robust_clean", 1.10),
    ("one 60 s dropout, without screening or bridging / clean", "plain_dropout", "plain_clean", None),
    ("10 % false loop pairs, robust / clean pairs", "robust_loops_false", "robust_loops_clean", 1.20),
    ("10 % false loop pairs, non-robust / clean pairs", "plain_loops_false", "robust_loops_clean", None),
    ("10 % false loop pairs, 2 s detection spacing, robust / clean pairs", "robust_loops_false_dense",
     "robust_loops_clean_dense", 1.20),
    ("sentinels + duplicated + jittered times + lock loss / clean", "robust_sentinels_dups",
     "robust_clean", None),
    ("10 % false loop pairs 3-20 m from the true partner, paper + Cauchy / clean pairs",
     "robust_loops_false_near", "robust_loops_clean", 1.20),
    ("10 % false loop pairs 3-20 m from the true partner, robust preset / clean pairs",
     "rpreset_loops_false_near", "rpreset_loops_clean", 1.20),
    ("10 % false loop pairs 3-20 m from the true partner, auto + Cauchy / clean pairs",
     "auto_loops_false_near", "auto_loops_clean", 1.20),
]



def _fault_cases() -> tuple[dict[str, dict[str, Any]], list[tuple[str, str, str, float | None]]]:
    """The cases and ratio rows of :data:`FAULT_SIZES`, then of the multibeam's faults at 2 and 10 %
    (through ICP pairs, against the same fit on the clean survey)."""
    cases: dict[str, dict[str, Any]] = {}
    ratios = []
    for fault, keys, fits, given, ref, bound, what, against in FAULT_SIZES:
        for fit in fits.split():
            told = given if fit in GIVEN_TO else {}
            name = f"{fit}_{fault}" + ("_given" if told else "")
            cases[name] = {"method": FITS[fit], "scenario_overrides": keys} | (
                {"method_overrides": told} if told else {})
            how = FIT_WORDS[fit] + " (given)" * bool(told)
            ratios.append((f"{what}, {how} / {against}", name,
                           REFERENCE[fit] if ref == "clean" else f"{fit}_{ref}", bound))
    cases["icp_clean"] = {"method": "paper", "method_overrides": ICP}
    for kind, what in (("water_column", "water-column returns"),
                       ("second_side", "beams tried for a second side")):
        for pct in (2, 10):
            name = f"icp_mb_{kind}_{pct}pct"
            cases[name] = {"method": "paper", "method_overrides": ICP,
                           "scenario_overrides": {f"faults.multibeam_{kind}_fraction": pct / 100}}
            ratios.append((f"{pct} % multibeam {what}, ICP pairs / clean", name, "icp_clean", None))
    return cases, ratios


_cases, _ratios = _fault_cases()
CASES |= _cases
RATIOS += _ratios
NEES_CASE = "full"
# the ratio rows that compare methods on clean surveys, not a fault with its reference
METHOD_COMPARISONS = ("full", "full_floor_nav_off", "matched", "full_physical")
MULTIBEAM_CASES = tuple(name for name in CASES if name.startswith("icp_"))
# the cases that need the GPS-burst keys (nav.gps_fixes_per_surfacing): left out of a run until they exist
BURST_CASES = tuple(name for name, case in CASES.items()
                    if "nav.gps_fixes_per_surfacing" in case.get("scenario_overrides", {}))
# --cases takes these names for their cases: the older study, the hard faults (with the clean
# `paper` and loop references, without the multibeam's), the hard faults at the issue's own sizes,
# the multibeam's, auto's (the costly fits: run them last) and the GPS bursts'
CASE_GROUPS: dict[str, tuple[str, ...]] = {
    "summary": SUMMARY_CASES,
    "hard": ("paper", "robust_loops_clean", *(name for name in CASES if name not in SUMMARY_CASES
                                             and name not in MULTIBEAM_CASES)),
    # the acceptance's rows: auto's cases with their paper and robust-preset siblings, and the
    # single-fix gross GPS fix (a cheaper study of a second scenario)
    "issue_sizes": ("paper", "robust_loops_clean", "robust_loops_false_near", *(
        name for name in CASES if name not in SUMMARY_CASES and name not in MULTIBEAM_CASES
        and (name.removeprefix("paper_").removeprefix("rpreset_").removeprefix("auto_").removesuffix("_given")
             in ISSUE_FAULTS))),
    "multibeam": MULTIBEAM_CASES,
    "auto": tuple(name for name, case in CASES.items() if case["method"] == "auto"),
    "burst": BURST_CASES,
}

# issue 21's acceptance, one row per fault (the fault's suffix of the case names): a ratio of medians
# with its bound, or (bound None) a fault the fit must flag or refuse
ACCEPTANCE: list[tuple[str, float | None, str]] = [
    *((f"5 % DVL outliers at {s} sigma", 1.15, f"outliers_{s}sigma") for s in (3, 5, 10)),
    ("10 % false loop pairs 3-20 m from the true partner (survey pairs, Cauchy loss)", 1.20,
     "loops_false_near"),
    ("GPS fix errors of sigma 5 m / exact fixes", 1.20, "gps_sigma5"),
    ("a DVL clock offset of 0.5 s (given to the robust preset and auto)", 1.10, "clock_0.5s"),
    ("one gross GPS fix (50 m), single fixes", None, "gps_gross"),
    ("one gross GPS fix (50 m) in a burst of 10 fixes", None, "gps_gross_burst"),
    ("an INS jump of 10 m", None, "ins_jump_10m"),
    ("aborted at 85 %, no overlap", None, "abort_85pct"),
]


def acceptance_case(fit: str, fault: str) -> str | None:
    """The case of ``fault`` (a suffix of :data:`ACCEPTANCE`) under ``fit`` (a key of :data:`FITS`),
    None if there is none; the survey's false loop pairs under ``paper`` are ``robust_loops_*``
    (paper + the Cauchy loss)."""
    prefix = "robust" if (fit, fault) == ("paper", "loops_false_near") else fit
    for name in (f"{prefix}_{fault}", f"{prefix}_{fault}_given"):
        if name in CASES:
            return name
    return None
