"""experiments.rotation_study: the plan (rates × reversals, the r = 0 world once, each method beside
its known-heading floor), the statistics (a failed run is an infinite error), the break-points and
their why on runs whose numbers are known (a stand-in for run_one), and a tiny real study."""

from __future__ import annotations

import csv
import json
import math

import pytest

from experiments import rotation_study, rotation_why, study_runs
from experiments.rotation_study import RATE_KEY, REVERSAL_KEY


def mean_rate(spec) -> float:
    lo, hi = spec["scenario_overrides"][RATE_KEY]
    return (lo + hi) / 2


def fake_run_one(spec):
    """Instant runs with known numbers: the floor 0.4 m; paper 0.5 + (r/100)² m (+0.01 m per seed),
    ×10 with reversals; with 2 reversals at r >= 100 every paper run fails (no pairs)."""
    rate = mean_rate(spec)
    reversals = spec["scenario_overrides"][REVERSAL_KEY][0]
    row = {"scenario": spec["scenario"], "method": spec["method"], "seed": spec["seed"], "status": "ok",
           "known_heading": spec.get("known_heading", False), "error": "", "simulate_seconds": 0.0}
    if spec.get("known_heading"):
        return row | {"rms_warp_m": 0.4 + 0.001 * spec["seed"], "heading_rmse_deg": 0.0,
                      "variance_factor": 400.0, "n_pairs": 60, "loop_gap_rms_m": 0.2,
                      "loop_gap_p2p_rms_m": 0.25}
    if reversals == 2 and rate >= 100:
        return row | {"status": "error", "error": "EstimatorError: no loop-closure pairs"}
    rms = (0.5 + (rate / 100) ** 2) * (10 if reversals and rate else 1) + 0.01 * spec["seed"]
    return row | {"rms_warp_m": rms, "heading_rmse_deg": 0.05 + rate / 10, "A3_chi2_per_dof": 0.4 + rate / 10,
                  "variance_factor": 500.0, "n_pairs": 60 - rate / 10, "loop_gap_rms_m": 0.3,
                  "loop_gap_p2p_rms_m": 0.4}


@pytest.fixture
def fake_runs(monkeypatch):
    import experiments.run

    monkeypatch.setattr(experiments.run, "run_one", fake_run_one)


def test_plan_runs_the_zero_rate_world_once_and_pairs_every_method_with_its_floor():
    points = tuple(rotation_study.points([0, 50, 100], [0, 2]))
    plan = rotation_study.Plan("paper", points, ("paper", "matched"),
                               study_runs.floor_methods(["paper", "matched"], "own"), (0, 1))
    assert plan.labels() == ["paper", "matched", "paper floor", "matched floor"]
    specs = plan.all_specs()
    # 3 rates × 2 series, r = 0 shared: 5 worlds × 4 labels × 2 seeds
    assert len(specs) == 5 * 4 * 2
    assert sum(s.get("known_heading", False) for s in specs) == 5 * 2 * 2
    zero = [p for p in plan.points if p.rate_deg_h == 0]
    assert zero[0].overrides() == zero[1].overrides() == {RATE_KEY: [0.0, 0.0], REVERSAL_KEY: [0, 0]}
    assert rotation_study.Point(2, 100).overrides() == {RATE_KEY: [50.0, 150.0], REVERSAL_KEY: [2, 2]}
    # one floor for all: only paper's
    one = rotation_study.Plan("paper", plan.points, ("paper", "matched"),
                              study_runs.floor_methods(["paper", "matched"], "paper"), (0,))
    assert one.labels() == ["paper", "matched", "paper floor"]
    known = rotation_study.method_spec("paper", rotation_study.Point(0, 25), "paper", 3, known_pairs=True)
    assert known["scenario_overrides"]["faults.loop_closures"] is True
    assert known["method_overrides"] == {"pairs.source": "survey"}


def test_a_failed_run_is_an_infinite_error_and_the_quartiles_stay_defined():
    ok = {"status": "ok", "rms_warp_m": 1.0, "simulate_seconds": 1.0}
    bad = {"status": "error", "error": "EstimatorError: no loop-closure pairs", "simulate_seconds": 1.0}
    s = study_runs.cell_stats([ok, ok | {"rms_warp_m": 3.0}, bad])
    assert (s["median"], s["n_ok"], s["n_failed"]) == (3.0, 2, 1)
    assert s["q25"] == 1.0 and math.isinf(s["q75"])
    assert s["errors"] == {"EstimatorError: no loop-closure pairs": 1}
    s = study_runs.cell_stats([ok, bad, bad], missing=2)
    assert math.isinf(s["median"]) and s["n_missing"] == 2
    assert study_runs.cell_stats([ok | {"rms_warp_m": None}])["n_failed"] == 1   # no finite metric
    assert math.isnan(study_runs.cell_stats([])["median"])
    # a run whose simulation failed (no simulate_seconds) has no survey: left out, counted apart
    no_survey = {"status": "error", "error": "RayMissError: no ice within range", "simulate_seconds": None}
    s = study_runs.cell_stats([ok, no_survey, ok | {"rms_warp_m": 2.0}])
    assert (s["n"], s["n_no_survey"], s["median"]) == (2, 1, 1.5)
    assert s["no_survey_errors"] == {"RayMissError: no ice within range": 1} and s["errors"] == {}
    assert study_runs.cell_text(study_runs.cell_stats([no_survey])) == "no survey"
    assert math.isnan(study_runs.ratio(1.0, math.inf)) and math.isinf(study_runs.ratio(math.inf, 2.0))


def test_break_points_and_their_why_on_known_runs(tmp_path, fake_runs):
    out = tmp_path / "rot"
    argv = ["--out", str(out), "--methods", "paper", "--seeds", "0-2", "--rates", "0,50,100,150",
            "--reversals", "0,2", "--workers", "0"]
    assert rotation_study.main(argv) == 0
    with (out / "rotation.csv").open(encoding="utf-8") as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == 2 * 4 * 2            # series × rates × (paper, paper floor)
    row = next(r for r in table if r["label"] == "paper" and r["series"] == "no reversals"
               and float(r["rate_deg_h"]) == 100)
    assert float(row["median"]) == pytest.approx(1.51)              # 1.5 + 0.01 × the median seed
    assert float(row["ratio_to_floor"]) == pytest.approx(1.51 / 0.401)
    text = (out / "rotation.md").read_text(encoding="utf-8")
    # no reversals: 0.75/0.4 < 2 at 50, 1.5/0.4 > 2 at 100; heading error and residuals grow
    assert "- `paper`, no reversals: breaks at 100 deg/h" in text
    assert "the heading model cannot follow the rotation" in text      # read on A3's χ², not the
    assert "DVL residual χ²/dof 0.400 → 10.4 (×26.0)" in text           # (constant) variance factor
    # 2 reversals: 10 × 0.75 at 50; every run fails from 100 on: the worst point names the pairs
    assert "- `paper`, 2 reversals: breaks at 50 deg/h" in text
    assert "the loop pairs: most runs failed" in text and "no loop-closure pairs" in text
    assert (out / "fig-rotation.png").stat().st_size > 0
    manifest = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
    assert manifest["total_runs"] == 7 * 2 * 3 and manifest["computed"] == 7 * 2 * 3
    # resume: nothing to run; summarize: the same tables from the files
    assert rotation_study.main([*argv, "--resume"]) == 0
    assert json.loads((out / "manifest.json").read_text(encoding="utf-8"))["computed"] == 0
    assert rotation_study.main([*argv, "--summarize"]) == 0
    assert (out / "rotation.md").read_text(encoding="utf-8") == text


def test_a_method_that_holds_says_so():
    rows = [{"series": "no reversals", "rate_deg_h": r, "label": "paper", "method": "paper",
             "is_floor": False, "median": 0.5, "floor_median": 0.45, "ratio_to_floor": 0.5 / 0.45,
             "n": 3, "n_failed": 0, "errors": {}} for r in (0.0, 100.0)]
    lines = rotation_why.findings(rows, ["paper"], {"paper": "paper"}, 2.0)
    assert lines == ["- `paper`, no reversals: holds to 100 deg/h (worst 1.11 × its floor, at 0 deg/h)."]
    assert rotation_why.break_point(rows, 1.1) is rows[0]


def test_a_tiny_real_study(tmp_path):
    out = tmp_path / "real"
    argv = ["--out", str(out), "--base", "small", "--methods", "paper", "--seeds", "0-1", "--rates", "50",
            "--reversals", "0,2", "--workers", "0"]
    assert rotation_study.main(argv) == 0
    with (out / "rotation.csv").open(encoding="utf-8") as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == 2 * 2 and all(int(r["n_ok"]) == 2 for r in table)
    # the floor's heading error is only its spline's least-squares misfit to the true heading:
    # below the method's, whose heading comes from the data
    for series in ("no reversals", "2 reversals"):
        cells = {r["label"]: r for r in table if r["series"] == series}
        assert (float(cells["paper floor"]["median_heading_rmse_deg"])
                < float(cells["paper"]["median_heading_rmse_deg"]))
    assert all(float(r["median"]) > 0 for r in table)


@pytest.mark.parametrize(("argv", "message"), [
    (["--rates", "x"], "comma-separated list of numbers"),
    (["--rates", "-5"], "none negative"),
    (["--methods", "no-such-method"], "none of them is a method"),
    (["--floor", "nope"], "must be own, none or a method"),
    (["--break-ratio", "1"], "must be > 1"),
    (["--summarize", "--out", "{tmp}/none"], "no such folder"),
])
def test_bad_arguments_exit_2_naming_the_problem(tmp_path, capsys, argv, message):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "out")]
    assert rotation_study.entry(argv) == 2
    assert message in capsys.readouterr().err
