"""Track pairs by registering the late pass onto the early pass: a rigid 2-D fit by arc-length lag.

The nearest-point pairs of :func:`estimator.pairs.closure.pairs_on_track` are right only when the
constant-rate track closes on the same ice. Under a varying rate (tidal and inertial wobble, a
reversal) the best constant rate bends the track, and its late pass crosses the early pass on
other ice, tens to hundreds of metres from the true partner. A heading error that accrues between
the passes, however, moves the late pass nearly *rigidly*: over the overlap (a few minutes) the
track's heading error changes by less than a degree, whatever it has reached. So the late pass is
matched to the early pass up to a rigid motion (rotation φ, translation t), found from the track's
own shape (the wall's bends, bays and corners at the vehicle's depth):

1. The DVL-only sounding track (m, in b) under the rate of the closure search, resampled every
   ``ds`` m of its arc length s (``ds`` the median spacing of the soundings).
2. For each lag L (m) the late points at s ∈ [L, s_end] are paired with the early points at
   s − L and fitted by the least-squares rigid motion (2-D Kabsch, :func:`rigid_fit`); L runs over
   overlaps s_end − L from :data:`MIN_OVERLAP_M` to the early pass's length
   (``pairs.early_fraction`` of s_end). The lag of the least RMS residual wins.
3. The late soundings of that overlap, moved by the rigid motion, are projected onto the early
   polyline (:func:`estimator.pairs.closure.project_onto_track`): the pairs, across the wall
   (the fit weights a track pair across the wall only, so a slip along a straight wall, where
   the lag is not determined, does no harm).

The rate that closes the pairs best (mean squared gap, as the ``given`` source) starts the outer
loop, and its track gives the wall direction at each pair (the across-wall weighting).

Units: m, s, rad; positions in b (north/east axes at t_1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.fft as sp_fft
from scipy.optimize import minimize_scalar

from estimator.errors import EstimatorError
from estimator.frames import rotate
from estimator.pairs.closure import pair_gaps, pairs_on_track, project_onto_track, rate_closing_pairs
from estimator.pairs.tracks import constant_rate_track
from estimator.pairs.types import LoopPairs

if TYPE_CHECKING:
    from estimator.config import FitConfig
    from estimator.observations import Observations

#: The shortest overlap (m) the lag scan tries: a few sounding spacings and a fraction of a stand-off,
#: below which any two stretches of wall match.
MIN_OVERLAP_M = 20.0
#: The largest RMS (m) of a rigid match of the passes that counts as the same ice; measured at the
#: true lag 0.03–1.3 m on typical-like surveys (wall seen from different stand-offs, Janus beams),
#: and ≥ 9 m where a long window matched a bend of other ice.
MAX_RMS_M = 2.5


@dataclass(frozen=True)
class Registration:
    """The rigid motion x_early ≈ R(φ) x_late + t of the late overlap onto the early pass: the
    lag ``lag_m`` (m of arc), ``overlap_m`` (m), ``phi_rad``, ``shift_m`` (2,), the RMS residual
    ``rms_m`` and the RMS of the lags scanned (``scan_rms_m``, over ``scan_overlap_m``)."""

    lag_m: float
    overlap_m: float
    phi_rad: float
    shift_m: np.ndarray
    rms_m: float
    scan_overlap_m: np.ndarray
    scan_rms_m: np.ndarray
    scan_line_m: np.ndarray

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Late points (p, 2), m, moved onto the early pass."""
        return rotate(np.full(points.shape[0], self.phi_rad), points) + self.shift_m[None, :]


def arc_length(points: np.ndarray) -> np.ndarray:
    """Cumulative chord length (n,) of the polyline ``points`` (n, 2), m, from 0."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])


def rigid_fit(late: np.ndarray, early: np.ndarray) -> tuple[float, float, np.ndarray]:
    """The least-squares rigid motion ``early ≈ R(φ) late + t`` of paired points (p, 2), m (2-D
    Kabsch: φ = atan2(Σ a×b, Σ a·b) over the centred points): (RMS residual m, φ rad, t m)."""
    ca, cb = late.mean(axis=0), early.mean(axis=0)
    a, b = late - ca, early - cb
    phi = float(np.arctan2(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), np.sum(a * b)))
    moved = rotate(np.full(a.shape[0], phi), a)
    rms = float(np.sqrt(np.mean(np.sum((b - moved) ** 2, axis=1))))
    return rms, phi, cb - rotate(np.array([phi]), ca[None, :])[0]


def straightness(points: np.ndarray) -> float:
    """RMS distance (m) of ``points`` (p, 2) to their least-squares straight line."""
    centred = points - points.mean(axis=0)
    return float(np.sqrt(np.linalg.eigvalsh(centred.T @ centred)[0] / max(points.shape[0], 1)))


def window_fits(x: np.ndarray, sizes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each window size w of ``sizes``: the RMS residual (m) of :func:`rigid_fit` of the last w
    points of ``x`` (m, 2) onto its first w (late point m − w + i on early point i), and the
    :func:`straightness` of the first w, all at once. The fit's sums are prefix sums and, for the
    cross terms Σ x[m − w + i]_p x[i]_q, one cross-correlation (zero-padded FFT) per axis pair;
    the least squared residual of a rigid 2-D fit is Σ|a|² + Σ|b|² − 2 |(Σ a·b, Σ a×b)| over the
    centred points."""
    m = x.shape[0]
    size = sp_fft.next_fast_len(2 * m, real=True)   # zero-padded: no wrap-around for lags 0 … m − 1
    spectra = [sp_fft.rfft(x[:, p], size) for p in (0, 1)]
    w = sizes.astype(np.float64)
    csum = np.vstack([np.zeros(2), np.cumsum(x, axis=0)])
    csq = np.concatenate([[0.0], np.cumsum(np.sum(x * x, axis=1))])
    first, first_sq = csum[sizes], csq[sizes]                         # Σ over the first w
    last, last_sq = csum[m] - csum[m - sizes], csq[m] - csq[m - sizes]  # Σ over the last w

    def cross(p: int, q: int) -> np.ndarray:   # Σ_i x[m − w + i, p] x[i, q]: lag k = m − w
        return sp_fft.irfft(spectra[p] * np.conj(spectra[q]), size)[m - sizes]

    dot = cross(0, 0) + cross(1, 1) - np.sum(last * first, axis=1) / w
    det = cross(0, 1) - cross(1, 0) - (last[:, 0] * first[:, 1] - last[:, 1] * first[:, 0]) / w
    spread = (last_sq - np.sum(last**2, axis=1) / w) + (first_sq - np.sum(first**2, axis=1) / w)
    rms = np.sqrt(np.maximum(spread - 2 * np.hypot(dot, det), 0.0) / w)
    # the first w points' scatter matrix, its least eigenvalue: the straight line's residual
    cxy = np.vstack([np.zeros(3), np.cumsum(np.column_stack([x[:, 0] ** 2, x[:, 1] ** 2,
                                                             x[:, 0] * x[:, 1]]), axis=0)])[sizes]
    sxx = cxy[:, 0] - first[:, 0] ** 2 / w
    syy = cxy[:, 1] - first[:, 1] ** 2 / w
    sxy = cxy[:, 2] - first[:, 0] * first[:, 1] / w
    least = 0.5 * (sxx + syy) - np.hypot(0.5 * (sxx - syy), sxy)
    return rms, np.sqrt(np.maximum(least, 0.0) / w)


def register_passes(points: np.ndarray, config: FitConfig, near_lag_m: float | None = None
                    ) -> Registration:
    """The lag scan of the module doc on the sounding track ``points`` (n, 2), m; with
    ``near_lag_m``, only over the lags within ``pairs.max_distance_m`` of it (a re-pairing keeps
    the overlap it had and refines it)."""
    s = arc_length(points)
    total = float(s[-1])
    ds = float(np.median(np.diff(s)))
    if not np.isfinite(ds) or ds <= 0:
        raise EstimatorError("no loop-closure pairs found: the DVL track does not move")
    ds = max(ds, total / 20000.0)   # at most 20 000 resampled points, to bound the scan's cost
    grid = np.arange(0.0, total, ds)
    res = np.column_stack([np.interp(grid, s, points[:, 0]), np.interp(grid, s, points[:, 1])])
    lo = max(int(np.ceil(MIN_OVERLAP_M / ds)), 3)   # (a rigid fit needs 3 points)
    hi = int(np.floor(config.pairs.early_fraction * total / ds))
    if hi < lo:
        raise EstimatorError(
            f"no loop-closure pairs found: the DVL track ({total:.0f} m) is too short for an overlap of "
            f"{lo * ds:.0f} m (estimator.pairs.register.MIN_OVERLAP_M = {MIN_OVERLAP_M} m, 3 soundings) "
            f"within its early pass (pairs.early_fraction = {config.pairs.early_fraction})")
    m = grid.size
    overlaps = np.arange(lo, hi + 1)
    if near_lag_m is not None:
        overlaps = overlaps[np.abs(grid[m - overlaps] - near_lag_m) <= config.pairs.max_distance_m]
        if overlaps.size == 0:
            raise EstimatorError(f"no loop-closure pairs found: the lag {near_lag_m:.0f} m lies outside "
                                 "the overlaps the track can hold")
    rms, line = window_fits(res - res.mean(axis=0), overlaps)
    # the least RMS against the window's own bending (a short or straight window matches anywhere),
    # among the windows matched within MAX_RMS_M (else the least RMS)
    score = np.where(rms <= MAX_RMS_M, rms / np.maximum(line, 1e-12), np.inf)
    best = int(np.argmin(score)) if np.isfinite(score).any() else int(np.argmin(rms))
    # the lag refined between the grid's neighbours: the late grid points from L on, paired with
    # the early track interpolated at s − L (the RMS is smooth in L there; the grid's step is a
    # sounding spacing, a slip along the wall of up to half of it)
    lag0 = float(grid[m - int(overlaps[best])])

    def fit_at(lag: float) -> tuple[float, float, np.ndarray]:
        late = grid >= lag
        early = np.column_stack([np.interp(grid[late] - lag, s, points[:, 0]),
                                 np.interp(grid[late] - lag, s, points[:, 1])])
        return rigid_fit(res[late], early)

    found = minimize_scalar(lambda lag: fit_at(lag)[0], bounds=(lag0 - ds, lag0 + ds), method="bounded",
                            options={"xatol": 1e-3 * ds})
    lag = float(found.x) if found.fun <= fit_at(lag0)[0] else lag0
    value, phi, shift = fit_at(lag)
    return Registration(lag_m=lag, overlap_m=total - lag, phi_rad=phi, shift_m=shift, rms_m=value,
                        scan_overlap_m=overlaps * ds, scan_rms_m=rms, scan_line_m=line)


def registered_pairs(obs: Observations, config: FitConfig, rate: float, source: str = "track",
                     points: np.ndarray | None = None, reg: Registration | None = None,
                     near_lag_m: float | None = None) -> tuple[LoopPairs, Registration]:
    """Pairs of the late overlap on the early pass by registration (module doc), on the DVL-only
    track ``points`` (n, 2), m (default: under the constant rate ``rate``, rad/s), and the
    registration. Without ``points`` the pairs carry the constant rate that closes them best and its
    track; with ``points`` (a re-pairing under a fitted heading) they carry ``rate`` and ``points``."""
    given_track = points is not None
    if points is None:
        points = constant_rate_track(obs, rate)
    reg = register_passes(points, config, near_lag_m) if reg is None else reg
    s = arc_length(points)
    early = np.flatnonzero(s <= config.pairs.early_fraction * s[-1])
    late = np.flatnonzero(s >= reg.lag_m)
    if early.size < 2 or late.size < 1:
        raise EstimatorError("no loop-closure pairs found: the registered overlap holds too few soundings")
    k, j, alpha, dist = project_onto_track(points, early, late, reg.apply(points[late]),
                                           config.pairs.max_distance_m)
    if k.size == 0:
        raise EstimatorError(
            f"no loop-closure pairs found: no late sounding of the registered overlap "
            f"({reg.overlap_m:.0f} m, RMS {reg.rms_m:.2f} m) lies within FitConfig.pairs.max_distance_m "
            f"= {config.pairs.max_distance_m} m of the early track")
    if k.size > config.pairs.max_count:
        pick = np.unique(np.linspace(0, k.size - 1, config.pairs.max_count).round().astype(int))
        k, j, alpha, dist = k[pick], j[pick], alpha[pick], dist[pick]
    if given_track:
        return LoopPairs(k=k, j=j, alpha=alpha, distance_m=dist, rate_rad_s=rate, source=source,
                         track_b_m=points, matching="register"), reg
    gaps = pair_gaps(obs, k, j, alpha)
    closing = rate_closing_pairs(gaps, config, np.mean)
    return LoopPairs(k=k, j=j, alpha=alpha, distance_m=gaps(closing)[0], rate_rad_s=closing, source=source,
                     track_b_m=constant_rate_track(obs, closing), matching="register"), reg


def registration_diagnostics(reg: Registration) -> dict[str, float]:
    """The registration's figures for ``Estimate.diagnostics`` (flat, unit-suffixed)."""
    return {"register_lag_m": reg.lag_m, "register_overlap_m": reg.overlap_m,
            "register_phi_rad": reg.phi_rad, "register_rms_m": reg.rms_m}


def repair_pairs(obs: Observations, config: FitConfig, loop: LoopPairs, points: np.ndarray) -> LoopPairs:
    """The fit's re-pairing of ``loop`` on the DVL-only track ``points`` (n, 2), m, of a fitted
    heading, the way ``loop`` was matched (``loop.matching``: ``"nearest"``,
    :func:`estimator.pairs.closure.pairs_on_track`; ``"register"``, :func:`registered_pairs`);
    ``loop.rate_rad_s`` is carried along. Registered pairs are registered again only near the lag
    they have on the new track: a heading that closes the track better need not be right (the
    heading fitted without loop closure can be tens of degrees off), and a free scan on its track
    can match other ice."""
    if loop.matching == "register":   # registered again near the lag the pairs have on this track
        s = arc_length(points)
        lag = float(np.median(s[loop.k] - ((1 - loop.alpha) * s[loop.j] + loop.alpha * s[loop.j + 1])))
        return registered_pairs(obs, config, loop.rate_rad_s, points=points, near_lag_m=lag)[0]
    return pairs_on_track(obs, config, loop.rate_rad_s, points=points)


def lag_disagreement_m(points: np.ndarray, loop: LoopPairs, reg: Registration) -> float:
    """How far (m of arc, median over the pairs) the pairs ``loop`` on the track ``points`` put
    each late sounding from where the registration's lag puts it: |s_k − s(j, α) − L|."""
    s = arc_length(points)
    partner = (1 - loop.alpha) * s[loop.j] + loop.alpha * s[loop.j + 1]
    return float(np.median(np.abs(s[loop.k] - partner - reg.lag_m)))


def checked_pairs(obs: Observations, config: FitConfig, nearest: LoopPairs, points: np.ndarray,
                  rate: float) -> tuple[LoopPairs, dict]:
    """``pairs.track_matching = "checked"``: the nearest-point pairs ``nearest`` (found on the
    track ``points`` under the closure search's heading, ``rate`` rad/s) unless the registration
    of the passes (:func:`register_passes`) puts the late pass further along the wall than
    ``pairs.max_distance_m`` (the tolerance of a pair) from where they put it: then the
    registered pairs. Two pairings of different kinds that agree are kept as they were."""
    reg = register_passes(points, config)
    disagreement = lag_disagreement_m(points, nearest, reg)
    details = {**registration_diagnostics(reg), "register_disagreement_m": disagreement}
    if disagreement <= config.pairs.max_distance_m:
        return nearest, details | {"track_matching": "nearest"}
    same_track = config.pairs.heading_model == "constant"   # ``points``: the constant-rate track
    return (registered_pairs(obs, config, rate, reg=reg if same_track else None)[0],
            details | {"track_matching": "register"})
