"""GTSAM solving the same cost (Eq. 1) jointly, against our variable projection (optional extra ``bench``).

    pip install -e '.[bench]'
    python -m benchmarks.gtsam_joint [--sizes 500 11400]

The factor graph has one vector variable for the free heading control points c (the first is pinned at
0, as in :mod:`estimator.outer`), one for the position control points P (I frame, m) and one 2-vector
per sounding b_i (b frame, m). Its factors are Python ``gtsam.CustomFactor`` s with exactly our
whitened residuals and their analytic Jacobians:

- per sounding, A1 and A2 (Eqs. 12, 13): √w1 (B_i P + R(ψ_i) b_i − x̂_i), √w2 (Ḃ_i P + ψ̇_i R J b_i − ẋ̂_i);
- per interval, A3 (Eq. 14): √w3 (b_i − b_{i−1} − d̂_i(c)), with d̂ from Eq. 10 under the heading c;
- per loop-closure pair, A4 (Eq. 15, interpolated form, with the pair's whitening);
- A5 (Eq. 16), √w5 Σ b_i. A factor on all n soundings would make the elimination dense, so the sum is
  carried by a chain of auxiliary 2-vectors s_i = s_{i−1} + b_i with stiff factors
  (σ = ``CHAIN_SIGMA_M`` = 1e-3 m), and √w5 s_n. That chain adds a negligible cost; the costs
  compared below are both *our* Eq. 1 evaluated at each method's solution (for GTSAM: θ and c as
  GTSAM returned them, no re-projection).

Both start from the same heading (the constant-rate loop-closure heading the fit uses) on the same
inner problem (same pairs and weights). GTSAM also starts from P = 0 and b_i = R(ψ_i)ᵀ x̂_i. Ours is
:func:`estimator.outer.varpro` on that heading search. Times are wall-clock seconds on this machine.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

# σ of the A5 sum chain's factors, m. Stiffer chains (1e-7 m) make GTSAM's Cholesky fail on the first
# LM step (0 iterations); at 1e-3 m the chain changes Eq. 1 at the optimum by < 1e-12 relative.
CHAIN_SIGMA_M = 1e-3


def _problem(n: int):
    from benchmarks.fit_scaling import scenario
    from estimator.fit import prepare

    syn, config = scenario(n)
    obs, _, psi_basis, loop, _, problem, search, _ = prepare(syn.survey, config)
    c0 = loop.rate_rad_s * (psi_basis.greville_s()[1:] - obs.t_s[0])
    return config, obs, problem, search, c0


def our_cost(problem, search, c_free: np.ndarray, b: np.ndarray, p: np.ndarray) -> float:
    """Eq. 1 at (c, P, b) — not minimised over θ — with our whitened operator."""
    sol, _ = search.evaluate(c_free)      # the heading's operator and right-hand side
    x = np.concatenate([b.ravel(), p.ravel()])
    r = sol.apply_matrix(x) - sol.system.heading.stacked_y()
    return float(r @ r)


def gtsam_solve(problem, search, obs, c0: np.ndarray, max_iterations: int = 100):
    import gtsam

    from estimator.observations import displacements

    n, nc = problem.n, problem.n_ctrl
    bp_all, dbp_all = search.basis_ping, search.dbasis_ping
    sel = obs.sel
    bpsi, dbpsi = bp_all[sel], dbp_all[sel]                 # heading basis at the soundings
    basis, dbasis = problem.basis.toarray(), problem.dbasis.toarray()
    sw1 = np.sqrt(np.broadcast_to(problem.w1, (n,)))
    sw2 = np.sqrt(np.broadcast_to(problem.w2, (n,)))
    sw3 = np.sqrt(np.broadcast_to(problem.w3, (n - 1,)))
    cache: dict = {}

    def heading(c_free: np.ndarray):
        """ψ_i, ψ̇_i at the soundings and d̂, ∂d̂/∂c under c (Eqs. 3, 10), cached per c."""
        key = c_free.tobytes()
        if cache.get("key") != key:
            c = np.concatenate([[0.0], c_free])
            psi_p, rate_p = bp_all @ c, dbp_all @ c
            d, dd = displacements(obs, psi_p, rate_p, "corrected", bp_all, dbp_all,
                                  integrator=search.integrator)
            cache.update(key=key, psi=psi_p[sel], rate=rate_p[sel], d=d, dd=dd[:, :, 1:])
        return cache

    jmat = np.array([[0.0, -1.0], [1.0, 0.0]])
    kc, kp = 0, 1

    def kb(i):
        return 2 + i

    def ks(i):
        return 2 + n + i

    unit2, unit4 = gtsam.noiseModel.Unit.Create(2), gtsam.noiseModel.Unit.Create(4)
    stiff = gtsam.noiseModel.Isotropic.Sigma(2, CHAIN_SIGMA_M)
    graph = gtsam.NonlinearFactorGraph()

    def inertial(i):
        kron_b = np.kron(basis[i], np.eye(2))
        kron_db = np.kron(dbasis[i], np.eye(2))

        def err(this, v, jac):
            h = heading(v.atVector(kc))
            p, b = v.atVector(kp), v.atVector(kb(i))
            ps, rt = h["psi"][i], h["rate"][i]
            cs, sn = np.cos(ps), np.sin(ps)
            rot = np.array([[cs, -sn], [sn, cs]])
            rb = rot @ b
            jrb = jmat @ rb
            e1 = sw1[i] * (kron_b @ p + rb - problem.pos_ned_m[i])            # Eq. 12
            e2 = sw2[i] * (kron_db @ p + rt * jrb - problem.vel_ned_m_s[i])   # Eq. 13
            if jac is not None:
                b1, db1 = bpsi[i, 1:], dbpsi[i, 1:]
                jac[0] = np.vstack([sw1[i] * np.outer(jrb, b1),
                                    sw2[i] * (np.outer(jrb, db1) - rt * np.outer(rb, b1))])
                jac[1] = np.vstack([sw1[i] * kron_b, sw2[i] * kron_db])
                jac[2] = np.vstack([sw1[i] * rot, sw2[i] * rt * rot @ jmat])
            return np.concatenate([e1, e2])
        return gtsam.CustomFactor(unit4, [kc, kp, kb(i)], err)

    def interval(i):   # i = 1..n−1, Eq. 14
        def err(this, v, jac):
            h = heading(v.atVector(kc))
            e = sw3[i - 1] * (v.atVector(kb(i)) - v.atVector(kb(i - 1)) - h["d"][i - 1])
            if jac is not None:
                jac[0] = -sw3[i - 1] * h["dd"][i - 1]
                jac[1] = -sw3[i - 1] * np.eye(2)
                jac[2] = sw3[i - 1] * np.eye(2)
            return e
        return gtsam.CustomFactor(unit2, [kc, kb(i - 1), kb(i)], err)

    def pair(q):       # Eq. 15
        k, j, a = int(problem.pair_k[q]), int(problem.pair_j[q]), float(problem.pair_alpha[q])
        lw = (np.sqrt(problem.w4) * np.eye(2) if problem.pair_whiten is None else problem.pair_whiten[q])

        def err(this, v, jac):
            e = lw @ (v.atVector(kb(k)) - (1 - a) * v.atVector(kb(j)) - a * v.atVector(kb(j + 1)))
            if jac is not None:
                jac[0], jac[1], jac[2] = lw, -(1 - a) * lw, -a * lw
            return e
        return gtsam.CustomFactor(unit2, [kb(k), kb(j), kb(j + 1)], err)

    def chain(i):      # s_i − s_{i−1} − b_i = 0 (stiff), carries Σ b for A5
        if i == 0:
            def err0(this, v, jac):
                if jac is not None:
                    jac[0], jac[1] = np.eye(2), -np.eye(2)
                return v.atVector(ks(0)) - v.atVector(kb(0))
            return gtsam.CustomFactor(stiff, [ks(0), kb(0)], err0)

        def err(this, v, jac):
            if jac is not None:
                jac[0], jac[1], jac[2] = np.eye(2), -np.eye(2), -np.eye(2)
            return v.atVector(ks(i)) - v.atVector(ks(i - 1)) - v.atVector(kb(i))
        return gtsam.CustomFactor(stiff, [ks(i), ks(i - 1), kb(i)], err)

    start = time.perf_counter()
    objectives = problem.objectives
    for i in range(n):
        graph.add(inertial(i))
    if "A3" in objectives:
        for i in range(1, n):
            graph.add(interval(i))
    if "A4" in objectives:
        for q in range(problem.pair_k.size):
            graph.add(pair(q))
    if "A5" in objectives:
        for i in range(n):
            graph.add(chain(i))
        sw5 = float(np.sqrt(problem.w5))

        def err5(this, v, jac):
            if jac is not None:
                jac[0] = sw5 * np.eye(2)
            return sw5 * v.atVector(ks(n - 1))
        graph.add(gtsam.CustomFactor(unit2, [ks(n - 1)], err5))
    values = gtsam.Values()
    values.insert(kc, np.asarray(c0, dtype=float))
    values.insert(kp, np.zeros(2 * nc))
    h0 = heading(np.asarray(c0, dtype=float))
    cs, sn = np.cos(h0["psi"]), np.sin(h0["psi"])
    x = problem.pos_ned_m
    b0 = np.stack([cs * x[:, 0] + sn * x[:, 1], -sn * x[:, 0] + cs * x[:, 1]], axis=1)   # R(ψ)ᵀ x̂
    for i in range(n):
        values.insert(kb(i), b0[i])
    sums = np.cumsum(b0, axis=0)
    for i in range(n):
        values.insert(ks(i), sums[i])
    t_build = time.perf_counter() - start
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    params.setRelativeErrorTol(1e-14)
    params.setAbsoluteErrorTol(0.0)
    start = time.perf_counter()
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    result = optimizer.optimize()
    t_opt = time.perf_counter() - start
    c = result.atVector(kc)
    p = result.atVector(kp).reshape(nc, 2)
    b = np.stack([result.atVector(kb(i)) for i in range(n)])
    return {"c": c, "p": p, "b": b, "build_s": t_build, "optimize_s": t_opt,
            "iterations": optimizer.iterations(), "graph_cost": 2.0 * graph.error(result)}


def compare(n: int, tol: float) -> dict:
    from estimator import inner, outer

    config, obs, problem, search, c0 = _problem(n)
    fresh = outer.HeadingSearch(obs=obs, problem=problem, basis=search.basis, eq10=config.eq10)
    start = time.perf_counter()
    res = outer.varpro(fresh, c0, tol, config.outer_max_iterations)
    t_ours = time.perf_counter() - start
    ours = fresh.evaluate(res.c_free)[0]
    g = gtsam_solve(problem, search, obs, c0)
    j_gtsam = our_cost(problem, search, g["c"], g["b"], g["p"])
    j_proj = inner.solve(problem, *_heading_args(search, obs, g["c"])).total_cost
    return {"n": n, "ours_s": t_ours, "ours_cost": ours.total_cost, "factorisations": fresh.inner_solves,
            "ours_iterations": res.iterations, "gtsam_build_s": g["build_s"], "gtsam_s": g["optimize_s"],
            "gtsam_iterations": g["iterations"], "gtsam_cost": j_gtsam, "gtsam_graph_cost": g["graph_cost"],
            "gtsam_projected_cost": j_proj}


def _heading_args(search, obs, c_free):
    from estimator.observations import displacements

    c = search.full(c_free)
    psi_p, rate_p = search.basis_ping @ c, search.dbasis_ping @ c
    d, _ = displacements(obs, psi_p, rate_p, "corrected", integrator=search.integrator)
    return psi_p[obs.sel], rate_p[obs.sel], d


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.gtsam_joint", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[500, 11400])
    parser.add_argument("--tol", type=float, default=1e-12, help="our varpro ftol/xtol/gtol")
    args = parser.parse_args(argv)
    try:
        import gtsam  # noqa: F401
    except ImportError as exc:
        print(f"gtsam is not installed ({exc}); pip install -e '.[bench]'")
        return 1
    load0 = os.getloadavg()
    print("| n | ours: varpro (s) | ours: factorisations / LM iterations | GTSAM LM (s) "
          "| GTSAM graph build (s) | GTSAM iterations | GTSAM / ours (LM only) | GTSAM / ours (with build) "
          "| our cost J | J at GTSAM's solution | relative difference |",
          "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|", sep="\n", flush=True)
    notes = []
    for n in args.sizes:     # one row as each size finishes (GTSAM at n = 11 400 takes many minutes)
        r = compare(n, args.tol)
        rel = abs(r["gtsam_cost"] - r["ours_cost"]) / r["ours_cost"]
        print(f"| {r['n']} | {r['ours_s']:.3f} | {r['factorisations']} / {r['ours_iterations']} "
              f"| {r['gtsam_s']:.2f} | {r['gtsam_build_s']:.2f} | {r['gtsam_iterations']} "
              f"| {r['gtsam_s'] / r['ours_s']:.0f}× "
              f"| {(r['gtsam_s'] + r['gtsam_build_s']) / r['ours_s']:.0f}× "
              f"| {r['ours_cost']:.12g} | {r['gtsam_cost']:.12g} | {rel:.1e} |", flush=True)
        notes.append(f"n = {r['n']}: GTSAM graph error ×2 (incl. the stiff A5 chain) "
                     f"{r['gtsam_graph_cost']:.12g}; our cost re-projected at GTSAM's heading "
                     f"{r['gtsam_projected_cost']:.12g}")
    load1 = os.getloadavg()
    print()
    print("\n".join(notes))
    print(f"load average before {load0[0]:.2f}/{load0[1]:.2f}/{load0[2]:.2f}, "
          f"after {load1[0]:.2f}/{load1[1]:.2f}/{load1[2]:.2f} on {os.cpu_count()} CPUs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
