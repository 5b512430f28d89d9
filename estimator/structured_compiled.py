"""Compiled (numba) kernels of the structured inner solve (:mod:`estimator.structured_heading`,
:mod:`estimator.structured_kronecker`) and of the Eq. 10 Jacobian (:mod:`estimator.eq10`).

Each replaces a chain of NumPy passes over (n, 2, k) arrays (a product, a strided copy, a
substitution: each a trip through memory, which the busy 2-core machines this project runs on pay
dearly) by one loop over the rows, and each does, element by element, the same floating-point
operations in the same order as the NumPy form it replaces, so the results are equal bit for bit
(``tests/test_structured_compiled.py`` keeps those forms as the oracles), but for one thing: the
coupling kernels flush subnormal results (|x| < 2.3e-308) to zero, which the NumPy form keeps:

- :func:`coupling_forward` / :func:`coupling_forward_s`: the b–P coupling [U, C] (Eqs. 12, 13, 16)
  built row by row inside the forward substitution L⁻¹[U, C] (:func:`estimator.banded.forward`);
- :func:`sparse_product`: the Eq. 10 Jacobian K Z (:class:`estimator.eq10.Eq10Jacobian`) with K's
  values formed on the fly, as SciPy's CSR product accumulates them (row by row, in index order);
- :func:`eq10_pings`: the corrected Eq. 10's integrand, lever arm and Jacobian values per ping;
- :func:`normal_terms`: the heading normal equations' per-sounding terms and right-hand side
  (:func:`estimator.varpro.heading_normal_equations`).
"""

from __future__ import annotations

import numba
import numpy as np

from estimator.banded import substitute_row  # row by row, subnormals flushed (estimator.banded)


@numba.njit(cache=True, nogil=True)
def _coupling_pq(w1b, w2db, rate, i, c, c_i, s_i, has_a2):  # pragma: no cover - compiled
    # p = w1 B cos − (w2 Ḃ ψ̇) sin, q = w1 B sin + (w2 Ḃ ψ̇) cos of sounding i, column c
    p = w1b[i, c] * c_i
    q = w1b[i, c] * s_i
    if has_a2:
        wdb = w2db[i, c] * rate[i]
        p -= wdb * s_i
        q += wdb * c_i
    return p, q


@numba.njit(cache=True, nogil=True)
def coupling_forward(lower, w1b, w2db, cos, sin, rate, sw5, a5, has_a2, out):  # pragma: no cover
    """Fill ``out`` (2n, a5 + 2 N_x) with L⁻¹ [U, C] (RCM order): row 2q + a of [U, C] is built
    (as :meth:`estimator.structured_heading.Heading._coupling`: p = w1 B cos − (w2 Ḃ ψ̇) sin,
    q = w1 B sin + (w2 Ḃ ψ̇) cos; C[., 0, c, 0] = C[., 1, c, 1] = p, C[., 0, c, 1] = q,
    C[., 1, c, 0] = −q; U's √w5 in the first ``a5`` columns) just before its substitution.
    ``w1b``, ``w2db`` (n, N_x): w1 B and w2 Ḃ in RCM order; ``cos``, ``sin``, ``rate`` (n,) too."""
    n, nc = w1b.shape
    for i in range(n):
        r0, r1 = 2 * i, 2 * i + 1
        for col in range(a5):
            out[r0, col] = 0.0
            out[r1, col] = 0.0
        if a5:
            out[r0, 0] = sw5
            out[r1, 1] = sw5
        c_i, s_i = cos[i], sin[i]
        for c in range(nc):
            p, q = _coupling_pq(w1b, w2db, rate, i, c, c_i, s_i, has_a2)
            out[r0, a5 + 2 * c] = p
            out[r1, a5 + 2 * c + 1] = p
            out[r0, a5 + 2 * c + 1] = q
            out[r1, a5 + 2 * c] = -q
        substitute_row(lower, out, r0)
        substitute_row(lower, out, r1)


@numba.njit(cache=True, nogil=True)
def coupling_forward_s(lower, w1b, w2db, cos, sin, rate, sw5, h, has_a2, out):  # pragma: no cover
    """The Kronecker form's F_s = L_s⁻¹ [u, p_1..p_Nx, q_1..q_Nx] into ``out`` (n, h + 2 N_x), RCM
    order, each row built (as ``KroneckerHeading._coupling_s``) just before its substitution."""
    n, nc = w1b.shape
    for i in range(n):
        if h:
            out[i, 0] = sw5
        c_i, s_i = cos[i], sin[i]
        for c in range(nc):
            p, q = _coupling_pq(w1b, w2db, rate, i, c, c_i, s_i, has_a2)
            out[i, h + c] = p
            out[i, h + nc + c] = q
        substitute_row(lower, out, i)


@numba.njit(cache=True, nogil=True)
def sparse_product(indptr, indices, coef, src, values, dense, out):  # pragma: no cover - compiled
    """out = K @ dense for the CSR K (indptr, indices) whose entry jj is coef[jj] · values[src[jj]]
    (SciPy's ``csr_matvecs`` order: out[i] = 0 + Σ_jj a_jj dense[indices[jj]], jj ascending)."""
    k = dense.shape[1]
    for i in range(indptr.size - 1):
        for c in range(k):
            out[i, c] = 0.0
        for jj in range(indptr[i], indptr[i + 1]):
            a = coef[jj] * values[src[jj]]
            col = indices[jj]
            for c in range(k):
                out[i, c] += a * dense[col, c]


@numba.njit(cache=True, nogil=True)
def normal_terms(cs, sn, b, w1, w2, rate, r1, r2, has_a1, has_a2, beta, dbeta, w3, ddisp, has_a3,
                 vec, gram_weight, rhs_b, w3d):  # pragma: no cover - compiled
    """The per-sounding terms of :func:`estimator.varpro.heading_normal_equations` in one pass.

    Fills ``vec`` (9, n, 2) with R b, J R b, hu, hv, du, dv, p1, p2, p3, ``gram_weight`` (n,),
    ``rhs_b`` (n, 2, k) = (hu + du) ⊗ β + (hv + dv) ⊗ β̇ with A3's differences of
    ``w3d`` = w3 ∂d̂/∂c (n − 1, 2, k), each element by the NumPy form's operations in its order
    (its zero-initialised sums as 0.0 + x). ``r1``, ``r2`` (n, 2): the A1, A2 residuals (unused
    without them); ``w1``, ``w2`` (n,), ``w3`` (n − 1,) the row weights (Eqs. 12–14)."""
    n, k = beta.shape
    if has_a3:
        for i in range(n - 1):
            for e in range(2):
                for j in range(k):
                    w3d[i, e, j] = w3[i] * ddisp[i, e, j]
    for i in range(n):
        c, s = cs[i], sn[i]
        b0, b1 = b[i, 0], b[i, 1]
        rb0 = c * b0 - s * b1
        rb1 = s * b0 + c * b1
        jrb0, jrb1 = -rb1, rb0
        jb0, jb1 = -b1, b0
        bb = b0 * b0 + b1 * b1
        hu0 = hu1 = hv0 = hv1 = du0 = du1 = dv0 = dv1 = 0.0
        p10 = p11 = p20 = p21 = p30 = p31 = 0.0
        gw = 0.0
        if has_a1:                                                      # Eq. 12
            w = w1[i]
            x0, x1 = r1[i, 0], r1[i, 1]
            hu0 = 0.0 + w * jb0
            hu1 = 0.0 + w * jb1
            sw = np.sqrt(w)
            du0 = 0.0 + sw * (c * x1 - s * x0)
            du1 = 0.0 + sw * (-c * x0 - s * x1)
            p10, p11 = w * jrb0, w * jrb1
            gw = 0.0 + w * bb
        if has_a2:                                                      # Eq. 13
            w = w2[i]
            q = rate[i]
            s2 = np.sqrt(w)
            x0, x1 = r2[i, 0], r2[i, 1]
            wq = w * q
            wqq = wq * q
            hu0 = hu0 + wqq * jb0
            hu1 = hu1 + wqq * jb1
            hv0, hv1 = wq * b0, wq * b1
            s2q = s2 * q
            du0 = du0 - s2q * (c * x0 + s * x1)
            du1 = du1 - s2q * (c * x1 - s * x0)
            dv0 = s2 * (c * x1 - s * x0)
            dv1 = s2 * (-c * x0 - s * x1)
            p20, p21 = w * jrb0, w * jrb1
            p30, p31 = -wq * rb0, -wq * rb1
            gw = gw + wqq * bb
        vals = (rb0, rb1, jrb0, jrb1, hu0, hu1, hv0, hv1, du0, du1, dv0, dv1, p10, p11, p20, p21,
                p30, p31)
        for m in range(9):
            vec[m, i, 0] = vals[2 * m]
            vec[m, i, 1] = vals[2 * m + 1]
        gram_weight[i] = gw
        for e in range(2):
            a = (hu0 + du0) if e == 0 else (hu1 + du1)
            d = (hv0 + dv0) if e == 0 else (hv1 + dv1)
            for j in range(k):
                x = a * beta[i, j]
                x = x + d * dbeta[i, j]
                if has_a3:
                    if i >= 1:
                        x = x - w3d[i - 1, e, j]
                    if i <= n - 2:
                        x = x + w3d[i, e, j]
                rhs_b[i, e, j] = x


@numba.njit(cache=True, nogil=True)
def eq10_pings(c, s, w, g, rate, q, rg, values):  # pragma: no cover - compiled
    """Per ping k, the corrected Eq. 10's integrand q and lever R_bI g (:func:`estimator.eq10.
    integrand`'s operations: R_bI w, R_bI g, q = R_bI w + ψ̇ J R_bI g) into ``q``, ``rg`` (m, 2), and
    the Eq. 10 Jacobian's per-ping values [a_x, a_y, (J R g)_x, (J R g)_y] (4m,) with
    a = −J R_bI w + ψ̇ R_bI g (:class:`estimator.eq10.Eq10Jacobian`) into ``values``.
    ``c``, ``s``: cos, sin of −ψ; ``w`` = R_Iv (−u), ``g`` = R_Iv r (m, 2); ``rate`` = ψ̇ (m,)."""
    m = c.size
    for k in range(m):
        ck, sk, r = c[k], s[k], rate[k]
        wx, wy, gx, gy = w[k, 0], w[k, 1], g[k, 0], g[k, 1]
        rwx = ck * wx - sk * wy
        rwy = sk * wx + ck * wy
        rgx = ck * gx - sk * gy
        rgy = sk * gx + ck * gy
        q[k, 0] = rwx + r * -rgy
        q[k, 1] = rwy + r * rgx
        rg[k, 0], rg[k, 1] = rgx, rgy
        values[k] = rwy + r * rgx                   # −J R w + ψ̇ R g, x: −(−rwy) + ψ̇ rgx
        values[m + k] = -rwx + r * rgy
        values[2 * m + k] = -rgy                    # J R g
        values[3 * m + k] = rgx
