"""Several passes over the same ice (a survey of several loops): the sounding track split into
passes, and every later pass paired with every earlier one (Eq. 15's pairs for A4).

From survey data only. The DVL-only sounding track in b (:mod:`estimator.pairs.tracks`, under the
constant rate that lays its passes best on one another, :func:`rate_closing_passes`, or the
fitted heading when the fit re-pairs) winds around the iceberg once per loop. Its winding
angle w(t) (rad) about the centroid of the track's points, unwrapped, signed so that it grows,
and made non-decreasing (a running maximum: where a concave wall makes the angle step back, the
pass does not), numbers the passes: pass ⌊w / 2π⌋. A one-loop survey has pass 0 (the loop) and
pass 1 (the overlap); a survey of k loops has k passes and the overlap.

Pairs (:func:`pass_pairs_on_track`): every sounding of pass q ≥ 1 is projected onto the polyline
of every earlier pass e < q (:func:`~estimator.pairs.closure.project_onto_track`) and kept when it
lies within ``pairs.max_distance_m`` of it, the two are at least half a loop apart in winding (π:
not the same stretch of wall seen a moment later) and at the same depth to within
:data:`DEPTH_TOLERANCE_M` as both ends of the early segment (loops at different depths see
different ice). At most
``pairs.max_count`` pairs, thinned evenly over all of them (so each pair of passes keeps its share).

The pair source ``"passes"`` (:func:`pass_pairs`) returns them as :class:`LoopPairs` with source
``"track-passes"``: DVL-track pairs (their weights and the fit's re-pairing under the fitted heading
treat them as ``"track"`` pairs; :mod:`estimator.fit` re-pairs them with :func:`pass_pairs_on_track`).
:func:`pass_count` says how many loops a survey holds, for a method whose spline resolution scales
with the mission. The report's ``pass_closure_rms_m`` (√ of :func:`passes_objective` on the pairs'
track) says how well that track lays its passes on one another; above half of
``pairs.max_distance_m`` the source warns: over several loops a heading rate that varies (e.g.
15–30 deg/h over 3 h) defeats the constant-rate track, and the chosen rate may be an alias.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.spatial import KDTree

from estimator.eq10 import segment_integrator
from estimator.errors import EstimatorError
from estimator.pairs.closure import closure_values, project_onto_track, quadratic_track, rate_grid_search
from estimator.pairs.register import repair_pairs
from estimator.pairs.tracks import constant_rate_track
from estimator.pairs.types import LoopPairs, PairReport

if TYPE_CHECKING:
    from estimator.config import FitConfig
    from estimator.io import Survey
    from estimator.observations import Observations

DEPTH_TOLERANCE_M = 2.0  # two soundings see the same ice only at the same depth (m)
SOURCE = "track-passes"  # the LoopPairs source name of these pairs
REPAIRED = ("track", SOURCE)  # the DVL-track pairs the fit re-pairs under its fitted heading


def winding_rad(points: np.ndarray) -> np.ndarray:
    """The non-decreasing winding angle (n,) rad of a track ``points`` (n, 2), m, about the
    centroid of its points, 0 at the first point (module docstring)."""
    pts = np.asarray(points, dtype=float)
    centre = pts.mean(axis=0)
    angle = np.unwrap(np.arctan2(pts[:, 1] - centre[1], pts[:, 0] - centre[0]))
    angle = angle - angle[0]
    if angle[-1] < 0:
        angle = -angle
    return np.maximum.accumulate(angle)


def pass_index(points: np.ndarray) -> np.ndarray:
    """The pass (0, 1, …) of each point of the track ``points`` (n, 2): ⌊w / 2π⌋."""
    return np.floor(winding_rad(points) / (2.0 * math.pi)).astype(np.int64)


def pass_count(obs: Observations, config: FitConfig) -> float:
    """How many times the DVL-only track (constant rate that closes it best) winds around the
    iceberg: w(t_n) / 2π (≈ loops + overlap / loop length)."""
    points = constant_rate_track(obs, rate_closing_passes(obs, config))
    return float(winding_rad(points)[-1] / (2.0 * math.pi))


def passes_objective(points: np.ndarray, cap_m: float) -> float:
    """How well the passes of a track ``points`` (n, 2), m, lie on one another (m²): the mean
    truncated (at ``cap_m``) squared distance of every point of every pass q ≥ 1 to the points of
    the passes before it. A track that does not come round once counts as ``cap_m``²."""
    passes = pass_index(points)
    if passes[-1] < 1:
        return cap_m**2
    total, count = 0.0, 0
    for q in range(1, int(passes[-1]) + 1):
        first = int(np.searchsorted(passes, q))   # the passes are contiguous (w never decreases)
        dist, _ = KDTree(points[:first]).query(points[passes == q], distance_upper_bound=cap_m)
        total += float(np.sum(np.minimum(dist, cap_m) ** 2))
        count += dist.size
    return total / max(count, 1)


def rate_closing_passes(obs: Observations, config: FitConfig, candidates: int = 8) -> float:
    """The constant heading rate (rad/s) whose DVL-only track lays its passes best on one another.

    Over several loops the closure search of one late pass on one early pass
    (:func:`~estimator.pairs.closure.constant_rate_from_track`) has aliases inside the rate bound
    (a rate that turns the track once more over the mission lays the last loop on the first one
    too, and its basin is as narrow as the true one: ≈ 10 mrad of heading at the end). So its grid
    (the same grid, fine enough for 10 mrad at the end) gives the ``candidates`` deepest local
    minima, and each is refined by a bounded 1-D search of :func:`passes_objective`, which sees every
    pass, between its grid neighbours; the best wins."""
    tracks, early, late, grid = rate_grid_search(obs, config)
    cap = config.pairs.cap_m
    values = np.concatenate([closure_values(tracks(grid[i:i + 64]), early, late, cap)
                             for i in range(0, grid.size, 64)])
    padded = np.concatenate([[np.inf], values, [np.inf]])
    minima = np.flatnonzero((values <= padded[:-2]) & (values <= padded[2:]))
    minima = minima[np.argsort(values[minima], kind="stable")][:candidates]
    integrator = segment_integrator(obs)

    def objective(rate: float) -> float:
        return passes_objective(constant_rate_track(obs, rate, integrator), cap)

    best_rate, best_value = float(grid[minima[0]]), np.inf
    step = grid[1] - grid[0]
    for i in minima:
        res = minimize_scalar(objective, bounds=(grid[i] - step, grid[i] + step), method="bounded",
                              options={"xatol": 1e-12 + 1e-6 * step})
        if res.fun < best_value:
            best_rate, best_value = float(res.x), float(res.fun)
    return best_rate


def pass_pairs_on_track(obs: Observations, config: FitConfig, rate: float, source: str = SOURCE,
                        points: np.ndarray | None = None) -> LoopPairs:
    """Pairs (k, j, α, distance) of every later pass's soundings on every earlier pass of the
    track ``points`` (n, 2), m (default: the DVL track under the constant rate ``rate`` rad/s)."""
    if points is None:
        points = constant_rate_track(obs, rate)
    w = winding_rad(points)
    passes = np.floor(w / (2.0 * math.pi)).astype(np.int64)
    depth = obs.pos_ned_m[:, 2]
    found = []
    for late_pass in range(1, int(passes[-1]) + 1):
        late = np.flatnonzero(passes == late_pass)
        for early_pass in range(late_pass):
            early = np.flatnonzero(passes == early_pass)
            if early.size < 2 or late.size == 0:
                continue
            k, j, alpha, dist = project_onto_track(points, early, late, points[late],
                                                   config.pairs.max_distance_m)
            w_j = (1.0 - alpha) * w[j] + alpha * w[j + 1]
            # both ends of the early segment at the late sounding's depth (a segment may span a
            # surfacing, from one loop's depth to the next one's)
            ok = ((w[k] - w_j >= math.pi) & (np.abs(depth[k] - depth[j]) <= DEPTH_TOLERANCE_M)
                  & (np.abs(depth[k] - depth[j + 1]) <= DEPTH_TOLERANCE_M))
            if ok.any():
                found.append((k[ok], j[ok], alpha[ok], dist[ok]))
    if not found:
        raise EstimatorError(
            f"no loop-closure pairs found: the DVL track (constant rate {rate:.3e} rad/s) winds "
            f"{w[-1] / (2 * math.pi):.2f} times around its centroid, and no sounding of a later pass "
            f"lies within FitConfig.pairs.max_distance_m = {config.pairs.max_distance_m} m of an "
            "earlier pass at its depth; does the survey pass over the same ice twice? (or pass pairs=)")
    k, j, alpha, dist = (np.concatenate(a) for a in zip(*found, strict=True))
    if k.size > config.pairs.max_count:
        pick = np.unique(np.linspace(0, k.size - 1, config.pairs.max_count).round().astype(int))
        k, j, alpha, dist = k[pick], j[pick], alpha[pick], dist[pick]
    return LoopPairs(k=k.astype(np.int64), j=j.astype(np.int64), alpha=alpha, distance_m=dist,
                     rate_rad_s=rate, source=source, track_b_m=points)


def pass_pairs(survey: Survey, obs: Observations, config: FitConfig, given: np.ndarray | None = None
               ) -> tuple[LoopPairs, PairReport]:
    """Pair source ``"passes"``: the DVL-only track under the constant rate (or, with
    ``pairs.heading_model="quadratic"``, the linearly varying rate) that closes it best, split into
    passes, every later pass paired with every earlier one (module docstring)."""
    rate = rate_closing_passes(obs, config)
    points = quadratic_track(obs, config, rate) if config.pairs.heading_model == "quadratic" else None
    pairs = pass_pairs_on_track(obs, config, rate, points=points)
    passes = pass_index(pairs.track_b_m)
    linked = {(int(passes[a]), int(passes[b])) for a, b in zip(pairs.k, pairs.j, strict=True)}
    rms = math.sqrt(passes_objective(pairs.track_b_m, config.pairs.cap_m))
    warnings = ()
    if rms > 0.5 * config.pairs.max_distance_m:
        warnings = (f"pair source 'passes': the constant-rate DVL track lays its passes on one another "
                    f"only to {rms:.3g} m RMS (> pairs.max_distance_m / 2): the heading rate likely varies "
                    "over the mission, and the pairs (and the rate) may be wrong",)
    return pairs, PairReport("passes", warnings=warnings, details={
        "pass_count": int(passes[-1]) + 1, "pass_pairs_linked": len(linked), "pass_closure_rms_m": rms})


def repair(obs: Observations, config: FitConfig, loop: LoopPairs, points: np.ndarray) -> LoopPairs:
    """The fit's re-pairing of the DVL-track pairs ``loop`` on the track ``points`` (n, 2), m, of a
    fitted heading: :func:`pass_pairs_on_track` for pairs of this source (every pass on every
    earlier one), else :func:`estimator.pairs.register.repair_pairs` (the late pass on the early
    one, the way ``loop`` was matched)."""
    if loop.source == SOURCE:
        return pass_pairs_on_track(obs, config, loop.rate_rad_s, points=points)
    return repair_pairs(obs, config, loop, points)
