"""The sampled covariance's draws (estimator.noise_draws, its compiled recursions in
estimator.covariance_compiled) against the NumPy forms they replaced, kept here as oracles: the same
Generator gives the same draws bit for bit, on uniform, nearly uniform and jittered clocks."""

import dataclasses

import numpy as np
import pytest

from benchmarks.problems import exact_pairs, make_survey
from estimator import method_preset, noise_draws
from estimator import uncertainty as unc
from estimator.fit import prepare
from estimator.observations import build_observations
from estimator.outer import outer_search

# -- the NumPy forms (as of bc72c59), useful only for testing ---------------------------------------


def gm2_reference(rng, t_s, sigma, tau_s, k):
    n = t_s.size
    p_inf = np.array([[1.0, 0.5], [0.5, 0.5]])
    state = np.linalg.cholesky(p_inf) @ rng.standard_normal((2, 2 * k))
    out = np.empty((n, 2 * k))
    out[0] = state[1]
    drive = rng.standard_normal((n - 1, 2, 2 * k))
    last, phi, root = None, None, None
    for i, step in enumerate(np.diff(t_s)):
        if step != last:
            x = step / max(tau_s, 1e-9)
            phi = np.exp(-x) * np.array([[1.0, 0.0], [x, 1.0]])
            q = p_inf - phi @ p_inf @ phi.T
            w, v = np.linalg.eigh(0.5 * (q + q.T))
            root, last = v * np.sqrt(np.maximum(w, 0.0)), step
        state = phi @ state + root @ drive[i]
        out[i + 1] = state[1]
    return sigma * np.sqrt(2.0) * out.reshape(n, 2, k)


def ar1_reference(rng, t_s, sigma, tau_s, k):
    n = t_s.size
    out = np.empty((n, 2, k))
    out[0] = rng.standard_normal((2, k))
    a = np.exp(-np.diff(t_s) / max(tau_s, 1e-9))
    drive = rng.standard_normal((n - 1, 2, k))
    for i in range(1, n):
        out[i] = a[i - 1] * out[i - 1] + np.sqrt(1 - a[i - 1] ** 2) * drive[i - 1]
    return sigma * out


def smoothed_reference(rng, t_s, noise, k):
    fixes = np.asarray(noise.gps_t_s, dtype=np.float64)
    if fixes.size < 2:
        fixes = t_s[[0, -1]]
    grid = np.union1d(t_s, fixes)
    omega = 2 * np.pi / noise_draws.SCHULER_PERIOD_S
    phase = rng.uniform(0.0, 2 * np.pi, (1, 2, k))
    vel = noise.ins_schuler_velocity_m_s * np.sin(omega * grid[:, None, None] + phase)
    if noise.ins_gm_velocity_m_s > 0:
        draw = gm2_reference if noise.ins_gm_order == 2 else ar1_reference
        vel = vel + draw(rng, grid, noise.ins_gm_velocity_m_s, noise.ins_gm_tau_s, k)
    if noise.ins_scale_sigma > 0 and noise.vehicle_vel_ned_m_s is not None:
        v = np.stack([np.interp(grid, t_s, noise.vehicle_vel_ned_m_s[:, a]) for a in range(2)], axis=1)
        vel = vel + noise.ins_scale_sigma * v[:, :, None] * rng.standard_normal(k)
    pos = np.zeros_like(vel)
    pos[1:] = np.cumsum(0.5 * (vel[1:] + vel[:-1]) * np.diff(grid)[:, None, None], axis=0)
    at_fix = np.searchsorted(grid, fixes)
    line = np.stack([np.stack([np.interp(grid, fixes, pos[at_fix, a, j]) for j in range(k)], axis=1)
                     for a in range(2)], axis=1)
    slope = np.gradient(line, grid, axis=0)
    idx = np.searchsorted(grid, t_s)
    return pos[idx] - line[idx], vel[idx] - slope[idx]


def whitened_reference(search, sol, c_free, noise, rng, k, on):
    """The (rows × k) δy of sampled_covariance as bc72c59 assembled it."""
    obs, problem, rows, n = search.obs, search.problem, sol.rows, search.obs.n
    psi_ping = search.basis_ping @ search.full(c_free)
    wg = np.zeros((sol.residual.size, k))
    t = obs.t_ping_s
    speed = np.linalg.norm(obs.neg_u_ned_ping, axis=1)
    if noise.dvl_model == "physical":
        scale = noise.dvl_scale_sigma * rng.standard_normal(k)
        du = scale[None, None, :] * (-obs.neg_u_ned_ping)[:, :, None]
        du = du + noise.dvl_white_m_s * rng.standard_normal((t.size, 2, k))
    else:
        block = np.floor((t - t[0]) / max(noise.dvl_block_s, 1e-9)).astype(np.int64)
        draws = rng.standard_normal((int(block[-1]) + 1, 2, k))
        du = noise.dvl_fraction * speed[:, None, None] * draws[block]
    du = on["dvl"] * du
    beam = obs.range_ned_ping / np.maximum(np.linalg.norm(obs.range_ned_ping, axis=1), 1e-9)[:, None]
    dr = on["range"] * noise.range_m * beam[:, :, None] * rng.standard_normal((t.size, 1, k))
    sw = np.sqrt(problem.w1)[:, None, None]
    wg[rows["A1"]] = (sw * dr[obs.sel]).reshape(2 * n, k)
    wg[rows["A1"]] += (on["ins_a1"] * sw * ar1_reference(
        rng, obs.t_s, noise.ins_position_m, noise.ins_position_tau_s, k)).reshape(2 * n, k)
    sw = np.sqrt(problem.w2)[:, None, None]
    wg[rows["A2"]] = (sw * du[obs.sel]).reshape(2 * n, k)
    wg[rows["A2"]] += (on["ins_a2"] * sw * ar1_reference(
        rng, obs.t_s, noise.ins_velocity_m_s, noise.ins_velocity_tau_s, k)).reshape(2 * n, k)
    cs, sn = np.cos(psi_ping)[:, None], np.sin(psi_ping)[:, None]
    rot = np.stack([cs * (-du[:, 0]) + sn * (-du[:, 1]), -sn * (-du[:, 0]) + cs * (-du[:, 1])], axis=1)
    d3 = (search.integrator @ rot.reshape(t.size, 2 * k)).reshape(n - 1, 2, k)
    cs_s, sn_s = cs[obs.sel], sn[obs.sel]
    dr_b = np.stack([cs_s * dr[obs.sel, 0] + sn_s * dr[obs.sel, 1],
                     -sn_s * dr[obs.sel, 0] + cs_s * dr[obs.sel, 1]], axis=1)
    d3 = d3 + dr_b[1:] - dr_b[:-1]
    wg[rows["A3"]] = (np.sqrt(problem.w3)[:, None, None] * d3).reshape(2 * (n - 1), k)
    wg[rows["A4"]] = on["loop"] * rng.standard_normal((rows["A4"].stop - rows["A4"].start, k))
    if noise.ins_schuler_velocity_m_s > 0 or noise.ins_gm_velocity_m_s > 0 or noise.ins_scale_sigma > 0:
        e_pos, e_vel = smoothed_reference(rng, obs.t_s, noise, k)
        e_pos, e_vel = on["ins_stated"] * e_pos, on["ins_stated"] * e_vel
        wg[rows["A1"]] += (np.sqrt(problem.w1)[:, None, None] * e_pos).reshape(2 * n, k)
        wg[rows["A2"]] += (np.sqrt(problem.w2)[:, None, None] * e_vel).reshape(2 * n, k)
    return wg


# -- the clocks ------------------------------------------------------------------------------------

CLOCKS = {
    "uniform": np.arange(600) * 0.25,                          # every step exactly the first's
    "nearly uniform": np.cumsum(np.full(600, 0.2)) - 0.2,      # steps differ in the last bits
    "jittered": np.sort(np.random.default_rng(3).uniform(0.0, 300.0, 600)),
}


def _noise(t, **kw):
    base = dict(dvl_model="paper", dvl_fraction=0.01, dvl_block_s=1.0, dvl_scale_sigma=0.0,
                dvl_white_m_s=0.0, ins_position_m=1.0, ins_position_tau_s=1.0, ins_velocity_m_s=0.1,
                ins_velocity_tau_s=1.0,
                vehicle_vel_ned_m_s=np.stack([np.sin(t / 50), np.cos(t / 70)], axis=1))
    return unc.NoiseModel(**(base | kw))


@pytest.mark.parametrize("clock", CLOCKS)
@pytest.mark.parametrize("order", [1, 2])
def test_gauss_markov_draws_equal_the_numpy_recursion(clock, order):
    t = CLOCKS[clock]
    new, old = ((noise_draws.gm2_draws, gm2_reference) if order == 2
                else (noise_draws.ar1_draws, ar1_reference))
    for tau in (0.3, 40.0):
        a = new(np.random.default_rng(1), t, 0.3, tau, 7)
        b = old(np.random.default_rng(1), t, 0.3, tau, 7)
        assert a.shape == (t.size, 2, 7)
        assert np.array_equal(a, b)


@pytest.mark.parametrize("clock", CLOCKS)
@pytest.mark.parametrize("parts", [dict(ins_gm_velocity_m_s=0.04, ins_gm_order=2, ins_scale_sigma=0.002),
                                   dict(ins_schuler_velocity_m_s=0.1, ins_gm_velocity_m_s=0.04),
                                   dict(ins_schuler_velocity_m_s=0.05, ins_scale_sigma=0.01),
                                   dict()])
def test_back_smoothed_ins_error_equals_the_numpy_form(clock, parts):
    """Every fix layout: none (the first and last time), both ends, fixes on and between the times,
    and fixes before the first and after the last (the line held constant outside them)."""
    t = CLOCKS[clock]
    for fixes in ((), (t[0], t[-1]), (t[0], t[200], 0.5 * (t[400] + t[401]), t[-1]),
                  (t[0] - 5.0, t[300] + 1e-3, t[-1] + 3.0)):
        noise = _noise(t, ins_gm_tau_s=30.0, gps_t_s=fixes, **parts)
        pos, vel = noise_draws.smoothed_ins_error(np.random.default_rng(2), t, noise, 9)
        ref_pos, ref_vel = smoothed_reference(np.random.default_rng(2), t, noise, 9)
        assert np.array_equal(pos, ref_pos) and np.array_equal(vel, ref_vel)


@pytest.fixture(scope="module")
def full_search():
    """A converged fit of A1..A5 with the full preset's weights, on a short synthetic survey."""
    survey = make_survey(nav_error_m=5.0, vel_error_m_s=0.01, dvl_vel_noise_m_s=0.01, seed=3, dvl_rate_hz=1.0)
    config = method_preset("full").replace(sounding_interval_s=2.0)
    pairs = exact_pairs(survey, build_observations(survey.survey, 2.0).t_s)
    search = prepare(survey.survey, config, pairs).search
    c_free = outer_search(search, config, np.zeros(search.n_free)).c_free
    return search, c_free


@pytest.mark.parametrize("model", ["paper", "physical"])
@pytest.mark.parametrize("sources", [unc.NOISE_SOURCES, ("dvl", "ins_a2"), ("range", "loop", "ins_stated")])
def test_whitened_draws_equal_the_numpy_assembly(full_search, model, sources):
    search, c_free = full_search
    sol, _ = search.evaluate(c_free, refine=True)
    t = search.obs.t_s
    noise = _noise(t, dvl_model=model, dvl_scale_sigma=0.002, dvl_white_m_s=0.003, range_m=0.05,
                   ins_gm_velocity_m_s=0.04, ins_gm_order=2, ins_gm_tau_s=900.0, ins_scale_sigma=0.002,
                   gps_t_s=(float(t[0]), float(t[-1])))
    on = {name: float(name in sources) for name in unc.NOISE_SOURCES}
    k = 11
    new = noise_draws.whitened_draws(search, sol, c_free, noise, np.random.default_rng(5), k, on)
    ref = whitened_reference(search, sol, c_free, noise, np.random.default_rng(5), k, on)
    assert np.array_equal(new, ref)
    # no range noise: its draws are skipped, not formed, and the rest is unchanged
    quiet = dataclasses.replace(noise, range_m=0.0)
    new = noise_draws.whitened_draws(search, sol, c_free, quiet, np.random.default_rng(5), k, on)
    ref = whitened_reference(search, sol, c_free, quiet, np.random.default_rng(5), k, on)
    assert np.array_equal(new, ref)


def test_sampled_covariance_equals_the_numpy_pipeline(full_search):
    """Every field of the Covariance bit for bit as bc72c59 computed it (δy, then N⁻¹ Aᵀ δy over all
    draws at once, the heading term, the rigid gauge), with more draws than one chunk of Aᵀ."""
    search, c_free = full_search
    sol, _ = search.evaluate(c_free, refine=True)
    jac, dtheta = search.jacobian_and_dtheta(c_free)
    t = search.obs.t_s
    noise = _noise(t, range_m=0.02, ins_gm_velocity_m_s=0.04, ins_gm_order=2, ins_gm_tau_s=900.0,
                   gps_t_s=(float(t[0]), float(t[-1])))
    k = unc._COLUMNS + 13
    cov = unc.sampled_covariance(search, c_free, noise, samples=k, seed=4)
    on = {name: 1.0 for name in unc.NOISE_SOURCES}
    wg = whitened_reference(search, sol, c_free, noise, np.random.default_rng(4), k, on)
    dth = sol.solve_normal(sol.apply_matrix_t(wg))
    dc = np.linalg.inv(jac.T @ jac) @ (jac.T @ wg)
    dth = dth + dtheta @ dc
    n = search.obs.n
    db = dth[:2 * n].reshape(n, 2, k)
    g = unc.rigid_gauge_basis(sol.sounding_b_m)
    shape = (db.reshape(2 * n, k) - g @ np.linalg.solve(g.T @ g, g.T @ db.reshape(2 * n, k))).reshape(n, 2, k)
    assert np.array_equal(cov.sounding_b_m2, np.einsum("nak,nbk->nab", db, db) / k)
    assert np.array_equal(cov.sounding_shape_b_m2, np.einsum("nak,nbk->nab", shape, shape) / k)
    assert np.array_equal(cov.position_control_m2, dth[2 * n:] @ dth[2 * n:].T / k)
    assert np.array_equal(cov.heading_control_rad2[1:, 1:], dc @ dc.T / k)
    assert cov.nees_quantiles == noise_draws.draw_nees_quantiles(shape, cov.sounding_shape_b_m2)
