"""DVL data screening before the fit: outlier pings and dropout bridging.

Frames and units: DVL velocities ``vel_v_m_s`` and range vectors ``range_v_m`` are in the vehicle
frame v (FRD), m/s and m, and ``nav`` is the vehicle's (the sensors' mounts already applied by
:func:`estimator.mounting.in_vehicle_frame`, as :func:`estimator.observations.build_observations`
does); times in s since the mission start.

- **Outlier pings** (:func:`flag_velocity_outliers`): a Hampel filter per v axis. A ping is flagged
  when its velocity departs from the median of its ±``window`` neighbours by more than
  ``n_sigma`` × max(the stated per-ping σ, 1.4826 × the local median absolute deviation). A flagged
  ping's velocity is replaced by that local median for the integral of Eq. 10, and the ping is not
  used as a sounding; the flags are kept and reported, the recorded data are not altered.
- **Dropouts** (:func:`bridge_gaps`): where the DVL lost lock on the ice and logged nothing for
  longer than ``gap_factor`` ping intervals, synthetic pings are inserted at the ping rate with the
  v-frame velocity and range vector interpolated linearly between the pings either side (the
  vehicle holds its speed through the water and its stand-off; its attitude comes from the
  INS). These pings carry Eq. 10's integral across the gap and are never soundings.
  :func:`bridge_sigma_m` measures, from the record itself, how wrong such a bridge is: the RMS error
  of the same linear interpolation over every window of the gap's length in the valid data.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import median_filter

from estimator.errors import EstimatorError
from estimator.frames import attitude_interpolator


@dataclass(frozen=True)
class ScreenConfig:
    """Screening parameters. ``window`` in pings each side; ``gap_factor`` in ping intervals."""

    n_sigma: float = 5.0
    window: int = 5
    gap_factor: float = 2.5
    bridge_flank_s: float = 120.0   # valid data each side of a dropout used to bridge it, s

    def __post_init__(self) -> None:
        if not (np.isfinite(self.n_sigma) and self.n_sigma > 0):
            raise EstimatorError(f"ScreenConfig.n_sigma = {self.n_sigma!r} must be > 0")
        if not (isinstance(self.window, int) and self.window >= 1):
            raise EstimatorError(f"ScreenConfig.window = {self.window!r} must be an integer >= 1")
        if not (np.isfinite(self.gap_factor) and self.gap_factor > 1):
            raise EstimatorError(f"ScreenConfig.gap_factor = {self.gap_factor!r} must be > 1")


def flag_velocity_outliers(vel_v_m_s: np.ndarray, sigma_m_s: np.ndarray | float,
                           config: ScreenConfig = ScreenConfig()) -> tuple[np.ndarray, np.ndarray]:
    """Hampel flags (m,) and the local-median velocities (m, 3) of DVL pings ``vel_v_m_s`` (m, 3).

    ``sigma_m_s`` is the stated per-ping velocity σ (scalar or (m,)), the floor of the threshold."""
    vel = np.asarray(vel_v_m_s, dtype=np.float64)
    if vel.ndim != 2 or vel.shape[1] != 3:
        raise EstimatorError(f"vel_v_m_s has shape {vel.shape}, expected (m, 3)")
    size = 2 * config.window + 1
    med = running_median(vel, size)
    dev = np.abs(vel - med)
    mad = 1.4826 * running_median(dev, size)
    sigma = np.broadcast_to(np.asarray(sigma_m_s, dtype=np.float64), (vel.shape[0],))[:, None]
    flags = (dev > config.n_sigma * np.maximum(mad, sigma)).any(axis=1)
    return flags, med


def running_median(x: np.ndarray, size: int) -> np.ndarray:
    """Median of each column of ``x`` (m, k) over a centred window of ``size`` (odd) rows, the ends
    padded with the edge rows; equal to ``median_filter(x, size=(size, 1), mode="nearest")``, but
    column by column, where scipy's one-dimensional rank filter is several times faster."""
    return np.column_stack([median_filter(x[:, a], size=size, mode="nearest") for a in range(x.shape[1])])


def find_gaps(t_s: np.ndarray, config: ScreenConfig = ScreenConfig()) -> np.ndarray:
    """Indices i with t[i+1] − t[i] > gap_factor × the median ping interval (dropouts)."""
    step = float(np.median(np.diff(t_s)))
    return np.flatnonzero(np.diff(t_s) > config.gap_factor * step)


def bridge_gaps(t_s: np.ndarray, range_v_m: np.ndarray, vel_v_m_s: np.ndarray,
                config: ScreenConfig = ScreenConfig(), nav=None):
    """Pings with synthetic pings inserted across every dropout.

    With ``nav`` (the survey's NavRecord) the velocity of the ensonified ice in I,
    v_pt = v_INS + R_Iv u (Eq. 8), is interpolated linearly across the gap and turned back into
    v-frame DVL velocities u = R_Iv⁻¹ (v_pt − v_INS) with the INS velocity and attitude inside the
    gap: the vehicle's turns are followed, and the INS velocity error at the gap's edges cancels.
    Without ``nav`` the v-frame velocity is interpolated. Range vectors are interpolated in v.
    Returns (t, range_v, vel_v, synthetic mask, list of (start_s, end_s) gaps)."""
    gaps = find_gaps(t_s, config)
    if gaps.size == 0:
        return t_s, range_v_m, vel_v_m_s, np.zeros(t_s.size, dtype=bool), []
    step = float(np.median(np.diff(t_s)))
    pieces_t, pieces_r, pieces_v, pieces_s = [], [], [], []
    last = 0
    spans = []
    for i in gaps:
        pieces_t.append(t_s[last:i + 1])
        pieces_r.append(range_v_m[last:i + 1])
        pieces_v.append(vel_v_m_s[last:i + 1])
        pieces_s.append(np.zeros(i + 1 - last, dtype=bool))
        t0, t1 = float(t_s[i]), float(t_s[i + 1])
        k = max(round((t1 - t0) / step) - 1, 1)
        tt = t0 + (t1 - t0) * np.arange(1, k + 1) / (k + 1)
        f = ((tt - t0) / (t1 - t0))[:, None]
        pieces_t.append(tt)
        pieces_r.append((1 - f) * range_v_m[i] + f * range_v_m[i + 1])
        if nav is None:
            pieces_v.append((1 - f) * vel_v_m_s[i] + f * vel_v_m_s[i + 1])
        else:
            v_ins, rot = _nav_at(nav, tt)
            v_pt = _flank_fit(t_s, vel_v_m_s, nav, t0, t1, config.bridge_flank_s)(tt)
            pieces_v.append(rot.inv().apply(v_pt - v_ins))
        pieces_s.append(np.ones(k, dtype=bool))
        spans.append((t0, t1))
        last = i + 1
    pieces_t.append(t_s[last:])
    pieces_r.append(range_v_m[last:])
    pieces_v.append(vel_v_m_s[last:])
    pieces_s.append(np.zeros(t_s.size - last, dtype=bool))
    return (np.concatenate(pieces_t), np.concatenate(pieces_r), np.concatenate(pieces_v),
            np.concatenate(pieces_s), spans)


def _ice_point_velocity(t_s, vel_v_m_s, nav) -> np.ndarray:
    """v_INS + R_Iv u (Eq. 8): the inertial velocity of the ensonified ice at the pings (m, 3)."""
    v_ins, rot = _nav_at(nav, t_s)
    return v_ins + rot.apply(vel_v_m_s)


def _flank_index(t_s, t0: float, t1: float, flank_s: float):
    """The pings within ``flank_s`` before t0 and after t1 (t0 < t1), in time order: two slices of
    the sorted ``t_s`` found by bisection, the very pings (and order) of the boolean mask
    ``(t0 − flank ≤ t ≤ t0) | (t1 ≤ t ≤ t1 + flank)``; the mask itself if ``t_s`` is unsorted."""
    if not _is_sorted(t_s):
        return ((t_s >= t0 - flank_s) & (t_s <= t0)) | ((t_s >= t1) & (t_s <= t1 + flank_s))
    a, b = np.searchsorted(t_s, t0 - flank_s, side="left"), np.searchsorted(t_s, t0, side="right")
    c, d = np.searchsorted(t_s, t1, side="left"), np.searchsorted(t_s, t1 + flank_s, side="right")
    return np.r_[a:b, max(c, b):d]


def _is_sorted(t_s) -> bool:
    return bool(t_s.size < 2 or np.all(t_s[1:] >= t_s[:-1]))


def _flank_line(t_s, v_pt, t0: float, t1: float, flank_s: float):
    """A straight line in time fitted to the ice point's inertial velocity ``v_pt`` (Eq. 8) over the
    valid pings within ``flank_s`` before t0 and after t1: the ice under the vehicle moves smoothly
    (iceberg drift plus ψ̇ × lever arm), and many pings average the DVL noise down."""
    near = _flank_index(t_s, t0, t1, flank_s)
    mid = 0.5 * (t0 + t1)
    coef = np.polynomial.polynomial.polyfit(t_s[near] - mid, v_pt[near], 1)

    def line(t):
        return np.polynomial.polynomial.polyval(np.asarray(t) - mid, coef).T

    return line


def _flank_fit(t_s, vel_v_m_s, nav, t0: float, t1: float, flank_s: float):
    near = ((t_s >= t0 - flank_s) & (t_s <= t0)) | ((t_s >= t1) & (t_s <= t1 + flank_s))
    v_pt = np.zeros((t_s.size, 3))
    v_pt[near] = _ice_point_velocity(t_s[near], vel_v_m_s[near], nav)
    return _flank_line(t_s, v_pt, t0, t1, flank_s)


@functools.lru_cache(maxsize=4)
def _attitude_interpolator(nav):
    return attitude_interpolator(nav)


def _nav_at(nav, t_s: np.ndarray):
    """INS velocity (k, 3) and attitude R_Iv (Rotation) at times ``t_s``."""
    vel = np.stack([np.interp(t_s, nav.t_s, nav.vel_ned_m_s[:, a]) for a in range(3)], axis=1)
    return vel, _attitude_interpolator(nav)(t_s)


def bridge_sigma_m(t_s: np.ndarray, vel_v_m_s: np.ndarray, duration_s: float, nav=None,
                   config: ScreenConfig = ScreenConfig(), max_windows: int = 200) -> float:
    """Empirical 1-σ horizontal error (m, per axis) of bridging a gap of ``duration_s`` the way
    :func:`bridge_gaps` does, measured on the record itself: for up to ``max_windows`` windows of
    that length spread over the valid data, the RMS difference between the DVL's own ∫ R_Iv u dt
    over the window and the bridge's ∫ (v_pt,line − v_INS) dt (trapezoid rule, north and east)."""
    t = np.asarray(t_s, dtype=np.float64)
    u = np.asarray(vel_v_m_s, dtype=np.float64)
    if t.size < 3 or duration_s <= 0:
        return 0.0
    flank = config.bridge_flank_s if nav is not None else 0.0
    lo, hi = t[0] + flank, t[-1] - flank - duration_s
    if hi <= lo:
        return float(np.sqrt(np.mean(u[:, :2] ** 2)) * duration_s)
    starts = np.linspace(lo, hi, max_windows)
    # the bridge's error over a window is ∫ (q − q_bridge) dt: with nav, q = v_pt and the line fitted
    # on the flanks (v_INS cancels); without, q = u and its chord between the window's ends
    q = _ice_point_velocity(t, u, nav) if nav is not None else u
    errs = []
    ordered = _is_sorted(t)
    for t0 in starts:
        t1 = t0 + duration_s
        if ordered:   # the same pings as the masks below, by bisection
            inside = slice(np.searchsorted(t, t0, side="left"), np.searchsorted(t, t1, side="right"))
            n_inside = max(inside.stop - inside.start, 0)
            n_flanks = _flank_index(t, t0, t1, flank).size
        else:
            inside = (t >= t0) & (t <= t1)
            n_inside = int(inside.sum())
            n_flanks = int((((t >= t0 - flank) & (t <= t0)) | ((t >= t1) & (t <= t1 + flank))).sum())
        if n_inside < 3 or (nav is not None and n_flanks < 2):  # e.g. a flank in another gap
            continue
        ti, qi = t[inside], q[inside][:, :2]
        if nav is None:
            f = ((ti - ti[0]) / (ti[-1] - ti[0]))[:, None]
            ref = (1 - f) * qi[0] + f * qi[-1]
        else:
            ref = _flank_line(t, q, t0, t1, flank)(ti)[:, :2]
        errs.append(np.trapezoid(qi - ref, ti, axis=0))
    if not errs:
        return 0.0
    return float(np.sqrt(np.mean(np.square(errs))))
