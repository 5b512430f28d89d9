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
That factorisation is a :class:`~estimator.structured_heading.Heading`. When every term of M is a
scalar times I₂ per sounding pair (no loop-closure pairs, as in the fit's pass without them, or
isotropic pair weights), M = M_s ⊗ I₂ and the coupling has the structure of a complex
multiplication (R(ψ) acts on a 2-vector as e^{iψ}): the
:class:`~estimator.structured_kronecker.KroneckerHeading` factors the n × n M_s and substitutes
1 + 2 N_x columns of n rows instead of 2 + 2 N_x columns of 2n rows, with the same results to
rounding. :meth:`Structure.factor` picks the one that applies.
The whitened matrix A is applied matrix-free (:meth:`Structure.apply`, :meth:`Structure.apply_t`);
the sparse A is built only on request (:meth:`Structure.sparse_matrix`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import reverse_cuthill_mckee

from estimator.structured_heading import Heading, NotBanded, rot_apply, rotj_apply
from estimator.structured_kronecker import KroneckerHeading, expansion

__all__ = ["MAX_BANDWIDTH", "Heading", "KroneckerHeading", "NotBanded", "Structure"]

# Above this half-bandwidth (in unknowns) the banded factor is not worth it: use the generic splu.
MAX_BANDWIDTH = 400


def _weights(w, size: int) -> np.ndarray:
    return np.ascontiguousarray(np.broadcast_to(np.asarray(w, dtype=np.float64), (size,)))


def _basis_mul(basis: sp.csr_array, xp: np.ndarray) -> np.ndarray:
    """B P for P of shape (N_x, 2, k) → (n, 2, k); B sparse (degree + 1 nonzeros per row)."""
    nc, _, k = xp.shape
    return (basis @ np.ascontiguousarray(xp).reshape(nc, 2 * k)).reshape(-1, 2, k)


def _basis_mul_t(basis_t: sp.csr_array, r: np.ndarray) -> np.ndarray:
    """Bᵀ r for r of shape (n, 2, k) → (N_x, 2, k); ``basis_t`` is Bᵀ as CSR."""
    n, _, k = r.shape
    return (basis_t @ np.ascontiguousarray(r).reshape(n, 2 * k)).reshape(-1, 2, k)


def _band_template(coo: tuple[np.ndarray, np.ndarray, np.ndarray], inv: np.ndarray,
                   key: tuple | None = None) -> np.ndarray:
    """The symmetric matrix of COO triplets (row, col, value; duplicates summed) under the order
    ``inv`` (unknown i goes to position inv[i]), in LAPACK lower band storage (u + 1, m).
    ``key``: names the pattern (rows, cols, inv) for :data:`_PATTERNS`, whose bins it then reuses."""
    row, col, val = coo
    cached = _PATTERNS.get(key) if key is not None else None
    if cached is None:
        m = inv.size
        pr, pc = inv[row], inv[col]
        low = pr >= pc
        off, pc_low = pr[low] - pc[low], pc[low]
        u = int(off.max())
        cached = (off * m + pc_low, low, u, m)
        for a in cached[:2]:
            a.setflags(write=False)
        if key is not None:
            _remember(key, cached)
    bins, low, u, m = cached
    return np.bincount(bins, weights=val[low], minlength=(u + 1) * m).reshape(u + 1, m)


# The heading-free pattern of the problems of one survey (the sounding chain and the loop pairs) is
# the same in every variance pass and refit, only its weights change: its RCM order and band bins,
# by pattern key (n, A3, pair indices), for the last few patterns seen
_PATTERNS: dict = {}
_PATTERN_SLOTS = 16


def _remember(key: tuple, value) -> None:
    if len(_PATTERNS) >= _PATTERN_SLOTS:
        _PATTERNS.pop(next(iter(_PATTERNS)))                 # the oldest
    _PATTERNS[key] = value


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
        self._basis_t = self._dbasis_t = self._y_fixed = None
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
        pairs = (np.asarray(problem.pair_k, dtype=np.int64), np.asarray(problem.pair_j, dtype=np.int64))
        pattern = ("order", n, self.has_a3, self.has_a4 and pairs[0].size,
                   self.has_a4 and pairs[0].tobytes() + pairs[1].tobytes())
        known = _PATTERNS.get(pattern)
        if known is None:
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
            known = (order, inv, perm, iperm)
            for a in known:                  # shared by every structure of this pattern
                a.setflags(write=False)
            _remember(pattern, known)
        self.order, inv, self.perm, self.iperm = known
        self._pattern = pattern
        self._ab_const = self.ab_const_s = None
        if self.kronecker:                   # M_s's template; M's (u = 2 u_s) only on request
            self.ab_const_s = _band_template(self._ms_coo, inv, ("M_s", *pattern))
            u = 2 * (self.ab_const_s.shape[0] - 1)
            self.expand = expansion(self.nc, self.has_a5)
        else:
            u = self.ab_const.shape[0] - 1
        if u > MAX_BANDWIDTH:
            raise NotBanded(f"half-bandwidth {u} > {MAX_BANDWIDTH}")
        self.bandwidth = u
        # the b–P coupling's heading-free factors in RCM sounding order (n, N_x)
        self.w1_basis_o = (self.w1[:, None] * self.basis)[self.order]
        if self.has_a2:
            self.w2_dbasis_o = (self.w2[:, None] * self.dbasis)[self.order]

    @property
    def ab_const(self) -> np.ndarray:
        """M's heading-free entries (A1, A3, A4) in LAPACK lower band storage, RCM order (2n)."""
        if self._ab_const is None:
            self._ab_const = _band_template(self._m_coo, self.iperm, ("M", *self._pattern))
        return self._ab_const

    @property
    def y_fixed(self) -> tuple[np.ndarray, np.ndarray | None]:
        """The whitened right-hand sides of A1 and A2, √w1 x̂ and √w2 ẋ̂ (raveled; heading-free)."""
        if self._y_fixed is None:
            self._y_fixed = ((self.sw1[:, None] * self.pos).ravel(),
                             (self.sw2[:, None] * self.vel).ravel() if self.has_a2 else None)
        return self._y_fixed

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
        out = [(self.sw1[:, None, None] * (_basis_mul(self.basis_sp, xp)
                                           + rot_apply(cs, sn, xb))).reshape(-1, k)]
        if self.has_a2:   # Eq. 13: Ḃ P + ψ̇ R J b
            out.append((self.sw2[:, None, None] * (_basis_mul(self.dbasis_sp, xp) + state.rate[:, None, None]
                                                   * rotj_apply(cs, sn, xb))).reshape(-1, k))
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
        ob = rot_apply(cs, sn, r1, transpose=True)
        op = _basis_mul_t(self.basis_t, r1)
        if self.has_a2:
            r2 = self.sw2[:, None, None] * r[rows["A2"]].reshape(n, 2, k)
            ob += state.rate[:, None, None] * rotj_apply(cs, sn, r2, transpose=True)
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
