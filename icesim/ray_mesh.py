"""Exact 3-D ray casting against a triangle mesh (the keel), for beams that leave the horizontal
plane: the Janus DVL's beams and a misaligned DVL look axis (:mod:`icesim.dvl_beams`).

Frames and units: any one Cartesian frame (here b, metres). A ray is an origin and a unit
direction; its range is the distance to the nearest triangle it crosses (Möller–Trumbore), inf
when there is none within ``max_range_m``. Rays come as a bundle (n, B): n origins (pings, in
time order, so that neighbours are close) and B directions per origin (beams).

Cost: the triangles are pre-filtered per chunk of pings and per beam by their bounding boxes
against the bounding box of the chunk's ray segments, first of length ``first_range_m``, then,
for the rays that found nothing that near, of twice that length, and so on up to
``max_range_m``. A triangle that a segment crosses meets the segment's box, so the nearest hit is
found exactly whatever the lengths.
"""

from __future__ import annotations

import numpy as np
import trimesh

_CELL_M = 10.0
"""The smallest grid cell of :class:`RayCaster`'s index, m."""


def _lengths(first_range_m: float, max_range_m: float) -> list[float]:
    """The ray segments' lengths, doubling from ``first_range_m`` to ``max_range_m``."""
    lengths = [min(first_range_m, max_range_m)]
    while lengths[-1] < max_range_m:
        lengths.append(min(2.0 * lengths[-1], max_range_m))
    return lengths


class RayCaster:
    """The triangles of ``mesh`` (F, 3, 3), ready for :meth:`ranges`."""

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        tri = np.asarray(mesh.vertices, dtype=float)[np.asarray(mesh.faces)]
        self.v0 = tri[:, 0]
        self.e1 = tri[:, 1] - tri[:, 0]
        self.e2 = tri[:, 2] - tri[:, 0]
        self.lo = tri.min(axis=1)
        self.hi = tri.max(axis=1)
        # A uniform grid in (x, y): each triangle is listed under every cell its box overlaps
        # (sorted by cell, rows y-major), so that a query box reads one contiguous run of the
        # list per grid row.
        extent = (self.hi - self.lo)[:, :2].max(axis=1)
        self.cell = float(max(_CELL_M, 4.0 * np.median(extent))) if extent.size else _CELL_M
        self.grid_lo = self.lo[:, :2].min(axis=0) if extent.size else np.zeros(2)
        c_lo = np.floor((self.lo[:, :2] - self.grid_lo) / self.cell).astype(np.int64)
        c_hi = np.floor((self.hi[:, :2] - self.grid_lo) / self.cell).astype(np.int64)
        self.nx = int(c_hi[:, 0].max()) + 1 if extent.size else 1
        self.ny = int(c_hi[:, 1].max()) + 1 if extent.size else 1
        ni, nj = c_hi[:, 0] - c_lo[:, 0] + 1, c_hi[:, 1] - c_lo[:, 1] + 1
        count = ni * nj
        face = np.repeat(np.arange(count.size), count)
        k = np.arange(face.size) - np.repeat(np.cumsum(count) - count, count)
        key = (c_lo[face, 1] + k // ni[face]) * self.nx + c_lo[face, 0] + k % ni[face]
        order = np.argsort(key, kind="stable")
        self.cell_faces = face[order]
        self.starts = np.searchsorted(key[order], np.arange(self.nx * self.ny + 1))

    def ranges(self, origin: np.ndarray, direction: np.ndarray, max_range_m: float,
               first_range_m: float = 25.0, chunk: int = 32) -> np.ndarray:
        """Nearest hit distance (n, B) along unit ``direction`` (n, B, 3) from ``origin`` (n, 3);
        inf where no triangle lies within ``max_range_m``. Compiled
        (:func:`icesim.compiled.mesh_ranges`), bit for bit :meth:`ranges_numpy`: checked against it
        on the first chunk of pings (a CPU that rounds otherwise falls back to it)."""
        from icesim import compiled  # numba loads when a beam leaves the horizontal plane

        origin = np.ascontiguousarray(origin, dtype=float)
        direction = np.ascontiguousarray(direction, dtype=float)
        lengths = np.array(_lengths(first_range_m, max_range_m))

        def compiled_route(o: np.ndarray, d: np.ndarray) -> np.ndarray:
            return compiled.mesh_ranges(self.v0, self.e1, self.e2, self.lo, self.hi, self.grid_lo,
                                        self.cell, self.nx, self.ny, self.cell_faces, self.starts, o, d,
                                        lengths, chunk)

        head = slice(0, chunk)
        if not np.array_equal(compiled_route(origin[head], direction[head]),
                              self.ranges_numpy(origin[head], direction[head], max_range_m, first_range_m,
                                                chunk)):
            return self.ranges_numpy(origin, direction, max_range_m, first_range_m, chunk)
        return compiled_route(origin, direction)

    def ranges_numpy(self, origin: np.ndarray, direction: np.ndarray, max_range_m: float,
                     first_range_m: float = 25.0, chunk: int = 32) -> np.ndarray:
        """:meth:`ranges` in NumPy (the compiled route's oracle)."""
        origin = np.asarray(origin, dtype=float)
        direction = np.asarray(direction, dtype=float)
        n, n_beams = direction.shape[:2]
        out = np.full((n, n_beams), np.inf)
        lengths = _lengths(first_range_m, max_range_m)
        for c0 in range(0, n, chunk):
            o = origin[c0:c0 + chunk]
            for b in range(n_beams):
                d = direction[c0:c0 + chunk, b]
                todo = np.ones(o.shape[0], dtype=bool)
                for length in lengths:
                    r = self._nearest(o[todo], d[todo], length)
                    idx = np.flatnonzero(todo)
                    out[c0 + idx, b] = r
                    todo[idx[np.isfinite(r)]] = False
                    if not todo.any():
                        break
        return out

    def _candidates(self, o: np.ndarray, d: np.ndarray, length: float) -> np.ndarray:
        """Indices of the triangles whose box meets the box of the segments from ``o`` (m, 3)
        along ``d`` (m, 3) of ``length``."""
        ends = o + length * d
        box_lo = np.minimum(o, ends).min(axis=0)
        box_hi = np.maximum(o, ends).max(axis=0)
        i0, j0 = np.floor((box_lo[:2] - self.grid_lo) / self.cell).astype(np.int64)
        i1, j1 = np.floor((box_hi[:2] - self.grid_lo) / self.cell).astype(np.int64)
        i0, i1 = max(i0, 0), min(i1, self.nx - 1)
        j0, j1 = max(j0, 0), min(j1, self.ny - 1)
        if i0 > i1 or j0 > j1:
            return np.zeros(0, dtype=np.int64)
        runs = [self.cell_faces[self.starts[j * self.nx + i0]:self.starts[j * self.nx + i1 + 1]]
                for j in range(j0, j1 + 1)]
        f = np.unique(np.concatenate(runs))
        keep = np.all((self.hi[f] >= box_lo) & (self.lo[f] <= box_hi), axis=1)
        return f[keep]

    def _nearest(self, o: np.ndarray, d: np.ndarray, length: float) -> np.ndarray:
        """Nearest hit within ``length`` of rays (m, 3) against the triangles in their box."""
        out = np.full(o.shape[0], np.inf)
        if o.shape[0] == 0:
            return out
        f = self._candidates(o, d, length)
        if f.size == 0:
            return out
        e1, e2 = self.e1[f], self.e2[f]
        dd = d[:, None, :]
        p = np.cross(dd, e2[None])                               # (m, f, 3)
        det = (e1[None] * p).sum(axis=-1)
        s = o[:, None, :] - self.v0[f][None]
        q = np.cross(s, e1[None])
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            u = (s * p).sum(axis=-1) * inv
            v = (dd * q).sum(axis=-1) * inv
            t = (e2[None] * q).sum(axis=-1) * inv
        hit = (det != 0) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0) & (t <= length)
        t = np.where(hit, t, np.inf)
        return t.min(axis=1)
