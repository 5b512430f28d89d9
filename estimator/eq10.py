"""The corrected Eq. 10: the b-frame displacement between consecutive soundings, written once.

Frames: ``I`` = NED (m), ``v`` = vehicle FRD, ``b`` = iceberg frame (z down); the model is planar, so
every vector here is its horizontal (north, east) part. ``R_bI = R(−ψ)`` and ``J = [[0, −1], [1, 0]]``
(``dR/dψ = J R``). With ``w = R_Iv (−u)`` (the DVL velocity, negated: the ice past the vehicle) and
``g = R_Iv r`` (the range vector to the ensonified point) at every DVL ping (``Observations``), the
displacement of the ensonified point in b over a sounding interval (t_{i−1}, t_i] is (docs/method.md):

    d̂_i = ∫ q dt + R_bI g(t_i) − R_bI g(t_{i−1}),     q = R_bI w + ψ̇ J R_bI g

the integral of the vehicle's b-frame velocity (the rotation of the frame included: the ψ̇ J term,
the correction to the paper's printed form) plus the change of the lever arm R_bI g.
``eq10="literal"`` is the paper's printed form, ``d̂_i = R_bv(t_{i−1}) (d_v − r_{i−1}) + R_bv(t_i) r_i``
with ``d_v = ∫ (−u) dt`` in v components (its v-frame part comes with the observations).

- :func:`integrand`: q and the lever R_bI g, componentwise (it broadcasts: one heading, or a grid
  of trial headings at once); :func:`integrand_rows` the same for (m, 2) rows. Every user of the
  corrected Eq. 10 (the outer search, the DVL tracks of the loop-closure search, the ICP source's
  vehicle track) takes q from here; its compiled twin, for a grid of constant rates, is
  :func:`estimator.eq10_compiled.constant_rate_tracks`, operation for operation the same.
- :func:`segment_integrator`: the interval integrals ∫ q dt over the sounding intervals as one
  sparse operator (composite Simpson), built once per survey.
- :func:`displacements`: d̂ (n−1, 2), m, under a heading sampled at the pings, and ∂d̂/∂c for the
  heading control points c; :class:`Eq10Jacobian` the latter as one sparse product.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from scipy.integrate import cumulative_simpson

from estimator import structured_compiled
from estimator.frames import perp, rotate

if TYPE_CHECKING:
    from estimator.observations import Observations


def integrand(c, s, wx, wy, gx, gy, rate):
    """The corrected Eq. 10 integrand, componentwise: with ``c, s`` = cos, sin of −ψ (R_bI = R(−ψ)),
    ``w = R_Iv (−u)`` (m/s) and ``g = R_Iv r`` (m) in I and the heading rate ``rate`` = ψ̇ (rad/s),
    returns ((R_bI w)_x, (R_bI w)_y), ((R_bI g)_x, (R_bI g)_y) and (q_x, q_y) with
    ``q = R_bI w + ψ̇ J R_bI g`` (m/s). Arrays broadcast (one heading at m pings, or (m, g) for g
    trial headings); the arithmetic, in this order, is the one every form of Eq. 10 shares."""
    rwx, rwy = c * wx - s * wy, s * wx + c * wy         # R_bI R_Iv (−u)
    rgx, rgy = c * gx - s * gy, s * gx + c * gy         # R_bI R_Iv r: the lever arm
    return (rwx, rwy), (rgx, rgy), (rwx + rate * -rgy, rwy + rate * rgx)   # + ψ̇ J R_bI R_Iv r


def integrand_rows(c: np.ndarray, s: np.ndarray, w: np.ndarray, g: np.ndarray, rate
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`integrand` for rows: ``w``, ``g`` (m, 2) in I, ``c, s`` (m,) of −ψ and ``rate`` (m,)
    or a scalar, rad/s. Returns R_bI w, R_bI g and q, each (m, 2)."""
    rate = np.asarray(rate)
    rate = rate[:, None] if rate.ndim else rate
    (rwx, rwy), (rgx, rgy), (qx, qy) = integrand(c[:, None], s[:, None], w[:, :1], w[:, 1:],
                                                 g[:, :1], g[:, 1:], rate)
    return np.hstack([rwx, rwy]), np.hstack([rgx, rgy]), np.hstack([qx, qy])


def segment_integrator(obs: Observations) -> sp.csr_array | None:
    """The linear map from an integrand sampled at the m pings to its integrals over the n−1
    sounding intervals (t_{i−1}, t_i] (Eq. 10), as a sparse (n−1, m) matrix.

    Its weights are those of :func:`scipy.integrate.cumulative_simpson` with unequal intervals
    (composite Simpson: interval k of ``[t_k, t_{k+1}]`` from the three points k, k+1, k+2 when k is
    even and not the last, else from k−1, k, k+1), so ``S @ q`` equals the differences of that
    cumulative integral at the soundings. It depends only on the ping times: build it once and
    reuse it for every heading. None when there are fewer than 3 pings (trapezoid case).
    """
    t = obs.t_ping_s
    m = t.size
    if m < 3:
        return None
    dx = np.diff(t)
    k = np.arange(m - 1)
    fwd = (k % 2 == 0) & (k < m - 2)
    # h1 rule (forward): points k, k+1, k+2 with x21 = dx_k, x32 = dx_{k+1}
    # h2 rule (backward): points k+1, k, k−1 with x21 = dx_k, x32 = dx_{k−1}
    x21 = dx
    x32 = np.where(fwd, dx[np.minimum(k + 1, m - 2)], dx[np.maximum(k - 1, 0)])
    x31 = x21 + x32
    r31, r32 = x21 / x31, x21 / x32
    c1 = x21 / 6 * (3 - r31)
    c2 = x21 / 6 * (3 + r31 * r32 + r31)
    c3 = x21 / 6 * (-r31 * r32)
    p1 = np.where(fwd, k, k + 1)
    p2 = np.where(fwd, k + 1, k)
    p3 = np.where(fwd, k + 2, k - 1)
    seg = np.searchsorted(obs.sel, k, side="right") - 1          # interval k lies in sounding gap seg
    rows = np.concatenate([seg, seg, seg])
    cols = np.concatenate([p1, p2, p3])
    vals = np.concatenate([c1, c2, c3])
    return sp.csr_array((vals, (rows, cols)), shape=(obs.n - 1, m))


class Eq10Jacobian:
    """∂d̂/∂c of the corrected Eq. 10 (n−1, 2, N) as one sparse product, for a heading basis fixed
    per search (built once, used for every heading).

    With S the interval integrator (:func:`segment_integrator`), Δ the difference at consecutive
    soundings (Δx)_i = x_{sel[i+1]} − x_{sel[i]}, and per ping a = −J R w + ψ̇ R g and J R g
    (R = R_bI R_Iv, w = −u, g = r), component e of ∂d̂/∂c is

        S (a_e ⊙ B_ψ) + S ((JRg)_e ⊙ Ḃ_ψ) − Δ ((JRg)_e ⊙ B_ψ)

    (the integral's and the lever arms' parts). With Z = [B_ψ; Ḃ_ψ] (2m, N) at the pings this is
    K Z, K (2(n−1), 2m) sparse with rows interleaved (i, e): its pattern and fixed coefficients are
    built here, and a heading only scales K's entries by the per-ping a_e and (JRg)_e.
    """

    def __init__(self, obs: Observations, integrator: sp.csr_array, basis_ping: np.ndarray,
                 dbasis_ping: np.ndarray) -> None:
        m, sel = obs.t_ping_s.size, obs.sel
        s = sp.csr_array(integrator)
        s.sort_indices()
        n1 = s.shape[0]
        count = np.diff(s.indptr)                           # entries of S in each row i
        # row 2i + e of K: S's row i at columns c (V index e m + c), then at columns m + c
        # (V index 2m + e m + c), then −Δ: −1 at sel[i+1] and +1 at sel[i] (V index 2m + e m + sel)
        self.indptr = np.concatenate([[0], np.cumsum(np.repeat(2 * count + 2, 2))]).astype(np.int32)
        nnz = int(self.indptr[-1])
        self.indices = np.empty(nnz, dtype=np.int32)
        self.coef = np.empty(nnz)
        self.src = np.empty(nnz, dtype=np.int64)
        s_row = np.repeat(np.arange(n1), count)             # the row of each entry of S
        within = np.arange(s.indices.size) - s.indptr[s_row]
        for e in (0, 1):
            start = self.indptr[2 * np.arange(n1) + e]      # where row 2i + e begins
            left = start[s_row] + within
            right = left + count[s_row]
            lever = start + 2 * count
            for dest, col, value, v_index in (
                    (left, s.indices, s.data, e * m + s.indices),
                    (right, m + s.indices, s.data, 2 * m + e * m + s.indices),
                    (lever, sel[1:], -1.0, 2 * m + e * m + sel[1:]),
                    (lever + 1, sel[:-1], 1.0, 2 * m + e * m + sel[:-1])):
                self.indices[dest], self.coef[dest], self.src[dest] = col, value, v_index
        self.shape = (2 * n1, 2 * m)
        self.stacked = np.ascontiguousarray(np.vstack([basis_ping, dbasis_ping]))   # Z

    def __call__(self, a: np.ndarray, jrg: np.ndarray) -> np.ndarray:
        """∂d̂/∂c (n−1, 2, N) for a, J R g (m, 2) at the pings."""
        return self.of_values(np.concatenate([a.T.ravel(), jrg.T.ravel()]))

    def of_values(self, values: np.ndarray) -> np.ndarray:
        """∂d̂/∂c (n−1, 2, N) for the per-ping values [a_x, a_y, (JRg)_x, (JRg)_y] (4m,)."""
        out = np.empty((self.shape[0], self.stacked.shape[1]))
        # K's values formed on the fly (no CSR built per heading); SciPy's product, bit for bit
        structured_compiled.sparse_product(self.indptr, self.indices, self.coef, self.src, values,
                                           self.stacked, out)
        return out.reshape(-1, 2, self.stacked.shape[1])

    def sparse(self, a: np.ndarray, jrg: np.ndarray) -> sp.csr_array:
        """K itself (2(n−1), 2m) for a, J R g (m, 2): the NumPy/SciPy form of :meth:`__call__`."""
        values = np.concatenate([a.T.ravel(), jrg.T.ravel()])
        return sp.csr_array((self.coef * values[self.src], self.indices, self.indptr), shape=self.shape)


def displacements(obs: Observations, psi_ping: np.ndarray, rate_ping: np.ndarray, eq10: str,
                  basis_ping: np.ndarray | None = None,
                  dbasis_ping: np.ndarray | None = None,
                  integrator: sp.csr_array | None = None,
                  jacobian: Eq10Jacobian | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """b-frame displacements ``d̂_i`` (n−1, 2) under the heading sampled at the pings (Eq. 10).

    With ``basis_ping`` / ``dbasis_ping`` (m, N_ψ: heading basis and its time derivative at the
    pings) also returns ``∂d̂/∂c`` of shape (n−1, 2, N_ψ) for the heading control points ``c``.
    ``integrator`` is :func:`segment_integrator` of ``obs`` (pass it to avoid rebuilding it per
    heading); without it the cumulative Simpson integral is taken directly. ``jacobian``: an
    :class:`Eq10Jacobian` of these bases and that integrator, which then gives ``∂d̂/∂c`` (corrected
    Eq. 10) in one sparse product.
    """
    sel = obs.sel
    g = obs.range_ned_ping
    want_jac = basis_ping is not None
    if eq10 == "literal":
        # Eq. 10 as printed: R_bv(t_{i−1})(d_v − r_{i−1}) + R_bv(t_i) r_i
        psi0, psi1 = psi_ping[sel[:-1]], psi_ping[sel[1:]]
        a = rotate(-psi0, obs.literal_h)
        b = rotate(-psi1, g[sel[1:]])
        d = a + b
        if not want_jac:
            return d, None
        # d/dψ R(−ψ) x = −J R(−ψ) x
        jac = (-perp(a)[:, :, None] * basis_ping[sel[:-1]][:, None, :]
               - perp(b)[:, :, None] * basis_ping[sel[1:]][:, None, :])
        return d, jac
    # corrected Eq. 10: integrand R_bI R_Iv (−u) + ψ̇ J R_bI R_Iv r at every ping
    neg_psi = -psi_ping
    c, s = np.cos(neg_psi), np.sin(neg_psi)
    if want_jac and jacobian is not None and integrator is not None:
        # the search's path: q, the lever and ∂d̂/∂c's per-ping values in one compiled pass
        m = c.size
        q, rg, values = np.empty((m, 2)), np.empty((m, 2)), np.empty(4 * m)
        structured_compiled.eq10_pings(c, s, np.ascontiguousarray(obs.neg_u_ned_ping),
                                       np.ascontiguousarray(g),
                                       np.ascontiguousarray(rate_ping, dtype=np.float64), q, rg, values)
        lever = rg[sel]
        return integrator @ q + lever[1:] - lever[:-1], jacobian.of_values(values)
    rw, rg, q = integrand_rows(c, s, obs.neg_u_ned_ping, g, rate_ping)
    jrg = perp(rg)
    lever = rg[sel]
    if integrator is None and obs.t_ping_s.size >= 3:
        integrator = segment_integrator(obs)

    def integrate(f: np.ndarray) -> np.ndarray:
        """∫ f dt over each sounding interval (rows), f sampled at the pings."""
        if integrator is not None:
            return integrator @ f
        cum = cumulative_simpson(f, x=obs.t_ping_s, axis=0, initial=0.0)
        return cum[sel[1:]] - cum[sel[:-1]]

    d = integrate(q) + lever[1:] - lever[:-1]
    if not want_jac:
        return d, None
    # ∂q/∂c_j = B_j (−J R w + ψ̇ R g) + Ḃ_j J R g
    a = -perp(rw) + rate_ping[:, None] * rg
    if jacobian is not None:
        return d, jacobian(a, jrg)
    dq = a[:, :, None] * basis_ping[:, None, :] + jrg[:, :, None] * dbasis_ping[:, None, :]
    m, _, nc = dq.shape
    dint = integrate(dq.reshape(m, 2 * nc)).reshape(-1, 2, nc)
    dlever = -jrg[sel][:, :, None] * basis_ping[sel][:, None, :]
    jac = dint + dlever[1:] - dlever[:-1]
    return d, jac
