"""Capped nearest-point distances between the passes of many tracks at once, exactly as a KD-tree.

The closure objective (:mod:`estimator.pairs.closure`) needs, for each of hundreds of trial tracks,
min(distance to the nearest early-pass point, cap) of every late-pass point. One KD-tree per track
costs more than the tracks; these give the very same values (the same ``√(Δx² + Δy²)`` of the same
nearest point) for all tracks together: :func:`nearest_capped` by cells of side ≈ cap (compiled),
:func:`nearest_capped_blocks` by a two-level bound in NumPy (its oracle, and its fallback).
Tracks are (2, g, n) arrays of (x, y) coordinates, m.
"""

from __future__ import annotations

import numba
import numpy as np


def _blocks(tracks: np.ndarray, index: np.ndarray, size: int):
    """The points ``index`` of each track (2, g, n) cut into runs of ``size`` consecutive ones: their
    coordinates x, y (g, nb, size) each (the last run padded with the last point), the runs' middle
    points x, y (g, nb) each and the runs' radii about them (g, nb), m."""
    nb = -(-index.size // size)
    bx, by = tracks[:, :, index[np.minimum(np.arange(nb * size), index.size - 1)]].reshape(
        2, tracks.shape[1], nb, size)
    cx, cy = bx[:, :, size // 2], by[:, :, size // 2]
    dx, dy = bx - cx[:, :, None], by - cy[:, :, None]
    return bx, by, cx, cy, np.sqrt((dx * dx + dy * dy).max(axis=2))


@numba.njit(cache=True, nogil=True)
def _nearest_capped_cells(x, y, early, query, cap, h, max_cells):  # pragma: no cover - compiled
    g, nq, ne = x.shape[0], query.size, early.size
    out = np.empty((g, nq))
    cell = np.empty(ne, dtype=np.int64)
    ex, ey = np.empty(ne), np.empty(ne)
    start = np.zeros(max_cells + 1, dtype=np.int64)
    for t in range(g):
        x0, y0, x1, y1 = np.inf, np.inf, -np.inf, -np.inf
        for idx in (early, query):
            for i in idx:
                x0, y0 = min(x0, x[t, i]), min(y0, y[t, i])
                x1, y1 = max(x1, x[t, i]), max(y1, y[t, i])
        # cells of side h numbered by columns, with an empty margin all round
        width = np.int64(np.floor((y1 - y0) / h)) + 3
        cells = (np.int64(np.floor((x1 - x0) / h)) + 3) * width
        start[:cells + 1] = 0
        for a in range(ne):
            i = early[a]
            c = (np.int64(np.floor((x[t, i] - x0) / h)) + 1) * width \
                + np.int64(np.floor((y[t, i] - y0) / h)) + 1
            cell[a] = c
            start[c + 1] += 1
        for c in range(cells):                 # counting sort: the early points cell by cell
            start[c + 1] += start[c]
        for a in range(ne):
            c = cell[a]
            ex[start[c]], ey[start[c]] = x[t, early[a]], y[t, early[a]]
            start[c] += 1
        for c in range(cells, 0, -1):          # back to each cell's first slot
            start[c] = start[c - 1]
        start[0] = 0
        for b in range(nq):
            qx, qy = x[t, query[b]], y[t, query[b]]
            cx = np.int64(np.floor((qx - x0) / h)) + 1
            cy = np.int64(np.floor((qy - y0) / h)) + 1
            best = np.inf
            for step in range(-1, 2):          # the 3 × 3 cells about the query's, column by column
                base = (cx + step) * width + cy
                for a in range(start[base - 1], start[base + 2]):
                    dx = qx - ex[a]
                    dy = qy - ey[a]
                    d2 = dx * dx + dy * dy
                    if d2 < best:
                        best = d2
            out[t, b] = min(np.sqrt(best), cap)
    return out


def nearest_capped(tracks: np.ndarray, early: np.ndarray, query: np.ndarray, cap: float) -> np.ndarray:
    """min(distance to the nearest early point, ``cap``) (g, l), m, of each query point, per track:
    points ``query`` (l,) against points ``early`` of each track (2, g, n) of (x, y), m.

    Exactly what a KD-tree query of each track gives (the same ``√(Δx² + Δy²)`` of the same nearest
    point), by cells of side h slightly over ``cap`` (compiled, :func:`_nearest_capped_cells`): an
    early point within ``cap`` of a query lies in the 3 × 3 cells about the query's, and when none
    does the answer is ``cap`` whichever is nearest. Where the cells would be many against the
    points (a cap small against the tracks' extent) it falls back to :func:`nearest_capped_blocks`."""
    if query.size == 0 or early.size == 0:
        return nearest_capped_blocks(tracks, early, query, cap)
    h = cap * (1.0 + 1e-9)                      # far beyond the rounding of the cell numbers
    points = np.r_[early, query]
    span_x = np.ptp(tracks[0][:, points], axis=1)
    span_y = np.ptp(tracks[1][:, points], axis=1)
    cells = float(((span_x / h + 4) * (span_y / h + 4)).max()) if h > 0 else np.inf
    if not np.isfinite(cells) or cells > 64 * points.size + 4096:
        return nearest_capped_blocks(tracks, early, query, cap)
    return _nearest_capped_cells(np.ascontiguousarray(tracks[0]), np.ascontiguousarray(tracks[1]),
                                 np.asarray(early, dtype=np.int64), np.asarray(query, dtype=np.int64),
                                 float(cap), h, int(cells) + 1)


def preload() -> None:
    """Load the compiled kernel of :func:`nearest_capped` from numba's cache (:mod:`estimator.preload`)."""
    _nearest_capped_cells(np.zeros((1, 2)), np.zeros((1, 2)), np.zeros(1, dtype=np.int64),
                          np.ones(1, dtype=np.int64), 1.0, 1.0, 16)


def nearest_capped_blocks(tracks: np.ndarray, early: np.ndarray, query: np.ndarray, cap: float,
                           size: int = 16, batch: int = 2048) -> np.ndarray:
    """:func:`nearest_capped` in NumPy (the oracle of the compiled path, and its fallback).

    Exactly what a KD-tree query of each track gives (the same ``√(Δx² + Δy²)`` of the same nearest
    point), by a two-level bound: both point sets are cut into runs of ``size`` consecutive points
    (compact, along a track); a pair of runs whose middles are further apart, less both radii,
    than the query run's best upper bound (or than ``cap``) cannot hold a query's nearest point
    (or holds only points beyond the cap), and only the few remaining pairs are measured point by
    point."""
    g = tracks.shape[1]
    ebx, eby, ecx, ecy, er = _blocks(tracks, early, size)
    qbx, qby, qcx, qcy, qr = _blocks(tracks, query, size)
    # radii enlarged far beyond the rounding of the coordinates, so that no bound is too tight
    scale = max(np.abs(ecx).max(), np.abs(ecy).max(), np.abs(qcx).max(), np.abs(qcy).max())
    slack = 1e-9 * (1.0 + float(scale) + float(max(er.max(), qr.max())))
    reach = (qr + slack)[:, :, None] + (er + slack)[:, None]                 # (g, nq, ne)
    dx, dy = qcx[:, :, None] - ecx[:, None], qcy[:, :, None] - ecy[:, None]
    apart = np.sqrt(dx * dx + dy * dy)
    upper = np.minimum((apart + reach).min(axis=2), cap)
    gi, qi, ei = np.nonzero(apart - reach <= upper[:, :, None])
    best = np.full(qbx.shape, np.inf)                                         # (g, nq, size), m²
    for lo in range(0, gi.size, batch):   # (batch pairs at a time, to bound the memory)
        g_, q_, e_ = gi[lo:lo + batch], qi[lo:lo + batch], ei[lo:lo + batch]
        dx = qbx[g_, q_][:, :, None] - ebx[g_, e_][:, None]                  # (c, size, size)
        dy = qby[g_, q_][:, :, None] - eby[g_, e_][:, None]
        dist2 = (dx * dx + dy * dy).min(axis=2)
        # np.nonzero runs in C order: the candidate pairs of one query run are consecutive
        first = np.flatnonzero(np.r_[True, (np.diff(g_) != 0) | (np.diff(q_) != 0)])
        g_, q_ = g_[first], q_[first]
        best[g_, q_] = np.minimum(best[g_, q_], np.minimum.reduceat(dist2, first, axis=0))
    # √ is monotonic, so the root of the least square is the least of the roots
    return np.minimum(np.sqrt(best.reshape(g, -1)[:, :query.size]), cap)

