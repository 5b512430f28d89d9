"""The survey the fit uses under ``config.robust`` (its fields ``dvl_clock_offset_s`` and ``pings``),
and what the Estimate reports of it. With the defaults the survey is passed through untouched, so
the fit is bit for bit what it was.

1. DVL-to-INS clock offset (:mod:`estimator.clock`): applied as given (σ 0; the module says why it
   is not estimated).
2. Ping screen (:mod:`estimator.ping_robust`): DVL velocity outliers of any size, found on the
   inertial velocity of the ice and replaced for Eq. 10's integral and Eq. 8.

The survey itself is never altered: both steps return copies. The Estimate gets
``flags["dvl_ping_rejected"]`` (per ping of ``survey.dvl`` as recorded), and
``diagnostics["clock_offset_s"]``, ``["clock_offset_sigma_s"]``, ``["clock_offset_source"]`` and
``["ping_screen"]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from estimator import clock, ping_robust
from estimator.errors import EstimatorError
from estimator.io import Survey


@dataclass(eq=False)
class RobustInputs:
    """A survey prepared for the fit and what to add to its Estimate."""

    survey: Survey
    flags: dict[str, np.ndarray] = field(default_factory=dict)
    diagnostics: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    def annotate(self, est):
        """Add the flags, diagnostics and warnings to ``est`` (in place) and return it."""
        est.flags.update(self.flags)
        est.diagnostics.update(self.diagnostics)
        est.diagnostics.setdefault("warnings", []).extend(self.warnings)
        return est


def prepare_survey(survey: Survey, config) -> RobustInputs:
    """Steps 1–2 of the module doc for ``config.robust`` of a FitConfig."""
    rc = config.robust
    if rc.dvl_clock_offset_s == 0.0 and not rc.pings:
        return RobustInputs(survey)
    if not isinstance(survey, Survey):
        raise EstimatorError(f"survey must be an estimator.Survey, got {type(survey).__name__}")
    out = RobustInputs(survey)
    if rc.dvl_clock_offset_s != 0.0:
        out.survey = clock.apply_offset(survey, rc.dvl_clock_offset_s)
        out.diagnostics.update({"clock_offset_s": float(rc.dvl_clock_offset_s),
                                "clock_offset_sigma_s": 0.0, "clock_offset_source": "given"})
    if rc.pings:
        screen = ping_robust.screen_pings(out.survey)
        out.survey = screen.survey
        out.flags["dvl_ping_rejected"] = screen.rejected
        out.diagnostics["ping_screen"] = screen.diagnostics()
    return out
