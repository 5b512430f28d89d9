"""Faults the fit can see in its own inputs and outputs, and flags (or undoes) instead of mapping
them silently: a jump in the INS position record, and loop-closure pairs the map cannot close (a
mission that stops before it overlaps its start). Every check is truth-free.

**INS position jumps** (:func:`nav_jumps`). Between consecutive nav samples the position must move as
the velocity says, to the trapezoid rule's error: ``e_k = Δx_k − ½ (ẋ_k + ẋ_{k+1}) Δt_k`` (m, NED
horizontal) is ≈ ``ẍ Δt² / 12`` plus the INS noise (mm at 10 Hz). A position reset (a fix taken in, a
re-initialisation) puts its whole step into one ``e_k``. A jump is an ``e_k`` whose deviation from
the median exceeds both ``k ŝ`` (ŝ the normal-consistent MAD of e, k the Rayleigh quantile of
:data:`JUMP_PROBABILITY`, 5.26) and :data:`JUMP_FLOOR_M` (0.1 m, a fifth of the best map errors of
the paper surveys: a smaller step does not matter to the map). With ``robust.nav_jumps = "remove"``
each step is taken out of the position record after it (the INS's velocity carries the track
across; what the end fix's back-smoothing spread of it is a linear ramp, which the position spline
absorbs); with ``"flag"`` (the default) the fit only warns.

**Loop pairs the map does not close** (:func:`loop_inconsistency`). A fit that honours the DVL
closes true pairs to their own noise: the across-wall σ of A4 (``weights.sigma_loop_m``, ≥ 5 cm,
:mod:`estimator.weights`). If after the fit the paired soundings are still more than
:data:`LOOP_GAP_FACTOR` (20) such σ apart, on RMS (``Estimate.loop_gaps_m``), the pairs cannot be
the same ice: the loop did not close (a mission aborted before it overlaps its start, whose "pairs"
the constant-rate search forced), or the pairs are false. Measured on the paper surveys, seeds
101–104 cut at 85 and 90 % of their duration (no overlap; maps 25–300 m wrong): RMS gaps 1.4–308 m
(paper and matched); the whole surveys: 0.02–0.05 m. The fit warns; it does not refuse, since
the same gap can come from a few false pairs among true ones, which the robust loss handles.

**Loop pairs the map closes only along the wall** (:func:`pair_residuals_across`). The RMS gap
above is measured to the early polyline within ±25 soundings of the partner, so a map that slides
the late pass along the wall can look closed. Aborted at 85 % (the own scenario of
reports/faults/hard, seed 4), the constant-rate search for the rate that best closes the DVL-only
track runs to its bound (−1e-3 rad/s: a 0.15-circuit gap closed by turning the iceberg), finds 61
"pairs", and the fit brings them to a 0.66 m RMS gap (13 σ_loop, not flagged) with a 207 m map.
What a fit that honours the INS (A1) and the DVL (A3) cannot do is close such pairs *at their own
partners across the wall* (Eq. 15's across-wall row, the one a pair found on the DVL-only track
constrains): 0.61 m RMS there (12 σ_loop), against 0.02–0.05 m on the whole surveys. A scale of
these residuals (the normal-consistent median of |r|, so that a few false pairs among true ones,
which the robust loss leaves open, do not move it) beyond :data:`LOOP_ACROSS_FACTOR` (5) × σ_loop
is warned of too. Measured with
the `paper` method on the `paper` scenario and on the own scenario, seeds 0–19 each (numbers in
docs/method.md, "Loops that do not close").
"""

from __future__ import annotations

import dataclasses

import numpy as np

from estimator.io import Survey
from estimator.ping_robust import threshold
from estimator.robust import mad_scale

#: a clean nav interval is flagged as a jump with at most this probability (sets k)
JUMP_PROBABILITY = 1e-6
#: smallest position step (m) reported as a jump
JUMP_FLOOR_M = 0.1
#: loop gaps after the fit beyond this many σ_loop (RMS) are warned of
LOOP_GAP_FACTOR = 20.0
#: across-wall residuals of the loop pairs at their partners beyond this many σ_loop (RMS) are warned of
LOOP_ACROSS_FACTOR = 5.0
#: the median |r| of a normal r is this many σ (0.674)
MEDIAN_TO_SIGMA = 0.6744897501960817
#: σ_loop when the weights state none (μ weighting): the floor of estimator.weights, m
SIGMA_LOOP_FLOOR_M = 0.05


def nav_jumps(nav) -> list[dict]:
    """The INS position jumps of a NavRecord (module doc): one dict per jump, ``t_s`` (the first
    sample after it), ``step_ned_m`` (north, east) and ``size_m``."""
    t, x, v = nav.t_s, nav.pos_ned_m[:, :2], nav.vel_ned_m_s[:, :2]
    if t.size < 3:
        return []
    dt = np.diff(t)
    e = np.diff(x, axis=0) - 0.5 * (v[1:] + v[:-1]) * dt[:, None]
    dev = e - np.median(e, axis=0)
    limit = max(threshold(JUMP_PROBABILITY, dims=2) * mad_scale(dev), JUMP_FLOOR_M)
    size = np.linalg.norm(dev, axis=1)
    return [{"t_s": float(t[i + 1]), "step_ned_m": dev[i].tolist(), "size_m": float(size[i])}
            for i in np.flatnonzero(size > limit)]


def remove_jumps(survey: Survey, jumps: list[dict]) -> Survey:
    """A copy of ``survey`` whose nav position has each jump's step taken out after it."""
    if not jumps:
        return survey
    nav = survey.nav
    pos = np.array(nav.pos_ned_m, dtype=np.float64)
    for jump in jumps:
        pos[nav.t_s >= jump["t_s"], :2] -= np.asarray(jump["step_ned_m"])
    return dataclasses.replace(survey, nav=dataclasses.replace(nav, pos_ned_m=pos))


def jump_warning(jumps: list[dict], removed: bool) -> str:
    sizes = ", ".join(f"{j['size_m']:.2f} m at t = {j['t_s']:.1f} s" for j in jumps[:5])
    more = f" (and {len(jumps) - 5} more)" if len(jumps) > 5 else ""
    what = "taken out of the position record" if removed else "left in: the map may be warped there " \
        "(robust.nav_jumps = \"remove\" takes them out)"
    return f"INS position jump(s) of {sizes}{more}: {what}"


def pair_residuals_across(est) -> np.ndarray:
    """Each loop pair's residual across the wall at its own partner (m, in b): the component of
    b_k − [(1−α) b_j + α b_{j+1}] normal to the map's early track b_{j+1} − b_j (Eq. 15's across-wall
    row, the one a pair found on the DVL-only track constrains). Empty without pairs."""
    pairs = np.asarray(est.pairs, dtype=np.float64)
    if pairs.size == 0:
        return np.zeros(0)
    pairs = pairs.reshape(-1, pairs.shape[-1])
    k, j, alpha = pairs[:, 0].astype(np.int64), pairs[:, 1].astype(np.int64), pairs[:, 2]
    b = np.asarray(est.sounding_b_m, dtype=np.float64)[:, :2]
    tangent = b[j + 1] - b[j]
    length = np.linalg.norm(tangent, axis=1)
    tangent = np.where(length[:, None] > 0, tangent / np.maximum(length, 1e-300)[:, None], (1.0, 0.0))
    gap = b[k] - ((1 - alpha)[:, None] * b[j] + alpha[:, None] * b[j + 1])
    return gap[:, 1] * tangent[:, 0] - gap[:, 0] * tangent[:, 1]


def loop_inconsistency(est) -> str | None:
    """A warning if the fitted map leaves its loop pairs more than :data:`LOOP_GAP_FACTOR` × σ_loop
    apart (RMS), or their across-wall residuals at their own partners more than
    :data:`LOOP_ACROSS_FACTOR` × σ_loop (normal-consistent median), else None (module doc)."""
    gaps = est.loop_gaps_m()
    if gaps.size == 0:
        return None
    sigma = float((est.diagnostics.get("sigmas") or {}).get("sigma_loop_m") or SIGMA_LOOP_FLOOR_M)
    rms = float(np.sqrt(np.mean(gaps**2)))
    limit = LOOP_GAP_FACTOR * sigma
    if rms > limit:
        return (f"the map leaves its {gaps.size} loop-closure pairs {rms:.2f} m apart (RMS) after the "
                f"fit, more than {LOOP_GAP_FACTOR:g} × their σ ({limit:.2f} m): they are not the same "
                "ice. The mission may stop before it overlaps its start, or the pairs are false; do not "
                "trust this map")
    across = pair_residuals_across(est)
    # the normal-consistent median |r|: a few false pairs the robust loss leaves open do not move it
    scale = float(np.median(np.abs(across))) / MEDIAN_TO_SIGMA if across.size else 0.0
    limit = LOOP_ACROSS_FACTOR * sigma
    if scale > limit:
        return (f"the fit cannot close its {across.size} loop-closure pairs across the wall: "
                f"{scale:.2f} m (median |residual| / 0.674) at their partners, more than "
                f"{LOOP_ACROSS_FACTOR:g} × their "
                f"σ ({limit:.2f} m). The heading that paired them (constant rate "
                f"{float(est.diagnostics.get('loop_rate_rad_s') or float('nan')):.2e} rad/s) is not "
                "the one the INS and DVL give: the mission may stop before it overlaps its start (an "
                "abort), or the pairs are false; do not trust this map")
    return None
