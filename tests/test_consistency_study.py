"""experiments.consistency: one atomic file per run, --resume, the NEES summary's figures, and
bad input exits 2 with one error line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from experiments import consistency


def fake_run_one(spec):
    """Instant stand-in for experiments.run.run_one: NEES 2 × (seed + 1) / 4 (seeds 0..3: mean 1.25 × dof)."""
    if spec["method"] == "boom":
        raise RuntimeError("boom")
    nees = 2.0 * (spec["seed"] + 1) / 4
    return {"scenario": spec["scenario"], "method": spec["method"], "seed": spec["seed"], "status": "ok",
            "rms_warp_m": 0.5, "predicted_rms_m": 0.4, "nees_mean": nees, "nees_dof": 2,
            "nees_sampled_p05": 0.6, "nees_sampled_p50": 1.5, "nees_sampled_p95": 1.9}


@pytest.fixture
def fake_runs(monkeypatch):
    import experiments.run

    monkeypatch.setattr(experiments.run, "run_one", fake_run_one)


def test_one_file_per_run_and_resume(tmp_path, fake_runs):
    planned = consistency.specs(["paper"], ["full", "matched"], [0, 1], {"multibeam.enabled": False})
    assert planned[0] == ("paper-full-seed000", {"scenario": "paper", "method": "full", "seed": 0,
                                                 "scenario_overrides": {"multibeam.enabled": False},
                                                 "method_overrides": {}})
    rows = consistency.run_study(tmp_path, planned, workers=0)
    assert sorted(p.name for p in tmp_path.glob("*.json")) == [
        "paper-full-seed000.json", "paper-full-seed001.json", "paper-matched-seed000.json",
        "paper-matched-seed001.json"]
    assert len(rows) == 4
    (tmp_path / "paper-full-seed000.json").write_text(json.dumps({**rows[0], "nees_mean": 99.0}))
    seen = []
    consistency.run_study(tmp_path, planned, workers=0, resume=True,
                          on_start=lambda total, skipped: seen.append((total, skipped)))
    assert seen == [(4, 4)]
    assert json.loads((tmp_path / "paper-full-seed000.json").read_text())["nees_mean"] == 99.0


def test_summary_figures():
    rows = [fake_run_one({"scenario": "paper", "method": "full", "seed": s}) for s in range(4)]
    s = consistency.nees_summary(rows)
    # NEES / dof = 0.25, 0.5, 0.75, 1.0
    assert s["runs"] == 4 and s["mean"] == pytest.approx(0.625) and s["median"] == pytest.approx(0.625)
    assert s["in_band"] == pytest.approx(0.5) and not s["mean_in_band"]
    assert 0.25 <= s["mean_lo"] <= s["mean"] <= s["mean_hi"] <= 1.0
    # own spread: NEES 0.5, 1, 1.5, 2 against p05 0.6, p50 1.5, p95 1.9
    assert (s["own_below_p05"], s["own_above_p50"], s["own_above_p95"]) == (0.25, 0.25, 0.25)
    assert consistency.nees_summary(rows) == s                    # the bootstrap is seeded
    failed = {"scenario": "paper", "method": "full", "seed": 9, "status": "error", "error": "X: y"}
    text = consistency.summary_markdown([*rows, failed])
    assert "| paper | full | 4/5 | 0-3,9 | 0.500 | 0.400 | 0.62 | 0.62 [" in text
    assert "- paper full seed 9: X: y" in text
    assert consistency.nees_summary([failed]) == {"runs": 0}


def test_mean_band_uses_the_mean_not_the_median():
    """A consistent covariance: NEES / dof ~ χ²₁ (one dominant mode): median 0.45, mean 1."""
    x = np.random.default_rng(0).chisquare(1, 400)
    rows = [{"status": "ok", "nees_mean": 2 * v, "nees_dof": 2, "rms_warp_m": 1.0, "predicted_rms_m": 1.0}
            for v in x]
    s = consistency.nees_summary(rows)
    assert s["mean_in_band"] and s["median"] < 0.7


@pytest.mark.parametrize("argv, message", [
    (["--seeds", "5-2"], "runs backwards"),
    (["--workers", "-1"], "--workers"),
    (["--methods", "no-such-method"], "no-such-method"),
    (["--summarize", "--out", "{tmp}/missing"], "no such folder"),
])
def test_bad_input_exits_2(argv, message, tmp_path, capsys):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "out")]
    assert consistency.entry(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0], err
