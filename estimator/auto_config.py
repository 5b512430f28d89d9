"""``AutoConfig``: how the ``auto`` method (:mod:`estimator.auto`) chooses its splines.

A component of :class:`estimator.config.FitConfig` (``config.auto``); with ``enabled`` false (the
default, every preset but ``auto``) it does nothing. Its own module, so that the selection's
settings stay out of ``config.py``; the checks raise :class:`~estimator.errors.ConfigError`, naming
the field and the value, as every other component's do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from estimator.errors import ConfigError

FULL_RATE = ("never", "select", "always")


@dataclass(frozen=True)
class AutoConfig:
    """The spline selection of the ``auto`` method (see :mod:`estimator.auto`).

    - ``enabled``: choose ``position_elements`` and ``heading_elements`` from the data before the fit.
    - ``min_span_s``: the shortest knot span (s) a candidate spline may have; the largest candidate
      element count is the mission's duration over it, so the grid scales with the mission.
    - ``growth``: the ratio of successive element counts in the candidate ladder (2, 3, 5, 7, …).
    - ``patience``: a one-dimensional sweep stops after this many candidates in a row that do not
      lower the score.
    - ``selection_interval_s``: the sounding interval (s) of the cheap selection fits (> 0).
    - ``folds``, ``block_s``: the held-out score's blocks of ``block_s`` seconds of A3 rows, dealt
      round-robin into ``folds`` folds, each fold left out in turn (:mod:`estimator.auto_cv`).
    - ``full_rate``: the final fit at every DVL ping (``sounding_interval_s = 0`` with
      ``weights.correlated_noise``): ``"never"``, ``"always"``, or ``"select"`` (when its held-out score
      is lower than that of the chosen splines at ``selection_interval_s``).
    """

    enabled: bool = False
    min_span_s: float = 120.0
    growth: float = 1.5
    patience: int = 2
    selection_interval_s: float = 2.0
    folds: int = 4
    block_s: float = 120.0
    full_rate: str = "never"

    def __post_init__(self) -> None:
        def fail(name: str, why: str) -> None:
            raise ConfigError("AutoConfig", name, getattr(self, name), why)

        def number(name: str) -> bool:
            value = getattr(self, name)
            return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)

        if not isinstance(self.enabled, bool):
            fail("enabled", "must be true or false")
        for name in ("min_span_s", "selection_interval_s", "block_s"):
            if not number(name) or not getattr(self, name) > 0:
                fail(name, "must be a finite number > 0")
        if not number("growth") or not self.growth > 1:
            fail("growth", "must be a finite number > 1")
        for name, least in (("patience", 1), ("folds", 2)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < least:
                fail(name, f"must be an integer >= {least}")
        if self.full_rate not in FULL_RATE:
            fail("full_rate", f"unknown option; expected one of {list(FULL_RATE)}")
