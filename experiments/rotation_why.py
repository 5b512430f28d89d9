"""Where each method of the rotation study breaks, and what its runs say about why.

Input: the summary rows of :func:`experiments.rotation_study.summarise` (one per series × rate ×
label, with the medians of the run diagnostics). For each method and series, the break-point is
the first rate whose median exceeds ``break_ratio`` × the method's floor (without a floor: × the
method's own median at the series' lowest rate), or whose median is infinite (more than half of
the runs failed). At the break-point, and at the series' worst rate, the evidence is compared with
the lowest rate's:

- failures: how many runs failed, and their messages (e.g. no loop-closure pairs);
- the heading: the median RMS heading error against the truth (``heading_rmse_deg``, after the
  constant gauge offset), and the fit's residuals: the χ² per degree of freedom of the DVL
  displacement rows (A3, Eq. 10, where the heading enters the integral) against the survey's
  stated noise, truth-free (runs without it: the a-posteriori variance factor, which a method
  with variance components holds at 1); both growing means the heading model cannot follow the
  rotation;
- the loop pairs: their number, and the point-to-point gap to the true partner against the
  pass-to-pass gap the fit minimises: the first much larger means pairs that slip along the wall
  (wrong partners that the fit closes perfectly);
- the floor itself: a floor that grows too means part of the loss is not the heading; and the
  floor's heading error, which is the method's heading spline fitted by least squares to the true
  heading (the floor's map uses the true heading itself): when that alone is a large part of the
  method's heading error, the spline is too coarse for the rotation, whatever the data say.

The verdict rules (:func:`verdict`) are stated with their factors; they read evidence, they do
not tune anything.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from experiments.study_runs import errors_text, floor_label, fmt, ratio

GROWTH = 3.0        # a diagnostic that grows by more than this factor from the lowest rate "grows"
SLIP = 3.0          # point-to-point gap > SLIP × pass-to-pass gap (and > 1 m): pairs slip along the wall
SLIP_MIN_M = 1.0
COARSE = 0.5        # the spline's own misfit to the true heading >= COARSE × the method's heading error


def _growth(row: Mapping[str, Any], ref: Mapping[str, Any], key: str) -> float:
    return ratio(row.get(f"median_{key}", math.nan), ref.get(f"median_{key}", math.nan))


def residual_key(row: Mapping[str, Any]) -> str:
    """The residual diagnostic a row has: A3's χ²/dof, else the variance factor (older runs)."""
    has_a3 = math.isfinite(row.get("median_A3_chi2_per_dof", math.nan))
    return "A3_chi2_per_dof" if has_a3 else "variance_factor"


def break_point(rows: Sequence[Mapping[str, Any]], break_ratio: float) -> Mapping[str, Any] | None:
    """The first row (by rate) that breaks, or None."""
    first = rows[0]["median"] if rows else math.nan
    for row in rows:
        if math.isinf(row["median"]):
            return row
        limit = row["floor_median"] if math.isfinite(row["floor_median"]) else first
        if math.isfinite(limit) and row["median"] > break_ratio * limit:
            return row
    return None


def evidence(row: Mapping[str, Any], ref: Mapping[str, Any], floor_rows: Mapping[float, Mapping[str, Any]]
             ) -> list[str]:
    """The measured facts at ``row`` against the lowest rate's ``ref``, as short phrases."""
    out = []
    if row["n_failed"]:
        out.append(f"{row['n_failed']}/{row['n']} runs failed ({errors_text(row['errors'], 120)})")
    h, h0 = row.get("median_heading_rmse_deg", math.nan), ref.get("median_heading_rmse_deg", math.nan)
    if math.isfinite(h):
        out.append(f"heading error {fmt(h0, 2)}° → {fmt(h, 2)}° (×{fmt(ratio(h, h0), 2)})")
    key = residual_key(row)
    growth = _growth(row, ref, key)
    if math.isfinite(growth):
        name = "DVL residual χ²/dof" if key.startswith("A3") else "variance factor"
        out.append(f"{name} {fmt(ref.get(f'median_{key}'), 3)} → {fmt(row.get(f'median_{key}'), 3)} "
                   f"(×{fmt(growth, 2)})")
    pairs, pairs0 = row.get("median_n_pairs", math.nan), ref.get("median_n_pairs", math.nan)
    if math.isfinite(pairs):
        out.append(f"{fmt(pairs0, 3)} → {fmt(pairs, 3)} loop pairs")
    p2p, gap = row.get("median_loop_gap_p2p_rms_m", math.nan), row.get("median_loop_gap_rms_m", math.nan)
    if math.isfinite(p2p) and math.isfinite(gap):
        out.append(f"gap to the true partner {fmt(p2p, 2)} m vs pass-to-pass {fmt(gap, 2)} m")
    floor, floor0 = floor_rows.get(row["rate_deg_h"]), floor_rows.get(ref["rate_deg_h"])
    if floor is not None and floor0 is not None:
        out.append(f"floor {fmt(floor0['median'])} → {fmt(floor['median'])} m")
    if floor is not None and math.isfinite(floor.get("median_heading_rmse_deg", math.nan)):
        out.append(f"the heading spline fitted to the true heading misses it by "
                   f"{fmt(floor['median_heading_rmse_deg'], 2)}°")
    return out


def verdict(row: Mapping[str, Any], ref: Mapping[str, Any], floor_rows: Mapping[float, Mapping[str, Any]]
            ) -> str:
    """The likeliest cause, by rules read in order: most runs failed → the loop pairs; the spline
    fitted to the true heading misses it by >= COARSE × the method's heading error → the spline is
    too coarse; the heading error and the DVL residuals both grow by > GROWTH → the heading
    model; the true-partner gap above SLIP × the pass-to-pass gap (and SLIP_MIN_M) → wrong pairs;
    the floor grows by > GROWTH → not the heading; else no single cause stands out."""
    if row["n_failed"] * 2 > row["n"]:
        return "the loop pairs: most runs failed"
    causes = []
    floor, floor0 = floor_rows.get(row["rate_deg_h"]), floor_rows.get(ref["rate_deg_h"])
    spline = floor.get("median_heading_rmse_deg", math.nan) if floor is not None else math.nan
    heading = row.get("median_heading_rmse_deg", math.nan)
    if math.isfinite(spline) and math.isfinite(heading) and heading > 0 and spline >= COARSE * heading:
        causes.append("the heading spline is too coarse for this rotation (even fitted to the true heading "
                      f"it misses by {fmt(spline, 2)}°)")
    if _growth(row, ref, "heading_rmse_deg") > GROWTH and _growth(row, ref, residual_key(row)) > GROWTH:
        causes.append("the heading model cannot follow the rotation (heading error and residuals grow)")
    p2p, gap = row.get("median_loop_gap_p2p_rms_m", math.nan), row.get("median_loop_gap_rms_m", math.nan)
    if math.isfinite(p2p) and math.isfinite(gap) and p2p > max(SLIP * gap, SLIP_MIN_M):
        causes.append("wrong loop pairs (closed by the fit, far from the true partner)")
    if floor is not None and floor0 is not None and ratio(floor["median"], floor0["median"]) > GROWTH:
        causes.append("not only the heading: the floor grows too")
    if row["n_failed"]:
        causes.append("some runs failed")
    return "; ".join(causes) if causes else "no single cause stands out"


def findings(summary: Sequence[Mapping[str, Any]], methods: Sequence[str], floors: Mapping[str, str | None],
             break_ratio: float) -> list[str]:
    """Markdown bullet lines: per method and series, where it breaks (or holds) and why.
    ``floors[method]``: the method whose floor is its reference (None: none)."""
    lines = []
    for method in methods:
        for series in dict.fromkeys(r["series"] for r in summary):
            rows = sorted((r for r in summary if r["series"] == series and r["label"] == method),
                          key=lambda r: r["rate_deg_h"])
            if not rows:
                continue
            ref_method = floors.get(method)
            wanted = floor_label(ref_method) if ref_method is not None else None
            floor_rows = {r["rate_deg_h"]: r for r in summary
                          if r["series"] == series and r["label"] == wanted}
            ref = rows[0]
            worst = max(rows, key=lambda r: (r["ratio_to_floor"] if math.isfinite(r["ratio_to_floor"])
                                             else (math.inf if math.isinf(r["median"]) else -1.0)))
            hit = break_point(rows, break_ratio)
            head = f"- `{method}`, {series}: "
            if hit is None:
                lines.append(head + f"holds to {rows[-1]['rate_deg_h']:g} deg/h (worst "
                             f"{fmt(worst['ratio_to_floor'], 2)} × its floor, at "
                             f"{worst['rate_deg_h']:g} deg/h).")
                continue
            lines.append(head + f"breaks at {hit['rate_deg_h']:g} deg/h: median {fmt(hit['median'])} m, "
                         f"{fmt(hit['ratio_to_floor'], 2)} × its floor ({fmt(hit['floor_median'])} m). "
                         f"Why: {verdict(hit, ref, floor_rows)}. Evidence against "
                         f"{ref['rate_deg_h']:g} deg/h: " + "; ".join(evidence(hit, ref, floor_rows)) + ".")
            if worst is not hit:
                lines.append(f"  - worst at {worst['rate_deg_h']:g} deg/h: median {fmt(worst['median'])} m, "
                             f"{fmt(worst['ratio_to_floor'], 2)} × its floor. Why: "
                             f"{verdict(worst, ref, floor_rows)}. "
                             + "; ".join(evidence(worst, ref, floor_rows)) + ".")
    return lines


def diagnostics_table(summary: Sequence[Mapping[str, Any]], methods: Sequence[str],
                      floors: Mapping[str, str | None], series: str) -> list[str]:
    """One series' diagnostics, a row per (rate, method): the medians over the ok runs of the
    heading error (deg, against the truth), the heading spline's misfit to the true heading (the
    floor's heading error, deg), χ²/dof of the DVL rows (A3) and the pairs (A4) against the stated
    noise, the variance factor, the loop pairs, the gaps (m), and the failures."""
    lines = ["| rate (deg/h) | method | heading error (°) | spline misfit (°) | DVL χ²/dof | pair χ²/dof | "
             "variance factor | pairs | gap to true partner (m) | pass-to-pass gap (m) | failed |",
             "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for rate in dict.fromkeys(r["rate_deg_h"] for r in summary if r["series"] == series):
        cells = {r["label"]: r for r in summary if r["series"] == series and r["rate_deg_h"] == rate}
        for method in methods:
            row = cells.get(method)
            if row is None:
                continue
            ref = floors.get(method)
            floor = cells.get(floor_label(ref)) if ref is not None else None
            misfit = floor.get("median_heading_rmse_deg", math.nan) if floor is not None else math.nan
            lines.append(f"| {rate:g} | `{method}` | {fmt(row.get('median_heading_rmse_deg'), 2)} | "
                         f"{fmt(misfit, 3)} | {fmt(row.get('median_A3_chi2_per_dof'))} | "
                         f"{fmt(row.get('median_A4_chi2_per_dof'))} | "
                         f"{fmt(row.get('median_variance_factor'))} | "
                         f"{fmt(row.get('median_n_pairs'), 0)} | "
                         f"{fmt(row.get('median_loop_gap_p2p_rms_m'), 2)} | "
                         f"{fmt(row.get('median_loop_gap_rms_m'), 2)} | {row['n_failed']}/{row['n']} |")
    return lines
