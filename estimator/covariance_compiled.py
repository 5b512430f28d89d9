"""The compiled (numba) kernels of the sampled covariance's draws (:mod:`estimator.noise_draws`),
operation for operation.

A Gauss–Markov draw is a recursion along time of a (2, k) state, one step per sample: in NumPy
each step is a few calls on (2, k) rows (12 500 steps of ≈ 20 µs for the ``full`` preset's 200
draws), here one pass. The arithmetic is the NumPy form's, element by element, so the draws equal it
bit for bit: a·x + b·d for the first order; for the second order the 2 × 2 products Φ s and R d
the way OpenBLAS's ``dgemm`` forms them (``fma(a₁, s₁, a₀ s₀)``, :func:`_fma`), and the
back-smoothing's interpolation and gradient as ``numpy.interp`` and ``numpy.gradient`` compute them
(``tests/test_covariance_compiled.py`` keeps the NumPy forms as oracles).
"""

from __future__ import annotations

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


@intrinsic
def _fma(typingctx, x, y, z):  # pragma: no cover - compiled
    """x y + z rounded once (LLVM's ``llvm.fma.f64``)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        double = ir.DoubleType()
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(double, [double] * 3),
                                            "llvm.fma.f64")
        return builder.call(fn, args)

    return sig, codegen


@numba.njit(cache=True, nogil=True)
def ar1_steps(a, b, sigma, prev, drive, out):  # pragma: no cover - compiled
    """First-order steps x_i = a_i x_{i−1} + b_i d_i over a chunk: ``prev`` (2, k) the unscaled
    state before it (updated in place), ``a``, ``b`` (c,), ``drive`` (c, 2, k); ``out`` (c, 2, k)
    receives σ x_i."""
    for i in range(drive.shape[0]):
        ai, bi = a[i], b[i]
        for r in range(drive.shape[1]):
            for j in range(drive.shape[2]):
                x = ai * prev[r, j] + bi * drive[i, r, j]
                prev[r, j] = x
                out[i, r, j] = sigma * x


@numba.njit(cache=True, nogil=True)
def gm2_steps(which, phis, roots, state, drive, out):  # pragma: no cover - compiled
    """Second-order steps s_i = Φ s_{i−1} + R d_i over a chunk, Φ = ``phis[which[i]]``, R =
    ``roots[which[i]]`` (u, 2, 2): ``state`` (2, m) updated in place, ``drive`` (c, 2, m); ``out``
    (c, m) receives the second state row z_i."""
    m = state.shape[1]
    for i in range(drive.shape[0]):
        w = which[i]
        p00, p01, p10, p11 = phis[w, 0, 0], phis[w, 0, 1], phis[w, 1, 0], phis[w, 1, 1]
        r00, r01, r10, r11 = roots[w, 0, 0], roots[w, 0, 1], roots[w, 1, 0], roots[w, 1, 1]
        for j in range(m):
            s0, s1 = state[0, j], state[1, j]
            d0, d1 = drive[i, 0, j], drive[i, 1, j]
            y = _fma(p01, s1, p00 * s0) + _fma(r01, d1, r00 * d0)
            z = _fma(p11, s1, p10 * s0) + _fma(r11, d1, r10 * d0)
            state[0, j] = y
            state[1, j] = z
            out[i, j] = z


@numba.njit(cache=True, nogil=True)
def _cumulate(vel, dt, i, acc):  # pragma: no cover - compiled
    """acc += ½ (v_i + v_{i−1}) Δt_{i−1} (the trapezoid's step, NumPy's order)."""
    for a in range(vel.shape[1]):
        for j in range(vel.shape[2]):
            acc[a, j] += 0.5 * (vel[i, a, j] + vel[i - 1, a, j]) * dt[i - 1]


@numba.njit(cache=True, nogil=True)
def _copy(src, dst):  # pragma: no cover - compiled
    for a in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[a, j] = src[a, j]


@numba.njit(cache=True, nogil=True)
def _line_at(x, fixes, fp, slopes, row, s):  # pragma: no cover - compiled
    """``row`` (2, k) = numpy.interp(x, fixes, fp[:, a, j]) for every (a, j), ``slopes`` its
    segments' (fp[s + 1] − fp[s]) / (fixes[s + 1] − fixes[s]); ``s`` a segment at or before x's
    (the x's come in increasing order); returns x's."""
    nf = fixes.size
    if x < fixes[0]:
        _copy(fp[0], row)
        return s
    if x >= fixes[nf - 1]:            # beyond the last fix, or on it
        _copy(fp[nf - 1], row)
        return s
    while fixes[s + 1] <= x:          # fixes[s] <= x < fixes[s + 1], as interp's search
        s += 1
    if fixes[s] == x:
        _copy(fp[s], row)
        return s
    off = x - fixes[s]
    for a in range(fp.shape[1]):
        for j in range(fp.shape[2]):
            row[a, j] = slopes[s, a, j] * off + fp[s, a, j]
    return s


@numba.njit(cache=True, nogil=True)
def smoothed_at(vel, grid, dt, fixes, at_fix, coef, uniform, idx, out_pos, out_vel, w_pos, w_vel, on
                ):  # pragma: no cover - compiled
    """The back-smoothed position and velocity errors at the grid rows ``idx``: position = the
    trapezoid integral of ``vel`` (g, 2, k) over ``grid`` (steps ``dt``) less the line through
    its values at the fixes (grid rows ``at_fix``), velocity = ``vel`` less that line's
    ``numpy.gradient`` along the grid (``coef`` (3, g) its weights, interior rows 1..g−2; the
    edges first order; ``uniform`` > 0: NumPy's uniform-spacing form of step ``uniform``).
    Streams the grid twice (the fixes' values, then the rows) with no (g, 2, k) temporary.

    ``w_pos``, ``w_vel`` empty: ``out_pos[r]``, ``out_vel[r]`` (n, 2, k) receive the errors e;
    else they accumulate w[r] (on e) (the whitened rows of the sampled covariance, in place; an
    empty ``out`` is skipped)."""
    store = w_pos.size == 0
    want_pos, want_vel = out_pos.shape[0] > 0, out_vel.shape[0] > 0
    g, na, k = vel.shape
    nf = fixes.size
    fp = np.zeros((nf, na, k))
    acc = np.zeros((na, k))
    f = 0
    for i in range(g):
        if i:
            _cumulate(vel, dt, i, acc)
        while f < nf and at_fix[f] == i:
            _copy(acc, fp[f])
            f += 1
    slopes = np.zeros((max(nf - 1, 1), na, k))
    for s in range(nf - 1):
        for a in range(na):
            for j in range(k):
                slopes[s, a, j] = (fp[s + 1, a, j] - fp[s, a, j]) / (fixes[s + 1] - fixes[s])
    lines = np.zeros((3, na, k))      # the line at rows i − 1, i, i + 1 (rolling)
    row = np.zeros((na, k))           # its slope at row i
    acc[:, :] = 0.0
    s = _line_at(grid[0], fixes, fp, slopes, lines[1], 0)
    s = _line_at(grid[1], fixes, fp, slopes, lines[2], s)
    r = 0
    for i in range(g):
        if i:
            _cumulate(vel, dt, i, acc)
            _copy(lines[1], lines[0])
            _copy(lines[2], lines[1])
            if i + 1 < g:
                s = _line_at(grid[i + 1], fixes, fp, slopes, lines[2], s)
        lo, mid, hi = lines[0], lines[1], lines[2]
        while r < idx.size and idx[r] == i:
            for a in range(na):
                for j in range(k):
                    e = acc[a, j] - mid[a, j]
                    if store:
                        out_pos[r, a, j] = e
                    elif want_pos:
                        out_pos[r, a, j] += w_pos[r] * (on * e)
            if i == 0:                 # numpy.gradient's first-order edges
                for a in range(na):
                    for j in range(k):
                        row[a, j] = (hi[a, j] - mid[a, j]) / dt[0]
            elif i == g - 1:
                for a in range(na):
                    for j in range(k):
                        row[a, j] = (mid[a, j] - lo[a, j]) / dt[g - 2]
            elif uniform > 0:
                two = 2.0 * uniform
                for a in range(na):
                    for j in range(k):
                        row[a, j] = (hi[a, j] - lo[a, j]) / two
            else:
                c0, c1, c2 = coef[0, i], coef[1, i], coef[2, i]
                for a in range(na):
                    for j in range(k):
                        row[a, j] = c0 * lo[a, j] + c1 * mid[a, j] + c2 * hi[a, j]
            for a in range(na):
                for j in range(k):
                    e = vel[i, a, j] - row[a, j]
                    if store:
                        out_vel[r, a, j] = e
                    elif want_vel:
                        out_vel[r, a, j] += w_vel[r] * (on * e)
            r += 1

