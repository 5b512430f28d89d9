"""Derived measurements at the selected soundings (Eqs. 6, 8) and the DVL ping series Eq. 10 needs.

Frames: ``I`` = NED (m), ``v`` = vehicle FRD, ``b`` = iceberg frame (z down). The model is planar:
every derived measurement is the horizontal (north, east) part; the b-frame z of a sounding is its
measured down coordinate. ``R_Ib = Rz(ψ)``; in the plane ``R(ψ)`` is the 2-D rotation and
``J = [[0, -1], [1, 0]]`` (``dR/dψ = J R``).

The sensors' mounts (``Survey.mounting``) are applied first, so ``x_v``, ``R_Iv``, ``r`` and ``u``
below are the vehicle reference point's and the vehicle frame's (:mod:`estimator.mounting`).

- Eq. 6: ``x̂_i = x_v(t_i) + R_Iv(t_i) r_i`` (inertial position of the ensonified point).
- Eq. 8: ``ẋ̂_i = ẋ_v(t_i) + R_Iv(t_i) u_i`` (its inertial velocity).
- Eq. 10 depends on the trial heading, so it is not an observation: :mod:`estimator.eq10` computes
  it from the ping series kept here (``R_Iv (−u)`` and ``R_Iv r`` at every DVL ping between the first
  and the last sounding; for the paper's printed form, ``R_Iv(t_{i−1}) (d_v − r_{i−1})``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import cumulative_simpson, cumulative_trapezoid

from estimator import dvl_screen
from estimator.errors import EstimatorError
from estimator.frames import attitude_interpolator
from estimator.io import FLAG_DUPLICATE_TIME, FLAG_SENTINEL, Survey, check_finite
from estimator.mounting import in_vehicle_frame


def select_soundings(t_ping_s: np.ndarray, interval_s: float) -> np.ndarray:
    """Indices of the pings nearest a regular grid of step ``interval_s`` from the first ping.

    An interval no longer than the (median) ping interval selects every ping."""
    if t_ping_s.size < 2:
        raise EstimatorError(f"dvl.t_s has {t_ping_s.size} pings; at least 2 are needed")
    step = float(np.median(np.diff(t_ping_s)))
    if interval_s <= step * (1 + 1e-9):
        return np.arange(t_ping_s.size)
    grid = np.arange(t_ping_s[0], t_ping_s[-1] + 0.5 * step, interval_s)
    right = np.clip(np.searchsorted(t_ping_s, grid), 1, t_ping_s.size - 1)
    left = right - 1
    nearest = np.where(grid - t_ping_s[left] <= t_ping_s[right] - grid, left, right)
    return np.unique(nearest)


@dataclass(frozen=True, eq=False)
class Observations:
    """Soundings and the full-rate DVL series between the first and last of them.

    Sounding arrays have length n; ping arrays (``*_ping``) cover the m pings from the first to the
    last sounding; ``sel`` indexes the soundings within those pings.
    """

    t_s: np.ndarray                # (n,) sounding times, s
    ping_index: np.ndarray         # (n,) indices into survey.dvl
    sel: np.ndarray                # (n,) indices into the ping arrays below
    pos_ned_m: np.ndarray          # (n, 3) Eq. 6
    vel_ned_m_s: np.ndarray        # (n, 3) Eq. 8
    vehicle_pos_ned_m: np.ndarray  # (n, 3) x_v(t_i)
    vehicle_yaw_rad: np.ndarray    # (n,) vehicle yaw in I
    t_ping_s: np.ndarray           # (m,)
    neg_u_ned_ping: np.ndarray     # (m, 2) horizontal R_Iv (−u), m/s
    range_ned_ping: np.ndarray     # (m, 2) horizontal R_Iv r, m
    literal_h: np.ndarray          # (n−1, 2) horizontal R_Iv(t_{i−1}) (d_v − r_{i−1}), m
    distance_ice_m: np.ndarray     # (n−1,) ice-relative distance travelled per interval, m
    distance_nav_m: float          # vehicle distance travelled over the whole record (INS), m
    mean_speed_m_s: float          # mean vehicle speed over the ice (DVL), m/s
    ping_interval_s: float         # median DVL ping interval, s
    # (n−1,) extra 1-σ (m, per axis) of intervals that bridge a DVL dropout (0 elsewhere)
    bridge_sigma_m: np.ndarray | None = None
    # what screening flagged, by index into survey.dvl as recorded (kept, not deleted)
    screening: dict | None = None
    # (p, 2) external loop-closure detections (t_late_s, t_early_s) from survey.loop_closure, or None
    loop_closure_t_s: np.ndarray | None = None
    # the ping-level inputs of Eqs. 6, 8 and 10, kept so that :mod:`estimator.calibration` can redo
    # them under a sensor calibration: u and r in v (m, 3), R_Iv at the pings (a scipy Rotation)
    # and the vehicle's INS velocity x_v'(t_i) (n, 3) in I; None: not kept
    vel_v_ping: np.ndarray | None = None
    range_v_ping: np.ndarray | None = None
    rot_iv_ping: object | None = None
    vehicle_vel_ned_m_s: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(self.t_s.size)

    @property
    def range_ned_m(self) -> np.ndarray:
        """Horizontal ``R_Iv r`` at the soundings, (n, 2)."""
        return self.range_ned_ping[self.sel]


def _stated_ping_sigma_m_s(dvl, vel_v_m_s: np.ndarray) -> np.ndarray:
    """The stated per-ping, per-axis DVL velocity σ (m/s) of each ping: f × |u| (noise model "paper"),
    √(σ_w² + (s |u|)²) ("physical"); 0 when nothing is stated (then the local spread alone sets the
    outlier threshold)."""
    speed = np.linalg.norm(vel_v_m_s, axis=1)
    frac = dvl.displacement_noise_fraction or 0.0
    white = dvl.velocity_noise_m_s or 0.0
    scale = dvl.scale_factor_sigma or 0.0
    if dvl.noise_model == "physical":
        return np.hypot(white, scale * speed)
    return np.hypot(frac * speed, white if dvl.noise_model != "paper" else 0.0)


_DEFAULT_SCREEN = dvl_screen.ScreenConfig()


def build_observations(survey: Survey, interval_s: float,
                       screen: dvl_screen.ScreenConfig | None = _DEFAULT_SCREEN) -> Observations:
    """Select soundings and compute Eqs. 6 and 8 and the ping series Eq. 10 needs.

    Flagged DVL pings (sentinels, duplicated times: ``survey.dvl.ping_flags``) are left out. With
    ``screen`` (default on; None turns it off) velocity outliers are flagged and replaced by the
    local median in Eq. 10's integral (never soundings), and dropouts are bridged by interpolated
    pings (:mod:`estimator.dvl_screen`). ``ping_index`` always indexes ``survey.dvl`` as recorded.
    The sensors' mounts are applied first (:func:`estimator.mounting.in_vehicle_frame`: the nav
    moved to the vehicle reference point, the DVL's vectors to ``v``; nothing to do by default).
    """
    survey = in_vehicle_frame(survey)
    nav, raw = survey.nav, survey.dvl
    dvl, raw_index = raw.clean()
    check_finite("dvl.range_v_m", dvl.range_v_m)
    check_finite("dvl.vel_v_m_s", dvl.vel_v_m_s)
    t_all, r_all, u_all = dvl.t_s, dvl.range_v_m, dvl.vel_v_m_s
    outlier = np.zeros(t_all.size, dtype=bool)
    gaps: list = []
    real = np.ones(t_all.size, dtype=bool)
    orig = np.arange(t_all.size)
    if screen is not None:
        outlier, med = dvl_screen.flag_velocity_outliers(u_all, _stated_ping_sigma_m_s(dvl, u_all), screen)
        u_all = np.where(outlier[:, None], med, u_all)
        t_b, r_b, u_b, synthetic, gaps = dvl_screen.bridge_gaps(t_all, r_all, u_all, screen, nav)
        if gaps:
            real = ~synthetic
            orig = np.full(t_b.size, -1)
            orig[real] = np.arange(t_all.size)
            outlier_b = np.zeros(t_b.size, dtype=bool)
            outlier_b[real] = outlier
            t_all, r_all, u_all, outlier = t_b, r_b, u_b, outlier_b
    candidates = np.flatnonzero(real & ~outlier)
    if candidates.size < 2:
        raise EstimatorError(f"dvl has {candidates.size} usable pings after screening; at least 2 are needed")
    ping_index = candidates[select_soundings(t_all[candidates], interval_s)]
    if ping_index.size < 3:
        raise EstimatorError(f"sounding_interval_s = {interval_s!r} selects only {ping_index.size} "
                             "soundings; at least 3 are needed")
    lo, hi = int(ping_index[0]), int(ping_index[-1])
    t_ping = t_all[lo:hi + 1]
    sel = ping_index - lo
    # nav at the DVL ping times: linear for position and velocity, Slerp for attitude
    pos_v = np.stack([np.interp(t_ping, nav.t_s, nav.pos_ned_m[:, a]) for a in range(3)], axis=1)
    vel_v = np.stack([np.interp(t_ping, nav.t_s, nav.vel_ned_m_s[:, a]) for a in range(3)], axis=1)
    rot_iv = attitude_interpolator(nav)(t_ping)
    r_v = r_all[lo:hi + 1]
    u_v = u_all[lo:hi + 1]
    r_ned = rot_iv.apply(r_v)
    u_ned = rot_iv.apply(u_v)
    pos_pt = pos_v[sel] + r_ned[sel]   # Eq. 6
    vel_pt = vel_v[sel] + u_ned[sel]   # Eq. 8
    yaw = rot_iv[sel].as_euler("ZYX")[:, 0]
    # literal Eq. 10: d_v = ∫ (−u) dt in v components (4th-order rule), rotated at t_{i−1}
    dv_cum = cumulative_simpson(-u_v, x=t_ping, axis=0, initial=0.0)
    d_v = dv_cum[sel[1:]] - dv_cum[sel[:-1]]
    literal_h = rot_iv[sel[:-1]].apply(d_v - r_v[sel[:-1]])[:, :2]
    speed = np.linalg.norm(u_v[:, :2], axis=1)
    s_cum = cumulative_trapezoid(speed, x=t_ping, initial=0.0)
    nav_speed = np.linalg.norm(nav.vel_ned_m_s[:, :2], axis=1)
    duration = float(t_ping[-1] - t_ping[0])
    t_snd = t_all[ping_index]
    bridge = np.zeros(ping_index.size - 1)
    sigma_of: dict[float, float] = {}     # per gap length (to the ping interval): measured once
    step = float(np.median(np.diff(dvl.t_s)))
    for g0, g1 in gaps:   # an interval spanning a dropout carries the bridge's error (Eq. 10)
        k = np.flatnonzero((t_snd[:-1] <= g0) & (t_snd[1:] >= g1))
        if k.size:
            length = round((g1 - g0) / step) * step
            if length not in sigma_of:
                sigma_of[length] = dvl_screen.bridge_sigma_m(dvl.t_s, dvl.vel_v_m_s, length, nav, screen)
            bridge[k] = np.hypot(bridge[k], sigma_of[length])
    flags = raw.ping_flags
    screening = {
        "sentinel_pings": np.flatnonzero(flags & FLAG_SENTINEL).tolist(),
        "duplicate_time_pings": np.flatnonzero(flags & FLAG_DUPLICATE_TIME).tolist(),
        "velocity_outlier_pings": raw_index[orig[outlier & real]].tolist(),
        "bridged_gaps_s": [[float(a), float(b)] for a, b in gaps],
    }
    return Observations(
        t_s=t_snd.copy(), ping_index=raw_index[orig[ping_index]], sel=sel, pos_ned_m=pos_pt,
        vel_ned_m_s=vel_pt, vehicle_pos_ned_m=pos_v[sel], vehicle_yaw_rad=yaw, t_ping_s=t_ping,
        neg_u_ned_ping=-u_ned[:, :2], range_ned_ping=r_ned[:, :2], literal_h=literal_h,
        distance_ice_m=np.diff(s_cum[sel]),
        distance_nav_m=float(np.trapezoid(nav_speed, nav.t_s)),
        mean_speed_m_s=float(s_cum[-1] / duration) if duration > 0 else 0.0,
        ping_interval_s=float(np.median(np.diff(dvl.t_s))),
        bridge_sigma_m=bridge, screening=screening,
        loop_closure_t_s=None if getattr(survey, "loop_closure", None) is None else np.column_stack(
            [survey.loop_closure.t_late_s, survey.loop_closure.t_early_s]),
        vel_v_ping=u_v, range_v_ping=r_v, rot_iv_ping=rot_iv, vehicle_vel_ned_m_s=vel_v[sel],
    )
