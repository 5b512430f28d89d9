"""A mission of several loops around the iceberg: ``vehicle.loops`` circuits of the same wall-
following loop (:class:`icesim.mission.Mission`), each at its own depth, with optional surfacing
between loops. Frame b (metres, z down), seconds from the mission start.

Keys (``[vehicle]``; the defaults give today's one-loop :class:`~icesim.mission.Mission`, bit for
bit, and this module is not used):

- ``loops`` (1): how many times the vehicle runs once around the loop; the last loop adds
  ``vehicle.overlap_m``, so the mission covers ``loops × L + overlap`` metres along the wall.
- ``loop_depths_m`` (``[]``: every loop at ``depth_m``): the depth of each loop, m.
- ``surface_between_loops`` (false): after each loop but the last the vehicle stops where it is
  along the wall (it holds its place relative to the ice, an idealised station keeping), rises to
  the surface, stays ``surface_duration_s`` (300 s) there, takes one GPS fix half-way through that
  stay (rounded to the nav clock; the nav back-smoothing uses it, :func:`icesim.nav.make_nav_record`),
  and dives to the next loop's depth where it resumes. Its DVL and multibeam log nothing from the
  start of the ascent to the end of the descent (:meth:`MultiLoopMission.sensing`).

Depth changes: without surfacing, the vehicle changes to the next loop's depth at the start of
that loop while it keeps following the wall; the depth follows the quintic smoothstep
z = z₀ + (z₁ − z₀) S(τ), S = 10τ³ − 15τ⁴ + 6τ⁵, τ = (t − t₀)/T (C², zero vertical speed and
acceleration at both ends), over T = max(30 s, 1.875 |z₁ − z₀| / 0.3 m/s) (the peak vertical
speed 1.875 |Δz|/T is at most 0.3 m/s, an AUV's typical climb rate). The horizontal speed relative
to the ice stays ``vehicle.speed_m_s`` (the 3-D speed is √(v² + ż²), ≤ 2 % more). The vehicle is
level throughout. Several loops need a constant stand-off, depth and speed (the ``*_range`` keys at
[0, 0]; checked in :func:`icesim.section_checks.check_loops`).

Nothing here is random: the mission stream is not drawn from.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline, splev
from scipy.spatial import KDTree

from estimator.frames import wrap_rad
from icesim.faults import PAIR_MAX_DISTANCE_M, LoopClosures
from icesim.mission import Loop, Mission, MissionPath
from icesim.scenario import Faults, ScenarioError, Vehicle

CLIMB_RATE_M_S = 0.3  # peak vertical speed of a depth change, m/s
MIN_RAMP_S = 30.0  # shortest depth change, s
_PEAK = 1.875  # max of the smoothstep's derivative S'(τ) = 30 τ² (1 − τ)²


def ramp_duration_s(dz_m: float) -> float:
    """How long a depth change of ``dz_m`` metres takes (module docstring), s."""
    return max(MIN_RAMP_S, _PEAK * abs(dz_m) / CLIMB_RATE_M_S)


@dataclass(frozen=True)
class DepthRamp:
    """A smoothstep depth change from ``z0_m`` to ``z1_m`` over [t0_s, t0_s + duration_s]."""

    t0_s: float
    duration_s: float
    z0_m: float
    z1_m: float


@dataclass(frozen=True)
class MultiLoopMission(MissionPath):
    """Several loops of one horizontal path (``tck``, ``u_of_s``, ``loop_length_m``: the
    :class:`~icesim.mission.Mission` loop). The along-loop arc length s(t) is piecewise linear:
    it advances at ``speed_m_s`` between the knots ``knot_t_s`` / ``knot_s_m`` where the vehicle
    moves and holds where it surfaces; ``depth0_m`` and ``ramps`` give z(t). ``surface_windows_s``
    (w, 2): the surfacings' [start, end) (ascent to descent), sensors off; ``fix_times_s``: one GPS
    fix per surfacing, s."""

    tck: Any
    u_of_s: CubicSpline
    loop_length_m: float
    speed_m_s: float
    duration_s: float
    side_sign: int
    knot_t_s: np.ndarray
    knot_s_m: np.ndarray
    depth0_m: float
    ramps: tuple[DepthRamp, ...]
    surface_windows_s: np.ndarray
    fix_times_s: np.ndarray
    loops: int = 1
    loop_depths_m: tuple[float, ...] = ()
    loop_start_s: tuple[float, ...] = ()   # when each loop starts (after any descent), s

    @property
    def surface_fix_times_s(self) -> np.ndarray:
        return self.fix_times_s

    @property
    def constant_depth_m(self) -> float | None:
        # the sensors only log at the loops' depths (never on the way to or from the surface)
        return self.depth0_m if len(set(self.loop_depths_m)) == 1 else None

    @classmethod
    def plan(cls, base: Mission, vehicle: Vehicle, clock_hz: float) -> MultiLoopMission:
        """The schedule of ``vehicle.loops`` loops of ``base`` (module docstring); the duration is
        rounded up to a whole number of ``clock_hz`` periods, as :meth:`Mission.from_outline`."""
        k, v, length = vehicle.loops, float(vehicle.speed_m_s), base.loop_length_m
        depths = tuple(float(z) for z in vehicle.loop_depths_m) or (float(vehicle.depth_m),) * k
        t, s = 0.0, 0.0
        knot_t, knot_s, ramps, windows, fixes, starts = [0.0], [0.0], [], [], [], []
        for i in range(k):
            if i > 0 and not vehicle.surface_between_loops and depths[i] != depths[i - 1]:
                dz = depths[i] - depths[i - 1]
                ramps.append(DepthRamp(t, ramp_duration_s(dz), depths[i - 1], depths[i]))
            starts.append(t)
            travel = length + (vehicle.overlap_m if i == k - 1 else 0.0)
            t, s = t + travel / v, s + travel
            knot_t.append(t)
            knot_s.append(s)
            if i < k - 1 and vehicle.surface_between_loops:
                up, down = ramp_duration_s(depths[i]), ramp_duration_s(depths[i + 1])
                ramps.append(DepthRamp(t, up, depths[i], 0.0))
                hold = t + up
                fix = hold + 0.5 * vehicle.surface_duration_s
                fixes.append(math.floor(fix * clock_hz + 0.5) / clock_hz)  # on the nav clock
                ramps.append(DepthRamp(hold + vehicle.surface_duration_s, down, 0.0, depths[i + 1]))
                end = hold + vehicle.surface_duration_s + down
                windows.append((t, end))
                t = end
                knot_t.append(t)
                knot_s.append(s)
        duration = math.ceil(t * clock_hz - 1e-9) / clock_hz
        # past the last knot the vehicle keeps moving (the duration's rounding, < one clock period)
        knot_t.append(t + 1.0)
        knot_s.append(s + v)
        return cls(base.tck, base.u_of_s, length, v, duration, base.side_sign, np.array(knot_t),
                   np.array(knot_s), depths[0], tuple(ramps), np.array(windows, dtype=float).reshape(-1, 2),
                   np.array(fixes, dtype=float), k, depths, tuple(starts))

    # ---- along the loop --------------------------------------------------------------------------
    def arc_m(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The signed along-loop arc length s(t) (m; −s for ice to port) and ds/dt (m/s)."""
        t = np.asarray(t_s, dtype=float)
        s = np.interp(t, self.knot_t_s, self.knot_s_m)
        seg = np.clip(np.searchsorted(self.knot_t_s, t, side="right") - 1, 0, self.knot_t_s.size - 2)
        rate = np.diff(self.knot_s_m)[seg] / np.diff(self.knot_t_s)[seg]
        return self.side_sign * s, self.side_sign * rate

    def depth_m(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """z(t) (m, down) and ż (m/s)."""
        t = np.asarray(t_s, dtype=float)
        z = np.full_like(t, self.depth0_m)
        dz = np.zeros_like(t)
        for r in self.ramps:  # consecutive ramps: each one's start value is the previous one's end
            tau = np.clip((t - r.t0_s) / r.duration_s, 0.0, 1.0)
            step = r.z1_m - r.z0_m
            z = z + step * tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
            dz = dz + step * 30.0 * tau**2 * (1.0 - tau) ** 2 / r.duration_s
        return z, dz

    def _loop(self) -> Loop:
        return Loop(self.tck, self.u_of_s, self.loop_length_m)

    def pos_b_m(self, t_s: np.ndarray) -> np.ndarray:
        """Vehicle position q(t) in b, shape (..., 3), z = depth."""
        s, _ = self.arc_m(t_s)
        u, _ = self._loop().u(s)
        x, y = splev(u, self.tck)
        return np.stack([x, y, self.depth_m(t_s)[0]], axis=-1)

    def vel_b_m_s(self, t_s: np.ndarray) -> np.ndarray:
        """q̇(t) in b (the exact derivative of :meth:`pos_b_m` between the knots), shape (..., 3)."""
        s, rate = self.arc_m(t_s)
        u, du_ds = self._loop().u(s)
        dx, dy = splev(u, self.tck, der=1)
        k = du_ds * rate
        return np.stack([dx * k, dy * k, self.depth_m(t_s)[1]], axis=-1)

    def yaw_b_rad(self, t_s: np.ndarray) -> np.ndarray:
        """Direction of travel in b along the loop (also while the vehicle holds at a surfacing:
        the direction it will resume in), radians in [−π, π)."""
        s, _ = self.arc_m(t_s)
        u, _ = self._loop().u(s)
        dx, dy = splev(u, self.tck, der=1)
        return wrap_rad(np.arctan2(self.side_sign * dy, self.side_sign * dx))

    # ---- the sensors and the nav ---------------------------------------------------------------
    def sensing(self, t_s: np.ndarray) -> np.ndarray:
        """The ping times ``t_s`` outside the surfacings (the sensors log nothing there)."""
        t = np.asarray(t_s, dtype=float)
        keep = np.ones(t.size, dtype=bool)
        for a, b in self.surface_windows_s:
            keep &= ~((t >= a) & (t < b))
        return t[keep]

    def loop_index(self, t_s: np.ndarray) -> np.ndarray:
        """Which loop (0 … loops − 1) the vehicle is on at ``t_s`` (a surfacing counts to the loop
        before it)."""
        return np.clip(np.searchsorted(np.asarray(self.loop_start_s), np.asarray(t_s, dtype=float),
                                       side="right") - 1, 0, self.loops - 1)


# ---- the loop-closure record of a mission of several loops -------------------------------------------
def _project(points: np.ndarray, query: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each query (q, 3) on the polyline ``points`` (m, 3), m ≥ 2: the nearer of the two segments
    at its nearest vertex: segment j, fraction α in [0, 1], distance (m)."""
    _, near = KDTree(points).query(query)
    best_j = np.zeros(query.shape[0], dtype=np.int64)
    best_a, best_d = np.zeros(query.shape[0]), np.full(query.shape[0], np.inf)
    for j in (np.clip(near - 1, 0, points.shape[0] - 2), np.clip(near, 0, points.shape[0] - 2)):
        a, ab = points[j], points[j + 1] - points[j]
        length2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300)
        alpha = np.clip(np.einsum("ij,ij->i", query - a, ab) / length2, 0.0, 1.0)
        d = np.linalg.norm(a + alpha[:, None] * ab - query, axis=1)
        better = d < best_d
        best_j, best_a = np.where(better, j, best_j), np.where(better, alpha, best_a)
        best_d = np.minimum(d, best_d)
    return best_j, best_a, best_d


def pass_loop_closures(mission: MultiLoopMission, t_s: np.ndarray, point_b_m: np.ndarray, faults: Faults,
                       t_span_s: tuple[float, float]) -> LoopClosures:
    """The loop-closure record (``faults.loop_closures``) of a mission of several loops, from the
    truth of the ping clock (times t_s (n,), true ice points point_b_m (n, 3), b, m): the pass of a
    ping is ⌊s / L⌋ (s its along-loop arc length; the last pass is the overlap), and every
    ``faults.loop_closure_spacing_s``-th ping of every pass q ≥ 1 is paired with its nearest point
    on the ice-point polyline of every earlier pass, kept within
    :data:`icesim.faults.PAIR_MAX_DISTANCE_M` (3-D: loops at other depths see other ice) and with both
    times inside ``t_span_s`` (the logged record). No false pairs (``faults.false_pair_fraction``
    > 0 is refused)."""
    if not faults.loop_closures or t_s.size < 3:
        return LoopClosures.empty()
    if faults.false_pair_fraction > 0:
        raise ScenarioError(f"scenario key 'faults.false_pair_fraction' = {faults.false_pair_fraction!r}: "
                            f"false pairs are not simulated for vehicle.loops = {mission.loops} (> 1)")
    s, _ = mission.arc_m(t_s)
    passes = np.floor(np.abs(s) / mission.loop_length_m + 1e-9).astype(np.int64)
    step = max(1, round(faults.loop_closure_spacing_s / float(np.median(np.diff(t_s)))))
    late_t, early_t, dist = [], [], []
    for q in range(1, int(passes.max()) + 1):
        query = np.flatnonzero(passes == q)[::step]
        for e in range(q):
            early = np.flatnonzero(passes == e)
            if early.size < 2 or query.size == 0:
                continue
            j, alpha, d = _project(point_b_m[early], point_b_m[query])
            te = (1.0 - alpha) * t_s[early[j]] + alpha * t_s[early[j + 1]]
            gap = np.diff(t_s[early])[j] > 2.0 * float(np.median(np.diff(t_s)))  # not across a surfacing
            keep = (d < PAIR_MAX_DISTANCE_M) & ~gap & (te >= t_span_s[0]) & (t_s[query] <= t_span_s[1])
            keep &= ~((j == 0) & (alpha <= 0.0)) & ~((j == early.size - 2) & (alpha >= 1.0))
            late_t.append(t_s[query][keep])
            early_t.append(te[keep])
            dist.append(d[keep])
    if not late_t:
        return LoopClosures.empty()
    t_late, t_early, distance = (np.concatenate(a) for a in (late_t, early_t, dist))
    return LoopClosures(t_late, t_early, t_early.copy(), np.zeros(t_late.size, dtype=bool), distance)
