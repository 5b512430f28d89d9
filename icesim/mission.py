"""The AUV's wall-following loop around the iceberg, expressed in the iceberg frame b.

The path is the waterline outline offset outward by ``vehicle.standoff_m`` (shapely buffer; concave
bends are rounded to a turning radius of at least the stand-off by a morphological closing),
smoothed into a periodic C2 cubic B-spline (scipy ``splprep(per=1)``) and reparameterised by arc
length, so the vehicle's heading has no corners. With ``vehicle.side = "starboard"`` (the default)
the vehicle runs clockwise seen from above (increasing bearing, ice on its starboard side +y_v);
with "port" it runs the same loop the other way (anticlockwise, ice to port −y_v), from the same
start. It runs at ``vehicle.speed_m_s`` relative to the ice, once around plus ``vehicle.overlap_m``,
at the constant depth ``vehicle.depth_m`` (b z, down). A mission whose stand-off, depth or speed
varies is :class:`icesim.mission_plan.VaryingMission`; both share :class:`MissionPath`.

Inertial kinematics (exact): x_v = p + R_Ib q,  ẋ_v = ṗ + ψ̇ J R_Ib q + R_Ib q̇, vehicle yaw in I
= ψ + yaw_b, roll = pitch = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
from scipy.interpolate import CubicSpline, splev, splprep

from estimator.frames import j_times, rot_z, wrap_rad
from icesim.motion import IcebergMotion
from icesim.scenario import Vehicle
from icesim.shapes import outline_xy

_SAMPLE_SPACING_M = 2.0  # resampling of the offset outline before smoothing
_SMOOTHING_SIGMA_M = 0.25  # splprep smoothing: s = m · σ²
_TABLE_SIZE = 1 << 16  # arc-length table resolution


class MissionPath:
    """What every mission offers: the path in b (:meth:`pos_b_m`, :meth:`vel_b_m_s`, exact
    derivative) and, from it, the vehicle's yaw in b and its inertial kinematics. Subclasses set
    ``duration_s``, ``loop_length_m``, ``side_sign`` (+1: ice to starboard, −1: ice to port) and
    ``constant_depth_m`` (the depth if it never changes, else None)."""

    duration_s: float
    loop_length_m: float
    side_sign: int
    constant_depth_m: float | None

    def pos_b_m(self, t_s: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def vel_b_m_s(self, t_s: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def sensing(self, t_s: np.ndarray) -> np.ndarray:
        """The ping times among ``t_s`` at which the sensors log (all of them; a mission that
        surfaces, :class:`icesim.mission_loops.MultiLoopMission`, drops its surfacings)."""
        return t_s

    @property
    def surface_fix_times_s(self) -> np.ndarray:
        """GPS fixes between the start and the end (none; see :mod:`icesim.mission_loops`), s."""
        return np.zeros(0)

    def yaw_b_rad(self, t_s: np.ndarray) -> np.ndarray:
        """Direction of travel in b (horizontal tangent), radians, in [−π, π)."""
        v = self.vel_b_m_s(t_s)
        return wrap_rad(np.arctan2(v[..., 1], v[..., 0]))

    # ---- inertial -----------------------------------------------------------------------------
    def pos_ned_m(self, t_s: np.ndarray, motion: IcebergMotion) -> np.ndarray:
        """x_v = p + R_Ib q."""
        return motion.position_ned_m(t_s) + rot_z(motion.heading_rad(t_s), self.pos_b_m(t_s))

    def vel_ned_m_s(self, t_s: np.ndarray, motion: IcebergMotion) -> np.ndarray:
        """ẋ_v = ṗ + ψ̇ J R_Ib q + R_Ib q̇."""
        psi = motion.heading_rad(t_s)
        rq = rot_z(psi, self.pos_b_m(t_s))
        return (motion.velocity_ned_m_s(t_s) + motion.rate_rad_s(t_s)[..., None] * j_times(rq)
                + rot_z(psi, self.vel_b_m_s(t_s)))

    def rpy_rad(self, t_s: np.ndarray, motion: IcebergMotion) -> np.ndarray:
        """Vehicle (roll, pitch, yaw) in I: level (also while changing depth), yaw = ψ + yaw_b
        wrapped to [−π, π)."""
        yaw = wrap_rad(motion.heading_rad(t_s) + self.yaw_b_rad(t_s))
        z = np.zeros_like(yaw)
        return np.stack([z, z, yaw], axis=-1)


@dataclass(frozen=True)
class Loop:
    """A closed smooth loop in b: periodic cubic B-spline ``tck`` in u ∈ [0, 1) (increasing u =
    clockwise seen from above), ``u(s) = s/L + h(s)`` with h a periodic cubic spline in arc length
    s, and the length L (m). It starts at its northernmost point."""

    tck: Any
    u_of_s: CubicSpline
    length_m: float

    @classmethod
    def around(cls, outline: shapely.Polygon, standoff_m: float, closing_m: float) -> Loop:
        """The outline offset outward by ``standoff_m``, concave bends rounded by a morphological
        closing of radius ``closing_m`` (out by standoff + r, back in by r: an AUV cannot follow a
        cusp), resampled, smoothed and reparameterised by arc length."""
        r = closing_m
        ring = (shapely.Polygon(outline_xy(outline)).buffer(standoff_m + r, quad_segs=32)
                .buffer(-r, quad_segs=32))
        xy = outline_xy(ring)
        closed = np.vstack([xy, xy[:1]])
        seg = np.hypot(*np.diff(closed, axis=0).T)
        s_cum = np.concatenate([[0.0], np.cumsum(seg)])
        n = max(64, math.ceil(s_cum[-1] / _SAMPLE_SPACING_M))
        s_new = np.linspace(0.0, s_cum[-1], n, endpoint=False)
        pts = np.column_stack([np.interp(s_new, s_cum, closed[:, 0]), np.interp(s_new, s_cum, closed[:, 1])])
        start = int(np.argmax(pts[:, 0]))  # start at the northernmost point
        pts = np.roll(pts, -start, axis=0)
        pts = np.vstack([pts, pts[:1]])
        tck, _ = splprep([pts[:, 0], pts[:, 1]], s=pts.shape[0] * _SMOOTHING_SIGMA_M**2, per=1, k=3)
        return cls.from_tck(tck)

    @classmethod
    def from_tck(cls, tck: Any) -> Loop:
        """The loop of the closed periodic cubic B-spline ``tck`` (u ∈ [0, 1], splev format),
        reparameterised by arc length."""
        u = np.linspace(0.0, 1.0, _TABLE_SIZE + 1)
        dx, dy = splev(u, tck, der=1)
        speed_u = np.hypot(dx, dy)
        s_tab = np.concatenate([[0.0], np.cumsum(0.5 * (speed_u[1:] + speed_u[:-1]) * np.diff(u))])
        length = float(s_tab[-1])
        h = u - s_tab / length
        h[-1] = h[0]
        return cls(tck, CubicSpline(s_tab, h, bc_type="periodic"), length)

    def u(self, s_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The spline parameter u ∈ [0, 1) at arc length s (any real s, taken modulo L), and du/ds."""
        s = np.mod(np.asarray(s_m, dtype=float), self.length_m)
        u = s / self.length_m + self.u_of_s(s)
        return np.mod(u, 1.0), 1.0 / self.length_m + self.u_of_s(s, 1)


@dataclass(frozen=True)
class Mission(MissionPath):
    """The loop in b at constant stand-off, depth and speed. Times t_s in seconds from the start;
    positions in metres (b, z down)."""

    tck: Any  # periodic cubic B-spline of the horizontal path, parameter u ∈ [0, 1)
    u_of_s: CubicSpline  # u(s) − s/L as a periodic cubic spline in arc length s
    loop_length_m: float
    speed_m_s: float
    depth_m: float
    duration_s: float
    side_sign: int = 1

    @property
    def constant_depth_m(self) -> float:
        return self.depth_m

    @classmethod
    def from_outline(cls, outline: shapely.Polygon, vehicle: Vehicle, clock_hz: float) -> Mission:
        """Build the loop. ``duration_s`` is (loop + overlap)/speed rounded up to a whole number of
        ``clock_hz`` periods (the overlap grows by less than speed/clock_hz metres)."""
        # Morphological closing radius r = standoff: concave bends have a turning radius >= r,
        # convex ones >= standoff.
        loop = Loop.around(outline, vehicle.standoff_m, vehicle.standoff_m)
        travel = (loop.length_m + vehicle.overlap_m) / vehicle.speed_m_s
        duration = math.ceil(travel * clock_hz - 1e-9) / clock_hz
        return cls(loop.tck, loop.u_of_s, loop.length_m, float(vehicle.speed_m_s), float(vehicle.depth_m),
                   duration, vehicle.side_sign)

    def _u(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # starboard: s = v t; port: s = −v t (the same loop backwards), so ds/dt = side · v
        s = np.mod(self.side_sign * self.speed_m_s * np.asarray(t_s, dtype=float), self.loop_length_m)
        u = s / self.loop_length_m + self.u_of_s(s)
        du_ds = 1.0 / self.loop_length_m + self.u_of_s(s, 1)
        return np.mod(u, 1.0), du_ds

    def pos_b_m(self, t_s: np.ndarray) -> np.ndarray:
        """Vehicle position q(t) in b, shape (..., 3), z = depth."""
        u, _ = self._u(t_s)
        x, y = splev(u, self.tck)
        return np.stack([x, y, np.full_like(x, self.depth_m)], axis=-1)

    def vel_b_m_s(self, t_s: np.ndarray) -> np.ndarray:
        """q̇(t) in b (exact derivative of :meth:`pos_b_m`), shape (..., 3)."""
        u, du_ds = self._u(t_s)
        dx, dy = splev(u, self.tck, der=1)
        k = du_ds * (self.side_sign * self.speed_m_s)
        return np.stack([dx * k, dy * k, np.zeros_like(dx)], axis=-1)
