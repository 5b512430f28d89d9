"""The survey the fit uses under ``config.robust`` (its fields ``nav_jumps``, ``dvl_clock_offset_s``
and ``pings``), and what the Estimate reports of it. With the defaults the survey is passed through
untouched, so the fit is bit for bit what it was; the checks of :mod:`estimator.fault_checks` still
run, and only warn.

0. GPS fixes (:func:`estimator.gps_check.check_fixes`, every preset): a gross fix flagged
   (``flags["gps_fix_rejected"]``, ``diagnostics["gps_fixes"]``); INS position jumps
   (:func:`estimator.fault_checks.nav_jumps`): flagged, or taken out (``nav_jumps = "remove"``);
   ``diagnostics["nav_jumps"]``.
1. DVL-to-INS clock offset (:mod:`estimator.clock`): applied as given (σ 0; the module says why it
   is not estimated).
2. Ping screen (:mod:`estimator.ping_robust`): DVL velocity outliers of any size, found on the
   inertial velocity of the ice and replaced for Eq. 10's integral and Eq. 8.

After the fit, loop pairs the map does not close are warned of
(:func:`estimator.fault_checks.loop_inconsistency`; ``diagnostics["loop_inconsistent"]``).

The survey itself is never altered: every step returns a copy. The Estimate gets
``flags["dvl_ping_rejected"]`` (per ping of ``survey.dvl`` as recorded), and
``diagnostics["clock_offset_s"]``, ``["clock_offset_sigma_s"]``, ``["clock_offset_source"]`` and
``["ping_screen"]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from estimator import clock, fault_checks, gps_check, ping_robust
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
        loop = fault_checks.loop_inconsistency(est)
        if loop is not None:
            self.warnings.append(loop)
            self.diagnostics["loop_inconsistent"] = True
        est.flags.update(self.flags)
        est.diagnostics.update(self.diagnostics)
        est.diagnostics.setdefault("warnings", []).extend(self.warnings)
        return est


def prepare_survey(survey: Survey, config) -> RobustInputs:
    """Steps 0–2 of the module doc for ``config.robust`` of a FitConfig."""
    rc = config.robust
    out = RobustInputs(survey)
    if not isinstance(survey, Survey):     # the fit raises the clear error
        return out
    gps_check.annotate(out, survey.nav)
    jumps = fault_checks.nav_jumps(survey.nav)
    if jumps:
        remove = rc.nav_jumps == "remove"
        if remove:
            out.survey = fault_checks.remove_jumps(survey, jumps)
        out.diagnostics["nav_jumps"] = jumps
        out.warnings.append(fault_checks.jump_warning(jumps, remove))
    if rc.dvl_clock_offset_s != 0.0:
        out.survey = clock.apply_offset(out.survey, rc.dvl_clock_offset_s)
        out.diagnostics.update({"clock_offset_s": float(rc.dvl_clock_offset_s),
                                "clock_offset_sigma_s": 0.0, "clock_offset_source": "given"})
    if rc.pings:
        screen = ping_robust.screen_pings(out.survey)
        out.survey = screen.survey
        out.flags["dvl_ping_rejected"] = screen.rejected
        out.diagnostics["ping_screen"] = screen.diagnostics()
    return out
