"""The compiled (numba) twin of :mod:`estimator.eq10`, for the loop-closure search's grid of rates.

The search dead-reckons the DVL track under hundreds of trial constant rates ψ = ω τ
(:func:`estimator.pairs.tracks.decimated_tracks_fn`); one pass over the pings per rate, in
compiled code, replaces the (rates × pings) NumPy temporaries. The arithmetic is
:func:`estimator.eq10.integrand`'s, operation for operation (so the tracks equal the NumPy form's
bit for bit: ``tests/test_loop_closure_fast.py`` keeps that form as the oracle).
"""

from __future__ import annotations

import math

import numba


@numba.njit(cache=True, nogil=True)
def trapezoid_tracks(tau, rates, gx, gy, wx, wy, half_dt, out):  # pragma: no cover - compiled
    """Fill ``out`` (2, g, m) with the ice-relative sounding tracks (x, y), m, under the constant
    rates ``rates`` (g,), rad/s: per rate (row) and ping k, the trapezoid sum of Eq. 10's corrected
    integrand plus the lever arm R_bI R_Iv r. ``tau`` (m,): the ping times since the first, s;
    ``gx, gy`` (m,): R_Iv r, m; ``wx, wy`` (m,): R_Iv (−u), m/s; ``half_dt`` (m − 1,): half the ping
    intervals, s. cos and sin of −ω τ_k = (−ω) τ_k are computed here, by the C library as NumPy's
    are (the same values), without the (g, m) arrays of them: 64 rates × 1 389 samples in 0.55 of
    the time of NumPy's cos and sin plus this loop (1.4 against 2.5 ms, on the loaded 2-core machine).
    """
    # per rate ω (row) and sample k: R_bI R_Iv r = (c gx − s gy, s gx + c gy); Eq. 10's integrand
    # under ψ = ω τ, R_bI R_Iv (−u) + ω J R_bI R_Iv r (estimator.eq10.integrand); its trapezoid sums
    # ½ (q_k + q_{k−1}) Δτ, accumulated in order (halving a normal float is exact: the ½ goes with
    # Δτ), plus the lever
    for g in range(rates.shape[0]):
        rate = rates[g]
        neg_rate = -rate
        sum_x = sum_y = 0.0
        prev_x = prev_y = 0.0
        for k in range(tau.shape[0]):
            angle = neg_rate * tau[k]
            ck, sk = math.cos(angle), math.sin(angle)
            rgx = ck * gx[k] - sk * gy[k]
            rgy = sk * gx[k] + ck * gy[k]
            qx = (ck * wx[k] - sk * wy[k]) - rate * rgy
            qy = (sk * wx[k] + ck * wy[k]) + rate * rgx
            if k:
                sum_x += (qx + prev_x) * half_dt[k - 1]
                sum_y += (qy + prev_y) * half_dt[k - 1]
            prev_x, prev_y = qx, qy
            out[0, g, k] = sum_x + rgx
            out[1, g, k] = sum_y + rgy
