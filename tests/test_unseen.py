"""experiments.unseen: the families grid (>= 6 documented families, each a valid world), the plan
(the reference always run, each method beside its floor, the sweep's own specs), the acceptance
verdicts on runs whose numbers are known (a stand-in for run_one), a tiny real study, and the
realism study's --floor columns."""

from __future__ import annotations

import csv
import json
import math

import pytest

from experiments import realism, realism_report, study_runs, unseen
from experiments.realism_axes import Axis
from experiments.sweep_grid import load_grid, validate_grid

# per family: (paper, matched, floor) map RMS in m, the seed adds 0.001 m per seed
KNOWN = {"easy": (1.0, 0.9, 0.85), "hard": (2.0, 2.2, 1.0)}

TINY_GRID = """
name = "tiny"
scenario = "small"
methods = ["paper"]
seeds = 1
[[study]]
name = "easy"
description = "the small preset as it is"
[[study]]
name = "hard"
description = "the small preset, turning faster and farther out"
[study.scenario_overrides]
"motion.heading_rate_range_deg_h" = [60.0, 120.0]
"vehicle.standoff_m" = 30.0
"""


def fake_run_one(spec):
    """Instant runs with the numbers of KNOWN (family told by its stand-off override)."""
    family = "hard" if "vehicle.standoff_m" in spec["scenario_overrides"] else "easy"
    paper, matched, floor = KNOWN[family]
    if spec["method"] == "baseline":
        return {"status": "error", "error": "EstimatorError: no loop-closure pairs", "method": "baseline",
                "simulate_seconds": 0.0}
    value = floor if spec.get("known_heading") else {"paper": paper, "matched": matched}[spec["method"]]
    return {"method": spec["method"], "seed": spec["seed"], "status": "ok", "error": "",
            "simulate_seconds": 0.0, "rms_warp_m": value + 0.001 * spec["seed"], "heading_rmse_deg": 0.1,
            "n_pairs": 50}


@pytest.fixture
def fake_runs(monkeypatch):
    import experiments.run

    monkeypatch.setattr(experiments.run, "run_one", fake_run_one)


@pytest.fixture
def tiny_grid(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY_GRID, encoding="utf-8")
    return path


def test_the_families_grid_has_six_documented_valid_families_that_differ():
    grid = load_grid(unseen.DEFAULT_GRID)
    assert len(grid.studies) >= 6
    assert all(s.description and s.scenario_overrides for s in grid.studies)
    validate_grid(grid)                          # every family builds a valid world (nothing simulated)
    worlds = {json.dumps(sorted(s.scenario_overrides), default=str) for s in grid.studies}
    assert len(worlds) == len(grid.studies)
    varied = {k.split(".")[0] + "." + k.split(".")[1] for s in grid.studies for k, _ in s.scenario_overrides}
    # sizes, shapes, rates, reversals, drift speeds, stand-offs and depths all vary across families
    for key in ("iceberg.family", "iceberg.perimeter_range_m", "motion.heading_rate_range_deg_h",
                "motion.reversal_count_range", "motion.speed_range_m_s", "vehicle.standoff_m",
                "vehicle.depth_m"):
        assert key in varied, key


def test_the_plan_always_runs_the_reference_and_each_floor(tiny_grid):
    grid = load_grid(tiny_grid)
    plan = unseen.Plan(grid.studies, ("paper", "matched"), "paper",
                       study_runs.floor_methods(["paper", "matched"], "own"), (0, 1), grid)
    assert plan.labels() == ["paper", "matched", "paper floor", "matched floor"]
    specs = plan.all_specs()
    assert len(specs) == 2 * 4 * 2
    hard = plan.specs(grid.studies[1], "matched floor")
    assert [s["seed"] for s in hard] == [0, 1] and all(s["known_heading"] for s in hard)
    assert hard[0]["scenario_overrides"]["vehicle.standoff_m"] == 30.0
    # a method's spec is exactly the sweep's spec of that study (so its run file is the sweep's)
    (sweep_spec,) = [r.spec for r in grid.studies[1].runs(grid.resolve_scenario) if r.seed == 0]
    assert plan.specs(grid.studies[1], "paper")[0] == dict(sweep_spec)
    known = unseen.Plan(grid.studies, ("paper",), "paper", {"paper": "paper"}, (0,), grid, known_pairs=True)
    (spec,) = known.specs(grid.studies[0], "paper")
    assert spec["scenario_overrides"]["faults.loop_closures"] is True
    assert spec["method_overrides"] == {"pairs.source": "survey"}


def test_verdicts_follow_the_thresholds(tmp_path, tiny_grid, fake_runs, capsys):
    out = tmp_path / "acc"
    argv = ["--grid", str(tiny_grid), "--out", str(out), "--methods", "matched,baseline", "--seeds", "0-2",
            "--workers", "0"]
    assert unseen.main(argv) == 0
    with (out / "acceptance.csv").open(encoding="utf-8") as fh:
        rows = {(r["family"], r["label"]): r for r in csv.DictReader(fh)}
    # easy (median seed 1): matched 0.901 / floor 0.851 = 1.06 <= 1.2, / paper 1.001 = 0.9 <= 1.05: PASS
    easy = rows[("easy", "matched")]
    assert float(easy["ratio_to_floor"]) == pytest.approx(0.901 / 0.851)
    assert float(easy["ratio_to_reference"]) == pytest.approx(0.901 / 1.001) and easy["verdict"] == "PASS"
    # hard: matched 2.2 > 1.2 × floor 1.0 and > 1.05 × paper 2.0: FAIL; paper 2.0 / 1.0 > 1.2: FAIL
    assert rows[("hard", "matched")]["verdict"] == "FAIL" and rows[("hard", "paper")]["verdict"] == "FAIL"
    assert rows[("easy", "paper")]["verdict"] == "PASS"       # 1.001 / 0.851 = 1.18 <= 1.2
    # every baseline run failed: an infinite median, a FAIL, and its message in the table
    base = rows[("easy", "baseline")]
    assert math.isinf(float(base["median"])) and base["verdict"] == "FAIL"
    text = (out / "acceptance.md").read_text(encoding="utf-8")
    assert "no loop-closure pairs" in text and "| `easy` | the small preset as it is |" in text
    assert "- `matched`: 1/2 families pass; fails on `hard`." in text
    # looser thresholds on the command line pass the hard family's matched; --strict exits 1 on a FAIL
    capsys.readouterr()
    loose_argv = [*argv, "--summarize", "--max-floor-ratio", "2.5", "--max-reference-ratio", "1.2"]
    assert unseen.main(loose_argv) == 0
    with (out / "acceptance.csv").open(encoding="utf-8") as fh:
        loose = {(r["family"], r["label"]): r["verdict"] for r in csv.DictReader(fh)}
    assert loose[("hard", "matched")] == "PASS"
    assert unseen.main([*argv, "--summarize", "--strict"]) == 1
    # resume: nothing left to run
    assert unseen.main([*argv, "--resume"]) == 0
    assert json.loads((out / "manifest.json").read_text(encoding="utf-8"))["computed"] == 0


def test_a_tiny_real_study(tmp_path, tiny_grid):
    out = tmp_path / "real"
    argv = ["--grid", str(tiny_grid), "--out", str(out), "--methods", "paper", "--seeds", "0-1",
            "--families", "hard", "--workers", "0"]
    assert unseen.main(argv) == 0
    with (out / "acceptance.csv").open(encoding="utf-8") as fh:
        rows = {r["label"]: r for r in csv.DictReader(fh)}
    assert set(rows) == {"paper", "paper floor"}
    assert all(int(r["n_ok"]) == 2 and float(r["median"]) > 0 for r in rows.values())
    assert float(rows["paper"]["ratio_to_floor"]) == pytest.approx(
        float(rows["paper"]["median"]) / float(rows["paper floor"]["median"]))
    assert rows["paper"]["verdict"] in ("PASS", "FAIL")


@pytest.mark.parametrize(("argv", "message"), [
    (["--families", "nope"], "not in"),
    (["--methods", "no-such-method", "--reference", "nope"], "not a method"),
    (["--floor", "nope"], "must be own, none or a method"),
    (["--max-floor-ratio", "0"], "must be > 0"),
    (["--grid", "{tmp}/missing.toml"], "cannot be read"),
    (["--summarize", "--out", "{tmp}/none"], "no such folder"),
])
def test_bad_arguments_exit_2_naming_the_problem(tmp_path, capsys, argv, message):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "out")]
    assert unseen.entry(argv) == 2
    assert message in capsys.readouterr().err


def test_realism_floor_columns_run_with_the_true_heading_and_reach_the_findings(tmp_path, fake_runs):
    labels = realism.with_floors(["paper", "matched"])
    assert labels == ["paper", "matched", "paper floor", "matched floor"]
    assert realism.label_method("paper floor") == ("paper", True)
    out = tmp_path / "realism"
    argv = ["--quick", "--workers", "0", "--out", str(out), "--axes", "standoff", "--methods", "paper",
            "--floor"]
    assert realism.main(argv) == 0
    runs = {p.name: json.loads(p.read_text()) for p in (out / "runs").glob("*.json")}
    floors = [r for name, r in runs.items() if "-paper-floor-" in name]
    assert len(floors) == 2
    assert all(r["spec"]["known_heading"] and r["label"] == "paper floor" for r in floors)
    findings = (out / "findings.md").read_text(encoding="utf-8")
    assert "## Against the known-heading floor" in findings
    # the fake (both points set the stand-off: its "hard" family): paper 2.0, its floor 1.0
    assert "- `paper`: 0 of 2 points within 1.2 × its floor; worst 2.00" in findings
    table = (out / "realism.md").read_text(encoding="utf-8")
    assert "paper floor" in table
    summary = [{"axis": "a", "series": "", "point": "p", "method": m, "status": "ok", "median": v}
               for m, v in (("paper", 1.1), ("paper floor", 1.0))]
    axis = Axis("a", "mission", "a", ())
    assert "1 of 1 points within 1.2" in realism_report.floor_findings(summary, [axis], ["paper"], 1.2)
