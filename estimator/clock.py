"""A DVL-to-INS clock offset: applied when given, and measured from the survey's own data, with its σ
(``robust.dvl_clock_offset_s``).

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
cancel, ``δ g(t)`` with ``g = ∂ẋ̂/∂t_nav = a_v + R_Iv (ω_v × u)``, in the high-frequency part of ẋ̂ (the
ice's velocity is smooth; :mod:`estimator.ping_robust`). :func:`estimate_offset` fits δ by
Gauss–Newton on that: the residual ``HP(ẋ̂(δ))`` against ``HP(g)``, HP the deviation from the running
median over ``window_s``. Its σ is not the white-noise formula (the residuals are correlated): it is
the spread of the same estimate over ``blocks`` disjoint stretches of the mission, divided by
√blocks (a block jackknife of the mean). On the paper surveys (steady speed, steady turn) the
estimate sees nothing of a 0.5 s offset (δ̂ ≈ 0 ± 0.05 s): the offset is not observable there, and
the fit applies an estimate only when the config asks for it (``dvl_clock_offset_s = None``) and
it is significant (``|δ̂| > 3σ``); otherwise it warns. A given offset (a number) is applied exactly.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from estimator import dvl_screen
from estimator.errors import EstimatorError
from estimator.frames import attitude_interpolator
from estimator.io import DVL_SENTINELS, Survey

#: |δ| (s) beyond which a given or estimated offset is refused as implausible for a DVL/INS pair
MAX_OFFSET_S = 10.0
#: an estimated offset is applied only when |δ̂| exceeds this many σ
SIGNIFICANCE = 3.0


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


def _inertial_velocity(survey: Survey, dvl, shift_s: float) -> np.ndarray:
    """Eq. 8 at the valid pings with the nav taken at ``t_logged − shift_s`` (horizontal, m/s)."""
    nav = survey.nav
    t = np.clip(dvl.t_s - shift_s, nav.t_s[0], nav.t_s[-1])
    vel = np.column_stack([np.interp(t, nav.t_s, nav.vel_ned_m_s[:, a]) for a in range(2)])
    return vel + attitude_interpolator(nav)(t).apply(dvl.vel_v_m_s)[:, :2]


def _high_pass(x: np.ndarray, size: int) -> np.ndarray:
    return x - dvl_screen.running_median(x, size)


def estimate_offset(survey: Survey, *, window_s: float = 10.0, blocks: int = 8,
                    iterations: int = 4) -> tuple[float, float]:
    """(δ̂, σ) in s: the DVL-to-INS clock offset that makes the inertial ice velocity smoothest
    (module doc). The survey must be in the vehicle frame (:func:`estimator.mounting.in_vehicle_frame`)."""
    dvl, _ = survey.dvl.clean()
    step = float(np.median(np.diff(dvl.t_s)))
    size = max(3, 2 * round(0.5 * window_s / step) + 1)
    if dvl.t_s.size < blocks * size:
        raise EstimatorError(f"dvl has {dvl.t_s.size} valid pings: too few to measure a clock offset "
                             f"({blocks} blocks of {size})")
    h = 0.5 * step
    delta = 0.0
    for _ in range(iterations):
        y = _high_pass(_inertial_velocity(survey, dvl, delta), size)
        g = _high_pass((_inertial_velocity(survey, dvl, delta + h)
                        - _inertial_velocity(survey, dvl, delta - h)) / (2 * h), size)
        gg = float(np.sum(g * g))
        if not gg > 0:
            return delta, float("inf")
        delta -= float(np.sum(g * y)) / gg
        if abs(delta) > MAX_OFFSET_S:
            return delta, float("inf")
    # block jackknife: the same Gauss–Newton step on each stretch, from the final δ̂
    parts = np.array_split(np.arange(y.shape[0]), blocks)
    local = []
    for idx in parts:
        gi, yi = g[idx], y[idx]
        den = float(np.sum(gi * gi))
        if den > 0:
            local.append(delta - float(np.sum(gi * yi)) / den)
    if len(local) < 2:
        return delta, float("inf")
    return delta, float(np.std(local, ddof=1) / np.sqrt(len(local)))
