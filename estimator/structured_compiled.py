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
  values formed on the fly, as SciPy's CSR product accumulates them (row by row, in index order).
"""

from __future__ import annotations

import numba

from estimator.banded import TINY  # the smallest normal double (subnormals: see estimator.banded)


@numba.njit(cache=True, nogil=True)
def _substitute_row(lower, b, i):  # pragma: no cover - compiled
    # row i of L x = b: estimator.banded._forward_rows, operation for operation (a subnormal
    # result flushed to zero, as there: the coupling's columns decay far from their spline's support)
    u = lower.shape[0] - 1
    k = b.shape[1]
    for j in range(max(0, i - u), i):
        lij = lower[i - j, j]
        for c in range(k):
            b[i, c] -= lij * b[j, c]
    d = lower[0, i]
    for c in range(k):
        x = b[i, c] / d
        b[i, c] = x if abs(x) >= TINY else 0.0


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
            p = w1b[i, c] * c_i
            q = w1b[i, c] * s_i
            if has_a2:
                wdb = w2db[i, c] * rate[i]
                p -= wdb * s_i
                q += wdb * c_i
            out[r0, a5 + 2 * c] = p
            out[r1, a5 + 2 * c + 1] = p
            out[r0, a5 + 2 * c + 1] = q
            out[r1, a5 + 2 * c] = -q
        _substitute_row(lower, out, r0)
        _substitute_row(lower, out, r1)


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
            p = w1b[i, c] * c_i
            q = w1b[i, c] * s_i
            if has_a2:
                wdb = w2db[i, c] * rate[i]
                p -= wdb * s_i
                q += wdb * c_i
            out[i, h + c] = p
            out[i, h + nc + c] = q
        _substitute_row(lower, out, i)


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
