"""The inner least squares (Eqs. 1, 12–17) solved through its structure, with the pattern built once.

Frames and units as in :mod:`estimator.inner`: θ = [b_1..b_n (b frame, m, interleaved north/east),
P (position control points, I frame, m)] in the internal column order; rows are whitened (√w, Eq. 1).

What is fixed while the outer loop varies the heading ψ (Section IV-I), and is therefore computed once
per :class:`~estimator.inner.InnerProblem` (:class:`Structure`):

- the b–b block M of the normal matrix N = AᵀWA, except its diagonal's A2 part. A1 adds w1_i I
  (R(ψ)ᵀR(ψ) = I, Eq. 12), A3 a tridiagonal chain (Eq. 14), A4 the few loop-closure couplings
  (Eq. 15); A2 adds w2_i ψ̇_i² I (Eq. 13), the only heading-dependent entries of M;
- the P–P block D = (BᵀW1B + ḂᵀW2Ḃ) ⊗ I₂ and the P part of the right-hand side (Eqs. 12, 13);
- A5 (Eq. 16) as the rank-2 term U Uᵀ (Sherman–Morrison–Woodbury), never as fill;
- a reverse Cuthill–McKee ordering of the soundings. The chain plus the loop-closure chords form a
  ring, which that ordering turns into a narrow band (half-bandwidth ≈ 4 soundings for one loop);
  M is then factored by LAPACK's banded Cholesky (``pbtrf``) in O(n) time and memory, and its
  triangular solves take all right-hand sides at once (:mod:`estimator.banded`).

Per heading (:meth:`Structure.factor`) only R(ψ_i), ψ̇_i, the b–P coupling C and the b part of the
right-hand side are recomputed, all vectorised; the few position control points are eliminated through
the small dense Schur complement S = D − Cᵀ(M + UUᵀ)⁻¹C (Eq. 17 without a pseudoinverse).
When every term of M is a scalar times I₂ per sounding pair (no loop-closure pairs, as in the fit's
pass without them, or isotropic pair weights), M = M_s ⊗ I₂ and the coupling has the structure of a
complex multiplication (R(ψ) acts on a 2-vector as e^{iψ}): :class:`KroneckerHeading` factors the
n × n M_s and substitutes 1 + 2 N_x columns of n rows instead of 2 + 2 N_x columns of 2n rows,
with the same results to rounding.
The whitened matrix A is applied matrix-free (:meth:`Structure.apply`, :meth:`Structure.apply_t`);
the sparse A is built only on request (:meth:`Structure.sparse_matrix`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.linalg import LinAlgError, cho_factor, cho_solve, cholesky_banded
from scipy.sparse.csgraph import reverse_cuthill_mckee

from estimator import banded
from estimator.errors import EstimatorError

_J = np.array([[0.0, -1.0], [1.0, 0.0]])
# Above this half-bandwidth (in unknowns) the banded factor is not worth it: use the generic splu.
MAX_BANDWIDTH = 400


class NotBanded(Exception):
    """The problem's pattern does not suit the banded factorisation (fall back to the generic path)."""


def _weights(w, size: int) -> np.ndarray:
    return np.ascontiguousarray(np.broadcast_to(np.asarray(w, dtype=np.float64), (size,)))


def _rot(cos: np.ndarray, sin: np.ndarray, x: np.ndarray, transpose: bool = False) -> np.ndarray:
    """R(ψ_i) x_i (or R(ψ_i)ᵀ x_i) for x of shape (n, 2, k); cos, sin of shape (n,)."""
    c, s = cos[:, None], sin[:, None]
    x0, x1 = x[:, 0], x[:, 1]
    if transpose:
        return np.stack([c * x0 + s * x1, c * x1 - s * x0], axis=1)
    return np.stack([c * x0 - s * x1, s * x0 + c * x1], axis=1)


def _rotj(cos: np.ndarray, sin: np.ndarray, x: np.ndarray, transpose: bool = False) -> np.ndarray:
    """R(ψ_i) J x_i (or (R J)ᵀ x_i), R J = [[−s, −c], [c, −s]], for x of shape (n, 2, k)."""
    c, s = cos[:, None], sin[:, None]
    x0, x1 = x[:, 0], x[:, 1]
    if transpose:
        return np.stack([c * x1 - s * x0, -c * x0 - s * x1], axis=1)
    return np.stack([-s * x0 - c * x1, c * x0 - s * x1], axis=1)


def _basis_mul(basis: sp.csr_array, xp: np.ndarray) -> np.ndarray:
    """B P for P of shape (N_x, 2, k) → (n, 2, k); B sparse (degree + 1 nonzeros per row)."""
    nc, _, k = xp.shape
    return (basis @ np.ascontiguousarray(xp).reshape(nc, 2 * k)).reshape(-1, 2, k)


def _basis_mul_t(basis_t: sp.csr_array, r: np.ndarray) -> np.ndarray:
    """Bᵀ r for r of shape (n, 2, k) → (N_x, 2, k); ``basis_t`` is Bᵀ as CSR."""
    n, _, k = r.shape
    return (basis_t @ np.ascontiguousarray(r).reshape(n, 2 * k)).reshape(-1, 2, k)


def _tmm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """aᵀ b for tall a (N, p) and b (N, k): one BLAS product (aᵀ is a view, no copy)."""
    return a.T @ b


def _mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a b for tall a (N, p) and small b (p, k), as (bᵀ aᵀ)ᵀ. OpenBLAS is pathologically slow on a
    C-ordered tall a times a small b (≈ 16 ms against 0.2 ms here at N = 22 800, p = 14); the
    transposed product runs on the fast kernel. Returns an (N, k) array (Fortran order)."""
    return (b.T @ a.T).T


def _band_template(coo: tuple[np.ndarray, np.ndarray, np.ndarray], inv: np.ndarray) -> np.ndarray:
    """The symmetric matrix of COO triplets (row, col, value; duplicates summed) under the order
    ``inv`` (unknown i goes to position inv[i]), in LAPACK lower band storage (u + 1, m)."""
    row, col, val = coo
    m = inv.size
    pr, pc = inv[row], inv[col]
    low = pr >= pc
    off, pc_low = pr[low] - pc[low], pc[low]
    u = int(off.max())
    return np.bincount(off * m + pc_low, weights=val[low], minlength=(u + 1) * m).reshape(u + 1, m)


def _band_abs_colsum(lower: np.ndarray) -> np.ndarray:
    """Column sums of |M| for the symmetric M held in LAPACK lower band storage (u + 1, m):
    column j holds M[j + k, j] = lower[k, j] below the diagonal and, by symmetry, M[j − k, j] =
    lower[k, j − k] above it."""
    a = np.abs(lower)
    col = a.sum(axis=0)
    for k in range(1, a.shape[0]):
        col[k:] += a[k, :-k]
    return col


def _rotated_coupling(st: Structure, cos: np.ndarray, sin: np.ndarray, rate: np.ndarray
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


class Structure:
    """Everything about the inner problem that does not depend on the heading (built once)."""

    def __init__(self, problem) -> None:
        n, nc = problem.n, problem.n_ctrl
        self.n, self.nc = n, nc
        obj = problem.objectives
        self.has_a2 = "A2" in obj
        self.has_a3 = "A3" in obj
        self.has_a4 = "A4" in obj and problem.pair_k.size > 0
        self.has_a5 = "A5" in obj
        self.basis = problem.basis.toarray()                     # B(t_i), (n, N_x), Eq. 2
        self.dbasis = problem.dbasis.toarray()                   # Ḃ(t_i), Eq. 4
        self.basis_sp, self.dbasis_sp = sp.csr_array(problem.basis), sp.csr_array(problem.dbasis)
        self._basis_t = self._dbasis_t = None
        self.w1 = _weights(problem.w1, n)
        self.sw1 = np.sqrt(self.w1)
        self.pos = np.asarray(problem.pos_ned_m, dtype=np.float64)     # x̂ (Eq. 6)
        self.vel = np.asarray(problem.vel_ned_m_s, dtype=np.float64)   # ẋ̂ (Eq. 8)
        nb = 2 * n
        diag = np.repeat(self.w1, 2)                             # A1: w1 RᵀR = w1 I (Eq. 12)
        gram = self.basis.T @ (self.w1[:, None] * self.basis)
        rhs_p = self.basis.T @ (self.w1[:, None] * self.pos)    # Bᵀ W1 x̂ (heading-free)
        if self.has_a2:
            self.w2 = _weights(problem.w2, n)
            self.sw2 = np.sqrt(self.w2)
            gram = gram + self.dbasis.T @ (self.w2[:, None] * self.dbasis)
            rhs_p = rhs_p + self.dbasis.T @ (self.w2[:, None] * self.vel)
        # M's heading-free entries as COO triplets (duplicates summed where they are used)
        idx = np.arange(nb)
        rows, cols, vals = [idx], [idx], [diag]
        sounding = np.arange(n)                                  # M_s (M = M_s ⊗ I₂), if it is one
        rows_s, cols_s, vals_s = [sounding], [sounding], [self.w1]
        if self.has_a3:                                          # Eq. 14: chain b_i − b_{i−1}
            self.w3 = _weights(problem.w3, n - 1)
            self.sw3 = np.sqrt(self.w3)
            w = np.repeat(self.w3, 2)
            lo, hi = idx[:-2], idx[2:]
            rows += [lo, hi, lo, hi]
            cols += [lo, hi, hi, lo]
            vals += [w, w, -w, -w]
            lo, hi = sounding[:-1], sounding[1:]
            rows_s += [lo, hi, lo, hi]
            cols_s += [lo, hi, hi, lo]
            vals_s += [self.w3, self.w3, -self.w3, -self.w3]
        self.kronecker = True
        if self.has_a4:                                          # Eq. 15, interpolated form
            p = problem.pair_k.size
            alpha = np.asarray(problem.pair_alpha, dtype=np.float64)
            c4_vals = np.concatenate([np.ones(p), -(1 - alpha), -alpha])
            c4_cols = np.concatenate([problem.pair_k, problem.pair_j, problem.pair_j + 1])
            self.c4 = sp.csr_array((c4_vals, (np.tile(np.arange(p), 3), c4_cols)), shape=(p, n))
            self.c4t = sp.csr_array(self.c4.T)
            if problem.pair_whiten is None:
                lw = np.broadcast_to(np.sqrt(problem.w4) * np.eye(2), (p, 2, 2))
            else:
                lw = np.asarray(problem.pair_whiten, dtype=np.float64)
            self.l4 = np.ascontiguousarray(lw)                   # (p, 2, 2) √W of each pair
            g4 = np.einsum("pki,pkj->pij", lw, lw)               # LᵀL
            # C4ᵀ (LᵀL) C4 as 2×2 blocks: block (u, v) of pair p is c_u c_v LᵀL
            pidx = np.stack([problem.pair_k, problem.pair_j, problem.pair_j + 1], 1)      # (p, 3)
            coef = np.stack([np.ones(p), -(1 - alpha), -alpha], 1)
            blk = coef[:, :, None, None, None] * coef[:, None, :, None, None] * g4[:, None, None]
            r = 2 * pidx[:, :, None, None, None] + np.arange(2)[None, None, None, :, None]
            c = 2 * pidx[:, None, :, None, None] + np.arange(2)[None, None, None, None, :]
            r, c = np.broadcast_arrays(r, c, blk)[:2]
            rows.append(r.ravel())
            cols.append(c.ravel())
            vals.append(blk.ravel())
            # isotropic pair weights (√W = s I, exactly): C4ᵀ (LᵀL) C4 = (C4ᵀ s² C4) ⊗ I₂
            self.kronecker = bool(np.all(lw[:, 0, 1] == 0) and np.all(lw[:, 1, 0] == 0)
                                  and np.all(lw[:, 0, 0] == lw[:, 1, 1]))
            if self.kronecker:
                rs, cs_ = np.broadcast_arrays(pidx[:, :, None], pidx[:, None, :])
                rows_s.append(rs.ravel())
                cols_s.append(cs_.ravel())
                vals_s.append((coef[:, :, None] * coef[:, None, :] * g4[:, None, None, 0, 0]).ravel())
        if self.has_a5:
            self.sw5 = float(np.sqrt(problem.w5))
        self._m_coo = (np.concatenate(rows), np.concatenate(cols), np.concatenate(vals))
        self._ms_coo = (np.concatenate(rows_s), np.concatenate(cols_s), np.concatenate(vals_s)) \
            if self.kronecker else None
        self.d = np.kron(gram, np.eye(2))                         # D, internal (c, e) order
        self.rhs_p = rhs_p.ravel()
        self._order(problem)

    def _order(self, problem) -> None:
        """Reverse Cuthill–McKee ordering of the soundings and the banded template of M."""
        n = self.n
        rows = [np.arange(n)]
        cols = [np.arange(n)]
        if self.has_a3:
            rows.append(np.arange(n - 1))
            cols.append(np.arange(1, n))
        if self.has_a4:
            for a, b in ((problem.pair_k, problem.pair_j), (problem.pair_k, problem.pair_j + 1),
                         (problem.pair_j, problem.pair_j + 1)):
                rows.append(a)
                cols.append(b)
        r, c = np.concatenate(rows), np.concatenate(cols)
        natural = int(np.abs(r - c).max()) if r.size else 0
        band = natural
        if self.has_a4:   # without pairs M is a chain (or diagonal): the natural order is optimal
            graph = sp.csr_matrix((np.ones(r.size), (r, c)), shape=(n, n))
            graph = graph + graph.T
            order = reverse_cuthill_mckee(graph, symmetric_mode=True).astype(np.int64)
            inv = np.empty(n, dtype=np.int64)
            inv[order] = np.arange(n)
            band = int(np.abs(inv[r] - inv[c]).max()) if r.size else 0
        if natural <= band:                                       # e.g. the pure chain
            order, inv, band = np.arange(n), np.arange(n), natural
        perm = (2 * order[:, None] + np.arange(2)).ravel()        # interleaved north/east kept
        iperm = (2 * inv[:, None] + np.arange(2)).ravel()
        self.order, self.perm, self.iperm = order, perm, iperm
        self._ab_const = self.ab_const_s = None
        if self.kronecker:                   # M_s's template; M's (u = 2 u_s) only on request
            self.ab_const_s = _band_template(self._ms_coo, inv)
            u = 2 * (self.ab_const_s.shape[0] - 1)
            self._expand = _expansion(self.nc, self.has_a5)
        else:
            u = self.ab_const.shape[0] - 1
        if u > MAX_BANDWIDTH:
            raise NotBanded(f"half-bandwidth {u} > {MAX_BANDWIDTH}")
        self.bandwidth = u
        # the b–P coupling's heading-free factors in RCM sounding order (n, N_x)
        self.w1_basis_o = (self.w1[:, None] * self.basis)[order]
        if self.has_a2:
            self.w2_dbasis_o = (self.w2[:, None] * self.dbasis)[order]

    @property
    def ab_const(self) -> np.ndarray:
        """M's heading-free entries (A1, A3, A4) in LAPACK lower band storage, RCM order (2n)."""
        if self._ab_const is None:
            self._ab_const = _band_template(self._m_coo, self.iperm)
        return self._ab_const

    @property
    def basis_t(self) -> sp.csr_array:
        """Bᵀ (N_x, n) as CSR, for :meth:`apply_t` (built on request)."""
        if self._basis_t is None:
            self._basis_t = sp.csr_array(self.basis_sp.T)
        return self._basis_t

    @property
    def dbasis_t(self) -> sp.csr_array:
        """Ḃᵀ (N_x, n) as CSR, for :meth:`apply_t` (built on request)."""
        if self._dbasis_t is None:
            self._dbasis_t = sp.csr_array(self.dbasis_sp.T)
        return self._dbasis_t

    # -- the whitened operator A (Eqs. 12–16), matrix-free ------------------------------------------

    def rows(self) -> dict[str, slice]:
        n = self.n
        out, start = {}, 0
        for name, size, present in (("A1", 2 * n, True), ("A2", 2 * n, self.has_a2),
                                    ("A3", 2 * (n - 1), self.has_a3),
                                    ("A4", 2 * getattr(self, "l4", np.zeros(0)).shape[0], self.has_a4),
                                    ("A5", 2, self.has_a5)):
            if present:
                out[name] = slice(start, start + size)
                start += size
        return out

    def apply(self, state: Heading, x: np.ndarray) -> np.ndarray:
        """Whitened A x, all rows (A1..A5), for x of shape (unknowns,) or (unknowns, k)."""
        vec = x.ndim == 1
        x = x.reshape(x.shape[0], -1)
        n, k = self.n, x.shape[1]
        xb = x[: 2 * n].reshape(n, 2, k)
        xp = x[2 * n:].reshape(self.nc, 2, k)
        cs, sn = state.cos, state.sin
        out = [(self.sw1[:, None, None] * (_basis_mul(self.basis_sp, xp) + _rot(cs, sn, xb))).reshape(-1, k)]
        if self.has_a2:   # Eq. 13: Ḃ P + ψ̇ R J b
            out.append((self.sw2[:, None, None] * (_basis_mul(self.dbasis_sp, xp) + state.rate[:, None, None]
                                                   * _rotj(cs, sn, xb))).reshape(-1, k))
        if self.has_a3:   # Eq. 14
            out.append((self.sw3[:, None, None] * (xb[1:] - xb[:-1])).reshape(-1, k))
        if self.has_a4:   # Eq. 15
            e = (self.c4 @ xb.reshape(n, 2 * k)).reshape(-1, 2, k)
            out.append(np.einsum("pea,pak->pek", self.l4, e).reshape(-1, k))
        if self.has_a5:   # Eq. 16
            out.append(self.sw5 * xb.sum(axis=0))
        res = np.concatenate(out, axis=0)
        return res[:, 0] if vec else res

    def apply_t(self, state: Heading, r: np.ndarray) -> np.ndarray:
        """Whitened Aᵀ r for r of shape (rows,) or (rows, k) (all rows, A5 included)."""
        vec = r.ndim == 1
        r = r.reshape(r.shape[0], -1)
        n, k = self.n, r.shape[1]
        rows = state.row_slices
        cs, sn = state.cos, state.sin
        r1 = self.sw1[:, None, None] * r[rows["A1"]].reshape(n, 2, k)
        ob = _rot(cs, sn, r1, transpose=True)
        op = _basis_mul_t(self.basis_t, r1)
        if self.has_a2:
            r2 = self.sw2[:, None, None] * r[rows["A2"]].reshape(n, 2, k)
            ob += state.rate[:, None, None] * _rotj(cs, sn, r2, transpose=True)
            op += _basis_mul_t(self.dbasis_t, r2)
        if self.has_a3:
            r3 = self.sw3[:, None, None] * r[rows["A3"]].reshape(n - 1, 2, k)
            ob[1:] += r3
            ob[:-1] -= r3
        if self.has_a4:
            r4 = np.einsum("pea,pek->pak", self.l4, r[rows["A4"]].reshape(-1, 2, k))
            ob += (self.c4t @ r4.reshape(-1, 2 * k)).reshape(n, 2, k)
        if self.has_a5:
            ob += self.sw5 * r[rows["A5"]][None]
        res = np.concatenate([ob.reshape(-1, k), op.reshape(-1, k)], axis=0)
        return res[:, 0] if vec else res

    # -- one heading ------------------------------------------------------------------------------

    def factor(self, psi_rad: np.ndarray, rate_rad_s: np.ndarray, disp_b_m: np.ndarray,
               kronecker: bool | None = None) -> Heading:
        """The heading-dependent values of N and Aᵀ W y, and the factorisation of N (one per heading):
        a :class:`KroneckerHeading` when M = M_s ⊗ I₂ (unless ``kronecker=False``), else a
        :class:`Heading`."""
        if self.kronecker and kronecker is not False:
            return KroneckerHeading(self, psi_rad, rate_rad_s, disp_b_m)
        return Heading(self, psi_rad, rate_rad_s, disp_b_m)

    def sparse_matrix(self, state: Heading) -> tuple[sp.csr_array, np.ndarray | None]:
        """The whitened sparse A1..A4 and the dense A5 rows (internal order), as ``inner.assemble``."""
        n, nc = self.n, self.nc
        blocks = []
        rot_bd = sp.bsr_array((self.sw1[:, None, None] * state.rot, np.arange(n), np.arange(n + 1)),
                              shape=(2 * n, 2 * n))
        blocks.append(sp.hstack([rot_bd, sp.kron(sp.csr_array(self.sw1[:, None] * self.basis),
                                                 sp.identity(2))], format="csr"))
        if self.has_a2:
            rj = (self.sw2 * state.rate)[:, None, None] * state.rj
            bd = sp.bsr_array((rj, np.arange(n), np.arange(n + 1)), shape=(2 * n, 2 * n))
            blocks.append(sp.hstack([bd, sp.kron(sp.csr_array(self.sw2[:, None] * self.dbasis),
                                                 sp.identity(2))], format="csr"))
        if self.has_a3:
            diff = sp.diags_array([-self.sw3, self.sw3], offsets=[0, 1], shape=(n - 1, n))
            blocks.append(sp.hstack([sp.kron(diff, sp.identity(2)),
                                     sp.csr_array((2 * (n - 1), 2 * nc))], format="csr"))
        if self.has_a4:
            p = self.l4.shape[0]
            lbd = sp.bsr_array((self.l4, np.arange(p), np.arange(p + 1)), shape=(2 * p, 2 * p))
            blocks.append(sp.hstack([lbd @ sp.kron(self.c4, sp.identity(2)),
                                     sp.csr_array((2 * p, 2 * nc))], format="csr"))
        a5 = None
        if self.has_a5:
            a5 = np.zeros((2, 2 * (n + nc)))
            a5[0, 0:2 * n:2] = a5[1, 1:2 * n:2] = self.sw5
        return sp.vstack(blocks, format="csr"), a5


class Heading:
    """N = AᵀWA under one heading, factored: banded Cholesky of M (RCM order), Woodbury for A5,
    dense Cholesky of the Schur complement of P (Eq. 17). Also holds Aᵀ W y and R(ψ_i), ψ̇_i.

    The tall array ``fw`` = L⁻¹[U, C] (RCM order; ``v`` and ``w`` are its column blocks) is
    row-major, as the banded substitutions (:mod:`estimator.banded`) read and write it.
    """

    def __init__(self, st: Structure, psi_rad: np.ndarray, rate_rad_s: np.ndarray,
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
        self.fw = banded.forward(self.chol, self._coupling(), overwrite=True)   # L⁻¹ [U, C], RCM order
        self.a5 = a5 = 2 if st.has_a5 else 0
        self.v = self.fw[:, :a5] if a5 else None
        self.w = self.fw[:, a5:]                                 # L⁻¹ C
        self._eliminate(_tmm(self.fw, self.fw))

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

    def _set_heading(self, st: Structure, psi_rad: np.ndarray, rate_rad_s: np.ndarray,
                     disp_b_m: np.ndarray) -> None:
        """R(ψ_i), ψ̇_i, d̂ and the right-hand side Aᵀ W y (Eqs. 12–14) under this heading."""
        self.st = st
        self.row_slices = st.rows()
        psi_rad = np.asarray(psi_rad, dtype=np.float64)
        self.cos, self.sin = np.cos(psi_rad), np.sin(psi_rad)
        self.rate = np.asarray(rate_rad_s, dtype=np.float64)
        self.disp = np.asarray(disp_b_m, dtype=np.float64) if st.has_a3 else None
        cs, sn = self.cos, self.sin
        rhs_b = st.w1[:, None] * _rot(cs, sn, st.pos[:, :, None], transpose=True)[:, :, 0]  # Rᵀ W1 x̂
        if st.has_a2:
            w2r = st.w2 * self.rate
            rhs_b += w2r[:, None] * _rotj(cs, sn, st.vel[:, :, None], transpose=True)[:, :, 0]
        if st.has_a3:                                                           # D3ᵀ W3 d̂ (Eq. 14)
            wd = st.w3[:, None] * self.disp
            rhs_b[1:] += wd
            rhs_b[:-1] -= wd
        self.rhs = np.concatenate([rhs_b.ravel(), st.rhs_p])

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
        p, q = _rotated_coupling(st, self.cos, self.sin, self.rate)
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
        return self.w - _mm(self.v, self.k @ self.vtw)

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
        y, x_p = self._small_solve(_tmm(self.fw, t), rhs[nb:])
        x_b = self._bwd(t - _mm(self.fw, y))
        out = np.concatenate([x_b, x_p], axis=0)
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

    def normal_abs_colsum(self) -> np.ndarray:
        """Column sums of |AᵀWA| over A1..A4 plus those of A5ᵀA5 (as ``inner.condition_estimate``)."""
        st = self.st
        # C's entries are ±p, ±q (:meth:`_coupling`): row (i, a) of |C| sums to Σ_c |p_ic| + |q_ic|,
        # as does column (c, e) over i
        p, q = _rotated_coupling(st, self.cos, self.sin, self.rate)
        s_pq = np.abs(p) + np.abs(q)                             # (n, N_x), RCM order
        col_b = np.empty(2 * st.n)
        col_b[st.perm] = _band_abs_colsum(self.m_band) + np.repeat(s_pq.sum(axis=1), 2)
        col_p = np.repeat(s_pq.sum(axis=0), 2) + np.abs(st.d).sum(axis=0)
        col = np.concatenate([col_b, col_p])
        if st.has_a5:
            col[: 2 * st.n] += st.sw5**2 * st.n
        return col


def _expansion(nc: int, has_a5: bool) -> np.ndarray:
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
    place of F = L⁻¹ [U, C] (2n, 2 + 2 N_x): F = F_s E[a] per component (:func:`_expansion`),
    p_c = w1 B_c cos ψ − w2 ψ̇ Ḃ_c sin ψ and q_c = w1 B_c sin ψ + w2 ψ̇ Ḃ_c cos ψ (Eqs. 12, 13).
    The b unknowns (2n, k) enter the substitutions as (n, 2k) (their own memory: north columns,
    then east).
    The full-size ``chol``, ``fw``, ``v`` and ``w`` are built on request (for the uncertainty).
    """

    def __init__(self, st: Structure, psi_rad: np.ndarray, rate_rad_s: np.ndarray,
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
        self.fs = banded.forward(self.chol_s, self._coupling_s(), overwrite=True)   # F_s, RCM order
        gs = _tmm(self.fs, self.fs)
        e = st._expand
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
        out[:, h:h + nc], out[:, h + nc:] = _rotated_coupling(st, self.cos, self.sin, self.rate)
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
        gt = _tmm(self.fs, t)                                            # F_sᵀ t, (1 + 2N_x, 2k)
        e = self.st._expand
        y, x_p = self._small_solve(e[0].T @ gt[:, :k] + e[1].T @ gt[:, k:], rhs[2 * n:])
        t -= _mm(self.fs, np.concatenate([e[0] @ y, e[1] @ y], axis=1))  # t − F y
        x_b = self._from_s(banded.backward(self.chol_s, t, overwrite=True), False)
        out = np.concatenate([x_b, x_p], axis=0)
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
            e = self.st._expand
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
        col_b[st.perm] = np.repeat(_band_abs_colsum(self.m_band_s) + s_pq.sum(axis=1), 2)
        col_p = np.repeat(s_pq.sum(axis=0), 2) + np.abs(st.d).sum(axis=0)
        col = np.concatenate([col_b, col_p])
        if st.has_a5:
            col[: 2 * st.n] += st.sw5**2 * st.n
        return col
