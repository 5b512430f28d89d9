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
  (``Truth.multibeam_point_b_m``) is followed through the keel mesh (:mod:`trimesh`'s ray
  intersector, all hits) to its next crossing of the ice's surface beyond the first: the far side
  of a narrow ice tongue (or the keel's underside). If that crossing lies within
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
RAY_CHUNK = 256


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


def second_side_distance_m(mesh: trimesh.Trimesh, origin_b_m: np.ndarray, point_b_m: np.ndarray
                           ) -> np.ndarray:
    """For rays from ``origin_b_m`` (k, 3) through ``point_b_m`` (k, 3) (their first crossing of
    ``mesh``), the distance from the origin to the next crossing beyond the point (m); inf where the
    ray meets the mesh no more."""
    out = np.full(origin_b_m.shape[0], np.inf)
    if origin_b_m.shape[0] == 0:
        return out
    d1 = np.linalg.norm(point_b_m - origin_b_m, axis=1)
    direction = (point_b_m - origin_b_m) / np.maximum(d1, 1e-12)[:, None]
    intersector = trimesh.ray.ray_triangle.RayMeshIntersector(mesh)
    for lo in range(0, origin_b_m.shape[0], RAY_CHUNK):  # chunks bound the candidate lists' memory
        sl = slice(lo, lo + RAY_CHUNK)
        locations, ray, _ = intersector.intersects_location(origin_b_m[sl], direction[sl],
                                                            multiple_hits=True)
        if ray.size == 0:
            continue
        ray = ray + lo
        dist = np.linalg.norm(locations - origin_b_m[ray], axis=1)
        beyond = dist > d1[ray] + SAME_HIT_M
        np.minimum.at(out, ray[beyond], dist[beyond])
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
    d2 = second_side_distance_m(mesh, sonar_b_m[ping], points[idx])
    hit = d2 <= max_range_m
    out = flat.copy()
    out[idx[hit]] = flat[idx[hit]] + (d2[hit] - d1[hit])
    flags.ravel()[idx[hit]] = FAULT_SECOND_SIDE
    return out.reshape(range_m.shape), flags
