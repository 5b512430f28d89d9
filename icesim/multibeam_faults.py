"""Multibeam returns from what is not the wall being mapped: the water column and the ice's
second side.

Pure functions on the multibeam ranges (P pings × B beams, metres, NaN = no return) applied after
the range spikes of :func:`icesim.faults.apply_multibeam_spikes`; frames as in
:mod:`icesim.sensors` (b iceberg, z down). Counts are exact, as in :mod:`icesim.faults`
(:func:`icesim.faults.pick`).

- Water column (``multibeam_water_column_fraction`` of all P × B beams whose ice range, or
  ``multibeam.max_range_m`` where the beam saw no ice, exceeds :data:`MIN_WATER_COLUMN_RANGE_M`):
  fish or bubbles in the beam return first, at a range uniform in [1 m, that range). Draws: P × B
  uniform keys and P × B uniforms, from the faults stream's child "multibeam_water_column".
- Second side (``multibeam_second_side_fraction`` of the valid beams are tried): the beam's ray
  from the sonar (at the vehicle, ``sonar_b_m``) through its true return point
  (``Truth.multibeam_point_b_m``) is followed through the keel mesh (cut by the ping's fan plane,
  as :mod:`icesim.sensors` casts the beams) to its next crossing of the ice's surface beyond the
  first: the far side of a narrow ice tongue (or the keel's underside). If that crossing lies within
  ``multibeam.max_range_m`` the logged range becomes the measured one plus the extra path
  (d₂ − d₁); a tried beam without one keeps its range and is not flagged. Draws: P × B uniform
  keys from the child "multibeam_second_side".
"""

from __future__ import annotations

import numpy as np
import trimesh

from icesim.fault_sections import Faults
from icesim.faults import FAULT_SECOND_SIDE, FAULT_WATER_COLUMN, pick

MIN_WATER_COLUMN_RANGE_M = 1.0
SAME_HIT_M = 1e-3
"""Ray hits closer than this to the first one are the same crossing (a shared mesh edge)."""


def apply_water_column(range_m: np.ndarray, faults: Faults, max_range_m: float, rng: np.random.Generator
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Water-column returns (module docstring) in ``range_m`` (P, B), m. Returns the ranges and
    the (P, B) uint8 FAULT_WATER_COLUMN flags. Unchanged when the fraction is 0 (nothing drawn)."""
    flags = np.zeros(range_m.shape, dtype=np.uint8)
    if faults.multibeam_water_column_fraction <= 0 or range_m.size == 0:
        return range_m, flags
    flat = range_m.ravel()
    far = np.where(np.isfinite(flat), flat, max_range_m)
    idx = pick(rng, flat.size, faults.multibeam_water_column_fraction,
               eligible=far > MIN_WATER_COLUMN_RANGE_M)
    u = rng.random(flat.size)
    out = flat.copy()
    out[idx] = MIN_WATER_COLUMN_RANGE_M + u[idx] * (far[idx] - MIN_WATER_COLUMN_RANGE_M)
    flags.ravel()[idx] = FAULT_WATER_COLUMN
    return out.reshape(range_m.shape), flags


def _plane_segments(verts: np.ndarray, faces: np.ndarray, origin: np.ndarray, normal_xy: np.ndarray,
                    look_xy: np.ndarray) -> np.ndarray:
    """The mesh cut by the vertical plane through ``origin`` with horizontal normal ``normal_xy``:
    segments (S, 2, 2) in the plane's coordinates (along ``look_xy`` from the origin, depth below)."""
    sd = verts[:, :2] @ normal_xy - float(origin[:2] @ normal_xy)
    side = sd >= 0
    fs = side[faces]
    f = faces[(fs[:, 0] != fs[:, 1]) | (fs[:, 1] != fs[:, 2])]
    d = sd[f]
    s = side[f]
    pts, masks = [], []
    for i, j in ((0, 1), (1, 2), (2, 0)):
        with np.errstate(divide="ignore", invalid="ignore"):  # 0/0 only on edges not crossed
            tt = d[:, i] / (d[:, i] - d[:, j])
            pts.append(verts[f[:, i]] + tt[:, None] * (verts[f[:, j]] - verts[f[:, i]]))
        masks.append(s[:, i] != s[:, j])
    seg3 = np.stack(pts, axis=1)[np.stack(masks, axis=1)].reshape(-1, 2, 3)
    return np.stack([(seg3[..., :2] - origin[:2]) @ look_xy, seg3[..., 2] - origin[2]], axis=-1)


def second_side_distance_m(mesh: trimesh.Trimesh, origin_b_m: np.ndarray, point_b_m: np.ndarray,
                           plane: np.ndarray | None = None) -> np.ndarray:
    """For rays from ``origin_b_m`` (k, 3) through ``point_b_m`` (k, 3) (their first crossing of
    ``mesh``; not vertical), the distance from the origin to the next crossing beyond the point (m);
    inf where the ray meets the mesh no more. Each ray lies in the vertical plane through its
    origin and its point, cut from the mesh once per ``plane`` label (k,) (rays of one multibeam
    ping share their origin and plane; default: one plane per ray); the ray is then crossed with
    the cut's segments in 2-D."""
    k = origin_b_m.shape[0]
    out = np.full(k, np.inf)
    if k == 0:
        return out
    verts = np.asarray(mesh.vertices, dtype=float)
    faces = np.asarray(mesh.faces)
    plane = np.arange(k) if plane is None else np.asarray(plane)
    d1 = np.linalg.norm(point_b_m - origin_b_m, axis=1)
    for label in np.unique(plane):
        rays = np.flatnonzero(plane == label)
        o = origin_b_m[rays[0]]
        dxy = point_b_m[rays[0], :2] - o[:2]
        look = dxy / max(float(np.linalg.norm(dxy)), 1e-12)
        seg = _plane_segments(verts, faces, o, np.array([-look[1], look[0]]), look)
        if seg.shape[0] == 0:
            continue
        rel = point_b_m[rays] - o
        direction = np.column_stack([rel[:, :2] @ look, rel[:, 2]]) / np.maximum(d1[rays], 1e-12)[:, None]
        a, e = seg[:, 0], seg[:, 1] - seg[:, 0]
        dx, dy = direction[:, :1], direction[:, 1:]
        den = dx * e[:, 1] - dy * e[:, 0]          # (m, S): t·dir = a + s·e
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (a[:, 0] * e[:, 1] - a[:, 1] * e[:, 0]) / den
            s = (a[:, 0] * dy - a[:, 1] * dx) / den
        hit = (den != 0) & (s >= 0) & (s <= 1) & (t > d1[rays, None] + SAME_HIT_M)
        out[rays] = np.where(hit, t, np.inf).min(axis=1)
    return out


def apply_second_side(range_m: np.ndarray, point_b_m: np.ndarray, sonar_b_m: np.ndarray,
                      mesh: trimesh.Trimesh, faults: Faults, max_range_m: float, rng: np.random.Generator
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Second-side returns (module docstring): ``range_m`` (P, B) m, the true return points
    ``point_b_m`` (P, B, 3) and the sonar's positions ``sonar_b_m`` (P, 3) in b. Returns the
    ranges and the (P, B) uint8 FAULT_SECOND_SIDE flags (only beams that got one)."""
    flags = np.zeros(range_m.shape, dtype=np.uint8)
    if faults.multibeam_second_side_fraction <= 0 or range_m.size == 0:
        return range_m, flags
    flat = range_m.ravel()
    points = point_b_m.reshape(-1, 3)
    valid = np.isfinite(flat) & np.isfinite(points).all(axis=1)
    idx = pick(rng, flat.size, faults.multibeam_second_side_fraction, eligible=valid)
    ping = idx // range_m.shape[1]
    d1 = np.linalg.norm(points[idx] - sonar_b_m[ping], axis=1)
    d2 = second_side_distance_m(mesh, sonar_b_m[ping], points[idx], plane=ping)
    hit = d2 <= max_range_m
    out = flat.copy()
    out[idx[hit]] = flat[idx[hit]] + (d2[hit] - d1[hit])
    flags.ravel()[idx[hit]] = FAULT_SECOND_SIDE
    return out.reshape(range_m.shape), flags
