"""The fit_scaling benchmark's targets table: what it checks, not how fast this machine is."""

import math

from benchmarks.fit_scaling import targets


def _row(n, fit_s, runs=None):
    return {"n": n, "fit_s": fit_s, "fit_s_runs": runs or [fit_s], "peak_rss_mb": 100.0,
            "pinv_s": math.nan, "inner_s": 0.01, "map_diff_m": 1e-9, "cost_rel": 1e-14}


def test_the_timing_targets_use_the_median_of_the_runs():
    rows = [_row(11400, 0.41, [0.41, 0.28, 0.29, 0.35, 0.27]), _row(50000, 1.2, [1.2, 1.6, 1.7])]
    text = targets(rows, None)
    line_11k = next(line for line in text.splitlines() if "n = 11400" in line and "whole fit" in line)
    line_50k = next(line for line in text.splitlines() if "n = 50000" in line and "whole fit" in line)
    assert "0.290 s (median of 5 runs; 0.270–0.410 s, 3 of 5 ≤ 0.3 s)" in line_11k
    assert line_11k.endswith("| yes |")
    assert "1.600 s" in line_50k and line_50k.endswith("| NO |")


def test_a_single_run_is_reported_as_such():
    text = targets([_row(11400, 0.31)], None)
    line = next(line for line in text.splitlines() if "whole fit" in line)
    assert "0.310 s |" in line and "median" not in line and line.endswith("| NO |")


def test_peak_memory_is_checked_at_50_000_only():
    text = targets([_row(11400, 0.2), _row(50000, 1.0)], None)
    assert [line for line in text.splitlines() if "peak memory" in line] == [
        "| peak memory at n = 50000 | ≤ 1 GB | 100 MB | yes |"]
