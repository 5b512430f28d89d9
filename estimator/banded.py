"""Triangular solves with a banded Cholesky factor, many right-hand sides at once (compiled).

``lower`` is L in LAPACK lower band storage (u + 1, m): L[j + k, j] = lower[k, j], as
``scipy.linalg.cholesky_banded(..., lower=True)`` returns it. :func:`forward` solves L x = b and
:func:`backward` Lᵀ x = b, for b of shape (m,) or (m, k).

LAPACK's banded substitution (``tbtrs``) treats one right-hand side at a time and pays a BLAS call
per row for each (≈ 12 ns per row and column whatever the bandwidth). The inner solves of the fit
have 8–16 of them (the b–P coupling L⁻¹[U, C], the heading Jacobian's normal equations), so here a
row of L is applied to all columns of a row-major b at once. Measured on this project's 2-core
machine at n = 11 400 soundings (m = 22 800, u = 9): 16 columns in 0.9–1.2 ms against 3.1–4.4 ms
for ``tbtrs``; on the Kronecker form (m = 11 400, u = 2) 15 columns in ≈ 0.2 ms against ≈ 1.2 ms
(``benchmarks/fit_scaling.py`` times the whole fit). One column runs the same loop without the
inner one: 0.21 ms for the kernel, as ``tbtrs``. The arithmetic is LAPACK's
(subtract the known terms, divide by the diagonal) in another order of the sums: the results agree
to rounding. One difference: a subnormal result (|x| < 2.3e-308) is flushed to zero. A right-hand
side with local support (a heading-basis column, a unit vector, a position-spline column of the
b–P coupling) decays along the band into the subnormal range, where every operation costs a
microcode assist: the substitutions and every tall product of their results ran ≈ 20× slower
(20 ms against 1 ms for a 16-column Gram at n = 12 500). The flushed values differ from the exact
ones by < 2.3e-308 absolute, below what any sum with the O(1) entries they later meet can see.
"""

from __future__ import annotations

import numba
import numpy as np

TINY = 2.2250738585072014e-308      # the smallest normal double


@numba.njit(cache=True, nogil=True)
def substitute_row(lower, b, i):  # pragma: no cover - compiled
    """Row i of the forward substitution L x = b in place (rows before i already solved), a
    subnormal result flushed to zero."""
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
def _forward_rows(lower, b):  # pragma: no cover - compiled
    for i in range(b.shape[0]):
        substitute_row(lower, b, i)


@numba.njit(cache=True, nogil=True)
def _backward_rows(lower, b):  # pragma: no cover - compiled
    u = lower.shape[0] - 1
    m, k = b.shape
    for i in range(m - 1, -1, -1):
        for j in range(i + 1, min(m, i + u + 1)):
            lji = lower[j - i, i]
            for c in range(k):
                b[i, c] -= lji * b[j, c]
        d = lower[0, i]
        for c in range(k):
            x = b[i, c] / d
            b[i, c] = x if abs(x) >= TINY else 0.0


@numba.njit(cache=True, nogil=True)
def _forward_vector(lower, b):  # pragma: no cover - compiled
    u = lower.shape[0] - 1
    for i in range(b.shape[0]):
        s = b[i]
        for j in range(max(0, i - u), i):
            s -= lower[i - j, j] * b[j]
        x = s / lower[0, i]
        b[i] = x if abs(x) >= TINY else 0.0


@numba.njit(cache=True, nogil=True)
def _backward_vector(lower, b):  # pragma: no cover - compiled
    u = lower.shape[0] - 1
    m = b.shape[0]
    for i in range(m - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, min(m, i + u + 1)):
            s -= lower[j - i, i] * b[j]
        x = s / lower[0, i]
        b[i] = x if abs(x) >= TINY else 0.0


def _solve(kernels, lower: np.ndarray, b: np.ndarray, overwrite: bool) -> np.ndarray:
    lower = np.asarray(lower, dtype=np.float64)   # any layout: LAPACK returns it Fortran-ordered
    b = np.asarray(b, dtype=np.float64)
    if b.ndim not in (1, 2) or b.shape[0] != lower.shape[1]:
        raise ValueError(f"right-hand side of shape {b.shape}: expected ({lower.shape[1]},) or "
                         f"({lower.shape[1]}, k) rows for the factor")
    x = b if overwrite and b.flags.c_contiguous and b.flags.writeable else np.array(b, order="C")
    if x.ndim == 1:
        kernels[0](lower, x)
    elif x.shape[1] == 1:
        kernels[0](lower, x.reshape(-1))
    elif x.shape[1]:
        kernels[1](lower, x)
    return x


def forward(lower: np.ndarray, b: np.ndarray, overwrite: bool = False) -> np.ndarray:
    """L⁻¹ b (row-major; ``overwrite``: in place when b is a C-ordered float64 array)."""
    return _solve((_forward_vector, _forward_rows), lower, b, overwrite)


def backward(lower: np.ndarray, b: np.ndarray, overwrite: bool = False) -> np.ndarray:
    """L⁻ᵀ b (row-major; ``overwrite``: in place when b is a C-ordered float64 array)."""
    return _solve((_backward_vector, _backward_rows), lower, b, overwrite)
