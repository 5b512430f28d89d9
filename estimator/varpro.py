"""Variable projection: the derivatives of the inner solution's residual with respect to the
heading spline's control points (Eq. 18), for the outer search (:mod:`estimator.outer`) and the
covariance (:mod:`estimator.uncertainty`).

Under the heading ψ(t) = B_ψ(t) c (Eq. 3) the inner solve (:mod:`estimator.inner`, Eq. 17) gives
θ*(c); the projected residual is r(c) = W (A(c) θ*(c) − y(c)) over the rows A1..A5 (Eqs. 12–16).
A depends on c through R(ψ_i) and ψ̇_i (A1, A2: Eqs. 12, 13), y through the displacements d̂
(A3: Eq. 14). With G = ∂(WA)θ* − ∂(Wy) and the Golub–Pereyra formula, the exact Jacobian is
J = G − WA N⁻¹ (AᵀW G + ∂(WA)ᵀ r), N = AᵀWA: one set of back-substitutions with the factors
already computed for θ*, never a new factorisation.

- :func:`heading_jacobian`: J itself (rows × N_ψ), and optionally ∂θ*/∂c;
- :func:`heading_normal_equations`: JᵀJ and Jᵀr without forming J or G (the Levenberg–Marquardt
  step of the outer loop);
- :func:`heading_gradient`: Jᵀr alone, without an N⁻¹ solve.

Frames and units as in :mod:`estimator.inner`: b-frame soundings (m), ψ in rad, ψ̇ in rad/s;
``basis_psi``/``dbasis_psi`` are the heading basis and its time derivative (1/s) at the soundings.
"""

from __future__ import annotations

import numpy as np

from estimator import inner, structured_compiled


def _rjt_t(cs: np.ndarray, sn: np.ndarray, r: np.ndarray) -> np.ndarray:
    """(R(ψ_i) J)ᵀ r_i for r of shape (n, 2); R J = [[−s, −c], [c, −s]]."""
    return np.column_stack([cs * r[:, 1] - sn * r[:, 0], -cs * r[:, 0] - sn * r[:, 1]])


def _heading_derivatives(problem: inner.InnerProblem, sol: inner.InnerSolution, psi_rad: np.ndarray,
                         rate_rad_s: np.ndarray, basis_psi: np.ndarray, dbasis_psi: np.ndarray,
                         ddisp: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """G = ∂(WA)θ* − ∂(Wy) (rows, N_ψ) and dÃᵀ r = ∂(WA)ᵀ r (unknowns, N_ψ) at θ* (Eqs. 12–14)."""
    n = problem.n
    nc_psi = basis_psi.shape[1]
    rows = sol.rows
    g = np.zeros((sol.residual.size, nc_psi))
    dat_r = np.zeros((2 * n + 2 * problem.n_ctrl, nc_psi))
    cs, sn = np.cos(psi_rad), np.sin(psi_rad)
    b0, b1 = sol.sounding_b_m[:, 0], sol.sounding_b_m[:, 1]
    rb = np.stack([cs * b0 - sn * b1, sn * b0 + cs * b1], axis=1)      # R b
    jrb = np.stack([-rb[:, 1], rb[:, 0]], axis=1)                       # R J b = J R b
    bp = basis_psi[:, None, :]
    dbp = dbasis_psi[:, None, :]
    db = dat_r[: 2 * n].reshape(n, 2, nc_psi)

    if "A1" in rows:
        sw = np.sqrt(np.broadcast_to(problem.w1, (n,)))[:, None]
        # ∂/∂c_j [R(ψ_i) b_i] = B_ψj(t_i) J R b_i  (Eq. 12)
        g[rows["A1"]] = ((sw * jrb)[:, :, None] * bp).reshape(2 * n, nc_psi)
        r1 = sol.residual[rows["A1"]].reshape(n, 2)
        # (∂Ã)ᵀ r at b_i: (sw B_ψj R J)ᵀ r_i = sw B_ψj (R J)ᵀ r_i
        db += (sw * _rjt_t(cs, sn, r1))[:, :, None] * bp
    if "A2" in rows:
        sw = np.sqrt(np.broadcast_to(problem.w2, (n,)))[:, None]
        # ∂/∂c_j [ψ̇ R J b] = Ḃ_ψj R J b − ψ̇ B_ψj R b  (Eq. 13)
        g[rows["A2"]] = ((sw * jrb)[:, :, None] * dbp
                         - (sw * rate_rad_s[:, None] * rb)[:, :, None] * bp).reshape(2 * n, nc_psi)
        r2 = sol.residual[rows["A2"]].reshape(n, 2)
        rt_r = np.stack([cs * r2[:, 0] + sn * r2[:, 1], cs * r2[:, 1] - sn * r2[:, 0]], axis=1)
        db += (sw * _rjt_t(cs, sn, r2))[:, :, None] * dbp - (sw * rate_rad_s[:, None] * rt_r)[:, :, None] * bp
    if "A3" in rows and ddisp is not None:
        sw = np.sqrt(np.broadcast_to(problem.w3, (n - 1,)))[:, None, None]
        g[rows["A3"]] = -(sw * ddisp).reshape(2 * (n - 1), nc_psi)    # Eq. 14: −∂d̂/∂c
    return g, dat_r


def heading_jacobian(problem: inner.InnerProblem, sol: inner.InnerSolution, psi_rad: np.ndarray,
                     rate_rad_s: np.ndarray, basis_psi: np.ndarray, dbasis_psi: np.ndarray,
                     ddisp: np.ndarray | None, return_dtheta: bool = False):
    """Exact Jacobian of the variable-projection residual r(c) = W(A(c)θ*(c) − y(c)) (Eq. 18).

    ``basis_psi``/``dbasis_psi`` (n × N_ψ) are the heading basis and its derivative at the soundings;
    ``ddisp`` (n−1, 2, N_ψ) is ∂d̂/∂c. With G = ∂(WA)θ* − ∂(Wy) and dÃᵀ r, the Golub–Pereyra formula
    gives dr = G − WA N⁻¹ (AᵀW G + ∂(WA)ᵀ r). Returns (rows, N_ψ); with ``return_dtheta`` also
    ∂θ*/∂c = −N⁻¹ (AᵀW G + ∂(WA)ᵀ r) (unknowns, N_ψ; internal order), for the uncertainty.
    """
    g, dat_r = _heading_derivatives(problem, sol, psi_rad, rate_rad_s, basis_psi, dbasis_psi, ddisp)
    # one set of back-substitutions with the factors of θ* (no new factorisation)
    z = sol.solve_normal(sol.apply_matrix_t(g) + dat_r)
    if return_dtheta:
        return g - sol.apply_matrix(z), -z
    return g - sol.apply_matrix(z)


_NONE, _NONE2, _NONE3 = np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2, 0))   # absent objectives' inputs


def _row_weights(w, size: int) -> np.ndarray:
    return np.ascontiguousarray(np.broadcast_to(np.asarray(w, dtype=np.float64), (size,)))


def _dense_bases(problem: inner.InnerProblem) -> tuple[np.ndarray, np.ndarray]:
    """B(t_i) and Ḃ(t_i) (n, N_x) as dense arrays: the structured path's, else built here."""
    st = inner.structure(problem)
    if st is not None:
        return st.basis, st.dbasis
    return problem.basis.toarray(), problem.dbasis.toarray()


def _gram(weight: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Σ_i weight_i a_i a_iᵀ for a of shape (n, k): (k, k)."""
    return a.T @ (weight[:, None] * a)


def heading_normal_equations(problem: inner.InnerProblem, sol: inner.InnerSolution, psi_rad: np.ndarray,
                             rate_rad_s: np.ndarray, basis_psi: np.ndarray, dbasis_psi: np.ndarray,
                             ddisp: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """JᵀJ (N_ψ × N_ψ) and Jᵀr (N_ψ) of the exact variable-projection Jacobian J of
    :func:`heading_jacobian`, without forming J or G (rows × N_ψ).

    With G = ∂(WA)θ* − ∂(Wy), H = AᵀW G, D = ∂(WA)ᵀ r and Z = N⁻¹ (H + D), J = G − WA Z gives
    JᵀJ = GᵀG − HᵀZ − ZᵀH + Zᵀ N Z = GᵀG − HᵀZ + ZᵀD (since N Z = H + D), whose symmetric part is
    GᵀG + sym((D − H)ᵀZ); and Jᵀr = Gᵀr − Zᵀ AᵀW r = Gᵀr, as AᵀW r = 0 at θ* (Eq. 17).

    G's rows are per-sounding 2-vectors times heading-basis rows β_i = B_ψ(t_i), β̇_i = Ḃ_ψ(t_i)
    (s = √w, q = ψ̇_i, R = R(ψ_i), JR = RJ; A1: s1 JRb βᵀ, Eq. 12; A2: s2 (JRb β̇ᵀ − q Rb βᵀ),
    Eq. 13; A3: −s3 ∂d̂/∂c, Eq. 14), so GᵀG, Gᵀr, H and D follow from per-sounding scalars:
    |JRb| = |b|, JRb ⊥ Rb, Rᵀ J R = J; e.g. the b-rows of H are (w1 + w2 q²) J b βᵀ + w2 q b β̇ᵀ
    plus A3's differences. The one N⁻¹ solve has N_ψ columns.
    """
    n = problem.n
    rows = sol.rows
    k = basis_psi.shape[1]
    cs, sn = np.cos(psi_rad), np.sin(psi_rad)
    b = sol.sounding_b_m
    beta, dbeta = basis_psi, dbasis_psi
    # per-sounding 2-vectors: the b-rows of H are hu ⊗ β + hv ⊗ β̇ (+ A3's differences), of D
    # du ⊗ β + dv ⊗ β̇; the P-rows of H are Σ_i B_i ⊗ (p1_i ⊗ β_i) + Ḃ_i ⊗ (p2_i ⊗ β̇_i + p3_i ⊗ β_i);
    # GᵀG = βᵀ diag(gram_weight) β + β̇ᵀ diag(w2 |b|²) β̇ (+ A3). One compiled pass over the soundings
    # (estimator.structured_compiled.normal_terms; NumPy's operations, in order) gives them and the
    # solve's right-hand side H + D, written in place: b-rows, then P-rows
    a1, a2 = "A1" in rows, "A2" in rows
    a3 = "A3" in rows and ddisp is not None
    w1 = _row_weights(problem.w1, n) if a1 else _NONE
    w2 = _row_weights(problem.w2, n) if a2 else _NONE
    w3 = _row_weights(problem.w3, n - 1) if a3 else _NONE
    vec = np.empty((9, n, 2))
    gram_weight = np.empty(n)
    nb = 2 * n
    rhs = np.empty((nb + 2 * problem.n_ctrl, k))
    rhs_b = rhs[:nb].reshape(n, 2, k)
    w3d = np.empty(ddisp.shape) if a3 else _NONE3
    structured_compiled.normal_terms(
        cs, sn, np.ascontiguousarray(b), w1, w2, np.ascontiguousarray(rate_rad_s, dtype=np.float64),
        sol.residual[rows["A1"]].reshape(n, 2) if a1 else _NONE2,
        sol.residual[rows["A2"]].reshape(n, 2) if a2 else _NONE2, a1, a2,
        np.ascontiguousarray(beta), np.ascontiguousarray(dbeta), w3,
        np.ascontiguousarray(ddisp) if a3 else _NONE3, a3, vec, gram_weight, rhs_b, w3d)
    rb, jrb, hu, hv, du, dv, p1, p2, p3 = vec
    gtr = _gtr(problem, sol, rb, jrb, rate_rad_s, beta, dbeta, ddisp)
    gtg = np.zeros((k, k))
    if a2:                                                              # Eq. 13
        gtg += _gram(w2 * (b[:, 0] * b[:, 0] + b[:, 1] * b[:, 1]), dbeta)
    gtg += _gram(gram_weight, beta)
    # P-rows, component e: (B ⊙ p1_e + Ḃ ⊙ p3_e)ᵀ β + (Ḃ ⊙ p2_e)ᵀ β̇, with the dense bases (n, N_x)
    basis, dbasis = _dense_bases(problem)
    xp = rhs[nb:].reshape(-1, 2, k)
    for e in (0, 1):
        xp[:, e] = (basis * p1[:, e:e + 1] + dbasis * p3[:, e:e + 1]).T @ beta
        xp[:, e] += (dbasis * p2[:, e:e + 1]).T @ dbeta
    if a3:                                                              # Eq. 14
        # Aᵀ of G_A3 = −s3 ∂d̂ (in rhs_b above): −w3 ∂d̂ at b_i, +w3 ∂d̂ at b_{i−1}
        flat3 = ddisp.reshape(-1, k)
        gtg += w3d.reshape(flat3.shape).T @ flat3
    z = sol.solve_normal(rhs)
    zb = z[:nb].reshape(n, 2, -1)
    # (D − H)ᵀz from the per-sounding vectors: Σ_i β_i ((du − hu)_i · z_i) + β̇_i ((dv − hv)_i · z_i),
    # less the P-rows' and A3's parts of H
    dh = beta.T @ np.einsum("ie,iej->ij", du - hu, zb) + dbeta.T @ np.einsum("ie,iej->ij", dv - hv, zb)
    dh -= xp.reshape(-1, k).T @ z[nb:]
    if a3:
        dh -= w3d.reshape(-1, k).T @ (zb[:-1] - zb[1:]).reshape(-1, k)
    return gtg + 0.5 * (dh + dh.T), gtr


def _gtr(problem: inner.InnerProblem, sol: inner.InnerSolution, rb: np.ndarray, jrb: np.ndarray,
         rate_rad_s: np.ndarray, beta: np.ndarray, dbeta: np.ndarray, ddisp: np.ndarray | None
         ) -> np.ndarray:
    """Gᵀr = Jᵀr (N_ψ,) from the per-sounding R b_i, J R b_i (n, 2; m) and the residual (Eqs. 12–14)."""
    n, rows = problem.n, sol.rows
    gtr = np.zeros(beta.shape[1])
    if "A1" in rows:                                                    # Eq. 12
        s1 = np.sqrt(np.broadcast_to(np.asarray(problem.w1, dtype=np.float64), (n,)))
        r1 = sol.residual[rows["A1"]].reshape(n, 2)
        gtr += beta.T @ (s1 * np.einsum("ie,ie->i", r1, jrb))
    if "A2" in rows:                                                    # Eq. 13
        s2 = np.sqrt(np.broadcast_to(np.asarray(problem.w2, dtype=np.float64), (n,)))
        r2 = sol.residual[rows["A2"]].reshape(n, 2)
        gtr += (dbeta.T @ (s2 * np.einsum("ie,ie->i", r2, jrb))
                - beta.T @ (s2 * rate_rad_s * np.einsum("ie,ie->i", r2, rb)))
    if "A3" in rows and ddisp is not None:                              # Eq. 14
        s3 = np.sqrt(np.broadcast_to(np.asarray(problem.w3, dtype=np.float64), (n - 1,)))
        gtr -= (s3[:, None] * sol.residual[rows["A3"]].reshape(n - 1, 2)).ravel() \
            @ ddisp.reshape(-1, ddisp.shape[2])
    return gtr


def heading_gradient(problem: inner.InnerProblem, sol: inner.InnerSolution, psi_rad: np.ndarray,
                     rate_rad_s: np.ndarray, basis_psi: np.ndarray, dbasis_psi: np.ndarray,
                     ddisp: np.ndarray | None) -> np.ndarray:
    """Jᵀr (N_ψ,) of :func:`heading_normal_equations` alone (½ ∂‖r‖²/∂c), without its N⁻¹ solve."""
    cs, sn = np.cos(psi_rad), np.sin(psi_rad)
    b0, b1 = sol.sounding_b_m[:, 0], sol.sounding_b_m[:, 1]
    rb = np.column_stack([cs * b0 - sn * b1, sn * b0 + cs * b1])        # R b
    jrb = np.column_stack([-rb[:, 1], rb[:, 0]])                        # J R b
    return _gtr(problem, sol, rb, jrb, rate_rad_s, basis_psi, dbasis_psi, ddisp)
