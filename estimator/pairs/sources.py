"""The pair sources (Eq. 15's pairs for A4) and their registry, :data:`PAIR_SOURCES`.

Every source is a callable ``source(survey, obs, config, given) -> (LoopPairs, report)``
(:class:`~estimator.pairs.types.PairSource`): ``obs`` the soundings selected from ``survey``,
``given`` the caller's pairs (``fit(..., pairs=)``) or None; ``report`` has ``warnings`` and
``diagnostics()`` (added to the Estimate's). ``FitConfig.pairs.source`` names one of:

- ``"track"``: no truth needed. Dead-reckon the ice-relative sounding track from the DVL alone
  (Eq. 10, corrected) under a constant-rate heading ψ = ω (t − t_1), choose ω to close the track
  best, then pair every late sounding near the early track with the closest point of the early
  polyline (:mod:`estimator.pairs.closure`); or (``pairs.track_matching = "register"``, or
  ``"checked"`` when the two disagree) register the late pass onto the early one by a rigid motion
  found from the wall's shape (:mod:`estimator.pairs.register`).
- ``"given"``: the caller's pairs; ω is still fitted to them, to start the outer loop.
- ``"survey"``: the survey's own loop-closure record (a place-recognition front end's detections).
- ``"icp"``: the multibeam swaths of the two passes aligned (:mod:`estimator.pairs.icp_pairs`);
  :class:`IcpPairSource` with other :class:`~estimator.pairs.icp_pairs.IcpPairsConfig` settings can
  be passed to ``fit(..., pair_source=)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from estimator.errors import EstimatorError
from estimator.pairs.closure import (
    constant_rate_from_track,
    pair_gaps,
    pairs_from_given,
    pairs_on_track,
    quadratic_track,
    rate_closing_pairs,
)
from estimator.pairs.icp_pairs import IcpPairsConfig, IcpPairsReport, icp_loop_pairs
from estimator.pairs.passes import pass_pairs
from estimator.pairs.register import checked_pairs, registered_pairs, registration_diagnostics
from estimator.pairs.types import LoopPairs, PairReport, PairSource, SourceReport

if TYPE_CHECKING:
    from estimator.config import FitConfig
    from estimator.io import Survey
    from estimator.observations import Observations


def track_pairs(survey: Survey, obs: Observations, config: FitConfig, given: np.ndarray | None = None
                ) -> tuple[LoopPairs, PairReport]:
    """Pair source ``"track"``: dead reckoning of the DVL track (see the module doc) under the
    constant rate, or (``pairs.heading_model="quadratic"``) the linearly varying rate, that closes it;
    nearest-point pairs, or registered ones (``pairs.track_matching``)."""
    rate = constant_rate_from_track(obs, config)
    if config.pairs.track_matching == "register":
        loop, reg = registered_pairs(obs, config, rate)
        return loop, PairReport("track", details=registration_diagnostics(reg))
    points = quadratic_track(obs, config, rate) if config.pairs.heading_model == "quadratic" else None
    if config.pairs.track_matching != "checked":
        return pairs_on_track(obs, config, rate, points=points), PairReport("track")
    try:
        nearest = pairs_on_track(obs, config, rate, points=points)
    except EstimatorError as exc:   # no late sounding near the early track: register the passes
        loop, reg = registered_pairs(obs, config, rate)
        return loop, PairReport("track", details=registration_diagnostics(reg) | {
            "track_matching": "register", "register_disagreement_m": None}, warnings=(
            f"nearest-point track pairs failed ({exc}); pairs from the registered passes",))
    loop, details = checked_pairs(obs, config, nearest, nearest.track_b_m, rate)
    return loop, PairReport("track", details=details)


def given_pairs(survey: Survey, obs: Observations, config: FitConfig, given: np.ndarray | None
                ) -> tuple[LoopPairs, PairReport]:
    """Pair source ``"given"``: the caller's pairs; ω fitted to them by a bounded 1-D search."""
    if given is None:
        raise EstimatorError("FitConfig.pairs.source = 'given' but fit() got no pairs=")
    return pairs_from_given(obs, config, given), PairReport("given")


def survey_pairs(survey: Survey, obs: Observations, config: FitConfig, given: np.ndarray | None = None
                 ) -> tuple[LoopPairs, PairReport]:
    """Pair source ``"survey"``: the survey's own loop-closure record (``survey.loop_closure``: times
    (t_late, t_early) at which a place-recognition front end saw the same ice, as
    ``obs.loop_closure_t_s``).

    The late time goes to its nearest sounding k; the early time is shifted by the same offset
    (t_k − t_late, the vehicle holds its speed along the wall on both passes) and placed between the
    soundings j, j+1 around it (α linear in time). Detections outside the soundings' span are
    dropped. ω, for the outer loop's start, minimises the *median* squared pair gap of the constant-
    rate track, so that a minority of false detections does not move it."""
    times = obs.loop_closure_t_s
    if times is None or times.shape[0] == 0:
        raise EstimatorError("FitConfig.pairs.source = 'survey' but the survey has no loop_closure record")
    t = obs.t_s
    t_late, t_early = times[:, 0], times[:, 1]
    right = np.clip(np.searchsorted(t, t_late), 1, t.size - 1)
    k = np.where(t_late - t[right - 1] <= t[right] - t_late, right - 1, right)
    t_e = t_early + (t[k] - t_late)
    j = np.searchsorted(t, t_e, side="right") - 1
    record = np.arange(times.shape[0])
    ok = (j >= 0) & (j < t.size - 1) & (t_late >= t[0]) & (t_late <= t[-1])
    k, j, t_e, record = k[ok], j[ok], t_e[ok], record[ok]
    ok = (k != j) & (k != j + 1)
    k, j, t_e, record = k[ok], j[ok], t_e[ok], record[ok]
    if k.size == 0:
        raise EstimatorError("survey.loop_closure: no detection falls inside the soundings' span")
    alpha = np.clip((t_e - t[j]) / (t[j + 1] - t[j]), 0.0, 1.0)

    gaps = pair_gaps(obs, k, j, alpha)
    rate = rate_closing_pairs(gaps, config, np.median)
    return LoopPairs(k=k.astype(np.int64), j=j.astype(np.int64), alpha=alpha, distance_m=gaps(rate)[0],
                     rate_rad_s=rate, source="survey", record_index=record), PairReport("survey")


@dataclass(frozen=True)
class IcpPairSource:
    """Pair source ``"icp"`` with its settings: pairs from aligning the multibeam swaths
    (:func:`estimator.pairs.icp_pairs.icp_loop_pairs`). The report is the
    :class:`~estimator.pairs.icp_pairs.IcpPairsReport` (its ``icp_*`` diagnostics and any fallback
    warning go into the Estimate)."""

    settings: IcpPairsConfig = field(default_factory=IcpPairsConfig)

    def __call__(self, survey: Survey, obs: Observations, config: FitConfig, given: np.ndarray | None = None
                 ) -> tuple[LoopPairs, IcpPairsReport]:
        report = icp_loop_pairs(survey, obs, config, self.settings)
        return report.pairs, report


#: The pair sources by ``FitConfig.pairs.source`` name (``"auto"`` is resolved by the fit: ``"icp"``
#: when the survey recorded multibeam, else ``"track"``).
PAIR_SOURCES: dict[str, PairSource] = {
    "track": track_pairs,
    "given": given_pairs,
    "survey": survey_pairs,
    "icp": IcpPairSource(),
    "passes": pass_pairs,  # every later pass on every earlier one (estimator.pairs.passes)
}


def find_pairs(survey: Survey, obs: Observations, config: FitConfig, given=None,
               source: PairSource | None = None) -> tuple[LoopPairs, SourceReport]:
    """Run the configured pair source (or ``source``, if given); ``given`` pairs imply the
    ``"given"`` source."""
    if given is not None:
        source = given_pairs
    elif source is None:
        name = config.pairs.source
        if name not in PAIR_SOURCES:
            raise EstimatorError(f"FitConfig.pairs.source = {name!r}: no such pair source; registered: "
                                 f"{sorted(PAIR_SOURCES)}")
        source = PAIR_SOURCES[name]
    return source(survey, obs, config, None if given is None else np.asarray(given, dtype=float))
