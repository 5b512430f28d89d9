"""Cast the multibeam into the iceberg frame b: point cloud, swath mesh, export.

Frames (docs/method.md): ``I`` = NED (m), ``v`` = vehicle FRD, ``b`` = iceberg frame (z down).
``R_Ib = Rz(ψ)`` with ψ the iceberg heading; ``x_b(t)`` is the b-frame origin in I (horizontal).
The planar model has no heave, so a point's b-frame z is its inertial down coordinate.

For beam k of a ping at time t (angle ``a_k``, range ``ρ_k``; direction ``d_k = (0, cos a_k, sin a_k)``
in the multibeam frame, placed in v by its mount: lever arm ``l_mb``, rotation ``R_v,mb``):

    p_I = x_v(t) + R_Iv(t) (l_mb + R_v,mb ρ_k d_k)           (Eq. 6, applied to a beam)
    p_b = R_bI(ψ(t)) (p_I − x_b(t))   (horizontal),   z_b = z_I

with ``x_v``, ``R_Iv`` the vehicle's (the INS mount applied, :func:`estimator.mounting.vehicle_nav`)
and ``t`` the beam's own time when the record states one (``MultibeamRecord.beam_t_s``), else the
ping's. For the default mount ``l_mb = 0``, ``R_v,mb = I``. Nav is interpolated to those times:
linear in position, Slerp in attitude (as in :func:`estimator.observations.build_observations`).

The raw ping × beam grid is kept: :class:`MultibeamMap` holds the valid points (m, 3) with their
ping and beam indices, and a per-cell flag grid (valid / no return / range spike / outside the
estimate's span).

Range spikes: by default the ranges are first screened (:func:`estimator.multibeam_screen.screen_spikes`,
motion-independent); flagged beams are cast nowhere and flagged :data:`FLAG_SPIKE` in the grid, so
callers see which beams were excluded (:attr:`MultibeamMap.spikes`, :attr:`MultibeamMap.n_spikes`).
The swath mesh uses the grid's own topology: two triangles per cell whose four corners are valid
and whose edges are all shorter than a threshold.

Any motion can be used: an :class:`~estimator.estimate.Estimate` (paper, baseline, …) through
:func:`map_multibeam`, or raw heading / origin samples through :func:`cast_multibeam`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from estimator.errors import EstimatorError
from estimator.frames import attitude_interpolator
from estimator.io import Survey
from estimator.mounting import vehicle_nav
from estimator.multibeam_screen import SpikeScreen, resolve_screen, screen_spikes

#: cell flags of :attr:`MultibeamMap.flags`
FLAG_VALID = 0
FLAG_NO_RETURN = 1
FLAG_OUTSIDE_SPAN = 2
FLAG_SPIKE = 3


@dataclass(frozen=True, eq=False)
class MultibeamMap:
    """The multibeam in b. Arrays are read-only by convention.

    ``points_b_m`` (m, 3): valid beams in b (x, y, z down), metres, ordered ping-major then beam.
    ``ping_index``, ``beam_index`` (m,): where each point sits in the survey's (P, B) grid.
    ``flags`` (P, B) int8: :data:`FLAG_VALID`, :data:`FLAG_NO_RETURN` (NaN range),
    :data:`FLAG_SPIKE` (a return flagged as a range spike, excluded; takes precedence over the
    span) or :data:`FLAG_OUTSIDE_SPAN` (ping outside the motion's time span).
    ``t_s`` (P,): ping times, s.
    """

    points_b_m: np.ndarray
    ping_index: np.ndarray
    beam_index: np.ndarray
    flags: np.ndarray
    t_s: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        """(P, B) bool: the cell holds a point."""
        return self.flags == FLAG_VALID

    @property
    def spikes(self) -> np.ndarray:
        """(P, B) bool: returns excluded as range spikes."""
        return self.flags == FLAG_SPIKE

    @property
    def n_spikes(self) -> int:
        """The number of returns excluded as range spikes."""
        return int(np.count_nonzero(self.flags == FLAG_SPIKE))

    @property
    def size(self) -> int:
        return int(self.points_b_m.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.flags.shape)  # type: ignore[return-value]

    def index_grid(self) -> np.ndarray:
        """(P, B) int64: the row of each cell in ``points_b_m``, −1 where invalid."""
        grid = np.full(self.flags.shape, -1, dtype=np.int64)
        grid[self.ping_index, self.beam_index] = np.arange(self.size)
        return grid

    def subset(self, pings: np.ndarray) -> MultibeamMap:
        """The points of the pings selected by the bool mask or indices ``pings`` (grid kept; the
        other pings' cells are flagged outside the span)."""
        keep_ping = np.zeros(self.flags.shape[0], dtype=bool)
        keep_ping[pings] = True
        keep = keep_ping[self.ping_index]
        flags = self.flags.copy()
        flags[~keep_ping] = np.where(flags[~keep_ping] == FLAG_VALID, FLAG_OUTSIDE_SPAN,
                                     flags[~keep_ping])
        return MultibeamMap(self.points_b_m[keep], self.ping_index[keep], self.beam_index[keep], flags,
                            self.t_s)

    def median_spacing_m(self) -> float:
        """Median distance between grid neighbours (along the beam fan and along the track), m."""
        grid = self.index_grid()
        d = []
        for a, b in ((grid[:, :-1], grid[:, 1:]), (grid[:-1, :], grid[1:, :])):
            ok = (a >= 0) & (b >= 0)
            if ok.any():
                d.append(np.linalg.norm(self.points_b_m[a[ok]] - self.points_b_m[b[ok]], axis=1))
        if not d:
            raise EstimatorError("the map has no two neighbouring valid beams; no spacing")
        return float(np.median(np.concatenate(d)))

    def mesh_faces(self, max_edge_m: float | None = None, edge_factor: float = 5.0) -> np.ndarray:
        """Triangles (F, 3) over ``points_b_m`` from the ping × beam topology.

        Two triangles per grid cell whose four corners are valid and whose four sides and diagonal
        are all shorter than ``max_edge_m`` (default ``edge_factor`` × :meth:`median_spacing_m`).
        """
        if max_edge_m is None:
            max_edge_m = edge_factor * self.median_spacing_m()
        grid = self.index_grid()
        a, b = grid[:-1, :-1], grid[:-1, 1:]
        c, d = grid[1:, :-1], grid[1:, 1:]
        ok = (a >= 0) & (b >= 0) & (c >= 0) & (d >= 0)
        a, b, c, d = a[ok], b[ok], c[ok], d[ok]
        p = self.points_b_m

        def short(i, j):
            return np.linalg.norm(p[i] - p[j], axis=1) < max_edge_m

        good = short(a, b) & short(a, c) & short(b, d) & short(c, d) & short(b, c)
        a, b, c, d = a[good], b[good], c[good], d[good]
        return np.concatenate([np.column_stack([a, b, c]), np.column_stack([b, d, c])]).astype(np.int64)

    def to_trimesh(self, max_edge_m: float | None = None, edge_factor: float = 5.0):
        """The swath as a ``trimesh.Trimesh`` (b frame, m); unreferenced points are kept."""
        import trimesh

        faces = self.mesh_faces(max_edge_m, edge_factor)
        return trimesh.Trimesh(self.points_b_m, faces, process=False, validate=False)

    def write_ply(self, path: str | Path) -> Path:
        """The points as a PLY point cloud (trimesh.PointCloud.export)."""
        import trimesh

        path = Path(path)
        trimesh.PointCloud(self.points_b_m).export(str(path))
        return path

    def write_mesh(self, path: str | Path, max_edge_m: float | None = None, edge_factor: float = 5.0
                   ) -> Path:
        """The swath mesh; the format from the suffix (``.ply``, ``.obj``, anything trimesh writes)."""
        path = Path(path)
        self.to_trimesh(max_edge_m, edge_factor).export(str(path))
        return path


# ---- nav at ping times ---------------------------------------------------------------------------
def nav_at(survey: Survey, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vehicle position ``x_v`` (m, 3) NED m (linear) and ``R_Iv`` as (m, 3, 3) (Slerp) at ``t_s``,
    at the vehicle reference point (the INS mount applied, :func:`estimator.mounting.vehicle_nav`).

    Times outside the nav record are clamped to its ends."""
    nav = vehicle_nav(survey)
    t = np.clip(np.asarray(t_s, dtype=np.float64), nav.t_s[0], nav.t_s[-1])
    pos = np.stack([np.interp(t, nav.t_s, nav.pos_ned_m[:, a]) for a in range(3)], axis=1)
    rot = attitude_interpolator(nav)(t).as_matrix()      # Slerp, as build_observations
    return pos, rot


def beam_vectors_i(survey: Survey) -> tuple[np.ndarray, np.ndarray]:
    """Beam offsets (P, B, 3), NED m (NaN = no return), from the vehicle position at the ping
    time to the beam's point, and the vehicle positions ``x_v`` (P, 3) at the ping times.

    For the default multibeam mount with every beam at its ping's time the offset is
    ``R_Iv ρ (0, cos a, sin a)``; in general it is
    ``x_v(t_beam) − x_v(t_ping) + R_Iv(t_beam) (l_mb + R_v,mb ρ (0, cos a, sin a))`` (module doc)."""
    mb = survey.multibeam
    if mb is None:
        raise EstimatorError("the survey has no multibeam record; no map can be made")
    pos, rot = nav_at(survey, mb.t_s)
    mount = survey.mounting.multibeam
    at_ping = mb.beams_at_ping_time()
    if mount.is_identity and at_ping:
        ca, sa = np.cos(mb.beam_angle_rad), np.sin(mb.beam_angle_rad)
        # R_Iv (0, cos a, sin a) = cos a · R[:, :, 1] + sin a · R[:, :, 2]
        dirs = ca[None, :, None] * rot[:, None, :, 1] + sa[None, :, None] * rot[:, None, :, 2]
        return mb.range_m[:, :, None] * dirs, pos
    dirs_v = mb.beam_dirs_v() @ mount.rotation_vs().T                      # R_v,mb d_k, (B, 3)
    beam_v = mount.lever_arm_v_m + mb.range_m[:, :, None] * dirs_v[None]   # (P, B, 3) in v
    if at_ping:
        return np.einsum("pij,pbj->pbi", rot, beam_v), pos
    shape = mb.range_m.shape
    pos_beam, rot_beam = nav_at(survey, mb.beam_times_s().ravel())
    offset = np.einsum("nij,nj->ni", rot_beam, beam_v.reshape(-1, 3)).reshape(*shape, 3)
    return offset + (pos_beam.reshape(*shape, 3) - pos[:, None, :]), pos


def beam_directions_i(survey: Survey) -> np.ndarray:
    """Unit beam directions ``R_Iv R_v,mb (0, cos a, sin a)`` (P, B, 3) in I at each beam's time
    (at its ping's for the default record): the direction a range error moves a point along."""
    mb = survey.multibeam
    if mb is None:
        raise EstimatorError("the survey has no multibeam record; no map can be made")
    dirs_v = mb.beam_dirs_v() @ survey.mounting.multibeam.rotation_vs().T
    if mb.beams_at_ping_time():
        _, rot = nav_at(survey, mb.t_s)
        return np.einsum("pij,bj->pbi", rot, dirs_v)
    _, rot = nav_at(survey, mb.beam_times_s().ravel())
    dirs = np.broadcast_to(dirs_v, (*mb.range_m.shape, 3)).reshape(-1, 3)
    return np.einsum("nij,nj->ni", rot, dirs).reshape(*mb.range_m.shape, 3)


def spike_flags(survey: Survey, screen: SpikeScreen | bool | None = True) -> np.ndarray | None:
    """(P, B) bool: the survey's multibeam returns flagged as range spikes
    (:func:`~estimator.multibeam_screen.screen_spikes`); None when ``screen`` is False / None."""
    mb = survey.multibeam
    if mb is None:
        raise EstimatorError("the survey has no multibeam record; no map can be made")
    settings = resolve_screen(screen)
    if settings is None:
        return None
    return screen_spikes(mb.range_m, mb.beam_angle_rad, settings)[1]


def cast_multibeam(survey: Survey, heading_rad: np.ndarray, origin_ned_m: np.ndarray,
                   in_span: np.ndarray | None = None, *, spikes: np.ndarray | None = None) -> MultibeamMap:
    """Cast every valid beam into b, given the motion sampled at the multibeam ping times.

    ``heading_rad`` (P,): ψ (rad); ``origin_ned_m`` (P, 2): x_b, north/east m; or, sampled at every
    beam's own time (``MultibeamRecord.beam_t_s``), (P, B) and (P, B, 2). ``in_span`` (P,)
    bool: pings the motion covers (others are flagged :data:`FLAG_OUTSIDE_SPAN`; their heading and
    origin values are ignored); ``spikes`` (P, B) bool: returns to exclude, flagged
    :data:`FLAG_SPIKE` (e.g. from :func:`spike_flags`; None: none).
    """
    mb = survey.multibeam
    if mb is None:
        raise EstimatorError("the survey has no multibeam record; no map can be made")
    n_ping = mb.t_s.size
    heading_rad = np.asarray(heading_rad, dtype=np.float64)
    origin_ned_m = np.asarray(origin_ned_m, dtype=np.float64)
    per_beam = heading_rad.shape == mb.range_m.shape and origin_ned_m.shape == (*mb.range_m.shape, 2)
    if not per_beam and (heading_rad.shape != (n_ping,) or origin_ned_m.shape != (n_ping, 2)):
        raise EstimatorError(f"heading_rad {heading_rad.shape} / origin_ned_m {origin_ned_m.shape} must "
                             f"be ({n_ping},) / ({n_ping}, 2): one per multibeam ping (or "
                             f"{mb.range_m.shape} / {(*mb.range_m.shape, 2)}: one per beam)")
    in_span = np.ones(n_ping, dtype=bool) if in_span is None else np.asarray(in_span, dtype=bool)
    if spikes is not None:
        spikes = np.asarray(spikes, dtype=bool)
        if spikes.shape != mb.range_m.shape:
            raise EstimatorError(f"spikes has shape {spikes.shape}: must be {mb.range_m.shape}, the "
                                 "multibeam (pings, beams) grid")
    offset, pos = beam_vectors_i(survey)
    has_return = np.isfinite(mb.range_m)
    flags = np.where(has_return, FLAG_VALID, FLAG_NO_RETURN).astype(np.int8)
    flags[~in_span] = np.where(has_return[~in_span], FLAG_OUTSIDE_SPAN, FLAG_NO_RETURN)
    if spikes is not None:
        flags[spikes & has_return] = FLAG_SPIKE
    ping, beam = np.nonzero(flags == FLAG_VALID)
    off = offset[ping, beam]
    # horizontal: p_b = R(−ψ) (x_v + R_Iv ρ d − x_b); z unchanged (no heave)
    where = (ping, beam) if per_beam else ping
    h = pos[ping, :2] + off[:, :2] - origin_ned_m[where]
    psi = heading_rad[where]
    c, s = np.cos(psi), np.sin(psi)
    pts = np.empty((ping.size, 3))
    pts[:, 0] = c * h[:, 0] + s * h[:, 1]
    pts[:, 1] = -s * h[:, 0] + c * h[:, 1]
    pts[:, 2] = pos[ping, 2] + off[:, 2]
    return MultibeamMap(points_b_m=pts, ping_index=ping.astype(np.int64), beam_index=beam.astype(np.int64),
                        flags=flags, t_s=mb.t_s.copy())


def estimate_span_s(estimate: Any) -> tuple[float, float]:
    """The time span [s] over which the estimate's motion is defined."""
    knots = np.asarray(estimate.position_knots_s)
    return float(knots[0]), float(knots[-1])


def map_multibeam(estimate: Any, survey: Survey, *, screen: SpikeScreen | bool | None = True
                  ) -> MultibeamMap:
    """Cast the survey's multibeam into b through ``estimate`` (any method: same code).

    ``estimate`` needs ``heading_rad(t)``, ``position_ned_m(t)`` and ``position_knots_s``; pings
    outside its fitted span are flagged, not extrapolated. ``screen``: range-spike screening
    (True: the default :class:`~estimator.multibeam_screen.SpikeScreen`; a SpikeScreen; False or
    None: off); flagged returns are :data:`FLAG_SPIKE` in the map's grid.
    """
    mb = survey.multibeam
    if mb is None:
        raise EstimatorError("the survey has no multibeam record; no map can be made")
    bias = ((getattr(estimate, "diagnostics", None) or {}).get("calibration") or {}).get("ins_heading_bias")
    if bias:    # the INS heading bias β the fit estimated (estimator.calibration): cast at yaw − β
        rpy = survey.nav.rpy_rad.copy()
        rpy[:, 2] -= bias["value"]
        survey = dataclasses.replace(survey, nav=dataclasses.replace(survey.nav, rpy_rad=rpy))
    lo, hi = estimate_span_s(estimate)
    in_span = (mb.t_s >= lo) & (mb.t_s <= hi)
    # the motion at each ping's time, or at each beam's own (clamped to the estimate's span)
    t = mb.t_s if mb.beams_at_ping_time() else np.clip(mb.beam_times_s(), lo, hi)
    psi = np.zeros(t.shape)
    origin = np.zeros((*t.shape, 2))
    if in_span.any():
        psi[in_span] = estimate.heading_rad(t[in_span].ravel()).reshape(t[in_span].shape)
        origin[in_span] = estimate.position_ned_m(t[in_span].ravel()).reshape(*t[in_span].shape, 2)
    return cast_multibeam(survey, psi, origin, in_span, spikes=spike_flags(survey, screen))
