"""The loop-closure pairs, the pair-source protocol and a source's report (Eq. 15)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:
    from estimator.config import FitConfig
    from estimator.io import Survey
    from estimator.observations import Observations


@dataclass(frozen=True, eq=False)
class LoopPairs:
    """Loop-closure pairs (p,) of late sounding ``k`` on the early segment (``j``, ``j + 1``) at
    fraction ``alpha`` (Eq. 15), their gaps ``distance_m`` (m), and the constant heading rate
    (rad/s) that best closes the DVL track (the outer loop's start)."""

    k: np.ndarray
    j: np.ndarray
    alpha: np.ndarray
    distance_m: np.ndarray
    rate_rad_s: float
    source: str
    track_b_m: np.ndarray | None = None   # (n, 2) the DVL-only track the pairs were found on, m
    record_index: np.ndarray | None = None  # "survey" source: each pair's row in survey.loop_closure
    matching: str = "nearest"  # "track" source: nearest points ("nearest") or registered passes ("register")

    @property
    def size(self) -> int:
        return int(self.k.size)

    def as_array(self) -> np.ndarray:
        """(p, 4) array of (k, j, α, distance_m)."""
        return np.column_stack([self.k, self.j, self.alpha, self.distance_m]).astype(np.float64)


class SourceReport(Protocol):
    """What a pair source reports besides its pairs."""

    warnings: tuple[str, ...]

    def diagnostics(self) -> dict[str, Any]:
        """Flat, unit-suffixed diagnostics the fit adds to ``Estimate.diagnostics``."""
        ...


@dataclass(frozen=True)
class PairReport:
    """The report of a pair source with nothing to add but its name (and any warnings, or
    diagnostics ``details``): the ``track``, ``given`` and ``survey`` sources."""

    source: str
    warnings: tuple[str, ...] = ()
    details: Mapping[str, Any] = field(default_factory=dict)

    def diagnostics(self) -> dict[str, Any]:
        return dict(self.details)


class PairSource(Protocol):
    """A pair source: loop-closure pairs over the soundings of ``obs`` (selected from ``survey``)
    under ``config``; ``given`` is the caller's (p, 3) pairs (``fit(..., pairs=)``) or None.

    Within one fit the pairs are found once and shared by its passes (:mod:`estimator.fit_memo`),
    which differ only in the rows' σ's, the covariance options and the spline sizes: a source's
    pairs must not depend on those."""

    def __call__(self, survey: Survey, obs: Observations, config: FitConfig,
                 given: np.ndarray | None) -> tuple[LoopPairs, SourceReport]:
        ...
