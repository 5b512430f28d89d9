"""The mission as flown: which loop the vehicle follows, on which side, and how its stand-off,
depth and speed vary along the wall. Frame b (metres, z down), seconds from the mission start.

:func:`plan_mission` picks the path:

- **The envelope.** The keel at the vehicle's depths is bounded by the waterline outline when it
  only shrinks with depth (today's taper): then the loop is built around the outline, as it always
  was. Otherwise (an undercut, a ram: any cut at the mission's depths that reaches outside the
  waterline outline) around the union of the keel's exact cuts (:mod:`icesim.keel_slices`) at the
  mission's depth range (every vertex level inside it, both ends, and at most 5 m apart), so the
  stand-off holds from the ice at the vehicle's depth.
- **Constant** stand-off, depth and speed (every ``*_range`` key (0, 0), the default): the
  :class:`~icesim.mission.Mission` loop, bit for bit as before; ``side = "port"`` runs it backwards.
- **Varying** (:class:`VaryingMission`): stand-off d(t), depth z(t) and speed v(t) each vary as

      value(t) = lo + (hi − lo)(½ + ½ g(t)),  g(t) = ½ [sin(ω₁t + φ₁) + sin(ω₂t + φ₂)],

  with periods 2π/ω drawn uniformly from ``vehicle.variation_period_range_s`` and phases from
  U[0, 2π), per seed, from the "mission" stream (one child stream per quantity, in the order
  stand-off, depth, speed, so varying one leaves the others' draws unchanged). The horizontal path
  is the reference loop C at the lowest stand-off d_lo (concave bends rounded with radius d_hi, so
  that pushing it out by up to d_hi − d_lo leaves a turning radius ≥ d_lo) pushed out along its
  outward normal n by Δ(t) = d(t) − d_lo: P = C(s) + Δ(t) n(s). C is smoothed by a Gaussian of
  σ = min(2 m, d_lo/10) (:func:`reference_loop`), not by a least-squares spline: a positive kernel
  averages the ring's turning, so C's concave curvature stays ≥ −1/d_hi (to O(σ²κ²), measured
  −1.002/d_hi) and 1 + κΔ ≥ d_lo/d_hi > 0. (A spline fit overshoots where a convex bend meets a
  concave one, measured down to −1.8/d_hi: the pushed-out path then has a cusp and the speed
  spikes.) The along-loop arc length s(t) of C solves ṡ = ±√(v² − Δ̇² − ż²) / (1 + κ(s) Δ) (κ the
  curvature of C, > 0 where it bulges), so the vehicle's 3-D speed relative to the ice is v(t), to
  the accuracy of the curvature table, the integrator and the quintic spline (measured: median
  ~1e-7, max ≤ 5e-4 relative, in the tightest concave bends). P is sampled every ≤ 1 m of travel
  and ≤ σ/4 along C and interpolated by a quintic spline in time; the depth is z(t) in closed
  form. The spline *is* the path: position, velocity (its exact derivative) and yaw (the direction
  of the horizontal velocity) all come from it. The vehicle stays level (roll = pitch = 0) while it
  changes depth. The mission ends when s has run once around plus ``vehicle.overlap_m`` (rounded
  up to a whole nav-clock period, as before).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
import trimesh
from scipy.interpolate import BSpline, make_interp_spline, splev
from scipy.ndimage import gaussian_filter1d

from icesim.keel_slices import KeelSlicer, section_polygon
from icesim.mission import Loop, Mission, MissionPath
from icesim.mission_loops import MultiLoopMission
from icesim.motion import Variation
from icesim.scenario import Scenario, ScenarioError
from icesim.shapes import outline_xy

_MAX_SECTION_STEP_M = 5.0  # envelope cuts at most this far apart in depth
_SAMPLE_SPACING_M = 1.0  # path samples for the time spline, metres of travel
_PAD_M = 20.0  # the path runs this far past the mission's end (spline support)
_LOOP_SIGMA_M = 2.0  # Gaussian smoothing σ of the reference loop (at most d_lo / 10)
_KAPPA_STEP_SIGMA = 1.0 / 40.0  # curvature table spacing along the reference loop, in σ
_ARC_SPACING_SIGMA = 0.25  # path samples at most this far apart along the reference loop, in σ


def loop_sigma_m(standoff_lo_m: float) -> float:
    """σ (m) of the Gaussian that smooths the reference loop at stand-off ``standoff_lo_m``."""
    return min(_LOOP_SIGMA_M, 0.1 * standoff_lo_m)


def reference_loop(outline: shapely.Polygon, standoff_m: float, closing_m: float) -> Loop:
    """The reference loop C of a varying mission, in b (m): ``outline`` offset by ``standoff_m``
    and closed with radius ``closing_m`` (as :meth:`Loop.around`), then smoothed by a periodic
    Gaussian of σ = min(2 m, standoff/10) along its arc length and interpolated by a periodic
    cubic spline every σ/4. The closing's concave arcs are buffered with chords ≤ σ/2, so the
    smoothed turning has no ripple from them; the smoothing moves C inside a convex bend of
    radius R by ≈ σ²/2R (≤ standoff/200)."""
    sigma = loop_sigma_m(standoff_m)
    quad = max(32, math.ceil(math.pi * closing_m / sigma))
    ring = (shapely.Polygon(outline_xy(outline)).buffer(standoff_m + closing_m, quad_segs=quad)
            .buffer(-closing_m, quad_segs=quad))
    closed = np.vstack([outline_xy(ring), outline_xy(ring)[:1]])
    s_cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(closed, axis=0).T))])
    n = 8 * math.ceil(s_cum[-1] / sigma)  # spacing ≤ σ/8; n even: every 2nd is still uniform
    s_new = np.linspace(0.0, s_cum[-1], n, endpoint=False)
    pts = np.column_stack([np.interp(s_new, s_cum, closed[:, 0]), np.interp(s_new, s_cum, closed[:, 1])])
    pts = gaussian_filter1d(pts, sigma * n / s_cum[-1], axis=0, mode="wrap", truncate=5.0)[::2]
    pts = np.roll(pts, -int(np.argmax(pts[:, 0])), axis=0)  # start at the northernmost point
    pts = np.vstack([pts, pts[:1]])
    u = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    spline = make_interp_spline(u / u[-1], pts, k=3, bc_type="periodic")
    return Loop.from_tck((spline.t, [spline.c[:, 0], spline.c[:, 1]], 3))


# a smooth profile inside [lo, hi]: the motion's slow variation (value, rate, drawn the same way)
Profile = Variation


@dataclass(frozen=True)
class VaryingMission(MissionPath):
    """A mission with varying stand-off, depth or speed (module docstring). ``path`` is the quintic
    time spline of the horizontal position in b (m); ``depth`` the depth profile (m)."""

    path: BSpline
    velocity: BSpline
    depth: Profile
    standoff: Profile
    speed: Profile
    loop_length_m: float
    duration_s: float
    side_sign: int

    @property
    def constant_depth_m(self) -> float | None:
        return self.depth.lo if self.depth.lo == self.depth.hi else None

    def pos_b_m(self, t_s: np.ndarray) -> np.ndarray:
        """Vehicle position q(t) in b, shape (..., 3)."""
        t = np.asarray(t_s, dtype=float)
        xy = self.path(t)
        return np.concatenate([xy, self.depth.value(t)[..., None]], axis=-1)

    def vel_b_m_s(self, t_s: np.ndarray) -> np.ndarray:
        """q̇(t) in b (the exact derivative of :meth:`pos_b_m`), shape (..., 3)."""
        t = np.asarray(t_s, dtype=float)
        return np.concatenate([self.velocity(t), self.depth.rate(t)[..., None]], axis=-1)

    @classmethod
    def build(cls, loop: Loop, standoff: Profile, depth: Profile, speed: Profile, side_sign: int,
              overlap_m: float, clock_hz: float, period_range_s: tuple[float, float] = (0.0, 0.0)
              ) -> VaryingMission:
        """Solve for the along-loop progress, sample the path and fit its time spline. ``loop`` is
        the reference loop C (:func:`reference_loop` at stand-off ``standoff.lo``, closing radius
        ``standoff.hi``). ``period_range_s`` only names the key in an error."""
        d_lo = standoff.lo
        sigma = loop_sigma_m(d_lo)
        # curvature of the reference loop, tabulated every σ/40 of arc length (κ of the cubic
        # spline is piecewise smooth and varies over ≳ σ; linearly interpolated, it is off by
        # ≲ 1e-5/σ, which Δ/(1 + κΔ) turns into ≲ 1e-4 of the speed)
        n_tab = math.ceil(loop.length_m / (_KAPPA_STEP_SIGMA * sigma))
        s_tab = np.linspace(0.0, loop.length_m, n_tab + 1)
        u_tab, _ = loop.u(s_tab)
        dx, dy = splev(u_tab, loop.tck, der=1)
        ddx, ddy = splev(u_tab, loop.tck, der=2)
        kappa_tab = (dx * ddy - dy * ddx) / np.hypot(dx, dy) ** 3
        kappa_tab[-1] = kappa_tab[0]
        length = loop.length_m
        ds_tab = length / n_tab
        kappa_list = kappa_tab.tolist()

        # C bends concavely with radius ≥ d_hi (to 1 %), so 1 + κΔ ≥ squeeze ≈ d_lo/d_hi > 0: the
        # pushed-out path has no cusp, and its progress along C, ṡ ≤ v/squeeze, is sampled at most
        # σ/4 apart along C (a bend's features, ~σ long on C, are squeeze·σ long on the path) and
        # _SAMPLE_SPACING_M apart along the path
        squeeze = 1.0 + min(float(kappa_tab.min()), 0.0) * (standoff.hi - d_lo)
        if squeeze < 0.5 * d_lo / standoff.hi:
            raise ValueError(f"the reference loop bends with radius {-1.0 / kappa_tab.min():.1f} m, "
                             f"tighter than the closing radius {standoff.hi} m")
        goal = loop.length_m + overlap_m
        step = min(_SAMPLE_SPACING_M, _ARC_SPACING_SIGMA * sigma * squeeze) / speed.hi
        # The time-dependent factors on the integrator's half-step grid, vectorised up front:
        # ṡ(t, s) = side · A(t) / (1 + κ(s) Δ(t)), A = √(v² − Δ̇² − ż²), Δ = d − d_lo.
        t_max = 3.0 * (goal + _PAD_M) / speed.lo + 1.0
        n_max = math.ceil(t_max / step)
        t_half = np.arange(2 * n_max + 1) * (0.5 * step)
        v = speed.value(t_half)
        along = v**2 - standoff.rate(t_half) ** 2 - depth.rate(t_half) ** 2
        amp = (side_sign * np.sqrt(np.maximum(along, 0.0))).tolist()
        push_half = (standoff.value(t_half) - d_lo).tolist()

        def rhs(j: int, s_m: float) -> float:
            x = (s_m % length) / ds_tab
            i = min(int(x), n_tab - 1)
            kappa = kappa_list[i] + (x - i) * (kappa_list[i + 1] - kappa_list[i])
            return amp[j] / (1.0 + kappa * push_half[j])

        # classical RK4 on the sample grid (its error, O(h⁴) with h ≲ 0.5 s on a path whose
        # features take ≳ 4 h, only moves the samples along the loop, not off the path)
        s_list = [0.0]
        s_k = 0.0
        k = 0
        while abs(s_k) < goal + _PAD_M:
            if k >= n_max:
                raise ScenarioError(f"scenario key 'vehicle.speed_range_m_s' = {[speed.lo, speed.hi]}: "
                                    f"the mission did not complete its loop within {t_max:.0f} s")
            j = 2 * k
            k1 = rhs(j, s_k)
            k2 = rhs(j + 1, s_k + 0.5 * step * k1)
            k3 = rhs(j + 1, s_k + 0.5 * step * k2)
            k4 = rhs(j + 2, s_k + step * k3)
            s_k += step * (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0
            k += 1
            s_list.append(s_k)
        used = along[: 2 * k + 1] <= 0.25 * v[: 2 * k + 1] ** 2
        if used.any():
            raise ScenarioError(
                f"scenario key 'vehicle.variation_period_range_s' = {list(period_range_s)}: the "
                "stand-off and depth change so fast that the vehicle's speed cannot keep it moving "
                "along the wall; use longer periods or narrower ranges")
        t_list = t_half[: 2 * k + 1 : 2]
        t = np.array(t_list)
        s = np.array(s_list)
        i = int(np.argmax(np.abs(s) >= goal))
        s0, s1 = abs(s[i - 1]), abs(s[i])
        t_end = float(t[i - 1] + (goal - s0) / (s1 - s0) * step)
        duration = math.ceil(t_end * clock_hz - 1e-9) / clock_hz
        u, _ = loop.u(s)
        x, y = splev(u, loop.tck)
        dx, dy = splev(u, loop.tck, der=1)
        norm = np.hypot(dx, dy)
        push = standoff.value(t) - d_lo
        xy = np.column_stack([x + push * dy / norm, y - push * dx / norm])  # n = (T_y, −T_x): outward
        path = make_interp_spline(t, xy, k=5)
        return cls(path, path.derivative(1), depth, standoff, speed, loop.length_m, duration, side_sign)


def envelope(outline: shapely.Polygon, mesh: trimesh.Trimesh, depth_lo_m: float, depth_hi_m: float,
             slicer: KeelSlicer | None = None) -> shapely.Polygon:
    """The region the path must keep its stand-off from: ``outline`` itself when every keel cut at
    depths in [lo, hi] lies inside it (a taper), else the union of those cuts (module docstring)."""
    slicer = KeelSlicer.from_mesh(mesh) if slicer is None else slicer
    n = max(2, math.ceil((depth_hi_m - depth_lo_m) / _MAX_SECTION_STEP_M) + 1)
    inner = slicer.levels[(slicer.levels > depth_lo_m) & (slicer.levels < depth_hi_m)]
    depths = np.unique(np.concatenate([np.linspace(depth_lo_m, depth_hi_m, n), inner]))
    cuts = [slicer.section_at(float(z)) for z in depths]
    bound = outline.buffer(1e-6)
    shapely.prepare(bound)
    # a cut with every vertex inside the outline is taken as inside it (its segments are chords
    # of ~1 m between neighbouring vertices, of rings that shrink with depth in a taper)
    if all(shapely.contains_xy(bound, c[:, :, 0].ravel(), c[:, :, 1].ravel()).all() for c in cuts):
        return outline
    union = shapely.union_all([section_polygon(c) for c in cuts])
    parts = sorted(shapely.get_parts(union), key=lambda p: p.area)
    return shapely.Polygon(parts[-1].exterior)


def plan_mission(sc: Scenario, outline: shapely.Polygon, mesh: trimesh.Trimesh,
                 rng: np.random.Generator) -> MissionPath:
    """The mission of scenario ``sc`` around the keel ``mesh`` (waterline ``outline``); ``rng`` is
    the "mission" stream (drawn from only when something varies)."""
    veh = sc.vehicle
    depth_lo, depth_hi = veh.span("depth")
    if veh.loop_depths_m:  # several loops at their own depths (icesim.mission_loops)
        depth_lo, depth_hi = min(veh.loop_depths_m), max(veh.loop_depths_m)
    if depth_hi >= sc.iceberg.draft_m:
        raise ScenarioError(f"scenario key 'vehicle.depth_range_m' = {list(veh.depth_range_m)}: must stay "
                            f"shallower than the keel draft {sc.iceberg.draft_m} m")
    ref = envelope(outline, mesh, depth_lo, depth_hi)
    if veh.loops > 1 or veh.loop_depths_m:
        return MultiLoopMission.plan(Mission.from_outline(ref, veh, sc.nav.rate_hz), veh, sc.nav.rate_hz)
    if not veh.varies:
        return Mission.from_outline(ref, veh, sc.nav.rate_hz)
    d_rng, z_rng, v_rng = rng.spawn(3)
    period = veh.variation_period_range_s
    standoff = Profile.draw(*veh.span("standoff"), period, d_rng)
    depth = Profile.draw(depth_lo, depth_hi, period, z_rng)
    speed = Profile.draw(*veh.span("speed"), period, v_rng)
    loop = reference_loop(ref, standoff.lo, standoff.hi)
    return VaryingMission.build(loop, standoff, depth, speed, veh.side_sign, veh.overlap_m, sc.nav.rate_hz,
                                period)
