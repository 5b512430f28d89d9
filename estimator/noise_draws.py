"""Random draws of the sensors' noise for the sampled covariance (:mod:`estimator.uncertainty`).

Stationary Gauss–Markov processes of first and second order at arbitrary times, the INS velocity
error the survey states (Schuler, Gauss–Markov, the aiding scale factor) back-smoothed between the
GPS fixes, and the NEES spread of a set of draws. Frames: I (NED, horizontal) for the INS errors;
metres, seconds, m/s. Every draw comes from the caller's ``numpy.random.Generator``.
"""

from __future__ import annotations

import numpy as np


def gm2_draws(rng: np.random.Generator, t_s: np.ndarray, sigma: float, tau_s: float, k: int) -> np.ndarray:
    """(n, 2, k) stationary second-order Gauss–Markov draws of σ ``sigma`` at times ``t_s``: white
    noise through 1/(1 + sτ)² (spectrum ∝ ω⁻⁴ at high frequency; integral time scale 2τ), exactly
    discretised for any steps. The state (y, z): y unit-σ OU of time τ, ż = (y − z)/τ; stationary
    covariance P = [[1, ½], [½, ½]], transition Φ(Δ) = e^(−Δ/τ) [[1, 0], [Δ/τ, 1]], step noise
    Q = P − Φ P Φᵀ; the process is √2 z."""
    n = t_s.size
    p_inf = np.array([[1.0, 0.5], [0.5, 0.5]])
    state = np.linalg.cholesky(p_inf) @ rng.standard_normal((2, 2 * k))   # (y, z) × (axis, draw)
    out = np.empty((n, 2 * k))
    out[0] = state[1]
    drive = rng.standard_normal((n - 1, 2, 2 * k))
    last, phi, root = None, None, None
    for i, step in enumerate(np.diff(t_s)):       # n sequential steps of a (2, 2k) update
        if step != last:                          # a uniform clock factorises once
            x = step / max(tau_s, 1e-9)
            phi = np.exp(-x) * np.array([[1.0, 0.0], [x, 1.0]])
            q = p_inf - phi @ p_inf @ phi.T
            w, v = np.linalg.eigh(0.5 * (q + q.T))
            root, last = v * np.sqrt(np.maximum(w, 0.0)), step
        state = phi @ state + root @ drive[i]
        out[i + 1] = state[1]
    return sigma * np.sqrt(2.0) * out.reshape(n, 2, k)


def ar1_draws(rng: np.random.Generator, t_s: np.ndarray, sigma: float, tau_s: float, k: int) -> np.ndarray:
    """(n, 2, k) stationary AR(1) draws of σ ``sigma`` and correlation time ``tau_s`` at times t_s."""
    n = t_s.size
    out = np.empty((n, 2, k))
    out[0] = rng.standard_normal((2, k))
    a = np.exp(-np.diff(t_s) / max(tau_s, 1e-9))
    drive = rng.standard_normal((n - 1, 2, k))
    for i in range(1, n):                       # n sequential steps of a (2, k) update
        out[i] = a[i - 1] * out[i - 1] + np.sqrt(1 - a[i - 1] ** 2) * drive[i - 1]
    return sigma * out


SCHULER_PERIOD_S = 2 * np.pi * np.sqrt(6.371e6 / 9.81)   # 84.4 min, every inertial navigator's


def smoothed_ins_error(rng: np.random.Generator, t_s: np.ndarray, noise, k: int
                       ) -> tuple[np.ndarray, np.ndarray]:
    """(position (n, 2, k) m, velocity (n, 2, k) m/s) draws of the stated INS error at the times
    ``t_s`` for ``noise`` (an :class:`estimator.uncertainty.NoiseModel`): velocity error = Schuler
    oscillation + Gauss–Markov part (of order ``ins_gm_order``) + the aiding scale factor s × the
    vehicle's velocity (one s per draw, both axes), position = its integral, both back-smoothed
    linearly between the GPS fixes (the position error is zero at each fix, as in a GPS-fixed,
    back-smoothed navigation). The scale factor is drawn last: surveys that state none draw as
    before."""
    fixes = np.asarray(noise.gps_t_s, dtype=np.float64)
    if fixes.size < 2:
        fixes = t_s[[0, -1]]
    grid = np.union1d(t_s, fixes)
    omega = 2 * np.pi / SCHULER_PERIOD_S
    phase = rng.uniform(0.0, 2 * np.pi, (1, 2, k))
    vel = noise.ins_schuler_velocity_m_s * np.sin(omega * grid[:, None, None] + phase)
    if noise.ins_gm_velocity_m_s > 0:
        draw = gm2_draws if noise.ins_gm_order == 2 else ar1_draws
        vel = vel + draw(rng, grid, noise.ins_gm_velocity_m_s, noise.ins_gm_tau_s, k)
    if noise.ins_scale_sigma > 0 and noise.vehicle_vel_ned_m_s is not None:
        v = np.stack([np.interp(grid, t_s, noise.vehicle_vel_ned_m_s[:, a]) for a in range(2)], axis=1)
        vel = vel + noise.ins_scale_sigma * v[:, :, None] * rng.standard_normal(k)
    pos = np.zeros_like(vel)
    pos[1:] = np.cumsum(0.5 * (vel[1:] + vel[:-1]) * np.diff(grid)[:, None, None], axis=0)
    at_fix = np.searchsorted(grid, fixes)
    # the linear back-smoothing between consecutive fixes (constant before the first, after the last)
    line = np.stack([np.stack([np.interp(grid, fixes, pos[at_fix, a, j]) for j in range(k)], axis=1)
                     for a in range(2)], axis=1)
    slope = np.gradient(line, grid, axis=0)
    idx = np.searchsorted(grid, t_s)
    return pos[idx] - line[idx], vel[idx] - slope[idx]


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
