"""Random draws of the sensors' noise for the sampled covariance (:mod:`estimator.uncertainty`).

Stationary Gauss–Markov processes of first and second order at arbitrary times, the INS velocity
error the survey states (Schuler, Gauss–Markov, the aiding scale factor) back-smoothed between the
GPS fixes, the whitened data perturbations of every source (:func:`whitened_draws`), and the NEES
spread of a set of draws. Frames: I (NED, horizontal) for the INS errors; metres, seconds, m/s.
Every draw comes from the caller's ``numpy.random.Generator``, in the order and with the arithmetic
of the NumPy forms these replaced (bc72c59; ``tests/test_covariance_compiled.py`` keeps them as
oracles): the recursions and the back-smoothing are compiled (:mod:`estimator.covariance_compiled`),
the drive is drawn a chunk at a time, and nothing of (rows × draws) is formed twice.
"""

from __future__ import annotations

import numpy as np

from estimator import covariance_compiled

_CHUNK = 256
"""Time steps of drive drawn at once: the Generator fills a chunk as it fills the whole array, in
order, so the draws are the same while the drive never exists as a whole (n × 2 × k) array."""


def _drive_chunks(rng: np.random.Generator, steps: int, shape: tuple[int, ...]):
    """(start, chunk) over ``steps`` rows of standard normal drive of row shape ``shape``, in the
    order ``rng.standard_normal((steps, *shape))`` would draw them, into one reused buffer."""
    buf = np.empty((min(_CHUNK, steps), *shape))
    for start in range(0, steps, _CHUNK):
        chunk = buf[:min(_CHUNK, steps - start)]
        rng.standard_normal(out=chunk)
        yield start, chunk


def gm2_draws(rng: np.random.Generator, t_s: np.ndarray, sigma: float, tau_s: float, k: int) -> np.ndarray:
    """(n, 2, k) stationary second-order Gauss–Markov draws of σ ``sigma`` at times ``t_s``: white
    noise through 1/(1 + sτ)² (spectrum ∝ ω⁻⁴ at high frequency; integral time scale 2τ), exactly
    discretised for any steps. The state (y, z): y unit-σ OU of time τ, ż = (y − z)/τ; stationary
    covariance P = [[1, ½], [½, ½]], transition Φ(Δ) = e^(−Δ/τ) [[1, 0], [Δ/τ, 1]], step noise
    Q = P − Φ P Φᵀ; the process is √2 z. Φ and a root of Q once per distinct step (a uniform clock
    has a handful: its steps differ in the last bits), the recursion compiled
    (:func:`estimator.covariance_compiled.gm2_steps`)."""
    n = t_s.size
    p_inf = np.array([[1.0, 0.5], [0.5, 0.5]])
    state = np.linalg.cholesky(p_inf) @ rng.standard_normal((2, 2 * k))   # (y, z) × (axis, draw)
    out = np.empty((n, 2 * k))
    out[0] = state[1]
    steps, which = np.unique(np.diff(t_s), return_inverse=True)
    phis, roots = np.empty((steps.size, 2, 2)), np.empty((steps.size, 2, 2))
    for u, step in enumerate(steps):
        x = step / max(tau_s, 1e-9)
        phis[u] = phi = np.exp(-x) * np.array([[1.0, 0.0], [x, 1.0]])
        q = p_inf - phi @ p_inf @ phi.T
        w, v = np.linalg.eigh(0.5 * (q + q.T))
        roots[u] = v * np.sqrt(np.maximum(w, 0.0))
    state = np.ascontiguousarray(state)
    for start, drive in _drive_chunks(rng, n - 1, (2, 2 * k)):    # n sequential steps
        stop = start + drive.shape[0]
        covariance_compiled.gm2_steps(which[start:stop], phis, roots, state, drive, out[start + 1:stop + 1])
    out *= sigma * np.sqrt(2.0)
    return out.reshape(n, 2, k)


def ar1_draws(rng: np.random.Generator, t_s: np.ndarray, sigma: float, tau_s: float, k: int) -> np.ndarray:
    """(n, 2, k) stationary AR(1) draws of σ ``sigma`` and correlation time ``tau_s`` at times t_s:
    x_i = a_i x_{i−1} + √(1 − a_i²) d_i, a_i = e^(−Δt_i/τ) (the recursion compiled,
    :func:`estimator.covariance_compiled.ar1_steps`; √(1 − a²) once per distinct step)."""
    n = t_s.size
    out = np.empty((n, 2, k))
    prev = rng.standard_normal((2, k))
    out[0] = sigma * prev
    a = np.exp(-np.diff(t_s) / max(tau_s, 1e-9))
    distinct, which = np.unique(a, return_inverse=True)
    b = np.array([np.sqrt(1 - v ** 2) for v in distinct])[which]   # the scalar form, as before
    for start, drive in _drive_chunks(rng, n - 1, (2, k)):          # n sequential steps
        stop = start + drive.shape[0]
        covariance_compiled.ar1_steps(a[start:stop], b[start:stop], float(sigma), prev, drive,
                                 out[start + 1:stop + 1])
    return out


SCHULER_PERIOD_S = 2 * np.pi * np.sqrt(6.371e6 / 9.81)   # 84.4 min, every inertial navigator's


def smoothed_ins_error(rng: np.random.Generator, t_s: np.ndarray, noise, k: int, into=None
                       ) -> tuple[np.ndarray, np.ndarray]:
    """(position (n, 2, k) m, velocity (n, 2, k) m/s) draws of the stated INS error at the times
    ``t_s`` for ``noise`` (an :class:`estimator.uncertainty.NoiseModel`): velocity error = Schuler
    oscillation + Gauss–Markov part (of order ``ins_gm_order``) + the aiding scale factor s × the
    vehicle's velocity (one s per draw, both axes), position = its integral, both back-smoothed
    linearly between the GPS fixes (the position error is zero at each fix, as in a GPS-fixed,
    back-smoothed navigation). The scale factor is drawn last: surveys that state none draw as
    before. The integral, the line through the fixes and its slope (``numpy.interp`` and
    ``numpy.gradient``'s arithmetic) in one compiled pass (:func:`estimator.covariance_compiled.smoothed_at`).

    ``into`` = (pos rows, vel rows, their weights (n,), (n,), a scale): add weight × scale × error
    to those (n, 2, k) arrays in place (an empty one is skipped) and return them, rather than
    allocate the errors."""
    fixes = np.asarray(noise.gps_t_s, dtype=np.float64)
    if fixes.size < 2:
        fixes = t_s[[0, -1]]
    grid = np.union1d(t_s, fixes)
    omega = 2 * np.pi / SCHULER_PERIOD_S
    phase = rng.uniform(0.0, 2 * np.pi, (1, 2, k))
    vel = None                       # zero (a Schuler term of amplitude 0 adds nothing)
    if noise.ins_schuler_velocity_m_s != 0:
        vel = noise.ins_schuler_velocity_m_s * np.sin(omega * grid[:, None, None] + phase)
    if noise.ins_gm_velocity_m_s > 0:
        draw = gm2_draws if noise.ins_gm_order == 2 else ar1_draws
        gm = draw(rng, grid, noise.ins_gm_velocity_m_s, noise.ins_gm_tau_s, k)
        vel = gm if vel is None else np.add(vel, gm, out=vel)
    if noise.ins_scale_sigma > 0 and noise.vehicle_vel_ned_m_s is not None:
        v = np.stack([np.interp(grid, t_s, noise.vehicle_vel_ned_m_s[:, a]) for a in range(2)], axis=1)
        sv = noise.ins_scale_sigma * v[:, :, None]
        z = rng.standard_normal(k)
        if vel is None:
            vel = sv * z
        else:                        # vel + sv z, a block of rows at a time (no (g, 2, k) temporary)
            for start in range(0, grid.size, _CHUNK):
                vel[start:start + _CHUNK] += sv[start:start + _CHUNK] * z
    if vel is None:
        vel = np.zeros((grid.size, 2, k))
    dt = np.diff(grid)
    if grid.size < 2 or np.any(np.diff(fixes) <= 0):
        raise ValueError(f"smoothed_ins_error: {grid.size} times, fixes {fixes.tolist()} not increasing")
    # numpy.gradient's weights along the grid: its uniform form if every step is the first's
    uniform = float(dt[0]) if np.all(dt == dt[0]) else 0.0
    coef = np.zeros((3, grid.size))
    if not uniform and grid.size > 2:
        dx1, dx2 = dt[:-1], dt[1:]
        coef[0, 1:-1] = -(dx2) / (dx1 * (dx1 + dx2))
        coef[1, 1:-1] = (dx2 - dx1) / (dx1 * dx2)
        coef[2, 1:-1] = dx1 / (dx2 * (dx1 + dx2))
    idx = np.searchsorted(grid, t_s)
    if into is None:
        into = (np.empty((t_s.size, 2, k)), np.empty((t_s.size, 2, k)), np.zeros(0), np.zeros(0), 1.0)
    e_pos, e_vel, w_pos, w_vel, scale = into
    covariance_compiled.smoothed_at(vel, grid, dt, fixes, np.searchsorted(grid, fixes), coef, uniform, idx,
                               e_pos, e_vel, w_pos, w_vel, float(scale))
    return e_pos, e_vel


def _scaled(x: np.ndarray, factor: float) -> np.ndarray:
    """factor × x, in place (× 1 changes nothing: skipped)."""
    if factor != 1.0:
        x *= factor
    return x


def whitened_draws(search, sol, c_free: np.ndarray, noise, rng: np.random.Generator, k: int,
                   on: dict[str, float]) -> np.ndarray:
    """(rows, k) whitened data perturbations δy of the sampled covariance's ``k`` draws
    (:func:`estimator.uncertainty.sampled_covariance`: the fit's ``search``, inner solution ``sol``
    and free heading control points ``c_free``; ``noise`` an :class:`estimator.uncertainty.NoiseModel`),
    every source drawn from ``rng`` in ``uncertainty.NOISE_SOURCES``'s order (DVL velocity, DVL
    range, the A1 and A2 rows' AR(1) errors, the loop pairs, the stated INS error), each scaled by
    ``on[source]`` (1 or 0).

    The arithmetic is element for element that of the (rows × k) temporaries it replaced (products
    in the same order, sums in the same order), written into the rows of the result in place; a
    source that is zero (no range noise) adds nothing and is not formed, its normals drawn all
    the same."""
    obs, problem, rows = search.obs, search.problem, sol.rows
    n = obs.n
    wg = np.zeros((sol.residual.size, k))
    # DVL velocity errors at the pings, horizontal NED, (m, 2, k) (isotropic in the plane, so the
    # v → I rotation of a block's draw is immaterial)
    t = obs.t_ping_s
    if noise.dvl_model == "physical":
        scale = noise.dvl_scale_sigma * rng.standard_normal(k)
        du = scale[None, None, :] * (-obs.neg_u_ned_ping)[:, :, None]
        du += noise.dvl_white_m_s * rng.standard_normal((t.size, 2, k))
    else:
        speed = np.linalg.norm(obs.neg_u_ned_ping, axis=1)
        block = np.floor((t - t[0]) / max(noise.dvl_block_s, 1e-9)).astype(np.int64)
        du = rng.standard_normal((int(block[-1]) + 1, 2, k))[block]
        du *= (noise.dvl_fraction * speed)[:, None, None]
    du = _scaled(du, on["dvl"])
    # range noise along the beam (horizontal NED), per ping: (m, 2, k); none stated: not formed
    dr = None
    range_scale = on["range"] * noise.range_m
    if range_scale != 0:
        beam = obs.range_ned_ping / np.maximum(np.linalg.norm(obs.range_ned_ping, axis=1), 1e-9)[:, None]
        dr = range_scale * beam[:, :, None] * rng.standard_normal((t.size, 1, k))
    else:
        for _ in _drive_chunks(rng, t.size, (1, k)):      # drawn all the same
            pass
    sel = obs.sel
    every = sel.size == t.size and np.array_equal(sel, np.arange(t.size))

    def ins_rows(name, src, sigma, tau_s, sw):
        """A1/A2: √w × the DVL's (range, velocity) error + on × √w × an AR(1) INS error."""
        out = wg[rows[name]].reshape(n, 2, k)           # a view: filled in place
        ar1 = ar1_draws(rng, obs.t_s, sigma, tau_s, k)
        np.multiply(on["ins_" + name.lower()] * sw, ar1, out=ar1)
        if src is None:                                 # a zero error: 0 + x is x
            out[...] = ar1
        else:
            np.multiply(sw, src if every else src[sel], out=out)
            out += ar1

    if "A1" in rows:
        ins_rows("A1", dr, noise.ins_position_m, noise.ins_position_tau_s,
                 np.sqrt(problem.w1)[:, None, None])
    if "A2" in rows:
        ins_rows("A2", du, noise.ins_velocity_m_s, noise.ins_velocity_tau_s,
                 np.sqrt(problem.w2)[:, None, None])
    if "A3" in rows:
        # Eq. 10: the integrand holds R_bI (−R_Iv u): its error is R(−ψ)(−δu), integrated per
        # interval: (c (−δu₀) + s (−δu₁), −s (−δu₀) + c (−δu₁)) = (−(c δu₀ + s δu₁), s δu₀ − c δu₁)
        psi_ping = search.basis_ping @ search.full(c_free)
        cs, sn = np.cos(psi_ping)[:, None], np.sin(psi_ping)[:, None]
        rot = np.empty((t.size, 2, k))
        tmp = np.multiply(sn, du[:, 1])
        np.multiply(cs, du[:, 0], out=rot[:, 0])
        rot[:, 0] += tmp
        np.negative(rot[:, 0], out=rot[:, 0])
        np.multiply(sn, du[:, 0], out=rot[:, 1])
        np.multiply(cs, du[:, 1], out=tmp)
        rot[:, 1] -= tmp
        del tmp
        d3 = (search.integrator @ rot.reshape(t.size, 2 * k)).reshape(n - 1, 2, k)
        del rot
        if dr is not None:
            # Eq. 10's lever arms R_bv r_i − R_bv r_{i−1}: R(−ψ) of the range error at both soundings
            cs_s, sn_s = cs[sel], sn[sel]
            dr_b = np.stack([cs_s * dr[sel, 0] + sn_s * dr[sel, 1],
                             -sn_s * dr[sel, 0] + cs_s * dr[sel, 1]], axis=1)
            d3 = d3 + dr_b[1:] - dr_b[:-1]
        np.multiply(np.sqrt(problem.w3)[:, None, None], d3, out=wg[rows["A3"]].reshape(n - 1, 2, k))
        del d3
    del du, dr
    if "A4" in rows:
        rng.standard_normal(out=wg[rows["A4"]])
        _scaled(wg[rows["A4"]], on["loop"])
    if noise.ins_schuler_velocity_m_s > 0 or noise.ins_gm_velocity_m_s > 0 or noise.ins_scale_sigma > 0:
        empty = np.zeros((0, 2, k))
        sw = [np.sqrt(w) if name in rows else np.ones(n)
              for name, w in (("A1", problem.w1), ("A2", problem.w2))]
        smoothed_ins_error(rng, obs.t_s, noise, k, into=(
            wg[rows["A1"]].reshape(n, 2, k) if "A1" in rows else empty,
            wg[rows["A2"]].reshape(n, 2, k) if "A2" in rows else empty, sw[0], sw[1], on["ins_stated"]))
    return wg


NEES_QUANTILES = {"p05": 0.05, "p25": 0.25, "p50": 0.5, "p75": 0.75, "p95": 0.95}


def draw_nees_quantiles(shape_draws_m: np.ndarray, shape_cov_m2: np.ndarray) -> dict[str, float] | None:
    """Quantiles (:data:`NEES_QUANTILES`) over the draws of the map's mean NEES, each draw's shape
    error (n, 2, k) against the blocks (n, 2, 2) they give. A map's errors are correlated, so its
    mean NEES is not ≈ 2 but spread like a χ² of few degrees of freedom over their number: a
    consistent fit's NEES falls below p05 or above p95 in 10 % of its surveys. None if a block is
    singular (a sounding the draws do not move)."""
    if shape_draws_m.shape[2] < 2:
        return None
    try:
        z = np.linalg.solve(shape_cov_m2, shape_draws_m)
    except np.linalg.LinAlgError:
        return None
    per_draw = np.einsum("nak,nak->k", shape_draws_m, z) / shape_draws_m.shape[0]
    if not np.all(np.isfinite(per_draw)):
        return None
    return {name: float(np.quantile(per_draw, q)) for name, q in NEES_QUANTILES.items()}
