"""How well a DVL-only track closes its loop, the constant rate that closes it best, and the pairs
of its late pass on its early pass (Eq. 15).

The *overlap* is the late pass from the late sounding that passes closest to the track's start on
(the re-ensonified ice). The *closure objective* of a track is the mean truncated squared distance
of the overlap's points to the early pass, the start gap counted as one more point (m²). The
``track`` source chooses the constant heading rate ω (rad/s) that minimises it: on a grid of rates
over ±``pairs.rate_bound_rad_s``, all measured at once (:func:`closure_values`, with the very values
one KD-tree per rate would give), then refined by a bounded 1-D search. The pairs are then each
overlap sounding near the early track with the closest point of the early polyline
(:func:`pairs_on_track`). Given pairs get the rate that closes them best (:func:`pairs_from_given`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.spatial import KDTree

from estimator.eq10 import segment_integrator
from estimator.errors import EstimatorError
from estimator.pairs.nearest import nearest_capped
from estimator.pairs.tracks import (
    arc_fraction,
    constant_rate_track,
    constant_rate_tracks,
    decimated_tracks_fn,
    early_late_passes,
    sounding_track,
)
from estimator.pairs.types import LoopPairs

if TYPE_CHECKING:
    from estimator.config import FitConfig
    from estimator.observations import Observations


# ---- the closure objective -----------------------------------------------------------------------
def overlap_start(points: np.ndarray, late: np.ndarray) -> tuple[int, float]:
    """Where the overlap begins in ``late``: the index (into ``late``) of the late point closest to
    the track's start ``points[0]``, and its distance to the start, m."""
    start_gap = np.linalg.norm(points[late] - points[0], axis=1)
    k0 = int(np.argmin(start_gap))
    return k0, float(start_gap[k0])


def late_overlap(points: np.ndarray, early: np.ndarray, late: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, float]:
    """The late points from the one closest to the track's start on (the re-ensonified overlap),
    their distances to the early track (m), and the distance of that first one to the start (m)."""
    k0, gap = overlap_start(points, late)
    overlap = late[k0:]
    dist, _ = KDTree(points[early]).query(points[overlap])
    return overlap, dist, gap


def closure_value(points: np.ndarray, early: np.ndarray, late: np.ndarray, cap: float) -> float:
    """The closure objective of one track ``points`` (n, 2), m², by a KD-tree: the mean truncated
    squared distance of the overlap to the early track, the start gap counted as one more point.
    Starting the overlap at the track's start keeps a wrong rate from winning by laying the approach
    to the start along the early pass; an overlap of fewer than 3 points counts as ``cap``."""
    overlap, dist, gap = late_overlap(points, early, late)
    if overlap.size < 3:
        return cap**2
    return float((np.sum(np.minimum(dist, cap) ** 2) + min(gap, cap) ** 2) / (overlap.size + 1))


def closure_values(tracks: np.ndarray, early: np.ndarray, late: np.ndarray, cap: float) -> np.ndarray:
    """:func:`closure_value` of each track, bit for bit, for many tracks (2, g, n) at once and
    without a KD-tree per track (see :func:`estimator.pairs.nearest.nearest_capped`)."""
    dx, dy = tracks[0][:, late] - tracks[0][:, :1], tracks[1][:, late] - tracks[1][:, :1]
    start_gap = np.sqrt(dx * dx + dy * dy)
    k0 = np.argmin(start_gap, axis=1).tolist()
    squares = nearest_capped(tracks, early, late, cap) ** 2
    values = np.empty(tracks.shape[1])
    for row, k in enumerate(k0):
        size = late.size - k    # the overlap: the late points from the one closest to the start on
        if size < 3:
            values[row] = cap**2
        else:
            gap = float(start_gap[row, k])
            values[row] = float((squares[row, k:].sum() + min(gap, cap) ** 2) / (size + 1))
    return values


def polyline_distances(points: np.ndarray, early: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Distances (m) of ``query`` (q, 2) to the early polyline ``points[early]``: to the nearer of
    the two segments about each query's nearest early point (as :func:`project_onto_track`)."""
    _, nearest = KDTree(points[early]).query(query)
    j0, j_last = early[nearest], early[-1]
    _, d_a = project_onto_segments(points, np.clip(j0 - 1, 0, j_last - 1), query)
    _, d_b = project_onto_segments(points, np.clip(j0, 0, j_last - 1), query)
    return np.minimum(d_a, d_b)


def polyline_closure_value(points: np.ndarray, early: np.ndarray, late: np.ndarray, cap: float) -> float:
    """:func:`closure_value` with each overlap point's distance to the early *polyline* instead of
    to its nearest early *point* (``pairs.closure_distance = "segment"``), m².

    Why. The nearest-point distance of a late point that sits a fraction u of the early points'
    spacing h along the wall from its partner is √(d² + (u h)²), u ∈ [−½, ½]: the objective carries
    a ripple of up to (h/2)² m² peak to peak whose period in the rate is the rate that slides the late
    pass one spacing along the wall (h ≈ 1.8 m on the decimated tracks of a 2–4 km loop: a period of
    ≈ 2e-6 rad/s, ≈ 0.3 m² deep against a minimum of ≈ 0.2 m²). Its local minima, a spacing apart,
    are chosen between by the noise: on the own scenario of reports/faults/hard, seed 9, the ping
    screen's replacement of 497 outliers (median error 0.03 σ) moved the chosen rate from one to the
    next (3.63e-5 → 4.00e-5 rad/s), slid every pair 3.2 m along the wall and took the map from 0.39
    to 0.88 m. The distance to the polyline has no ripple (it is continuous in the slide); the
    objective is smooth there."""
    k0, gap = overlap_start(points, late)
    overlap = late[k0:]
    if overlap.size < 3:
        return cap**2
    dist = polyline_distances(points, early, points[overlap])
    return float((np.sum(np.minimum(dist, cap) ** 2) + min(gap, cap) ** 2) / (overlap.size + 1))


def closure_objective(obs: Observations, config: FitConfig, rate: float,
                      points: np.ndarray | None = None) -> float:
    """The closure objective at the soundings for a track (default: constant rate ``rate``), on
    nearest-point distances or (``pairs.closure_distance = "segment"``) on the early polyline."""
    if points is None:
        points = constant_rate_track(obs, rate)
    early, late = early_late_passes(obs, config)
    if config.pairs.closure_distance == "segment":
        return polyline_closure_value(np.asarray(points, dtype=np.float64), early, late, config.pairs.cap_m)
    # the batched (compiled) form: closure_value's value, bit for bit, without a KD-tree
    return float(closure_values(np.asarray(points, dtype=np.float64).T[:, None, :], early, late,
                                config.pairs.cap_m)[0])


# ---- the heading that closes the track -----------------------------------------------------------
def rate_grid_search(obs: Observations, config: FitConfig):
    """What a search for the rate closing the DVL-only track starts from: the decimated tracks'
    builder (rates → tracks), the early and late passes' indices into them, and the grid of rates
    over ±pairs.rate_bound_rad_s, fine enough that neighbouring rates differ by ≤ 10 mrad of heading
    at the end. Raises EstimatorError when the track cannot hold an early and a late pass."""
    tracks, idx = decimated_tracks_fn(obs)
    frac = arc_fraction(obs, obs.t_ping_s[idx])
    early = np.flatnonzero(frac <= config.pairs.early_fraction)
    late = np.flatnonzero(frac >= 1 - config.pairs.late_fraction)
    if early.size < 2 or late.size < 1:
        raise EstimatorError("no loop-closure pairs found: the DVL track is too short to hold an "
                             "early and a late pass")
    bound = config.pairs.rate_bound_rad_s
    duration = float(obs.t_ping_s[-1] - obs.t_ping_s[0])
    n_grid = max(config.pairs.rate_grid, int(np.ceil(2 * bound * duration / 1e-2)) + 1)
    return tracks, early, late, np.linspace(-bound, bound, n_grid)


def constant_rate_from_track(obs: Observations, config: FitConfig) -> float:
    """The constant heading rate (rad/s) that best closes the DVL-only track: the closure objective
    (:func:`closure_value`) on a grid of rates over ±pairs.rate_bound_rad_s, then a bounded 1-D
    search between the best grid rate's neighbours. The grid's tracks are built and measured
    together (:func:`closure_values`), with the very values one KD-tree per rate would give. With
    ``pairs.closure_distance = "segment"`` the best grid rate and its two neighbours each side are
    measured again on the early polyline (:func:`polyline_closure_value`, free of the nearest-point
    ripple), and the 1-D search runs on that."""
    tracks, early, late, grid = rate_grid_search(obs, config)
    n_grid = grid.size
    cap = config.pairs.cap_m

    def objectives(rates: np.ndarray, chunk: int = 64) -> np.ndarray:
        # the grid's tracks are built and measured ``chunk`` rates at a time, to bound the memory
        return np.concatenate([closure_values(tracks(rates[i:i + chunk]), early, late, cap)
                               for i in range(0, rates.size, chunk)])

    values = objectives(grid)
    best = int(np.argmin(values))
    measure = objectives
    if config.pairs.closure_distance == "segment":
        # the grid (nearest points, rippled) finds the basin; the polyline distance (smooth) its
        # minimum, among the grid's best rate and two neighbours each side, then between neighbours
        def measure(rates: np.ndarray) -> np.ndarray:
            return np.array([polyline_closure_value(track.T, early, late, cap)
                             for track in np.moveaxis(tracks(rates), 1, 0)])

        near = np.arange(max(best - 2, 0), min(best + 3, n_grid))
        values = np.full(n_grid, np.inf)
        values[near] = measure(grid[near])
        best = int(np.argmin(values))
    lo, hi = grid[max(best - 1, 0)], grid[min(best + 1, n_grid - 1)]
    res = minimize_scalar(lambda r: float(measure(np.array([r]))[0]), bounds=(lo, hi),
                          method="bounded", options={"xatol": 1e-12 + 1e-6 * (hi - lo)})
    return float(res.x) if res.fun <= values[best] else float(grid[best])


def quadratic_track(obs: Observations, config: FitConfig, rate: float) -> np.ndarray:
    """The DVL-only sounding track under the linearly varying rate ψ = ω τ + ½ ω̇ τ² that best closes
    it (Nelder–Mead on the closure objective from the constant rate ``rate``, ω̇ = 0)."""
    from scipy.optimize import minimize

    tau = obs.t_ping_s - obs.t_ping_s[0]
    duration = max(float(tau[-1]), 1e-9)
    early, late = early_late_passes(obs, config)

    integrator = segment_integrator(obs)   # Eq. 10's interval integrals, for every trial heading

    def track(x):
        w, dw = x[0], x[1] / duration
        return sounding_track(obs, w * tau + 0.5 * dw * tau**2, w + dw * tau, integrator)

    def objective(x):
        return closure_value(track(x), early, late, config.pairs.cap_m)

    step = max(abs(rate), 1e-5)
    res = minimize(objective, [rate, 0.0], method="Nelder-Mead",
                   options={"initial_simplex": [[rate, 0.0], [rate + 0.1 * step, 0.0], [rate, 0.5 * step]],
                            "xatol": 1e-10, "fatol": 1e-6, "maxfev": 300})
    return track(res.x)


# ---- the pairs of the late pass on the early track -----------------------------------------------
def project_onto_segments(points: np.ndarray, j: np.ndarray, query: np.ndarray
                          ) -> tuple[np.ndarray, np.ndarray]:
    """Each ``query`` point (p, 2) projected onto the segment (``points[j]``, ``points[j + 1]``):
    the fraction α in [0, 1] along it and the distance to the projection, m."""
    a, b = points[j], points[j + 1]
    ab = b - a
    alpha = np.clip(np.einsum("ij,ij->i", query - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab),
                                                                       1e-300), 0.0, 1.0)
    dist = np.linalg.norm(a + alpha[:, None] * ab - query, axis=1)
    return alpha, dist


def project_onto_track(points: np.ndarray, early: np.ndarray, late: np.ndarray, query: np.ndarray,
                       max_distance_m: float) -> tuple[np.ndarray, ...]:
    """Project ``query`` (the late soundings ``late``, perhaps moved) onto the early polyline
    ``points[early]``: the kept (k, j, α, distance_m) of those within ``max_distance_m`` of it. A
    projection clamped to the very start of the early track lies off it (not the same ice)."""
    _, nearest = KDTree(points[early]).query(query)
    j0 = early[nearest]
    j_last = early[-1]
    cand_a = np.clip(j0 - 1, 0, j_last - 1)
    cand_b = np.clip(j0, 0, j_last - 1)
    al_a, d_a = project_onto_segments(points, cand_a, query)
    al_b, d_b = project_onto_segments(points, cand_b, query)
    use_b = d_b < d_a
    j = np.where(use_b, cand_b, cand_a)
    alpha = np.where(use_b, al_b, al_a)
    dist = np.where(use_b, d_b, d_a)
    keep = (dist <= max_distance_m) & ~((j == 0) & (alpha <= 0.0))
    return late[keep], j[keep], alpha[keep], dist[keep]


def pairs_on_track(obs: Observations, config: FitConfig, rate: float, source: str = "track",
                   points: np.ndarray | None = None) -> LoopPairs:
    """Pairs (k, j, α, distance) of late soundings near the early track of ``points`` (n, 2; by
    default the DVL track under the constant rate ψ = ω (t − t_1))."""
    if points is None:
        points = constant_rate_track(obs, rate)
    early, late = early_late_passes(obs, config)
    if early.size < 2 or late.size < 1:
        raise EstimatorError("no loop-closure pairs found: too few soundings in the early or late pass "
                             f"({early.size} early, {late.size} late)")
    late = late[overlap_start(points, late)[0]:]   # the overlap
    k, j, alpha, dist = project_onto_track(points, early, late, points[late], config.pairs.max_distance_m)
    if k.size == 0:
        raise EstimatorError(
            f"no loop-closure pairs found: under the heading (constant rate {rate:.3e} rad/s) no late "
            f"sounding lies within FitConfig.pairs.max_distance_m = {config.pairs.max_distance_m} m of "
            "the early track; does the survey overlap its start? (or pass pairs=)"
        )
    if k.size > config.pairs.max_count:
        pick = np.unique(np.linspace(0, k.size - 1, config.pairs.max_count).round().astype(int))
        k, j, alpha, dist = k[pick], j[pick], alpha[pick], dist[pick]
    return LoopPairs(k=k, j=j, alpha=alpha, distance_m=dist, rate_rad_s=rate, source=source,
                     track_b_m=points)


# ---- the rate that closes given pairs ------------------------------------------------------------
def validate_pairs(pairs: np.ndarray, n: int) -> np.ndarray:
    """Check given pairs (p, 3 or 4) of (k, j, α[, distance]) against n soundings."""
    pairs = np.atleast_2d(np.asarray(pairs, dtype=np.float64))
    if pairs.ndim != 2 or pairs.shape[1] not in (3, 4) or pairs.shape[0] == 0:
        raise EstimatorError(f"pairs has shape {pairs.shape}; expected (p, 3) rows of (k, j, alpha), "
                             "p >= 1 (no loop-closure pairs given)")
    for i, row in enumerate(pairs):
        k, j, a = row[0], row[1], row[2]
        if not np.all(np.isfinite(row)):
            raise EstimatorError(f"pairs[{i}] = {row.tolist()} is not finite")
        if k != int(k) or j != int(j) or not (0 <= k < n) or not (0 <= j < n - 1):
            raise EstimatorError(f"pairs[{i}] = {row.tolist()}: k must be in [0, {n}) and j in "
                                 f"[0, {n - 1}), both integers")
        if not 0 <= a <= 1:
            raise EstimatorError(f"pairs[{i}] alpha = {a!r} must be in [0, 1]")
        if k in (j, j + 1):
            raise EstimatorError(f"pairs[{i}] = {row.tolist()}: k must differ from j and j + 1")
    return pairs


def pair_gaps(obs: Observations, k: np.ndarray, j: np.ndarray, alpha: np.ndarray
              ) -> Callable[[np.ndarray], np.ndarray]:
    """Rates ω (g,) ↦ the gaps (g, p), m, of the pairs (k, j, α) on the constant-rate DVL tracks
    (:func:`estimator.pairs.tracks.constant_rate_tracks`; Eq. 10's interval integrals built once
    for every trial rate)."""
    integrator = segment_integrator(obs)

    def gaps(rates: np.ndarray) -> np.ndarray:
        p = constant_rate_tracks(obs, np.atleast_1d(rates), integrator)
        return np.linalg.norm(p[:, k] - ((1 - alpha)[:, None] * p[:, j] + alpha[:, None] * p[:, j + 1]),
                              axis=-1)

    return gaps


def rate_closing_pairs(gaps: Callable[[np.ndarray], np.ndarray], config: FitConfig, average) -> float:
    """The constant rate ω minimising ``average`` of the squared pair gaps (``gaps``: rates (g,) ↦
    gaps (g, p)): a coarse grid over ±pairs.rate_bound_rad_s (the gap is smooth in ω), all its
    tracks at once, then a bounded 1-D search around the best."""
    bound = config.pairs.rate_bound_rad_s
    grid = np.linspace(-bound, bound, config.pairs.rate_grid)
    values = average(gaps(grid) ** 2, axis=1)
    best = int(np.argmin(values))
    lo, hi = grid[max(best - 1, 0)], grid[min(best + 1, grid.size - 1)]
    res = minimize_scalar(lambda r: float(average(gaps(r)[0] ** 2)), bounds=(lo, hi), method="bounded",
                          options={"xatol": 1e-12 + 1e-6 * (hi - lo)})
    return float(res.x)


def pairs_from_given(obs: Observations, config: FitConfig, given: np.ndarray, source: str = "given"
                     ) -> LoopPairs:
    """Given pairs (p, 3 or 4; :func:`validate_pairs`) as :class:`LoopPairs`, with the constant
    rate that closes them best (mean squared gap) and their gaps on its track."""
    pairs = validate_pairs(given, obs.n)
    k, j, alpha = pairs[:, 0].astype(int), pairs[:, 1].astype(int), pairs[:, 2]
    gaps = pair_gaps(obs, k, j, alpha)
    rate = rate_closing_pairs(gaps, config, np.mean)
    return LoopPairs(k=k, j=j, alpha=alpha, distance_m=gaps(rate)[0], rate_rad_s=rate, source=source)
