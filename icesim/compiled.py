"""The simulator's compiled (numba) kernels, each the twin of a NumPy route kept as its oracle.

They exist for speed only: each computes the same floating-point operations, in the same order, as
the route it replaces, so a survey simulated through them is bit-identical to one simulated without
(tests/test_icesim_compiled.py holds both routes side by side).

- :func:`fan_segments` and :func:`beam_ranges`: the multibeam's fan-plane cut of the keel mesh and
  the nearest hit per beam (the NumPy route: ``icesim.sensors._fan_segments`` and
  ``icesim.sensors._beam_ranges``, one ping at a time). The NumPy route's two BLAS products are
  written out as the fused multiply-adds OpenBLAS computes them: ``vxy @ f`` (rows ≥ 2, and the
  stacked ``(S, 2, 2) @ f``) as ``fma(x, f₀, y f₁)``, the 2-vector dot ``q @ f`` as
  ``fma(y, f₁, x f₀)``. The arctangent stays with NumPy (its SIMD arctan2 is not libm's), between
  the two kernels. Every other operation is elementwise IEEE arithmetic, which numba compiles
  without fast-math (nothing fused or reassociated).
- :func:`mesh_ranges`: the 3-D Möller–Trumbore casts of :class:`icesim.ray_mesh.RayCaster` (its
  NumPy route ``RayCaster.ranges_numpy``): the same candidate triangles per chunk, beam and length,
  ``np.cross`` and the 3-term sums written out in NumPy's order ((x₀ + x₁) + x₂).

A BLAS or CPU that rounds otherwise would break the identity silently, so the callers check each
kernel against its oracle on the survey's own first pings and fall back to the oracle on any
difference (:func:`icesim.sensors.fan_ranges`, :meth:`icesim.ray_mesh.RayCaster.ranges`).
"""

from __future__ import annotations

import numba
import numpy as np
from numba import types
from numba.extending import intrinsic


@intrinsic
def _fma(typingctx, a, b, c):
    """a × b + c, rounded once (LLVM's ``llvm.fma``)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        return builder.fma(*args)

    return sig, codegen


@numba.njit(cache=True, nogil=True)
def fan_segments(verts, faces, f_lo, f_hi, q, fwd, look, reach, chunk):
    """The keel cut by each ping's fan plane (the vertical plane through ``q[k]`` (P, 3) with
    horizontal normal ``fwd[k]`` (P, 2)), as 2-D segments in the plane's (u along ``look[k]``,
    w down from ``q[k]``) coordinates, clipped to u ≥ 0: (ping (K,), a (K, 2), b (K, 2)).

    Faces are pre-filtered per chunk of ``chunk`` pings as the NumPy route does (boxes (F, 2)
    ``f_lo``, ``f_hi`` meeting the pings' box grown by ``reach``), and further to those whose box
    meets the box of the chunk's look segments (q to q + reach × look, grown by 1 m): a hit within
    ``reach`` lies on a face of that box, and no other can be nearer than ``reach``."""
    n_ping = q.shape[0]
    n_face = faces.shape[0]
    cap = 1024
    ping = np.empty(cap, np.int64)
    a = np.empty((cap, 2))
    b = np.empty((cap, 2))
    k_out = 0
    cand = np.empty(n_face, np.int64)
    pts = np.empty((2, 3))
    for c0 in range(0, n_ping, chunk):
        c1 = min(c0 + chunk, n_ping)
        lo0, lo1, hi0, hi1 = np.inf, np.inf, -np.inf, -np.inf
        t_lo0, t_lo1, t_hi0, t_hi1 = np.inf, np.inf, -np.inf, -np.inf
        for k in range(c0, c1):
            lo0, hi0 = min(lo0, q[k, 0]), max(hi0, q[k, 0])
            lo1, hi1 = min(lo1, q[k, 1]), max(hi1, q[k, 1])
            e0, e1 = q[k, 0] + reach * look[k, 0], q[k, 1] + reach * look[k, 1]
            t_lo0, t_hi0 = min(t_lo0, q[k, 0], e0), max(t_hi0, q[k, 0], e0)
            t_lo1, t_hi1 = min(t_lo1, q[k, 1], e1), max(t_hi1, q[k, 1], e1)
        box_lo0, box_lo1, box_hi0, box_hi1 = lo0 - reach, lo1 - reach, hi0 + reach, hi1 + reach
        t_lo0, t_lo1, t_hi0, t_hi1 = t_lo0 - 1.0, t_lo1 - 1.0, t_hi0 + 1.0, t_hi1 + 1.0
        n_cand = 0
        for f in range(n_face):
            if (f_hi[f, 0] >= box_lo0 and f_hi[f, 1] >= box_lo1 and f_lo[f, 0] <= box_hi0
                    and f_lo[f, 1] <= box_hi1 and f_hi[f, 0] >= t_lo0 and f_hi[f, 1] >= t_lo1
                    and f_lo[f, 0] <= t_hi0 and f_lo[f, 1] <= t_hi1):
                cand[n_cand] = f
                n_cand += 1
        for k in range(c0, c1):
            f0, f1 = fwd[k, 0], fwd[k, 1]
            s0, s1 = look[k, 0], look[k, 1]
            qx, qy, qz = q[k, 0], q[k, 1], q[k, 2]
            qd = _fma(qy, f1, qx * f0)                     # q[:2] @ fwd (BLAS ddot)
            for c in range(n_cand):
                f = cand[c]
                i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
                d0 = _fma(verts[i0, 0], f0, verts[i0, 1] * f1) - qd   # vxy @ fwd (BLAS dgemv)
                d1 = _fma(verts[i1, 0], f0, verts[i1, 1] * f1) - qd
                d2 = _fma(verts[i2, 0], f0, verts[i2, 1] * f1) - qd
                p0, p1, p2 = d0 >= 0, d1 >= 0, d2 >= 0
                if p0 == p1 and p1 == p2:
                    continue
                n_pt = 0
                for e in range(3):                          # edges (0, 1), (1, 2), (2, 0)
                    if e == 0:
                        vi, vj, di, dj, si, sj = i0, i1, d0, d1, p0, p1
                    elif e == 1:
                        vi, vj, di, dj, si, sj = i1, i2, d1, d2, p1, p2
                    else:
                        vi, vj, di, dj, si, sj = i2, i0, d2, d0, p2, p0
                    if si == sj:
                        continue
                    tt = di / (di - dj)
                    for m in range(3):
                        pts[n_pt, m] = verts[vi, m] + tt * (verts[vj, m] - verts[vi, m])
                    n_pt += 1
                ua = _fma(pts[0, 0] - qx, s0, (pts[0, 1] - qy) * s1)   # (seg3 - q) @ stb
                ub = _fma(pts[1, 0] - qx, s0, (pts[1, 1] - qy) * s1)
                if not max(ua, ub) > 0:
                    continue
                wa, wb = pts[0, 2] - qz, pts[1, 2] - qz
                if ua < 0:                                  # clip to the look side, u ≥ 0
                    lam = ub / (ub - ua)
                    ua, wa = ub + lam * (ua - ub), wb + lam * (wa - wb)
                    ua = 0.0
                if ub < 0:
                    lam = ua / (ua - ub)
                    ub, wb = ua + lam * (ub - ua), wa + lam * (wb - wa)
                    ub = 0.0
                if k_out == cap:
                    cap *= 2
                    ping2, a2, b2 = np.empty(cap, np.int64), np.empty((cap, 2)), np.empty((cap, 2))
                    ping2[:k_out], a2[:k_out], b2[:k_out] = ping[:k_out], a[:k_out], b[:k_out]
                    ping, a, b = ping2, a2, b2
                ping[k_out] = k
                a[k_out, 0], a[k_out, 1], b[k_out, 0], b[k_out, 1] = ua, wa, ub, wb
                k_out += 1
    return ping[:k_out], a[:k_out], b[:k_out]


@numba.njit(cache=True, nogil=True)
def _search(sorted_a, x, right):
    """np.searchsorted(sorted_a, x, side="right" if right else "left")."""
    lo, hi = 0, sorted_a.size
    while lo < hi:
        mid = (lo + hi) // 2
        if sorted_a[mid] < x or (right and sorted_a[mid] == x):
            lo = mid + 1
        else:
            hi = mid
    return lo


@numba.njit(cache=True, nogil=True)
def beam_ranges(ping, a, b, pa, pb, angles, cos_a, sin_a, n_ping):
    """Nearest positive range (n_ping, B) per beam (sorted ``angles``) to the segments of
    :func:`fan_segments` (their end points' angles ``pa``, ``pb``); inf for no hit."""
    out = np.full((n_ping, angles.size), np.inf)
    for s in range(ping.size):
        lo = _search(angles, min(pa[s], pb[s]), False)
        hi = _search(angles, max(pa[s], pb[s]), True)
        e0, e1 = b[s, 0] - a[s, 0], b[s, 1] - a[s, 1]
        num = a[s, 0] * e1 - a[s, 1] * e0
        k = ping[s]
        for bi in range(lo, hi):
            den = cos_a[bi] * e1 - sin_a[bi] * e0
            if den != 0:
                rho = num / den
                if rho > 0 and rho < out[k, bi]:
                    out[k, bi] = rho
    return out


@numba.njit(cache=True, nogil=True)
def mesh_ranges(v0, e1, e2, lo, hi, grid_lo, cell, nx, ny, cell_faces, starts, origin, direction,
                lengths, chunk):
    """:meth:`icesim.ray_mesh.RayCaster.ranges` (its oracle, NumPy): the nearest Möller–Trumbore hit
    (n, B) along ``direction`` (n, B, 3) from ``origin`` (n, 3), per chunk of pings and beam
    against the triangles in the box of the rays still without a hit, for each of ``lengths``."""
    n, n_beams = direction.shape[0], direction.shape[1]
    n_face = v0.shape[0]
    out = np.full((n, n_beams), np.inf)
    stamp = np.full(n_face, -1, np.int64)
    cand = np.empty(n_face, np.int64)
    todo = np.empty(chunk, np.int64)
    visit = 0
    for c0 in range(0, n, chunk):
        c1 = min(c0 + chunk, n)
        for bm in range(n_beams):
            m = 0
            for k in range(c0, c1):
                todo[m] = k
                m += 1
            for li in range(lengths.size):
                if m == 0:
                    break
                length = lengths[li]
                b_lo = np.full(3, np.inf)
                b_hi = np.full(3, -np.inf)
                for j in range(m):
                    k = todo[j]
                    for ax in range(3):
                        end = origin[k, ax] + length * direction[k, bm, ax]
                        b_lo[ax] = min(b_lo[ax], min(origin[k, ax], end))
                        b_hi[ax] = max(b_hi[ax], max(origin[k, ax], end))
                i0 = max(int(np.floor((b_lo[0] - grid_lo[0]) / cell)), 0)
                j0 = max(int(np.floor((b_lo[1] - grid_lo[1]) / cell)), 0)
                i1 = min(int(np.floor((b_hi[0] - grid_lo[0]) / cell)), nx - 1)
                j1 = min(int(np.floor((b_hi[1] - grid_lo[1]) / cell)), ny - 1)
                visit += 1
                n_cand = 0
                if i0 > i1:
                    j1 = j0 - 1                                 # no cell: no candidate
                for jj in range(j0, j1 + 1):
                    for idx in range(starts[jj * nx + i0], starts[jj * nx + i1 + 1]):
                        f = cell_faces[idx]
                        if stamp[f] == visit:
                            continue
                        stamp[f] = visit
                        if (hi[f, 0] >= b_lo[0] and hi[f, 1] >= b_lo[1] and hi[f, 2] >= b_lo[2]
                                and lo[f, 0] <= b_hi[0] and lo[f, 1] <= b_hi[1] and lo[f, 2] <= b_hi[2]):
                            cand[n_cand] = f
                            n_cand += 1
                m_next = 0
                for j in range(m):
                    k = todo[j]
                    d0, d1, d2 = direction[k, bm, 0], direction[k, bm, 1], direction[k, bm, 2]
                    best = np.inf
                    for c in range(n_cand):
                        f = cand[c]
                        p0 = d1 * e2[f, 2] - d2 * e2[f, 1]          # d × e2 (np.cross)
                        p1 = d2 * e2[f, 0] - d0 * e2[f, 2]
                        p2 = d0 * e2[f, 1] - d1 * e2[f, 0]
                        det = (e1[f, 0] * p0 + e1[f, 1] * p1) + e1[f, 2] * p2
                        if det == 0:
                            continue
                        s0, s1, s2 = origin[k, 0] - v0[f, 0], origin[k, 1] - v0[f, 1], origin[k, 2] - v0[f, 2]
                        q0 = s1 * e1[f, 2] - s2 * e1[f, 1]          # s × e1
                        q1 = s2 * e1[f, 0] - s0 * e1[f, 2]
                        q2 = s0 * e1[f, 1] - s1 * e1[f, 0]
                        inv = 1.0 / det
                        u = ((s0 * p0 + s1 * p1) + s2 * p2) * inv
                        v = ((d0 * q0 + d1 * q1) + d2 * q2) * inv
                        t = ((e2[f, 0] * q0 + e2[f, 1] * q1) + e2[f, 2] * q2) * inv
                        if u >= 0 and v >= 0 and u + v <= 1 and t > 0 and t <= length and t < best:
                            best = t
                    out[k, bm] = best
                    if not best < np.inf:
                        todo[m_next] = k
                        m_next += 1
                m = m_next
    return out
