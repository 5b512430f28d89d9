"""A DVL-to-INS clock offset, applied when given (``robust.dvl_clock_offset_s``); why it is not
estimated from the survey.

Convention: the DVL's logged times run ahead of the INS's by ``δ`` (s): a ping measured at INS time
``t`` is logged at ``t + δ``. Its correction is ``t ← t_logged − δ``.

What an offset does. Every ping is placed with the nav of the wrong instant. In Eq. 6 the inertial
position of the ensonified ice, ``x_v(t + δ) + R_Iv(t + δ) r``, is off by ``δ ẋ_v`` (0.75 m for 0.5 s
at 1.5 m/s), along the track; Eq. 8's inertial velocity ``ẋ_v(t + δ) + R_Iv(t + δ) u`` is off by
``δ (a_v + R_Iv (ω_v × u))``, which in a steady turn is ``δ ω_v × ẋ̂``: the vehicle's own
velocity cancels, and what is left is the vehicle's turn rate times the *ice's* velocity (≈ 1e-4 m/s).
Eq. 10's displacements are the same pings' and barely change. So on a steady circumnavigation the
offset slides every sounding along the wall by ``δ`` times the speed over the ice, and every
objective stays nearly consistent with the slid map: the wall is mapped, but each ping is placed
where the beam hit ``δ`` later. A point-to-point map error (``experiments.metrics.rms_warp_m``) sees
the slide in full.

What the data show of it. The only trace in DVL + INS is the part of Eq. 8's error that does not
cancel, ``δ g(t)`` with ``g = ∂ẋ̂/∂t = a_v + R_Iv (ω_v × u)``, in the high-frequency part of ẋ̂ (the
ice's velocity is smooth; :mod:`estimator.ping_robust`). A Gauss–Newton fit of δ to it (the
deviation of ẋ̂ from its running median over 2–60 s against that of g, σ by a block jackknife over 8
stretches) was tried and dropped: on the paper surveys (steady speed, steady turn) it returned
0.00 ± 0.002 s (2 s window), −0.13 ± 0.10 s (10 s) and −0.37 ± 0.09 s (60 s) for a true 0.5 s, and
on a survey with varying speed and stand-off 0.12–0.16 ± 0.02–0.04 s for a true 0: blind to the
offset and biased by the ice's own motion, with a σ that does not cover the bias. Nor does the fit's
cost see it (the inner cost under the fitted heading changed by < 0.2 % and not at δ, over
δ = −0.25 … 1 s). A constant offset is therefore taken as *given* (a number measured on the bench,
or from the logs' time-sync messages): :func:`apply_offset`; the fit reports it with σ = 0
(``diagnostics["clock_offset_s"]``). A DVL clock *drift* (ppm) is not handled.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from estimator.errors import EstimatorError
from estimator.io import DVL_SENTINELS, Survey

#: |δ| (s) beyond which a given offset is refused as implausible for a DVL/INS pair
MAX_OFFSET_S = 10.0


def apply_offset(survey: Survey, offset_s: float) -> Survey:
    """``survey`` with its DVL times corrected by ``offset_s`` (``t ← t_logged − δ``), a copy (the
    survey is unchanged). Pings that the correction moves outside the nav record keep their index
    (``ping_index`` still counts the pings as recorded) but become no-data pings: time clipped to the
    nav record, velocity the RDI sentinel, so that the fit leaves them out."""
    if isinstance(offset_s, bool) or not isinstance(offset_s, int | float | np.floating) \
            or not np.isfinite(offset_s) or abs(offset_s) > MAX_OFFSET_S:
        raise EstimatorError(f"dvl_clock_offset_s = {offset_s!r}: must be a finite number of seconds "
                             f"within ±{MAX_OFFSET_S}")
    if offset_s == 0:
        return survey
    dvl, nav = survey.dvl, survey.nav
    t = dvl.t_s - float(offset_s)
    outside = (t < nav.t_s[0]) | (t > nav.t_s[-1])
    vel = np.array(dvl.vel_v_m_s, dtype=np.float64)
    vel[outside] = DVL_SENTINELS[0]
    moved = dataclasses.replace(dvl, t_s=np.clip(t, nav.t_s[0], nav.t_s[-1]), vel_v_m_s=vel)
    return dataclasses.replace(survey, dvl=moved)
