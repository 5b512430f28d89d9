"""The Kronecker form of the structured inner factorisation (Eqs. 12–17): when every term of the
b–b block M is a scalar times I₂ per sounding pair (no loop-closure pairs, as in the fit's pass
without them, or isotropic pair weights), M = M_s ⊗ I₂, and the b–P coupling C has the structure of
a complex multiplication (R(ψ) acts on a 2-vector as e^{iψ}). :class:`KroneckerHeading` factors
the n × n M_s and substitutes 1 + 2 N_x columns of n rows instead of the general
:class:`~estimator.structured_heading.Heading`'s 2 + 2 N_x columns of 2n rows, with the same
results to rounding. Frames and units as in :mod:`estimator.structured_heading`.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import LinAlgError, cholesky_banded

from estimator import banded, structured_compiled
from estimator.structured_heading import (
    Heading,
    NotBanded,
    band_abs_colsum,
    rotated_coupling,
    tall_matmul,
    tall_t_matmul,
)


def expansion(nc: int, has_a5: bool) -> np.ndarray:
    """E (2, 1 + 2 N_x, 2 + 2 N_x) (without A5: (2, 2 N_x, 2 N_x)) with F = [V, W] = L⁻¹[U, C]
    recovered from the n-row F_s = L_s⁻¹ [u, p_1..p_Nx, q_1..q_Nx] as component a of F = F_s E[a].

    L = L_s ⊗ I₂; U = u ⊗ I₂ (u = √w5 1, Eq. 16); C's columns (c, 0) and (c, 1) are [p_c, −q_c]
    and [q_c, p_c] over the (north, east) components, as C = Rᵀ w1 B + (R J)ᵀ w2 ψ̇ Ḃ (Eqs. 12,
    13) with R = [[cos, −sin], [sin, cos]] and R J = [[−sin, −cos], [cos, −sin]]."""
    h = 1 if has_a5 else 0
    a5 = 2 * h
    e = np.zeros((2, h + 2 * nc, a5 + 2 * nc))
    if has_a5:
        e[0, 0, 0] = e[1, 0, 1] = 1.0                  # V = [[u, 0], [0, u]]
    c = np.arange(nc)
    pc, qc, col0 = h + c, h + nc + c, a5 + 2 * c
    e[0, pc, col0], e[1, qc, col0] = 1.0, -1.0          # column (c, 0) = [p_c, −q_c]
    e[0, qc, col0 + 1] = e[1, pc, col0 + 1] = 1.0       # column (c, 1) = [q_c, p_c]
    return e


class KroneckerHeading(Heading):
    """:class:`Heading` for M = M_s ⊗ I₂ (no pairs, or isotropic pair weights): the banded Cholesky
    L_s of the n × n M_s, and F_s = L_s⁻¹ [u, p, q] (n, 1 + 2 N_x; RCM order, row-major) in
    place of F = L⁻¹ [U, C] (2n, 2 + 2 N_x): F = F_s E[a] per component (:func:`expansion`),
    p_c = w1 B_c cos ψ − w2 ψ̇ Ḃ_c sin ψ and q_c = w1 B_c sin ψ + w2 ψ̇ Ḃ_c cos ψ (Eqs. 12, 13).
    The b unknowns (2n, k) enter the substitutions as (n, 2k) (their own memory: north columns,
    then east).
    The full-size ``chol``, ``fw``, ``v`` and ``w`` are built on request (for the uncertainty).
    """

    def __init__(self, st, psi_rad: np.ndarray, rate_rad_s: np.ndarray,
                 disp_b_m: np.ndarray) -> None:
        self._set_heading(st, psi_rad, rate_rad_s, disp_b_m)
        ab = st.ab_const_s.copy()
        extra = st.w2 * self.rate**2 if st.has_a2 else np.zeros(st.n)          # w2 ψ̇² (Eq. 13)
        ab[0] += extra[st.order]
        self.m_band_s = ab                                       # M_s, lower band storage, RCM order
        try:
            self.chol_s = cholesky_banded(ab, lower=True, check_finite=False)
        except LinAlgError as exc:
            raise NotBanded(f"banded Cholesky failed ({exc})") from exc
        self.a5 = 2 if st.has_a5 else 0
        self.fs = self._coupling_forward(self.chol_s, st.n, self.a5 // 2,    # F_s, RCM order
                                         structured_compiled.coupling_forward_s)
        gs = tall_t_matmul(self.fs, self.fs)
        e = st.expand
        self._eliminate(e[0].T @ gs @ e[0] + e[1].T @ gs @ e[1])       # FᵀF = Σ_a E[a]ᵀ F_sᵀF_s E[a]
        self._fw = None

    def _coupling_s(self) -> np.ndarray:
        """[u, p_1..p_Nx, q_1..q_Nx] (n, 1 + 2 N_x) in the RCM sounding order (u only with A5)."""
        st = self.st
        n, nc = st.n, st.nc
        h = 1 if st.has_a5 else 0
        out = np.empty((n, h + 2 * nc))
        if h:
            out[:, 0] = st.sw5
        out[:, h:h + nc], out[:, h + nc:] = rotated_coupling(st, self.cos, self.sin, self.rate)
        return out

    def _to_s(self, v: np.ndarray) -> np.ndarray:
        """b-rows (2n, k), original order → (n, 2k) in the RCM order: the same memory as (n, 2, k),
        column a k + j holding component a of column j."""
        n = self.st.n
        return np.take(np.asarray(v, dtype=np.float64).reshape(n, -1), self.st.order, axis=0)

    def _from_s(self, x: np.ndarray, permuted: bool) -> np.ndarray:
        """(n, 2k) in the RCM order → b-rows (2n, k), in the RCM order or (``permuted``=False) not."""
        n = self.st.n
        if permuted:
            return x.reshape(2 * n, -1)
        out = np.empty(x.shape)
        out[self.st.order] = x
        return out.reshape(2 * n, -1)

    def _fwd(self, v: np.ndarray) -> np.ndarray:
        """L⁻¹ v[perm] (v (2n, k) in the original order; result in the RCM order)."""
        v = np.asarray(v, dtype=np.float64)
        x = self._to_s(v.reshape(v.shape[0], -1))
        return self._from_s(banded.forward(self.chol_s, x, overwrite=True), True)

    def _bwd(self, v: np.ndarray) -> np.ndarray:
        """L⁻ᵀ v (v (2n, k) in the RCM order, result in the original order)."""
        n = self.st.n
        x = np.array(np.asarray(v, dtype=np.float64).reshape(n, -1), order="C")
        return self._from_s(banded.backward(self.chol_s, x, overwrite=True), False)

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """N⁻¹ rhs as :meth:`Heading.solve`, with the substitutions on n rows and 2k columns."""
        rhs = np.asarray(rhs, dtype=np.float64)
        vec = rhs.ndim == 1
        rhs = rhs.reshape(rhs.shape[0], -1)
        n = self.st.n
        k = rhs.shape[1]
        t = banded.forward(self.chol_s, self._to_s(rhs[:2 * n]), overwrite=True)   # L⁻¹ r_b, (n, 2k)
        gt = tall_t_matmul(self.fs, t)                                            # F_sᵀ t, (1 + 2N_x, 2k)
        e = self.st.expand
        y, x_p = self._small_solve(e[0].T @ gt[:, :k] + e[1].T @ gt[:, k:], rhs[2 * n:])
        t -= tall_matmul(self.fs, np.concatenate([e[0] @ y, e[1] @ y], axis=1))  # t − F y
        out = np.empty((2 * n + x_p.shape[0], k))
        out[:2 * n].reshape(n, -1)[self.st.order] = banded.backward(self.chol_s, t, overwrite=True)
        out[2 * n:] = x_p
        return out[:, 0] if vec else out

    @property
    def chol(self) -> np.ndarray:
        """L = L_s ⊗ I₂ in LAPACK lower band storage (2 u_s + 1, 2n), RCM order."""
        us, n = self.chol_s.shape[0] - 1, self.st.n
        band = np.zeros((2 * us + 1, 2 * n))
        band[0::2, 0::2] = band[0::2, 1::2] = self.chol_s
        return band

    @property
    def fw(self) -> np.ndarray:
        """F = L⁻¹ [U, C] (2n, 2 + 2 N_x), RCM order (built on request)."""
        if self._fw is None:
            e = self.st.expand
            full = np.empty((self.st.n, 2, e.shape[2]))
            full[:, 0], full[:, 1] = self.fs @ e[0], self.fs @ e[1]
            self._fw = full.reshape(2 * self.st.n, -1)
        return self._fw

    @property
    def v(self) -> np.ndarray | None:
        return self.fw[:, :self.a5] if self.a5 else None

    @property
    def w(self) -> np.ndarray:
        return self.fw[:, self.a5:]

    def normal_abs_colsum(self) -> np.ndarray:
        """As :meth:`Heading.normal_abs_colsum`: row (i, a) of |C| sums to Σ_c |p_ic| + |q_ic|, as
        does column (c, e) over i."""
        st = self.st
        h, nc = self.a5 // 2, st.nc
        pq = np.abs(self._coupling_s()[:, h:])
        s_pq = pq[:, :nc] + pq[:, nc:]                           # (n, N_x), RCM order
        col_b = np.empty(2 * st.n)                               # |M| = |M_s| ⊗ I₂
        col_b[st.perm] = np.repeat(band_abs_colsum(self.m_band_s) + s_pq.sum(axis=1), 2)
        col_p = np.repeat(s_pq.sum(axis=0), 2) + np.abs(st.d).sum(axis=0)
        col = np.concatenate([col_b, col_p])
        if st.has_a5:
            col[: 2 * st.n] += st.sw5**2 * st.n
        return col
