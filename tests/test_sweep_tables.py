"""Sweep storage, tables and figures, on fake run functions in this process (fast)."""

from __future__ import annotations

import json
import random
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from experiments import sweep_store
from experiments.sweep import SweepOptions, run_sweep, summarize
from experiments.sweep_grid import parse_grid
from experiments.sweep_plots import method_colours
from experiments.sweep_tables import pick_records, runs_frame, summary_frame

BASE = {"paper": 1.0, "baseline": 5.0, "matched": 0.8}


def fake_run(spec):
    """Deterministic fake metrics; 8 elements fail like an estimator rejection, 3 raise."""
    elements = spec["method_overrides"].get("position_elements", 4)
    if elements == 8:
        return {"status": "error", "error": "EstimatorError: knot span 3 contains no soundings"}
    if elements == 3:
        raise RuntimeError("boom")
    warp = BASE[spec["method"]] * (1 + 0.1 * spec["seed"]) / (1 + 0.01 * elements)
    return {"status": "ok", "error": "", "rms_warp_m": warp, "loop_gap_max_m": warp / 10,
            "fit_seconds": random.random(), "simulate_seconds": random.random()}


GRID = {
    "name": "fake",
    "seeds": 4,
    "methods": ["paper", "baseline", "matched"],
    "axes": {"elements": [2, 3, 4, 8], "degree": [1, 3]},
}


@pytest.fixture
def sweep_out(tmp_path):
    grid = parse_grid(GRID)
    result = run_sweep(grid, SweepOptions(out=tmp_path, workers=0, report=True), run_fn=fake_run,
                       validate_spec=lambda spec: None)
    return tmp_path, grid, result


def test_run_keys_depend_on_spec_code_and_scenario_file(tmp_path):
    spec = {"scenario": "small", "scenario_overrides": {}, "method": "paper",
            "method_overrides": {"mu3": 1e4}, "seed": 1}
    key = sweep_store.run_key(spec, "v1")
    assert key == sweep_store.run_key(dict(reversed(list(spec.items()))), "v1")
    assert key != sweep_store.run_key(spec, "v2")
    assert key != sweep_store.run_key({**spec, "seed": 2}, "v1")
    scenario = tmp_path / "s.toml"
    scenario.write_text('base = "small"\n')
    with_file = {**spec, "scenario": str(scenario)}
    first = sweep_store.run_key(with_file, "v1")
    scenario.write_text('base = "small"\n[dvl]\nrate_hz = 4\n')
    assert sweep_store.run_key(with_file, "v1") != first
    version = sweep_store.code_version()
    assert len(version) == 16 and version == sweep_store.code_version()
    files = dict(sweep_store._code_files())
    assert "experiments/run.py" in files and any(k.startswith("estimator/") for k in files)
    assert not any("sweep" in k for k in files)  # editing the sweep does not invalidate runs


def test_atomic_write_leaves_only_whole_files(tmp_path):
    sweep_store.write_run(tmp_path, "abc", "v", {"seed": np.int64(3)},
                          {"status": "ok", "x": np.float64(np.nan), "n": np.int32(2)}, 0.5)
    assert sweep_store.finished_keys(tmp_path) == {"abc"}
    assert [p.name for p in (tmp_path / "runs").iterdir()] == ["abc.json"]
    record = json.loads((tmp_path / "runs" / "abc.json").read_text())
    assert record["row"] == {"status": "ok", "x": None, "n": 2} and record["spec"] == {"seed": 3}
    (tmp_path / "runs" / ".def.json.123.tmp").write_text("{torn")
    assert sweep_store.finished_keys(tmp_path) == {"abc"}


def test_tables_broadcast_the_baseline_and_count_failures(sweep_out):
    out, _, result = sweep_out
    # paper and matched: 4 elements x 2 degrees; the baseline once; 4 seeds each.
    assert result.total == (8 + 8 + 1) * 4
    assert dict(result.counts) == {"ok": (4 + 4 + 1) * 4, "error": 8 * 4, "missing": 0,
                                   "total": 68}
    summary = pd.read_csv(out / "summary.csv", dtype=str)
    warp = summary[summary["metric"] == "rms_warp_m"]
    base = warp[warp["method"] == "baseline"]
    assert len(base) == 8 and base["median"].nunique() == 1 and set(base["n_ok"]) == {"4"}
    cell = warp[(warp["elements"] == "2") & (warp["degree"] == "3") & (warp["method"] == "paper")].iloc[0]
    expected = np.median([(1 + 0.1 * s) / 1.02 for s in range(4)])
    assert float(cell["median"]) == pytest.approx(expected, rel=1e-5)
    ratio = warp[(warp["elements"] == "2") & (warp["degree"] == "3") & (warp["method"] == "baseline/paper")]
    assert float(ratio["median"].iloc[0]) == pytest.approx(5.0 * 1.02 / 1.04, rel=1e-5)
    failed = warp[(warp["elements"] == "8") & (warp["method"] == "paper")]
    assert set(failed["n_failed"]) == {"4"} and failed["median"].isna().all()
    md = (out / "summary.md").read_text()
    assert "| elements | degree | paper | baseline | matched | baseline/paper |" in md
    assert "— ✗4" in md and "16 × EstimatorError: knot span 3" in md and "16 × RuntimeError: boom" in md
    frame = pd.read_parquet(out / "runs.parquet")
    raised = frame[frame["fit.position_elements"] == 3]
    assert set(raised["status"]) == {"error"} and set(raised["error"]) == {"RuntimeError: boom"}
    assert frame.loc[frame["method"] == "baseline", "fit.position_elements"].eq(1).all()  # preset value
    assert frame["fit.position_elements"].dtype == np.int64


def test_row_order_and_tables_do_not_depend_on_completion_order(sweep_out):
    out, grid, _ = sweep_out
    records = sweep_store.load_runs(out)
    version = sweep_store.code_version()
    first = runs_frame(pick_records(grid, records, version))
    shuffled = list(records)
    random.Random(4).shuffle(shuffled)
    pairs = pick_records(grid, shuffled, version)
    pd.testing.assert_frame_equal(first, runs_frame(pairs))
    pd.testing.assert_frame_equal(summary_frame(grid, pick_records(grid, records, version)),
                                  summary_frame(grid, pairs))
    before = {n: (out / n).read_bytes() for n in ("summary.csv", "summary.md")}
    summarize(out)  # from the manifest and the run files alone
    assert before == {n: (out / n).read_bytes() for n in ("summary.csv", "summary.md")}


def test_resume_skips_finished_runs_and_counts(sweep_out):
    out, grid, _ = sweep_out
    victims = sorted((out / "runs").glob("*.json"))[:5]
    for path in victims:
        path.unlink()
    calls = []

    def counting(spec):
        calls.append(spec)
        return fake_run(spec)

    result = run_sweep(grid, SweepOptions(out=out, workers=0, resume=True), run_fn=counting,
                       validate_spec=lambda spec: None)
    assert len(calls) == 5 and result.skipped == 63 and result.computed == 5
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["skipped"] == 63 and manifest["computed"] == 5 and manifest["resume"] is True


def test_report_figures(sweep_out):
    out, _, result = sweep_out
    names = sorted(p.name for p in result.files if p.suffix == ".png")
    assert names == ["boxplot_fake.png", "heatmap_fake.png"]
    for name in names:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and (out / name).stat().st_size > 10_000
    colours = method_colours(["zeta", "matched", "paper", "baseline", "alpha"])
    assert colours["paper"] == "tab:blue" and colours["baseline"] == "tab:red"
    assert colours["matched"] == "tab:green" and colours["alpha"] != colours["zeta"]


def test_summarize_needs_a_sweep_folder(tmp_path, capsys):
    from experiments.sweep import main

    assert main(["--summarize", str(tmp_path)]) == 2
    assert "manifest.json" in capsys.readouterr().err
    assert not Path(tmp_path / "runs.parquet").exists()
