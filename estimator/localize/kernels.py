"""The particle filter's compiled (numba, ``cache=True``) per-step kernels, one loop over the particles.

``predict_weigh`` is :meth:`estimator.localize.particles.ParticleFilter`'s propagation and range
likelihood for one step (the module docstring of :mod:`estimator.localize.particles` has the model);
``mode_moments`` the weighted moments of the particles within a mode's ball. Both read the map's
fields (:class:`estimator.localize.map_field.MapField`) by the same bilinear (distance) and
nearest-cell (σ, inside) rules as its NumPy methods, which the tests hold them to.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, inline="always")
def _bilinear(grid, u, v):
    nx, ny = grid.shape
    u = min(max(u, 0.0), nx - 1.0)
    v = min(max(v, 0.0), ny - 1.0)
    i = min(int(u), nx - 2)
    j = min(int(v), ny - 2)
    a, b = u - i, v - j
    return ((1 - a) * (1 - b) * grid[i, j] + a * (1 - b) * grid[i + 1, j]
            + (1 - a) * b * grid[i, j + 1] + a * b * grid[i + 1, j + 1])


@numba.njit(cache=True, inline="always")
def _nearest(grid, u, v):
    nx, ny = grid.shape
    i = min(max(int(math.floor(u + 0.5)), 0), nx - 1)  # noqa: RUF046 (numba's floor may be a float)
    j = min(max(int(math.floor(v + 0.5)), 0), ny - 1)  # noqa: RUF046
    return grid[i, j]


@numba.njit(cache=True)
def predict_weigh(x, psi, rate, logw, noise, move, lever, sig_pos, dt, rough_psi, rate_walk,
                  rng_x, dist, sig, inside, origin, cell, s2_floor, outlier, band, exponent,
                  log_inside, predict):
    """One step in place: (if ``predict``) Δx = R(ψ)ᵀ(move + ψ̇ lever) + noise, ψ += ψ̇ dt + noise,
    ψ̇ += noise; then logw += exponent · log((1 − ε) N(d; σ²) + ε / band) (+ log_inside inside the
    ice), d the wall point's distance to the map. ``noise`` (4, N) standard normals."""
    n = x.shape[0]
    for p in range(n):
        c, s = math.cos(psi[p]), math.sin(psi[p])
        if predict:
            mx = move[0] + rate[p] * lever[0]
            my = move[1] + rate[p] * lever[1]
            x[p, 0] += c * mx + s * my + sig_pos * noise[0, p]
            x[p, 1] += -s * mx + c * my + sig_pos * noise[1, p]
            psi[p] += rate[p] * dt + rough_psi * noise[2, p]
            rate[p] += rate_walk * noise[3, p]
            c, s = math.cos(psi[p]), math.sin(psi[p])
        px = x[p, 0] + c * rng_x[0] + s * rng_x[1]
        py = x[p, 1] - s * rng_x[0] + c * rng_x[1]
        u = (px - origin[0]) / cell
        v = (py - origin[1]) / cell
        d = _bilinear(dist, u, v)
        sm = _nearest(sig, u, v)
        s2 = s2_floor + sm * sm
        like = (1.0 - outlier) * math.exp(-0.5 * d * d / s2) / math.sqrt(2.0 * math.pi * s2) + outlier / band
        ll = exponent * math.log(like)
        if _nearest(inside, (x[p, 0] - origin[0]) / cell, (x[p, 1] - origin[1]) / cell):
            ll += log_inside
        logw[p] += ll


@numba.njit(cache=True)
def _outside_ball(x0, x1, sc, ss, centre, r2):
    """Whether the particle at (x0, x1, s cos ψ, s sin ψ) lies farther than √r2 from the mode's
    ``centre``."""
    d0, d1, d2, d3 = x0 - centre[0], x1 - centre[1], sc - centre[2], ss - centre[3]
    return d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3 > r2


@numba.njit(cache=True)
def mode_moments(x, psi, rate, w, centre, radius, scale, p_ins):
    """Weighted moments of the particles within ``radius`` of ``centre`` in (x, y, s cos ψ, s sin ψ):
    mass, mean x (2), cov x (3: xx, xy, yy), Σw sin ψ, Σw cos ψ, mean ψ̇, mean ψ̇², mean o (2) and
    its second moments (3), o = p_ins − R(ψ) x; unnormalised sums divided by the mass."""
    out = np.zeros(16)
    r2 = radius * radius
    for p in range(x.shape[0]):
        c, s = math.cos(psi[p]), math.sin(psi[p])
        if _outside_ball(x[p, 0], x[p, 1], scale * c, scale * s, centre, r2):
            continue
        wp = w[p]
        ox = p_ins[0] - (c * x[p, 0] - s * x[p, 1])
        oy = p_ins[1] - (s * x[p, 0] + c * x[p, 1])
        out[0] += wp
        out[1] += wp * x[p, 0]
        out[2] += wp * x[p, 1]
        out[3] += wp * x[p, 0] * x[p, 0]
        out[4] += wp * x[p, 0] * x[p, 1]
        out[5] += wp * x[p, 1] * x[p, 1]
        out[6] += wp * s
        out[7] += wp * c
        out[8] += wp * rate[p]
        out[9] += wp * rate[p] * rate[p]
        out[10] += wp * ox
        out[11] += wp * oy
        out[12] += wp * ox * ox
        out[13] += wp * ox * oy
        out[14] += wp * oy * oy
    if out[0] > 0:
        out[1:15] /= out[0]
    return out


@numba.njit(cache=True)
def heading_spread(psi, w, centre, radius, scale, x, mean_psi):
    """Weighted mean of wrap(ψ − mean_psi)² over the particles of the mode's ball."""
    acc, mass = 0.0, 0.0
    r2 = radius * radius
    for p in range(x.shape[0]):
        c, s = math.cos(psi[p]), math.sin(psi[p])
        if _outside_ball(x[p, 0], x[p, 1], scale * c, scale * s, centre, r2):
            continue
        dp = (psi[p] - mean_psi + math.pi) % (2.0 * math.pi) - math.pi
        acc += w[p] * dp * dp
        mass += w[p]
    return acc / mass if mass > 0 else 0.0
