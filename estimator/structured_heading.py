"""The inner normal matrix N = AᵀWA (Eqs. 12–17) under one heading, factored through its structure:
the banded Cholesky of the b–b block M in reverse Cuthill–McKee order, Woodbury for the rank-2 A5
term (Eq. 16), and the dense Cholesky of the small Schur complement of the position control
points P (Eq. 17 without a pseudoinverse). :class:`Heading` is the general form (any M); the
Kronecker form for M = M_s ⊗ I₂ is :class:`~estimator.structured_kronecker.KroneckerHeading`.

Both are built by :meth:`estimator.structured.Structure.factor` from the heading-free
:class:`~estimator.structured.Structure` (``st`` below), whose frames and units they share:
θ = [b_1..b_n (b frame, m, interleaved north/east), P (I frame, m)], internal column order, rows
whitened (√w, Eq. 1). The small helpers here (R(ψ_i) and R(ψ_i) J on stacks of 2-vectors, the
tall products, the b–P coupling's entries) serve the structure and both heading forms.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import LinAlgError, cho_factor, cho_solve, cholesky_banded

from estimator import banded, structured_compiled
from estimator.errors import EstimatorError

_J = np.array([[0.0, -1.0], [1.0, 0.0]])


class NotBanded(Exception):
    """The problem's pattern does not suit the banded factorisation (fall back to the generic path)."""


def rot_apply(cos: np.ndarray, sin: np.ndarray, x: np.ndarray, transpose: bool = False) -> np.ndarray:
    """R(ψ_i) x_i (or R(ψ_i)ᵀ x_i) for x of shape (n, 2, k); cos, sin of shape (n,)."""
    c, s = cos[:, None], sin[:, None]
    x0, x1 = x[:, 0], x[:, 1]
    if transpose:
        return np.stack([c * x0 + s * x1, c * x1 - s * x0], axis=1)
    return np.stack([c * x0 - s * x1, s * x0 + c * x1], axis=1)


def rotj_apply(cos: np.ndarray, sin: np.ndarray, x: np.ndarray, transpose: bool = False) -> np.ndarray:
    """R(ψ_i) J x_i (or (R J)ᵀ x_i), R J = [[−s, −c], [c, −s]], for x of shape (n, 2, k)."""
    c, s = cos[:, None], sin[:, None]
    x0, x1 = x[:, 0], x[:, 1]
    if transpose:
        return np.stack([c * x1 - s * x0, -c * x0 - s * x1], axis=1)
    return np.stack([-s * x0 - c * x1, c * x0 - s * x1], axis=1)


def tall_t_matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """aᵀ b for tall a (N, p) and b (N, k): one BLAS product (aᵀ is a view, no copy)."""
    return a.T @ b


def tall_matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a b for tall a (N, p) and small b (p, k), as (bᵀ aᵀ)ᵀ. OpenBLAS is pathologically slow on a
    C-ordered tall a times a small b (≈ 16 ms against 0.2 ms here at N = 22 800, p = 14); the
    transposed product runs on the fast kernel. Returns an (N, k) array (Fortran order)."""
    return (b.T @ a.T).T


def band_abs_colsum(lower: np.ndarray) -> np.ndarray:
    """Column sums of |M| for the symmetric M held in LAPACK lower band storage (u + 1, m):
    column j holds M[j + k, j] = lower[k, j] below the diagonal and, by symmetry, M[j − k, j] =
    lower[k, j − k] above it."""
    a = np.abs(lower)
    col = a.sum(axis=0)
    for k in range(1, a.shape[0]):
        col[k:] += a[k, :-k]
    return col


def rotated_coupling(st, cos: np.ndarray, sin: np.ndarray, rate: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """p = w1 B cos ψ − w2 ψ̇ Ḃ sin ψ and q = w1 B sin ψ + w2 ψ̇ Ḃ cos ψ (n, N_x), RCM sounding order:
    the entries of the b–P coupling C = Rᵀ w1 B + (R J)ᵀ w2 ψ̇ Ḃ (Eqs. 12, 13)."""
    o = st.order
    c_o, s_o = cos[o][:, None], sin[o][:, None]
    p = st.w1_basis_o * c_o
    q = st.w1_basis_o * s_o
    if st.has_a2:
        wdb = st.w2_dbasis_o * rate[o][:, None]                 # w2 ψ̇ Ḃ
        p -= wdb * s_o
        q += wdb * c_o
    return p, q


class Heading:
    """N = AᵀWA under one heading, factored: banded Cholesky of M (RCM order), Woodbury for A5,
    dense Cholesky of the Schur complement of P (Eq. 17). Also holds Aᵀ W y and R(ψ_i), ψ̇_i.

    The tall array ``fw`` = L⁻¹[U, C] (RCM order; ``v`` and ``w`` are its column blocks) is
    row-major, as the banded substitutions (:mod:`estimator.banded`) read and write it.
    """

    def __init__(self, st, psi_rad: np.ndarray, rate_rad_s: np.ndarray,
                 disp_b_m: np.ndarray) -> None:
        self._set_heading(st, psi_rad, rate_rad_s, disp_b_m)
        ab = st.ab_const.copy()
        if st.has_a2:
            ab[0] += np.repeat(st.w2 * self.rate**2, 2)[st.perm]                # w2 ψ̇² I (Eq. 13)
        self.m_band = ab                                         # M, lower band storage, RCM order
        try:
            self.chol = cholesky_banded(ab, lower=True, check_finite=False)
        except LinAlgError as exc:
            raise NotBanded(f"banded Cholesky failed ({exc})") from exc
        # With M = L Lᵀ and V = L⁻¹U, (M + UUᵀ)⁻¹ = L⁻ᵀ Q L⁻¹ with Q = I − V K Vᵀ, K = (I + VᵀV)⁻¹
        # (Woodbury). With W = L⁻¹C the Schur complement of P is S = D − Wᵀ Q W
        # = D − WᵀW + (VᵀW)ᵀ K (VᵀW): one forward substitution of all columns F = [V, W] of
        # L⁻¹ [U, C] and one Gram FᵀF; Q W itself is never needed (see :meth:`solve`).
        self.a5 = a5 = 2 if st.has_a5 else 0
        self.fw = self._coupling_forward(self.chol, 2 * st.n, a5,        # L⁻¹ [U, C], RCM order
                                         structured_compiled.coupling_forward)
        self.v = self.fw[:, :a5] if a5 else None
        self.w = self.fw[:, a5:]                                 # L⁻¹ C
        self._eliminate(tall_t_matmul(self.fw, self.fw))

    def _eliminate(self, gram: np.ndarray) -> None:
        """K and VᵀW (A5, Woodbury) and the factored Schur complement S of P from the Gram FᵀF."""
        a5 = self.a5
        schur = self.st.d - gram[a5:, a5:]
        if a5:
            self.k = np.linalg.inv(np.eye(2) + gram[:2, :2])
            self.vtw = gram[:2, 2:]                              # VᵀW
            schur += self.vtw.T @ self.k @ self.vtw
        try:
            self.schur = cho_factor(schur)
        except LinAlgError as exc:
            raise EstimatorError("inner least squares is singular: the position spline control points "
                                 "are not determined (too few soundings per knot span?)") from exc

    def _set_heading(self, st, psi_rad: np.ndarray, rate_rad_s: np.ndarray,
                     disp_b_m: np.ndarray) -> None:
        """R(ψ_i), ψ̇_i, d̂ and the right-hand side Aᵀ W y (Eqs. 12–14) under this heading."""
        self.st = st
        self.row_slices = st.rows()
        psi_rad = np.asarray(psi_rad, dtype=np.float64)
        self.cos, self.sin = np.cos(psi_rad), np.sin(psi_rad)
        self.rate = np.asarray(rate_rad_s, dtype=np.float64)
        self.disp = np.asarray(disp_b_m, dtype=np.float64) if st.has_a3 else None
        cs, sn = self.cos, self.sin
        rhs_b = st.w1[:, None] * rot_apply(cs, sn, st.pos[:, :, None], transpose=True)[:, :, 0]  # Rᵀ W1 x̂
        if st.has_a2:
            w2r = st.w2 * self.rate
            rhs_b += w2r[:, None] * rotj_apply(cs, sn, st.vel[:, :, None], transpose=True)[:, :, 0]
        if st.has_a3:                                                           # D3ᵀ W3 d̂ (Eq. 14)
            wd = st.w3[:, None] * self.disp
            rhs_b[1:] += wd
            rhs_b[:-1] -= wd
        self.rhs = np.concatenate([rhs_b.ravel(), st.rhs_p])

    def _coupling_forward(self, lower: np.ndarray, rows: int, lead: int, kernel) -> np.ndarray:
        """L⁻¹ [U, C] (rows = 2n, lead = a5, ``kernel`` = ``coupling_forward``) or the Kronecker
        form's F_s (n, 1 with A5, ``coupling_forward_s``) for the banded factor ``lower``: each row
        of the coupling is built inside the substitution, in one compiled pass
        (:mod:`estimator.structured_compiled`; bit for bit ``banded.forward(lower, _coupling())``)."""
        st = self.st
        o = st.order
        out = np.empty((rows, lead + 2 * st.nc))
        kernel(lower, st.w1_basis_o, st.w2_dbasis_o if st.has_a2 else st.w1_basis_o, self.cos[o],
               self.sin[o], self.rate[o], st.sw5 if st.has_a5 else 0.0, lead, st.has_a2, out)
        return out

    def _coupling(self) -> np.ndarray:
        """[U, C] in the RCM sounding order q (sounding i = order[q]), shape (2n, 2 + 2 N_x).

        C[i, a, c, e] = w1 B_ic R_ea + w2 ψ̇ Ḃ_ic (RJ)_ea (Eqs. 12, 13), R = [[c, −s], [s, c]],
        RJ = [[−s, −c], [c, −s]], stored at [2q + a, 2 + 2c + e]; U (A5 as U Uᵀ, Eq. 16) in the first
        two columns when A5 is present.
        """
        st = self.st
        n, nc = st.n, st.nc
        a5 = 2 if st.has_a5 else 0
        out = np.empty((n, 2, a5 + 2 * nc))
        if a5:
            out[:, :, :2] = 0.0
            out[:, 0, 0] = out[:, 1, 1] = st.sw5
        # with p = w1 B cos − w2 ψ̇ Ḃ sin and q = w1 B sin + w2 ψ̇ Ḃ cos (RCM order, (n, N_x)):
        # C[i, 0, c, 0] = C[i, 1, c, 1] = p, C[i, 0, c, 1] = q, C[i, 1, c, 0] = −q
        p, q = rotated_coupling(st, self.cos, self.sin, self.rate)
        out[:, 0, a5::2] = p
        out[:, 1, a5 + 1::2] = p
        out[:, 0, a5 + 1::2] = q
        np.negative(q, out=out[:, 1, a5::2])
        return out.reshape(2 * n, -1)

    @property
    def c(self) -> np.ndarray:
        """The b–P block C of N (2n, 2 N_x), original order (rebuilt on request)."""
        n = self.st.n
        a5 = 2 if self.st.has_a5 else 0
        out = np.empty((n, 2, 2 * self.st.nc))
        out[self.st.order] = self._coupling()[:, a5:].reshape(n, 2, -1)
        return out.reshape(2 * n, -1)

    def _fwd(self, v: np.ndarray) -> np.ndarray:
        """L⁻¹ v[perm] (v in the original order, result in the RCM order, row-major)."""
        return banded.forward(self.chol, np.take(np.asarray(v, dtype=np.float64), self.st.perm, axis=0),
                              overwrite=True)

    def _bwd(self, v: np.ndarray) -> np.ndarray:
        """L⁻ᵀ v (v in the RCM order, result in the original order)."""
        x = banded.backward(self.chol, v)
        out = np.empty(x.shape)
        out[self.st.perm] = x
        return out

    @property
    def qw(self) -> np.ndarray:
        """Q L⁻¹ C = W − V K VᵀW (RCM order; built on request, for the uncertainty)."""
        if self.v is None:
            return self.w
        return self.w - tall_matmul(self.v, self.k @ self.vtw)

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """N⁻¹ rhs (A5 included); rhs (unknowns,) or (unknowns, k), internal order.

        With t = L⁻¹ r_b (one forward banded substitution) and the small products Vᵀt, Wᵀt:
        x_P = S⁻¹ (r_P − Wᵀ Q t), Wᵀ Q t = Wᵀt − (VᵀW)ᵀ K Vᵀt, and
        x_b = L⁻ᵀ Q (t − W x_P) = L⁻ᵀ (t − V K (Vᵀt − VᵀW x_P) − W x_P) (one backward substitution):
        the tall arrays enter through one product Fᵀt and one F y (F = [V, W]).
        """
        rhs = np.asarray(rhs, dtype=np.float64)
        vec = rhs.ndim == 1
        rhs = rhs.reshape(rhs.shape[0], -1)
        nb = 2 * self.st.n
        t = self._fwd(rhs[:nb])
        y, x_p = self._small_solve(tall_t_matmul(self.fw, t), rhs[nb:])
        t -= tall_matmul(self.fw, y)                     # in place: t is this solve's own
        out = np.empty((nb + x_p.shape[0], t.shape[1]))
        out[:nb][self.st.perm] = banded.backward(self.chol, t, overwrite=True)   # L⁻ᵀ, original order
        out[nb:] = x_p
        return out[:, 0] if vec else out

    def _small_solve(self, ft: np.ndarray, rhs_p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """From Fᵀt = [Vᵀt; Wᵀt] and r_P: y = [K (Vᵀt − VᵀW x_P); x_P] and x_P (see :meth:`solve`)."""
        a5 = self.a5
        wqt = ft[a5:]
        if a5:
            wqt = wqt - self.vtw.T @ (self.k @ ft[:a5])
        x_p = cho_solve(self.schur, rhs_p - wqt, check_finite=False)
        y = x_p
        if a5:
            y = np.concatenate([self.k @ (ft[:a5] - self.vtw @ x_p), x_p], axis=0)
        return y, x_p

    @property
    def rot(self) -> np.ndarray:
        """R(ψ_i), (n, 2, 2)."""
        r = np.empty((self.cos.size, 2, 2))
        r[:, 0, 0], r[:, 0, 1], r[:, 1, 0], r[:, 1, 1] = self.cos, -self.sin, self.sin, self.cos
        return r

    @property
    def rj(self) -> np.ndarray:
        """R(ψ_i) J, (n, 2, 2)."""
        return self.rot @ _J

    def stacked_y(self) -> np.ndarray:
        """The whitened right-hand side √w y of all rows (A1..A5)."""
        st = self.st
        out = [(st.sw1[:, None] * st.pos).ravel()]
        if st.has_a2:
            out.append((st.sw2[:, None] * st.vel).ravel())
        if st.has_a3:
            out.append((st.sw3[:, None] * self.disp).ravel())
        if st.has_a4:
            out.append(np.zeros(2 * st.l4.shape[0]))
        if st.has_a5:
            out.append(np.zeros(2))
        return np.concatenate(out)

    def subtract_y(self, ax: np.ndarray) -> np.ndarray:
        """A x − √w y in place, for ``ax`` = whitened A x over all rows (A1..A5): as
        ``ax - stacked_y()``, bit for bit, without stacking y (its heading-free A1 and A2 parts are
        the structure's, the A4 and A5 rows' are zero)."""
        st = self.st
        rows = self.row_slices
        ax[rows["A1"]] -= st.y_fixed[0]
        if st.has_a2:
            ax[rows["A2"]] -= st.y_fixed[1]
        if st.has_a3:
            ax[rows["A3"]] -= (st.sw3[:, None] * self.disp).ravel()
        return ax

    def normal_abs_colsum(self) -> np.ndarray:
        """Column sums of |AᵀWA| over A1..A4 plus those of A5ᵀA5 (as ``inner.condition_estimate``)."""
        st = self.st
        # C's entries are ±p, ±q (:meth:`_coupling`): row (i, a) of |C| sums to Σ_c |p_ic| + |q_ic|,
        # as does column (c, e) over i
        p, q = rotated_coupling(st, self.cos, self.sin, self.rate)
        s_pq = np.abs(p) + np.abs(q)                             # (n, N_x), RCM order
        col_b = np.empty(2 * st.n)
        col_b[st.perm] = band_abs_colsum(self.m_band) + np.repeat(s_pq.sum(axis=1), 2)
        col_p = np.repeat(s_pq.sum(axis=0), 2) + np.abs(st.d).sum(axis=0)
        col = np.concatenate([col_b, col_p])
        if st.has_a5:
            col[: 2 * st.n] += st.sw5**2 * st.n
        return col
