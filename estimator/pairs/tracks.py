"""The DVL-only sounding tracks in b under a trial heading (Eq. 10, corrected), and the passes.

The iceberg's translation does not enter a DVL-relative track: dead-reckoning the DVL under a
heading ψ(t) gives the ice-relative track of the ensonified points, started at the first sounding's
``R_bI R_Iv r`` (m, in b). A wrong heading bends the track, and the late pass misses the early one:
the loop-closure search (:mod:`estimator.pairs.closure`) measures that.

- :func:`sounding_track`: at the soundings, under a heading given at the pings (Simpson);
  :func:`constant_rate_track` / :func:`constant_rate_tracks` under ψ = ω (t − t_1), one rate or
  many at once (the same values, operation for operation).
- :func:`decimated_tracks_fn`: a grid of constant rates at a stride of the pings (trapezoid rule),
  compiled (:func:`estimator.eq10_compiled.trapezoid_tracks`).
- :func:`vehicle_track_b`: the vehicle's own track at every ping (the ICP source's frame).
- :func:`arc_fraction`, :func:`early_late_passes`: where along the loop a sounding lies.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from scipy.integrate import cumulative_simpson

from estimator.eq10 import displacements, integrand, integrand_rows
from estimator.eq10_compiled import trapezoid_tracks
from estimator.frames import rotate

if TYPE_CHECKING:
    from estimator.config import FitConfig
    from estimator.observations import Observations


def arc_fraction(obs: Observations, t_s: np.ndarray) -> np.ndarray:
    """The fraction (0–1) of the ice-relative distance travelled by times ``t_s``, s."""
    s = np.concatenate([[0.0], np.cumsum(obs.distance_ice_m)])
    return np.interp(t_s, obs.t_s, s) / max(s[-1], 1e-12)


def early_late_passes(obs: Observations, config: FitConfig) -> tuple[np.ndarray, np.ndarray]:
    """Sounding indices of the early pass (arc fraction ≤ pairs.early_fraction) and of the late
    pass (≥ 1 − pairs.late_fraction), where the loop-closure overlap is looked for."""
    frac = arc_fraction(obs, obs.t_s)
    return (np.flatnonzero(frac <= config.pairs.early_fraction),
            np.flatnonzero(frac >= 1 - config.pairs.late_fraction))


def sounding_track(obs: Observations, psi_ping: np.ndarray, rate_ping: np.ndarray,
                   integrator: sp.csr_array | None = None) -> np.ndarray:
    """The DVL-only dead-reckoned b-frame sounding track (n, 2), m, under a heading given at the
    pings (rad, rad/s; corrected Eq. 10, started at the first sounding's range vector).
    ``integrator``: :func:`estimator.eq10.segment_integrator` of ``obs``, to build it once for many
    headings."""
    d, _ = displacements(obs, psi_ping, rate_ping, "corrected", integrator=integrator)
    start = rotate(-psi_ping[:1], obs.range_ned_m[:1])[0]
    return np.vstack([start, start + np.cumsum(d, axis=0)])


def constant_rate_track(obs: Observations, rate: float, integrator: sp.csr_array | None = None
                        ) -> np.ndarray:
    """:func:`sounding_track` under the constant rate ψ = ω (t − t_1), ω = ``rate`` rad/s."""
    psi = rate * (obs.t_ping_s - obs.t_ping_s[0])
    return sounding_track(obs, psi, np.full_like(psi, rate), integrator)


def constant_rate_tracks(obs: Observations, rates: np.ndarray, integrator: sp.csr_array,
                         block: int = 32) -> np.ndarray:
    """:func:`constant_rate_track` for many constant rates (g,) at once: (g, n, 2), m, the same
    values operation for operation (elementwise arithmetic in the same order; the integrator's rows
    summed in the same order for each column)."""
    rates = np.asarray(rates, dtype=np.float64)
    tau = (obs.t_ping_s - obs.t_ping_s[0])[:, None]
    wx, wy = obs.neg_u_ned_ping[:, :1], obs.neg_u_ned_ping[:, 1:]
    gx, gy = obs.range_ned_ping[:, :1], obs.range_ned_ping[:, 1:]
    g0x, g0y = obs.range_ned_m[0]
    sel, n, m = obs.sel, obs.n, tau.size
    out = np.empty((rates.size, n, 2))
    for lo in range(0, rates.size, block):       # pings down, rates across: (m, g) arrays
        rate = rates[None, lo:lo + block]
        neg_psi = -(tau * rate)                                   # ψ = ω (t − t_1), at the pings
        c, s = np.cos(neg_psi), np.sin(neg_psi)
        _, (rgx, rgy), (qx, qy) = integrand(c, s, wx, wy, gx, gy, rate)   # Eq. 10, corrected
        q = np.empty((m, 2, rate.shape[1]))
        q[:, 0], q[:, 1] = qx, qy
        d = (integrator @ q.reshape(m, -1)).reshape(n - 1, 2, -1)
        d[:, 0] += rgx[sel[1:]]
        d[:, 0] -= rgx[sel[:-1]]
        d[:, 1] += rgy[sel[1:]]
        d[:, 1] -= rgy[sel[:-1]]
        track = np.empty((n, 2, rate.shape[1]))
        track[0, 0], track[0, 1] = c[0] * g0x - s[0] * g0y, s[0] * g0x + c[0] * g0y
        track[1:] = track[:1] + np.cumsum(d, axis=0)
        out[lo:lo + block] = track.transpose(2, 0, 1)
    return out


def decimated_tracks_fn(obs: Observations, max_samples: int = 1500
                        ) -> tuple[Callable[[np.ndarray], np.ndarray], np.ndarray]:
    """Rates ω (g,) rad/s ↦ the ice-relative tracks at every ``stride``-th ping, one per rate
    (trapezoid rule, constant rate ω), as (2, g, m') arrays of (x, y) coordinates, m; and the ping
    indices (m',) of the samples."""
    stride = max(1, int(np.ceil(obs.t_ping_s.size / max_samples)))
    idx = np.unique(np.r_[np.arange(0, obs.t_ping_s.size, stride), obs.t_ping_s.size - 1])
    tau = obs.t_ping_s[idx] - obs.t_ping_s[0]
    wx, wy = obs.neg_u_ned_ping[idx].T.copy()
    gx, gy = obs.range_ned_ping[idx].T.copy()
    half_dt = 0.5 * np.diff(tau)

    def tracks(rates: np.ndarray) -> np.ndarray:
        rates = np.asarray(rates, dtype=np.float64).reshape(-1, 1)
        out = np.empty((2, rates.shape[0], tau.size))
        # R(−ψ) under ψ = ω τ, with −(ω τ) = (−ω) τ exactly; compiled (trapezoid_tracks), operation
        # for operation as NumPy would take it, the cosines and sines included
        trapezoid_tracks(tau, rates[:, 0], gx, gy, wx, wy, half_dt, out)
        return out

    return tracks, idx


def vehicle_track_b(obs: Observations, rate_rad_s: float) -> np.ndarray:
    """Vehicle position in b (m, 2), m, at the DVL pings ``obs.t_ping_s`` under ψ = ω (t − t_1),
    dead-reckoned from the DVL (Eq. 10's corrected integrand, cumulative Simpson), with the first
    sounding at ``R_bI R_Iv r_1`` (as :func:`constant_rate_track`)."""
    tau = obs.t_ping_s - obs.t_ping_s[0]
    neg_psi = -(rate_rad_s * tau)
    _, _, q = integrand_rows(np.cos(neg_psi), np.sin(neg_psi), obs.neg_u_ned_ping, obs.range_ned_ping,
                             rate_rad_s)
    return cumulative_simpson(q, x=obs.t_ping_s, axis=0, initial=0.0)
