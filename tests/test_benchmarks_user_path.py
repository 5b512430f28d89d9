"""benchmarks.user_path's bookkeeping: the stage clock's exclusive times and the report's figures,
on fake functions and made-up runs (no subprocess, no fit, no timing of this machine)."""

import math
import sys
import types
from dataclasses import dataclass

import numpy as np
import pytest

from benchmarks import user_path_report as report
from benchmarks.user_path_child import StageClock


class FakeTimer:
    """A clock that moves only when the fake functions say so: exact, integer seconds."""

    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


@dataclass
class Problem:
    objectives: tuple


@dataclass
class Search:
    problem: Problem


@dataclass
class Config:
    objectives: tuple = ("A1", "A2", "A4")


@pytest.fixture
def fake_fit(monkeypatch):
    """A module shaped like estimator.fit: _fit → prepare, a free outer search (no A4), the main
    one, a re-pairing that changes the pairs and a refinement outer search; costs in seconds."""
    timer = FakeTimer()
    mod = types.ModuleType("fake_fit_module")

    def prepare():
        timer.now += 1.0

    def outer_search(search, config, c0):
        timer.now += 10.0 if "A4" in search.problem.objectives else 100.0

    def _repair(changed):
        timer.now += 1000.0
        return None, None, None, (1.0 if changed else None)

    def _fit(survey, config):
        timer.now += 10000.0                     # its own work
        mod.prepare()
        mod.outer_search(Search(Problem(("A1", "A2"))), config, 0)      # free: a refinement fit
        mod.outer_search(Search(Problem(config.objectives)), config, 0)  # main
        mod._repair(changed=False)
        mod.outer_search(Search(Problem(config.objectives)), config, 0)  # still main: nothing changed
        mod._repair(changed=True)
        mod.outer_search(Search(Problem(config.objectives)), config, 0)  # refinement

    mod.prepare, mod.outer_search, mod._repair, mod._fit = prepare, outer_search, _repair, _fit
    monkeypatch.setitem(sys.modules, "fake_fit_module", mod)
    functions = (("observations", "fake_fit_module", "prepare"), ("pairs", "fake_fit_module", "_repair"),
                 ("outer", "fake_fit_module", "outer_search"), ("outer", "fake_fit_module", "_fit"),
                 ("covariance", "fake_fit_module", "missing"), ("estimate", "no_such_module_here", "x"))
    return mod, StageClock(functions, timer), timer


def test_the_stage_clock_counts_exclusive_time_and_refinement_fits(fake_fit):
    mod, clock, timer = fake_fit
    wrapped = clock.install()
    assert wrapped == ["fake_fit_module.prepare", "fake_fit_module._repair", "fake_fit_module.outer_search",
                       "fake_fit_module._fit"]          # what a tree lacks is skipped
    mod._fit(None, Config())
    assert timer.now == 1 + 100 + 10 + 10 + 10 + 2000 + 10000
    assert clock.seconds["observations"] == 1
    assert clock.seconds["pairs"] == 100 + 2000 + 10    # the free fit, the re-pairings, the refinement
    assert clock.seconds["outer"] == 10 + 10 + 10000    # the main searches and _fit's own time
    assert clock.calls["fake_fit_module.outer_search"] == 4
    clock.uninstall()
    assert not hasattr(mod._fit, "__wrapped__")


def test_nested_wrapped_calls_are_not_counted_twice(fake_fit):
    mod, clock, timer = fake_fit
    clock.install()
    mod._fit(None, Config())
    assert sum(clock.seconds.values()) == timer.now     # every second in exactly one stage
    clock.uninstall()


def _runs(seconds):
    return [{"result": {"fits": [{"seconds": s}]}} if s is not None else {"result": None} for s in seconds]


def test_the_paired_ratio_is_the_median_of_the_pairs_ratios():
    this, base = _runs([1.0, 2.0, None, 3.0]), _runs([2.0, 2.0, 5.0, 30.0])
    ratio = report.paired_ratio(this, base, report.fit_get(0))
    assert ratio == {"median": 0.5, "min": 0.1, "max": 1.0, "n": 3}    # the failed pair left out
    assert report.summary(report.values(this, report.fit_get(0)))["median"] == 2.0


def test_the_exponent_of_a_power_law():
    ns = [6250, 12500, 25000, 50000]
    assert report.exponent(ns, [3e-5 * n for n in ns]) == pytest.approx(1.0, abs=1e-12)
    assert report.exponent(ns, [1e-9 * n**1.5 for n in ns]) == pytest.approx(1.5, abs=1e-12)
    assert math.isnan(report.exponent([12500], [1.0]))


def test_targets_pass_or_fail_on_this_trees_median():
    fig = {"fit/paper/paper/warm": {"this": report.summary([0.04, 0.06, 0.045]), "base": None, "ratio": None},
           "fit/paper/full/warm": {"this": report.summary([0.5]), "base": None, "ratio": None}}
    lines = report.targets_table(fig)
    assert lines[2].startswith("| `paper` warm fit") and lines[2].endswith("| PASS |")
    assert lines[3].startswith("| `full` warm fit") and lines[3].endswith("| FAIL |")
    assert len(lines) == 4                               # targets without a figure are left out


def test_the_results_check_finds_a_difference_above_rounding(tmp_path):
    b = np.arange(12.0).reshape(6, 2)
    cov = np.tile(np.eye(2), (6, 1, 1))
    np.savez(tmp_path / "base.npz", **{"full/sounding_b_m": b, "full/sounding_cov_b_m2": cov,
                                       "paper/sounding_b_m": b})
    np.savez(tmp_path / "this.npz", **{"full/sounding_b_m": b + 1e-12,
                                       "full/sounding_cov_b_m2": cov * (1 + 1e-6),
                                       "paper/sounding_b_m": b + 1e-6})
    rows = {m: {"metrics": {"rms_warp_m": 0.5}, "n": 6} for m in ("full", "paper")}
    entry = {"methods": ["full", "paper", "auto"],
             "this": {"npz": str(tmp_path / "this.npz"), "proc": {"result": {"rows": rows}}},
             "base": {"npz": str(tmp_path / "base.npz"), "proc": {"result": {"rows": rows}}}}
    full, paper, auto = report.compare_results(entry)
    assert full["sounding_m"] == pytest.approx(1e-12, rel=0.1) and full["cov_rel"] == pytest.approx(1e-6)
    assert not full["identical"]                         # the covariance moved by 1e-6 relative
    assert paper["sounding_m"] == pytest.approx(1e-6) and not paper["identical"]
    assert auto["status"].startswith("failed") and not auto["identical"]


def test_the_digest_sees_every_array():
    from benchmarks.user_path_child import digest

    @dataclass
    class Record:
        t_s: np.ndarray
        inner: Problem
        name: str = "dvl"

    a = Record(np.arange(4.0), Problem(("A1",)))
    assert digest(a) == digest(Record(np.arange(4.0), Problem(("A1",))))
    one_ulp = np.array([0.0, 1.0, 2.0, np.nextafter(3.0, 4.0)])
    assert digest(a) != digest(Record(one_ulp, Problem(("A1",))))
    assert digest(a) != digest(Record(np.arange(4.0), Problem(("A1", "A4"))))
    assert digest(a) != digest(Record(np.arange(4.0, dtype=np.float32), Problem(("A1",))))


def test_a_subprocess_reports_its_exit_code_and_own_memory(tmp_path):
    from benchmarks.user_path import Side, run_process

    side = Side("this", tmp_path)
    proc = run_process(side, [sys.executable, "-c", "import sys; b = bytearray(200 << 20); sys.exit(3)"],
                       tmp_path, timeout=60)
    assert proc["rc"] == 3
    assert proc["peak_rss_mb"] >= 200          # the 200 MB it held, from wait4: its own, not ours
