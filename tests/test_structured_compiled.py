"""The compiled kernels of the structured inner solve (estimator.structured_compiled) against the
NumPy forms they replaced, bit for bit; and the banded substitutions' flush of subnormal results."""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.linalg import solve_triangular

from benchmarks.problems import make_survey
from estimator import banded, inner, method_preset, varpro
from estimator.eq10 import displacements
from estimator.fit import LOOSE_TOLERANCE, _fit, prepare
from estimator.frames import perp
from estimator.variance_passes import PassSummary

# a paper-like loop (every ping a sounding), as tests/test_structured_solve.py's
SYN = make_survey(a_m=600.0, b_m=350.0, standoff_m=30.0, loop_period_s=2150.0, overlap_fraction=0.06,
                  dvl_rate_hz=500 / 2279.0, nav_error_m=5.0, dvl_vel_noise_m_s=0.005, seed=1)
CONFIGS = {"paper": method_preset("paper").replace(sounding_interval_s=0.5 * 2279.0 / 500,
                                                    **{"pairs.source": "track"}),
           "sigma": method_preset("matched").replace(**{"weights.variance_iterations": 0,
                                                         "pairs.source": "track"})}


@pytest.fixture(scope="module", params=sorted(CONFIGS))
def case(request):
    prep = prepare(SYN.survey, CONFIGS[request.param])
    search, obs = prep.search, prep.obs
    c = search.full(2e-4 * (prep.psi_basis.greville_s()[1:] - obs.t_s[0]))
    psi, rate = search.basis_ping @ c, search.dbasis_ping @ c
    disp, ddisp = displacements(obs, psi, rate, "corrected", search._free_ping, search._dfree_ping,
                                integrator=search.integrator, jacobian=search.eq10_jacobian)
    sel = obs.sel
    return SimpleNamespace(prep=prep, search=search, psi=psi, rate=rate, disp=disp, ddisp=ddisp,
                           psi_s=psi[sel], rate_s=rate[sel], st=inner.structure(prep.problem))


@pytest.mark.parametrize("kronecker", [False, True])
def test_the_coupling_built_inside_the_substitution_equals_the_two_steps(case, kronecker):
    st = case.st
    if kronecker:       # M = M_s ⊗ I2 without the (anisotropic) loop pairs, as in the pass without them
        free = dataclasses.replace(case.prep.problem,
                                   objectives=tuple(o for o in case.prep.problem.objectives if o != "A4"))
        st = inner.structure(free)
        assert st.kronecker
    heading = st.factor(case.psi_s, case.rate_s, case.disp, kronecker=kronecker)
    if kronecker:
        assert np.array_equal(heading.fs, banded.forward(heading.chol_s, heading._coupling_s()))
    else:
        assert np.array_equal(heading.fw, banded.forward(heading.chol, heading._coupling()))


def test_the_eq10_jacobian_product_equals_scipys(case):
    search, obs = case.search, case.prep.obs
    c, s = np.cos(-case.psi), np.sin(-case.psi)
    rw = np.column_stack([c * obs.neg_u_ned_ping[:, 0] - s * obs.neg_u_ned_ping[:, 1],
                          s * obs.neg_u_ned_ping[:, 0] + c * obs.neg_u_ned_ping[:, 1]])
    rg = np.column_stack([c * obs.range_ned_ping[:, 0] - s * obs.range_ned_ping[:, 1],
                          s * obs.range_ned_ping[:, 0] + c * obs.range_ned_ping[:, 1]])
    a, jrg = -perp(rw) + case.rate[:, None] * rg, perp(rg)
    jac = search.eq10_jacobian
    assert np.array_equal(jac(a, jrg).reshape(jac.shape[0], -1), jac.sparse(a, jrg) @ jac.stacked)
    # the search's compiled per-ping pass (d̂ and ∂d̂/∂c) against the NumPy forms
    d_numpy, _ = displacements(obs, case.psi, case.rate, "corrected", integrator=search.integrator)
    assert np.array_equal(case.disp, d_numpy)
    assert np.array_equal(case.ddisp, jac(a, jrg))


def _normal_equations_numpy(problem, sol, psi_rad, rate_rad_s, basis_psi, dbasis_psi, ddisp):
    """estimator.varpro.heading_normal_equations as it was in NumPy (bc72c59): the oracle."""
    n = problem.n
    rows = sol.rows
    k = basis_psi.shape[1]
    cs, sn = np.cos(psi_rad), np.sin(psi_rad)
    b = sol.sounding_b_m
    b0, b1 = b[:, 0], b[:, 1]
    rb = np.column_stack([cs * b0 - sn * b1, sn * b0 + cs * b1])        # R b
    jrb = np.column_stack([-rb[:, 1], rb[:, 0]])                        # J R b = R J b
    jb = np.column_stack([-b1, b0])                                     # J b
    bb = b0 * b0 + b1 * b1                                              # |b|² = |J R b|²
    beta, dbeta = basis_psi, dbasis_psi
    gtr = varpro._gtr(problem, sol, rb, jrb, rate_rad_s, beta, dbeta, ddisp)
    # per-sounding 2-vectors: the b-rows of H are hu ⊗ β + hv ⊗ β̇ (+ A3's differences), of D
    # du ⊗ β + dv ⊗ β̇; the P-rows of H are Σ_i B_i ⊗ (p1_i ⊗ β_i) + Ḃ_i ⊗ (p2_i ⊗ β̇_i + p3_i ⊗ β_i)
    hu = np.zeros((n, 2))
    hv, du, dv, p1, p2, p3 = hu.copy(), hu.copy(), hu.copy(), hu.copy(), hu.copy(), hu.copy()
    gram_weight = np.zeros(n)                 # GᵀG = βᵀ diag(.) β + β̇ᵀ diag(w2 |b|²) β̇ (+ A3)
    gtg = np.zeros((k, k))
    if "A1" in rows:                                                    # Eq. 12
        w1 = np.broadcast_to(np.asarray(problem.w1, dtype=np.float64), (n,))
        r1 = sol.residual[rows["A1"]].reshape(n, 2)
        hu += w1[:, None] * jb
        du += np.sqrt(w1)[:, None] * varpro._rjt_t(cs, sn, r1)
        p1 = w1[:, None] * jrb
        gram_weight += w1 * bb
    if "A2" in rows:                                                    # Eq. 13
        w2 = np.broadcast_to(np.asarray(problem.w2, dtype=np.float64), (n,))
        s2 = np.sqrt(w2)
        q = rate_rad_s
        r2 = sol.residual[rows["A2"]].reshape(n, 2)
        hu += (w2 * q * q)[:, None] * jb
        hv = (w2 * q)[:, None] * b
        rt_r2 = np.column_stack([cs * r2[:, 0] + sn * r2[:, 1], cs * r2[:, 1] - sn * r2[:, 0]])  # Rᵀ r
        du -= (s2 * q)[:, None] * rt_r2
        dv = s2[:, None] * varpro._rjt_t(cs, sn, r2)
        p2 = w2[:, None] * jrb
        p3 = -(w2 * q)[:, None] * rb
        gram_weight += w2 * q * q * bb
        gtg += varpro._gram(w2 * bb, dbeta)
    gtg += varpro._gram(gram_weight, beta)
    # the solve's right-hand side H + D, written in place: b-rows, then P-rows
    nb = 2 * n
    rhs = np.empty((nb + 2 * problem.n_ctrl, k))
    rhs_b = rhs[:nb].reshape(n, 2, k)
    np.multiply((hu + du)[:, :, None], beta[:, None, :], out=rhs_b)
    rhs_b += (hv + dv)[:, :, None] * dbeta[:, None, :]
    # P-rows, component e: (B ⊙ p1_e + Ḃ ⊙ p3_e)ᵀ β + (Ḃ ⊙ p2_e)ᵀ β̇, with the dense bases (n, N_x)
    basis, dbasis = varpro._dense_bases(problem)
    xp = rhs[nb:].reshape(-1, 2, k)
    for e in (0, 1):
        xp[:, e] = (basis * p1[:, e:e + 1] + dbasis * p3[:, e:e + 1]).T @ beta
        xp[:, e] += (dbasis * p2[:, e:e + 1]).T @ dbeta
    a3 = "A3" in rows and ddisp is not None
    if a3:                                                              # Eq. 14
        w3 = np.broadcast_to(np.asarray(problem.w3, dtype=np.float64), (n - 1,))
        w3d = w3[:, None, None] * ddisp
        rhs_b[1:] -= w3d                # Aᵀ of G_A3 = −s3 ∂d̂: −w3 ∂d̂ at b_i, +w3 ∂d̂ at b_{i−1}
        rhs_b[:-1] += w3d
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


def test_the_normal_equations_equal_the_numpy_form(case):
    search = case.search
    problem = case.prep.problem
    for drop in ((), ("A3",), ("A1",)):     # all objectives; without A3 (no ∂d̂); without A1
        p = dataclasses.replace(problem, objectives=tuple(o for o in problem.objectives if o not in drop))
        sol = inner.solve(p, case.psi_s, case.rate_s, case.disp, refine=False)
        args = (p, sol, case.psi_s, case.rate_s, search._free_sel, search._dfree_sel, case.ddisp)
        for new, old in zip(varpro.heading_normal_equations(*args), _normal_equations_numpy(*args),
                            strict=True):
            assert np.array_equal(new, old), drop


def test_a_decaying_substitution_flushes_subnormals_and_keeps_the_rest():
    # L = I − 0.05 (shift): L⁻¹ e_0 = (0.05^i), below the normal range (2.2e-308) from i ≈ 237 on
    m, u = 400, 1
    lower = np.zeros((u + 1, m))
    lower[0], lower[1, :-1] = 1.0, -0.05
    dense = np.diag(lower[0]) + np.diag(lower[1, :-1], -1)
    b = np.zeros((m, 3))
    b[0] = 1.0, 2.0, -3.0
    exact = solve_triangular(dense, b, lower=True)               # LAPACK keeps the subnormals
    tiny = (exact != 0) & (np.abs(exact) < banded.TINY)
    assert tiny.any()                                            # the case this test is about
    for x in (banded.forward(lower, b), banded.forward(lower, b[:, 0])[:, None]):
        normal = np.abs(exact[:, :x.shape[1]]) >= banded.TINY
        assert not ((x != 0) & (np.abs(x) < banded.TINY)).any()
        # each entry is a product of i factors 0.05: its rounding grows like i ulp (i ≤ 400)
        np.testing.assert_allclose(x[normal], exact[:, :x.shape[1]][normal], rtol=400 * 2.3e-16)
        assert np.all(x[~normal] == 0) and np.all(np.abs(exact[:, :x.shape[1]][~normal]) < banded.TINY)
    back = banded.backward(lower, b[::-1].copy())
    assert not ((back != 0) & (np.abs(back) < banded.TINY)).any()


def test_a_variance_pass_summary_carries_what_the_estimate_would():
    # a summary's searches stop at LOOSE_TOLERANCE, as this config's fit does (its tolerance is
    # that), and its solution goes without the refinement step, which moves θ by < 2e-8 m and the
    # costs by < 1e-14 relative (estimator.inner.solve): the tolerances below hold that with margin
    config = method_preset("matched").replace(**{"weights.variance_iterations": 0, "pairs.source": "track",
                                                 "uncertainty.covariance": False,
                                                 "search.tolerance": LOOSE_TOLERANCE})
    est, _ = _fit(SYN.survey, config, None, None, None)
    summary, _ = _fit(SYN.survey, config, None, None, None, summary=True)
    assert isinstance(summary, PassSummary)
    assert summary.n == est.n and summary.costs.keys() == est.costs.keys()
    # the total cost moves by second order in θ's change (< 1e-14), each objective's by first order
    # (≈ 2e-11 relative here): what the next pass's σ̂ reads from them moves by half that
    # (an objective with next to no cost, to ~1e-12 of the total)
    total = sum(est.costs.values())
    np.testing.assert_allclose(sum(summary.costs.values()), total, rtol=1e-12)
    for name, cost in est.costs.items():
        np.testing.assert_allclose(summary.costs[name], cost, rtol=1e-9, atol=1e-12 * total)
    np.testing.assert_allclose(summary.position_control_m, est.position_control_m, rtol=0, atol=1e-7)
    assert summary.diagnostics["sigmas"] == est.diagnostics["sigmas"]
    # the correlation time is smooth in the residuals, which move by ~1e-8 of their size
    np.testing.assert_allclose(summary.diagnostics["dvl_correlation_s"], est.diagnostics["dvl_correlation_s"],
                               rtol=1e-6)


def test_the_variance_passes_search_the_pairs_once():
    from estimator.fit import fit
    from estimator.pairs.sources import track_pairs

    calls = []

    def counted(survey, obs, config, given):
        calls.append(config)
        return track_pairs(survey, obs, config, given)

    config = method_preset("matched").replace(**{"pairs.source": "track", "uncertainty.covariance": False})
    est = fit(SYN.survey, config, pair_source=counted)
    assert len(calls) == 1 and est.diagnostics["variance_iterations"] == 2
