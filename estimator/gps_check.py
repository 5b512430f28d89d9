"""A gross GPS fix, flagged from the survey's own redundancy (truth-free; the fit only warns).

The fixes of the survey (``nav.gps_t_s``, ``nav.gps_pos_ned_m``: frame I = NED, m; s since the
mission start) anchor the INS's back-smoothing (the GPS-fixed, back-smoothed x_v whose rows A1 of
Eq. 1's cost fit). Two fixes, one at the deployment and one at the recovery, have no redundancy: a
gross one is a constant plus a linear trend in the track, which the fitted drift absorbs, and it is
not observable. A vehicle at the surface logs a burst of fixes; that is the redundancy used here.

**Surfacings** (:func:`surfacings`): consecutive fixes less than :data:`SURFACING_GAP_S` (60 s) apart
are one surfacing. A burst is logged at the receiver's rate (1–10 Hz, fixes seconds apart), while a
dive between two surfacings that maps ice lasts tens of minutes (a loop of ≥ 1 km at ≤ 2 m/s:
≥ 8 min); a minute separates the two with a wide margin on both sides.

**Burst check** (surfacings of ≥ 2 fixes). Each fix i is referred to the raw INS track r (``nav.
pos_raw_ned_m``, else the back-smoothed ``pos_ned_m``; the INS carries the vehicle between the fixes):
d_i = fix_i − r(t_i) (horizontal). The fixes of one surfacing share their common error, so the
d_i differ by each fix's own error (σ_w per axis: the stated ``nav.gps_jitter_sigma_m``, else the
stated fix σ ``nav.gps_sigma_m`` (an upper bound: the fixes share part of it), else
:data:`ASSUMED_FIX_SIGMA_M`, said so in the diagnostics) and by the INS's drift over the burst
(the stated drift fraction × the median speed × |t_i − t_c|). The centre c is the per-axis median
of the d_i (2 fixes: their mean); a fix is rejected when |d_i − c|² / σ_i² exceeds the χ²(2) quantile
−2 ln P at P = :data:`FIX_PROBABILITY` (a clean fix is rejected with about that probability),
σ_i² = σ_w² (1 + π / (2m)) + (INS drift)² (the median of m fixes has variance ≈ π σ_w² / (2m); for
m = 2, σ_w² / 2: the pair can only be rejected together).

**Mission check** (needs the raw INS and a stated drift fraction). Between consecutive surfacings a
and b the centres' difference c_b − c_a is the raw INS error accumulated between them (the INS is
not reset by a fix) plus the fixes' errors. The stated INS figure bounds the first: a drift of
``nav.drift_fraction`` × the distance D between them (m, 2-D; per axis D / √2): the distance
travelled, or the median speed × the time between them if that is more (the INS's unseen current
acts in time, also while the vehicle holds station at a surfacing; measured on `small` with three
loops and two surfacings, seeds 0–3: raw INS misfits up to 3.8 × the distance-based D), so a
surfacing is rejected when |c_b − c_a|² / σ² exceeds the same χ²(2) quantile at
:data:`MISSION_PROBABILITY`, σ² = D² / 2 + σ_a² + σ_b² (σ_s² = σ_g² + σ_w² / m, σ_g the stated fix
σ). On `paper` (D ≈ 140 m) that cut is ≈ 480 m: a km-gross single fix is flagged, a 50 m one is not
(it needs a burst). An inner surfacing whose two pairs both fail is the gross one; any other
failing pair rejects its later surfacing, or the deployment if it is the first pair and the next
one passes; with two surfacings the deployment and the recovery cannot be told apart (the warning
says so).

Outputs (:func:`check_fixes`): per fix a rejection flag (``Estimate.flags["gps_fix_rejected"]``), the
diagnostics (``Estimate.diagnostics["gps_fixes"]``: per fix its surfacing, its deviation from the
burst's centre (m) and σ (m per axis), the cut, the per-pair mission misfits; and why a check is not
observable) and warnings starting "GPS fix rejected".
"""

from __future__ import annotations

import copy
import math
import weakref

import numpy as np

#: fixes closer than this (s) belong to one surfacing (module doc)
SURFACING_GAP_S = 60.0
#: per-fix probability of rejecting a clean fix of a burst
FIX_PROBABILITY = 1e-5
#: per-pair probability of rejecting a clean surfacing in the mission check
MISSION_PROBABILITY = 1e-5
#: the fix σ (m per horizontal axis) assumed when a survey states none: a standalone GNSS receiver's
ASSUMED_FIX_SIGMA_M = 5.0
#: smallest within-burst σ (m): fixes seconds apart never agree better than this
MIN_SIGMA_M = 0.1


def chi2_2_quantile(probability: float) -> float:
    """The χ²(2) value exceeded with ``probability``: −2 ln P (the χ²(2) law is exponential)."""
    return -2.0 * math.log(probability)


def surfacings(gps_t_s) -> list[np.ndarray]:
    """The fixes' indices grouped into surfacings (consecutive fixes < :data:`SURFACING_GAP_S` apart)."""
    t = np.asarray(gps_t_s, dtype=np.float64)
    if t.size == 0:
        return []
    cuts = np.flatnonzero(np.diff(t) >= SURFACING_GAP_S) + 1
    return np.split(np.arange(t.size), cuts)


def anchor_times(gps_t_s) -> np.ndarray:
    """One time (s) per surfacing, the back-smoothing's anchor (the noise model treats a burst as ONE
    anchor: :func:`estimator.weights.stated_noise_model`): a single fix's own time; for a burst, one
    of its fixes' times: the first surfacing's first fix and the last surfacing's last (the mission
    the INS record spans, as the on-board smoother of :mod:`icesim.nav` anchors it), an inner
    surfacing's middle fix. An anchor at a fix's own time adds no point to the noise draws' clock, so
    a burst survey's sampled covariance is that of the same survey with one fix per surfacing."""
    t = np.asarray(gps_t_s, dtype=np.float64)
    groups = surfacings(t)
    last = len(groups) - 1
    return np.array([t[g[0]] if s == 0 else t[g[-1]] if s == last else t[g[g.size // 2]]
                     for s, g in enumerate(groups)], dtype=np.float64)


def _offsets(nav) -> tuple[np.ndarray, str]:
    """d_i = fix_i − r(t_i) (m, north, east) and which INS track r is."""
    raw = nav.pos_raw_ned_m is not None
    track = nav.pos_raw_ned_m if raw else nav.pos_ned_m
    ref = np.stack([np.interp(nav.gps_t_s, nav.t_s, track[:, a]) for a in range(2)], axis=1)
    return nav.gps_pos_ned_m[:, :2] - ref, "pos_raw_ned_m" if raw else "pos_ned_m"


def _sigmas(nav) -> tuple[float, float | None, str]:
    """(σ_g the common fix σ, σ_j the stated jitter or None, where σ_g comes from), m per axis."""
    if nav.gps_sigma_m is not None:
        return float(nav.gps_sigma_m), nav.gps_jitter_sigma_m, "stated nav.gps_sigma_m"
    return ASSUMED_FIX_SIGMA_M, nav.gps_jitter_sigma_m, f"assumed ({ASSUMED_FIX_SIGMA_M:g} m: none stated)"


_DONE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()   # NavRecord → its checks (records are frozen)


def check_fixes(nav) -> tuple[np.ndarray, dict, list[str]]:
    """The burst and mission checks of the module doc on a NavRecord: (rejected (n_fix,) bool,
    diagnostics, warnings). Each record is checked once (≈ 1 ms on `paper`); a refit of the same
    survey gets copies."""
    done = _DONE.get(nav)
    if done is None:
        done = _DONE[nav] = _check(nav)
    rejected, diag, warnings = done
    return rejected.copy(), copy.deepcopy(diag), list(warnings)


def _check(nav) -> tuple[np.ndarray, dict, list[str]]:
    """:func:`check_fixes`, uncached."""
    n = nav.gps_t_s.size
    rejected = np.zeros(n, dtype=bool)
    groups = surfacings(nav.gps_t_s)
    diag: dict = {"t_s": nav.gps_t_s.tolist(), "surfacing": [0] * n, "deviation_m": [None] * n,
                  "sigma_m": [None] * n, "fix_probability": FIX_PROBABILITY,
                  "cut_sigma": math.sqrt(chi2_2_quantile(FIX_PROBABILITY))}
    if n == 0:
        diag["burst_check"] = diag["mission_check"] = "not observable: the survey has no GPS fix"
        return rejected, diag, []
    d, track = _offsets(nav)
    sg, sj, source = _sigmas(nav)
    sw = max(sj if sj is not None else sg, MIN_SIGMA_M)
    source = source if sj is None else "stated nav.gps_jitter_sigma_m"
    diag.update({"reference": track, "sigma_source": source, "n_surfacings": len(groups)})
    speed = np.hypot(nav.vel_ned_m_s[:, 0], nav.vel_ned_m_s[:, 1])      # horizontal, m/s
    dist = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(nav.t_s))])  # trapezoid
    typical = float(np.median(speed))        # the speed while it moves (a surfacing's station keeping aside)
    ins_rate = (nav.drift_fraction or 0.0) * typical                    # m/s of INS drift, stated
    cut2 = chi2_2_quantile(FIX_PROBABILITY)
    warnings: list[str] = []
    centres, centre_var = [], []
    for s, g in enumerate(groups):
        for i in g:
            diag["surfacing"][i] = s
        m = g.size
        if m == 1:
            centres.append(d[g[0]])
            centre_var.append(sg**2 + (sj or 0.0) ** 2)
            continue
        c = np.median(d[g], axis=0)
        t_c = float(np.median(nav.gps_t_s[g]))
        var = sw**2 * (0.5 if m == 2 else 1.0 + math.pi / (2 * m)) + (ins_rate * (nav.gps_t_s[g] - t_c)) ** 2
        dev = np.linalg.norm(d[g] - c, axis=1)
        bad = dev**2 / var > cut2
        rejected[g] = bad
        for i, dv, v in zip(g, dev, var, strict=True):
            diag["deviation_m"][i], diag["sigma_m"][i] = float(dv), float(math.sqrt(v))
        keep = g[~bad] if np.any(~bad) else g
        centres.append(np.median(d[keep], axis=0))
        centre_var.append(sg**2 + (sw**2 / keep.size if sj is not None else 0.0))
        if np.any(bad):
            which = ", ".join(f"{dev[k]:.1f} m ({dev[k] / math.sqrt(var[k]):.1f} σ) at t = "
                              f"{nav.gps_t_s[g[k]]:.1f} s" for k in np.flatnonzero(bad)[:5])
            warnings.append(f"GPS fix rejected: in the surfacing at t = {nav.gps_t_s[g[0]]:.1f} s, "
                            f"{int(bad.sum())} of its {m} fixes lie off the burst's centre by {which}; "
                            f"the χ²(2) cut at P = {FIX_PROBABILITY:g} on σ = {sw:.3g} m ({source}). "
                            "The vehicle's back-smoothing may have used it: the track is biased by it / the "
                            "burst's size")
    bursts = any(g.size > 1 for g in groups)
    diag["burst_check"] = "ok" if bursts else (
        "not observable: one fix per surfacing (a gross fix is a constant plus a linear trend that "
        "the fitted drift absorbs); log a burst of fixes per surfacing to check them")
    diag["mission"], diag["mission_check"] = _mission(nav, groups, np.array(centres), np.array(centre_var),
                                                      rejected, warnings, track, (dist, typical))
    return rejected, diag, warnings


def annotate(inputs, nav) -> None:
    """Run :func:`check_fixes` on ``nav`` and add its results to ``inputs`` (an
    :class:`estimator.robust_inputs.RobustInputs`, in place): ``flags["gps_fix_rejected"]`` (when the
    survey has fixes), ``diagnostics["gps_fixes"]`` and the warnings."""
    rejected, inputs.diagnostics["gps_fixes"], warnings = check_fixes(nav)
    if rejected.size:
        inputs.flags["gps_fix_rejected"] = rejected
    inputs.warnings.extend(warnings)


def _mission(nav, groups, centres, centre_var, rejected, warnings, track, speeds) -> tuple[list[dict], str]:
    """The mission check of the module doc (in place on ``rejected`` and ``warnings``); ``speeds`` =
    (the distance travelled up to each nav sample (m), the median speed (m/s))."""
    if len(groups) < 2:
        return [], "not observable: one surfacing"
    if track != "pos_raw_ned_m":
        return [], "not observable: no raw INS record (the back-smoothed track passes through the fixes)"
    if not nav.drift_fraction:
        return [], "not observable: the survey states no INS drift fraction"
    t = nav.t_s
    dist, typical = speeds
    times = np.array([float(np.median(nav.gps_t_s[g])) for g in groups])
    along = np.interp(times, t, dist)          # the distance travelled up to each surfacing
    cut2 = chi2_2_quantile(MISSION_PROBABILITY)
    pairs = []
    for a in range(len(groups) - 1):
        b = a + 1
        drift = nav.drift_fraction * max(float(along[b] - along[a]), typical * float(times[b] - times[a]))
        var = 0.5 * drift**2 + centre_var[a] + centre_var[b]
        misfit = float(np.linalg.norm(centres[b] - centres[a]))
        pairs.append({"from_t_s": float(times[a]), "to_t_s": float(times[b]), "misfit_m": misfit,
                      "sigma_m": math.sqrt(var), "limit_m": math.sqrt(var * cut2),
                      "fails": bool(misfit**2 / var > cut2)})
    fails = [p["fails"] for p in pairs]
    explained = [False] * len(pairs)
    gross = []
    for s in range(1, len(groups) - 1):          # an inner surfacing fails both its pairs
        if fails[s - 1] and fails[s] and not explained[s - 1]:
            gross.append((s, s - 1))
            explained[s - 1] = explained[s] = True
    for a, bad in enumerate(fails):              # else the later one (the first if the next pair passes)
        if bad and not explained[a]:
            gross.append((0 if a == 0 and len(pairs) > 1 else a + 1, a))
    ambiguous = " (the deployment and the recovery cannot be told apart)" if len(groups) == 2 else ""
    for s, a in sorted(gross):
        p = pairs[a]
        rejected[groups[s]] = True
        warnings.append(f"GPS fix rejected: the surfacing at t = {times[s]:.1f} s disagrees with the "
                        f"INS across the mission from t = {p['from_t_s']:.1f} s to {p['to_t_s']:.1f} s by "
                        f"{p['misfit_m']:.1f} m, beyond the {p['limit_m']:.1f} m that the stated INS drift "
                        f"and fix σ allow (χ²(2) cut at P = {MISSION_PROBABILITY:g}){ambiguous}: a gross fix")
    return pairs, "ok"
