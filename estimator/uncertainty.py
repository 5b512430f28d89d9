"""Uncertainty of the fit: covariances of the soundings and of the motion splines.

The linearised joint problem has unknowns θ = [b (n × 2, frame b, m), P (N_x × 2, frame I, m)] and
the free heading control points c (rad; c_1 = 0 is the gauge ψ(t_1) = 0, Eq. 3). Its Gauss–Newton
information matrix is [[AᵀWA, AᵀWG], [GᵀWA, GᵀWG]] with A the inner matrix (Eqs. 12–16) and G the
heading derivative of the residual at fixed θ. The marginal covariances follow from the blocks that
variable projection already has (Eq. 18):

- the heading: Σ_c = σ₀² (J_vpᵀ J_vp)⁻¹, J_vp the reduced (Golub–Pereyra) Jacobian, which is the
  Schur complement of the information matrix onto c;
- the inner unknowns: Σ_θ = σ₀² N⁻¹ + D Σ_c Dᵀ, with N = AᵀWA and D = ∂θ*/∂c = −N⁻¹(AᵀW G + ∂Aᵀr)
  the derivative of the inner solution along the heading (the heading's uncertainty propagated).

σ₀² is 1 when the rows are weighted by 1/σ² from the sensors (``weights.scheme="sigma"``): the
covariance is then the a-priori one. With the paper's μ weights the σ's are only relative, and the
a-posteriori variance factor σ̂₀² = r̂ᵀr̂ / (rows − unknowns) is used.

Only the 2 × 2 diagonal blocks of Σ_b are formed: from the banded Cholesky factor of the b–b block
(:class:`estimator.structured.Heading`) by the Takahashi recursion for the entries of M⁻¹ inside
the band (O(n u²) for half-bandwidth u), then the A5 Woodbury and the P Schur-complement terms as
low-rank row products. The generic sparse path (no banded factor) solves for unit columns instead.

The b frame's origin and orientation are gauges (A5 and ψ(t_1) = 0 only pick them); a map's
*shape* error, the one ``rms_warp_m`` measures after a rigid alignment, is e − G_r (G_rᵀG_r)⁻¹ G_rᵀ e
with G_r the three rigid motions of the map (north, east, rotation about the centroid). The
corresponding "shape" covariance blocks are returned too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_solve

from estimator import noise_draws
from estimator.errors import EstimatorError


@dataclass(frozen=True, eq=False)
class Covariance:
    """Covariances of one fit. Frames: b for soundings (m²), I for the position control points (m²),
    rad² for the heading control points (the gauge c_1 = 0 has zero variance)."""

    sounding_b_m2: np.ndarray          # (n, 2, 2), gauge of the fit (ψ(t_1) = 0, Σ b ≈ 0)
    sounding_shape_b_m2: np.ndarray    # (n, 2, 2), rigid gauge removed (what rms_warp_m sees)
    position_control_m2: np.ndarray    # (2 N_x, 2 N_x), row-major (north, east) per control point
    heading_control_rad2: np.ndarray   # (N_ψ, N_ψ)
    variance_factor: float             # σ₀² applied
    variance_factor_a_posteriori: float  # r̂ᵀr̂ / (rows − unknowns), reported either way
    # sampled covariance only: quantiles of the map's mean NEES over the draws themselves (each
    # draw's shape error against these blocks; their mean is 2 by construction). The spread a
    # consistent fit's NEES has, the errors of one map being correlated: {"p05": …, …, "p95": …}
    nees_quantiles: dict[str, float] | None = None


def band_inverse_diagonals(chol_band: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Diagonal and first sub-diagonal of (L Lᵀ)⁻¹ for L in LAPACK lower band storage
    (``chol_band[k, j] = L[j + k, j]``, half-bandwidth u), by the block Takahashi recursion.

    In blocks of size s ≥ u, L is block lower bidiagonal (diagonal blocks L_k, sub-diagonal blocks
    E_k), and Lᵀ Z = L⁻¹ (upper triangle zero) gives, from the last block back,
    Z_{k+1,k} = −Z_{k+1,k+1} E_k L_k⁻¹ and Z_{k,k} = L_k⁻ᵀ (L_k⁻¹ − E_kᵀ Z_{k+1,k}):
    O(N s²) time, N/s steps of s × s products."""
    u = chol_band.shape[0] - 1
    size = chol_band.shape[1]
    s = max(u, 1)
    nblk = -(-size // s)
    total = nblk * s
    band = np.zeros((u + 1, total))
    band[:, :size] = chol_band
    for k in range(1, u + 1):          # entries past the matrix's end are not part of L
        band[k, size - k:] = 0.0
    band[0, size:] = 1.0               # identity padding
    a = np.arange(s)
    rows = np.arange(nblk)[:, None, None] * s + a[None, :, None]
    cols = np.arange(nblk)[:, None, None] * s + a[None, None, :]
    off = rows - cols
    diag_blk = np.where((off >= 0) & (off <= u), band[np.clip(off, 0, u), cols], 0.0)
    off = rows + s - cols
    sub_blk = np.where((off >= 0) & (off <= u) & (rows + s < total), band[np.clip(off, 0, u), cols], 0.0)
    if np.any(np.diagonal(diag_blk, axis1=1, axis2=2) <= 0):
        j = int(np.argmax(band[0, :size] <= 0))
        raise EstimatorError(f"covariance: Cholesky pivot {j} = {band[0, j]!r} is not > 0")
    # every L_k⁻¹ in one batched call (lower triangular, well conditioned: Cholesky blocks)
    linvs = np.tril(np.linalg.inv(diag_blk))
    z_diag = np.empty((nblk, s, s))
    z_sub = np.zeros((nblk, s, s))         # z_sub[k] = Z_{k+1,k}
    linv = linvs[-1]
    z = linv.T @ linv
    z_diag[-1] = z
    for k in range(nblk - 2, -1, -1):
        linv = linvs[k]
        zs = -(z @ sub_blk[k]) @ linv
        z = linv.T @ (linv - sub_blk[k].T @ zs)
        z_diag[k], z_sub[k] = z, zs
    diag = np.diagonal(z_diag, axis1=1, axis2=2).reshape(-1)[:size]
    sub = np.zeros(total)
    inner = np.diagonal(z_diag, offset=-1, axis1=1, axis2=2)      # (nblk, s−1): Z[i+1, i] inside
    sub.reshape(nblk, s)[:, :-1] = inner
    sub.reshape(nblk, s)[:-1, -1] = z_sub[:-1, 0, -1]              # Z[(k+1)s, (k+1)s − 1]
    sub = sub[:size]
    if size:
        sub[-1] = 0.0
    return diag, sub


def _blocks_from_rows(x: np.ndarray, middle: np.ndarray) -> np.ndarray:
    """(n, 2, 2) diagonal blocks of X M Xᵀ for X (2n, k): (X M) row by row against X (X M as
    (Mᵀ Xᵀ)ᵀ, OpenBLAS's fast form for a tall X; a three-operand einsum runs a naive loop)."""
    xr = x.reshape(-1, 2, x.shape[1])
    xm = np.ascontiguousarray((middle.T @ x.T).T).reshape(xr.shape[0], 2, -1)
    return np.einsum("nal,nbl->nab", xm, xr)


def normal_inverse_blocks(system) -> tuple[np.ndarray, np.ndarray]:
    """Diagonal 2 × 2 b-blocks of N⁻¹ (n, 2, 2) and the P–P block (2N_x, 2N_x) of N = AᵀWA.

    ``system`` is an InnerSolution's ``system``: the structured banded one, or the generic sparse
    one (then by solves for unit columns, O(n²): a fallback)."""
    heading = getattr(system, "heading", None)
    if heading is None:
        return _generic_blocks(system)
    st = heading.st
    n = st.n
    diag, sub = band_inverse_diagonals(heading.chol)
    p = st.iperm[0::2]                  # permuted position of each sounding's north unknown
    blocks = np.empty((n, 2, 2))
    blocks[:, 0, 0] = diag[p]
    blocks[:, 1, 1] = diag[p + 1]
    blocks[:, 0, 1] = blocks[:, 1, 0] = sub[p]
    if heading.v is not None:           # A5 (Eq. 16): (M + UUᵀ)⁻¹ = M⁻¹ − (L⁻ᵀV) K (L⁻ᵀV)ᵀ
        y = heading._bwd(heading.v.copy())
        blocks -= _blocks_from_rows(y, heading.k)
    s_inv = cho_solve(heading.schur, np.eye(heading.schur[0].shape[0]))
    x = heading._bwd(heading.qw.copy())  # (M + UUᵀ)⁻¹ C
    blocks += _blocks_from_rows(x, s_inv)
    return blocks, s_inv


def _generic_blocks(system) -> tuple[np.ndarray, np.ndarray]:
    n_b = system.lu.n_b
    total = n_b + system.lu.schur[0].shape[0]
    blocks = np.empty((n_b // 2, 2, 2))
    for start in range(0, n_b, 512):
        stop = min(start + 512, n_b)
        e = np.zeros((total, stop - start))
        e[np.arange(start, stop), np.arange(stop - start)] = 1.0
        cols = system.solve(e)
        idx = np.arange(start, stop, 2)
        local = idx - start
        blocks[idx // 2, :, 0] = np.stack([cols[idx, local], cols[idx + 1, local]], axis=1)
        blocks[idx // 2, :, 1] = np.stack([cols[idx, local + 1], cols[idx + 1, local + 1]], axis=1)
    e = np.zeros((total, total - n_b))
    e[n_b + np.arange(total - n_b), np.arange(total - n_b)] = 1.0
    s_inv = system.solve(e)[n_b:]
    return blocks, s_inv


def rigid_gauge_basis(xy_m: np.ndarray) -> np.ndarray:
    """(2n, 3) basis of the map's rigid motions at points ``xy_m`` (n, 2): north, east and a rotation
    about the centroid (J (x − x̄)), stacked row-major like θ_b."""
    n = xy_m.shape[0]
    g = np.zeros((n, 2, 3))
    g[:, 0, 0] = 1.0
    g[:, 1, 1] = 1.0
    d = xy_m - xy_m.mean(axis=0)
    g[:, 0, 2] = -d[:, 1]
    g[:, 1, 2] = d[:, 0]
    return g.reshape(2 * n, 3)


def shape_blocks(blocks: np.ndarray, sigma_g: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Diagonal blocks of P Σ Pᵀ, P = I − G (GᵀG)⁻¹ Gᵀ, from Σ's diagonal blocks, Σ G (2n, 3) and G."""
    h = g @ np.linalg.inv(g.T @ g)                       # (2n, 3)
    gsg = g.T @ sigma_g                                  # Gᵀ Σ G (3, 3)
    hr = h.reshape(-1, 2, 3)
    sgr = sigma_g.reshape(-1, 2, 3)
    cross = np.einsum("nak,nbk->nab", hr, sgr)           # H_i (Σ G)_iᵀ
    out = blocks - cross - np.swapaxes(cross, 1, 2) + np.einsum("nak,kl,nbl->nab", hr, gsg, hr)
    return 0.5 * (out + np.swapaxes(out, 1, 2))


class NoDegreesOfFreedom(EstimatorError):
    """A μ-weighted fit with no more rows than unknowns: its a-posteriori variance factor, and so
    its covariance, is undefined (the fit itself is fine; the caller warns and leaves it out)."""


def fit_covariance(sol, jac_free: np.ndarray | None, dtheta_dc_free: np.ndarray | None,
                   n_heading: int, weighting: str) -> Covariance:
    """The :class:`Covariance` of a converged fit.

    ``sol`` is the inner solution at the fitted heading; ``jac_free`` the VP Jacobian (rows, N_ψ − 1)
    and ``dtheta_dc_free`` = ∂θ*/∂c (unknowns, N_ψ − 1, internal order: b then P), or None when the
    heading was not estimated (a known heading: no heading term)."""
    n = sol.sounding_b_m.shape[0]
    nc = sol.control_points_m.shape[0]
    rows = sol.residual.size
    n_free = 0 if jac_free is None else jac_free.shape[1]
    dof = rows - (2 * n + 2 * nc + n_free)
    if dof <= 0 and weighting != "sigma":
        raise NoDegreesOfFreedom(
            f"covariance: the mu-weighted fit has no residual degrees of freedom (rows {rows}, "
            f"unknowns {rows - dof}), so its variance factor is undefined: no covariance")
    a_post = float(sol.residual @ sol.residual / dof) if dof > 0 else float("nan")
    factor = 1.0 if weighting == "sigma" else a_post
    if not np.isfinite(factor) or factor <= 0:
        raise EstimatorError(f"covariance: variance factor {factor!r} (rows {rows}, unknowns "
                             f"{rows - dof}) is not finite and > 0")
    blocks, s_inv = normal_inverse_blocks(sol.system)
    blocks = factor * blocks
    cov_p = factor * s_inv
    cov_c = np.zeros((n_heading, n_heading))
    nb = 2 * n
    g = rigid_gauge_basis(sol.sounding_b_m)
    sigma_g = factor * sol.solve_normal(np.concatenate([g, np.zeros((2 * nc, 3))]))[:nb]
    if jac_free is not None and n_free > 0:
        jtj = jac_free.T @ jac_free
        try:
            cov_free = factor * np.linalg.inv(jtj)
        except np.linalg.LinAlgError as exc:
            raise EstimatorError("covariance: the heading Jacobian is rank deficient") from exc
        cov_c[1:, 1:] = cov_free
        d = dtheta_dc_free
        db = d[:nb]
        blocks = blocks + _blocks_from_rows(db, cov_free)
        dp = d[nb:]
        cov_p = cov_p + dp @ cov_free @ dp.T
        sigma_g = sigma_g + db @ (cov_free @ (db.T @ g))
    blocks = 0.5 * (blocks + np.swapaxes(blocks, 1, 2))
    shape = shape_blocks(blocks, sigma_g, g)
    for name, value in (("sounding", blocks), ("shape", shape), ("position", cov_p), ("heading", cov_c)):
        if not np.all(np.isfinite(value)):
            raise EstimatorError(f"covariance: the {name} covariance is not finite")
    return Covariance(sounding_b_m2=blocks, sounding_shape_b_m2=shape, position_control_m2=cov_p,
                      heading_control_rad2=cov_c, variance_factor=float(factor),
                      variance_factor_a_posteriori=a_post)


def nees(error_m: np.ndarray, cov_m2: np.ndarray) -> np.ndarray:
    """Per-point normalised estimation error squared eᵢᵀ Σᵢ⁻¹ eᵢ for errors (n, 2) and blocks (n, 2, 2)."""
    sol = np.linalg.solve(cov_m2, error_m[..., None])[..., 0]
    return np.einsum("na,na->n", error_m, sol)


def integrated_correlation_s(series: np.ndarray, interval_s: float, max_lag: int | None = None) -> float:
    """Integrated autocorrelation time τ = Δt (1 + 2 Σ_k ρ_k) of a residual series (n,) or (n, d)
    sampled every ``interval_s`` (s), per column averaged over the columns; the sum runs over the
    initial positive sequence (Geyer: lags until the first pair sum ρ_{2m} + ρ_{2m+1} ≤ 0). White
    noise gives τ ≈ Δt; a series that shares one error over T seconds gives τ ≈ T."""
    x = np.asarray(series, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    n = x.shape[0]
    if n < 4:
        return float(interval_s)
    x = x - x.mean(axis=0)
    size = 1 << int(np.ceil(np.log2(2 * n)))
    spec = np.fft.rfft(x, size, axis=0)
    acf = np.fft.irfft(spec * np.conj(spec), size, axis=0)[:n].sum(axis=1)
    if not acf[0] > 0:
        return float(interval_s)
    rho = acf / acf[0]
    lags = n // 2 if max_lag is None else min(max_lag, n - 1)
    total = 0.0
    for m in range(0, lags // 2):
        pair = rho[2 * m] + rho[2 * m + 1]
        if pair <= 0:
            break
        total += pair
    tau = interval_s * (2.0 * total - 1.0)
    return float(max(tau, interval_s))


DVL_NOISE_WINDOW_S = 30.0
"""Window (s) of the smoother that :func:`dvl_noise_correlation_s` subtracts from the A2 residuals."""


def dvl_noise_correlation_s(residual: np.ndarray, t_s: np.ndarray,
                            window_s: float = DVL_NOISE_WINDOW_S) -> float:
    """Correlation time (s) of the DVL velocity noise, estimated from the fit's own A2 residuals.

    ``residual`` (n, 2): the velocity rows' residuals (Eq. 13; whitened by a weight constant along
    the record, or not), at the sounding times ``t_s`` (n,). They hold the DVL velocity noise
    (R_Iv δu, Eq. 8) plus the INS velocity error and the spline's misfit of the ice motion, which
    vary over minutes to hours (Schuler 84.4 min, Gauss–Markov times of 10 min, motion periods of
    15 min and more). A cubic Savitzky–Golay smoother over ``window_s`` (scipy.signal) removes those;
    what is left is the noise at periods shorter than the window, and its integrated
    autocorrelation time (:func:`integrated_correlation_s`) is the noise's correlation time: the
    sounding interval for white noise, ≈ T for an error held over blocks of T ≪ ``window_s`` (the
    high-pass biases it low: 1.67 s for T = 2 s at 30 s). A longer window is less biased but lets
    the INS error in: white DVL noise (``paper-physical``) then reads 0.2–0.4 s at 60 s and up to
    1.4 s at 120 s (docs/method.md). Uses neither the truth nor a stated block length. Soundings
    are taken as equally spaced at their median interval (a dropout's gap shortens the estimate
    slightly). Fewer than 4 windows' worth of rows: the median interval."""
    from estimator.savgol import savgol_filter  # scipy.signal's, bit for bit, without importing it

    r = np.asarray(residual, dtype=np.float64).reshape(len(t_s), -1)
    interval = float(np.median(np.diff(t_s))) if len(t_s) > 1 else 1.0
    win = round(window_s / max(interval, 1e-9)) | 1
    if win < 9 or r.shape[0] < 4 * win:
        return interval
    high = r - savgol_filter(r, win, 3, axis=0)
    return integrated_correlation_s(high, interval)


@dataclass(frozen=True)
class NoiseModel:
    """The noise the sampled covariance propagates (:func:`sampled_covariance`). Units in the names.

    DVL (from the survey's stated noise): ``dvl_model`` "paper" draws one horizontal velocity
    error per ``dvl_block_s`` block of σ = ``dvl_fraction`` × |u|; "physical" a per-survey scale
    factor of σ ``dvl_scale_sigma`` plus white per-ping noise ``dvl_white_m_s``. INS rows A1/A2:
    first-order autoregressive errors of σ ``ins_position_m`` / ``ins_velocity_m_s`` and correlation
    time ``ins_position_tau_s`` / ``ins_velocity_tau_s``. Loop pairs: white at their own weight."""

    dvl_model: str
    dvl_fraction: float
    dvl_block_s: float
    dvl_scale_sigma: float
    dvl_white_m_s: float
    ins_position_m: float
    ins_position_tau_s: float
    ins_velocity_m_s: float
    ins_velocity_tau_s: float
    range_m: float = 0.0      # white DVL range noise along the beam, per ping (m)
    # the INS's stated velocity error, consistent in A1 (its integral) and A2, back-smoothed between
    # the GPS fixes: a Schuler oscillation (84.4 min, random phase per axis) of this amplitude, and
    # a first-order Gauss–Markov part of σ ins_gm_velocity_m_s and correlation time ins_gm_tau_s
    ins_schuler_velocity_m_s: float = 0.0
    ins_gm_velocity_m_s: float = 0.0
    ins_gm_tau_s: float = 600.0
    ins_gm_order: int = 1     # 1: first-order (rough, ω⁻²); 2: second-order (smooth, ω⁻⁴) Gauss–Markov
    # the aiding velocity's scale factor (σ, fraction; one draw per survey): an INS velocity error
    # s × the vehicle's velocity ``vehicle_vel_ned_m_s`` (n, 2) at the soundings, position error s × path
    ins_scale_sigma: float = 0.0
    vehicle_vel_ned_m_s: np.ndarray | None = None
    gps_t_s: tuple[float, ...] = ()    # the fix times (s); none: the first and last sounding




NOISE_SOURCES = ("dvl", "range", "ins_a1", "ins_a2", "loop", "ins_stated")
"""The sources :func:`sampled_covariance` draws, in its draw order: the DVL velocity noise, the DVL
range noise, the AR(1) INS rows of A1 and of A2 (at the fit's σ's), the loop pairs (A4, white),
and the INS velocity error the survey states (A1 and A2 consistently)."""


_COLUMNS = 50
"""Draws pushed through Aᵀ at once by :func:`sampled_covariance` (peak memory, not time; Aᵀ's
arithmetic is column by column, the same for any number of columns)."""


def sampled_covariance(search, c_free: np.ndarray, noise: NoiseModel, samples: int = 200,
                       seed: int = 0, weighting: str = "sigma",
                       sources: tuple[str, ...] = NOISE_SOURCES) -> Covariance:
    """Covariance of the fit from the sensors' noise model, by linearised sampling.

    ``samples`` data perturbations δy are drawn from ``noise`` (a seeded Generator: the same fit
    gives the same covariance) and pushed through the linearised estimator: the inner solution
    moves by N⁻¹AᵀW δy and the heading by δc = (J_vpᵀJ_vp)⁻¹ J_vpᵀ W^½ δy, which moves the inner
    solution by (∂θ*/∂c) δc (Eqs. 17, 18). The covariances are the sample second moments. Unlike
    :func:`fit_covariance` this honours noise that is correlated between rows: the DVL's noise
    blocks (one draw shared by every A2 and A3 row in a block, Eqs. 8, 10) or its scale factor, and
    autocorrelated INS errors. With white noise at the fit's own weights both agree (to sampling
    error, √(2/samples) relative).

    The sources: DVL velocity and range; INS position rows A1 and velocity rows A2 as AR(1) errors
    of the fit's σ's (what the residuals show); loop pairs A4; and the INS velocity error the
    survey states (nav attributes), drawn by :func:`estimator.noise_draws.smoothed_ins_error` and
    entering A1 and A2 consistently, as the navigation's own error does: the position spline
    absorbs most of it, and what it cannot follow reaches the map through the heading, leaving
    little residual. The (rows × samples) δy are assembled in place by
    :func:`estimator.noise_draws.whitened_draws`; Aᵀ takes them :data:`_COLUMNS` at a time, N⁻¹
    (the factor in hand) all at once.

    ``sources`` (a subset of :data:`NOISE_SOURCES`) propagates only those; every source is drawn
    all the same (the same seed gives the same draws), so the covariances of disjoint subsets add
    up to that of their union up to the sampling cross terms.
    """
    unknown = sorted(set(sources) - set(NOISE_SOURCES))
    if unknown:
        raise EstimatorError(f"sampled_covariance: unknown noise source(s) {unknown}; "
                             f"known: {list(NOISE_SOURCES)}")
    on = {name: float(name in sources) for name in NOISE_SOURCES}
    obs = search.obs
    sol, _ = search.evaluate(c_free, refine=True)
    jac, dtheta = search.jacobian_and_dtheta(c_free)
    wg = noise_draws.whitened_draws(search, sol, c_free, noise, np.random.default_rng(seed), samples, on)
    n, k = obs.n, samples
    jtw = jac.T @ wg
    # Aᵀ δy a few draws (columns) at a time: each column's arithmetic is the same, while Aᵀ's
    # temporaries stay a fraction of the (rows × k) draws, which are gone before the solve (its
    # banded substitutions and tall products take all k columns at once: they round alike only so)
    rhs = np.empty((2 * (n + sol.control_points_m.shape[0]), k))
    for start in range(0, k, _COLUMNS):
        cols = slice(start, min(start + _COLUMNS, k))
        rhs[:, cols] = sol.apply_matrix_t(np.ascontiguousarray(wg[:, cols]))
    del wg
    dth = sol.solve_normal(rhs)
    del rhs
    jtj_inv = np.linalg.inv(jac.T @ jac)
    dc = jtj_inv @ jtw
    dth += dtheta @ dc
    nb = 2 * n
    db = dth[:nb].reshape(n, 2, k)
    g = rigid_gauge_basis(sol.sounding_b_m)
    shape = g @ np.linalg.solve(g.T @ g, g.T @ db.reshape(nb, k))
    shape = np.subtract(db.reshape(nb, k), shape, out=shape).reshape(n, 2, k)
    blocks = np.einsum("nak,nbk->nab", db, db) / k
    shape_blocks_ = np.einsum("nak,nbk->nab", shape, shape) / k
    cov_p = dth[nb:] @ dth[nb:].T / k
    cov_c = np.zeros((search.basis.n_basis, search.basis.n_basis))
    cov_c[1:, 1:] = dc @ dc.T / k
    rows_total = sol.residual.size
    dof = rows_total - (nb + 2 * sol.control_points_m.shape[0] + jac.shape[1])
    a_post = float(sol.residual @ sol.residual / dof) if dof > 0 else float("nan")
    return Covariance(sounding_b_m2=blocks, sounding_shape_b_m2=shape_blocks_, position_control_m2=cov_p,
                      heading_control_rad2=cov_c, variance_factor=1.0, variance_factor_a_posteriori=a_post,
                      nees_quantiles=noise_draws.draw_nees_quantiles(shape, shape_blocks_))
