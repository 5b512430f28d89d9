"""A robust screen of every DVL ping in the inertial frame, where the signal is smooth, so that it
reaches the pings inside Eq. 10's integral (``robust.pings``).

Why. The Hampel screen (:mod:`estimator.dvl_screen`) works on the DVL velocity ``u`` in the vehicle
frame v. There ``u`` carries the vehicle's own motion over the ice (its speed, its turns, its sway),
so the local spread is large and an outlier of a few stated σ passes. The robust loss of the fit
(A2, A4: :mod:`estimator.robust`, ``fit._irls``) reaches only the soundings' rows, while A3's
displacements integrate every ping (Eq. 10). A ping's velocity outlier of 3–5 σ therefore enters the
map through the integral, unseen (issue 21: paper, 5 % outliers at 5 σ, map error ×1.7–2).

What. Eq. 8 at every ping, ``ẋ̂(t) = ẋ_v(t) + R_Iv(t) u(t)`` (I = NED, m/s, all three axes), is
the inertial velocity of the ensonified ice: the vehicle's motion cancels, and what remains (the
drift and the rotation of the ice, ``ẋ_b + ψ̇ J (x̂ − x_b)``, plus the INS velocity error) is smooth
in time, but for steps: where the DVL's noise changes from one block to the next (the simulator's
"paper" model holds it for 2 s) and where the beam jumps to another face. So each ping is compared
with two one-sided running medians of ẋ̂, over the ``window`` pings before it and the ``window``
after it (the same ±5 as the Hampel screen), and its residual is taken against the nearer one:

    ε_p = ẋ̂_p − (the nearer of median(ẋ̂_{p−w..p−1}), median(ẋ̂_{p+1..p+w}))
    z_p = ‖ε_p‖ / s_p,    s_p = max(σ_p, ŝ)

A clean ping at a step matches one side exactly; an outlier matches neither. (A centred median
does not do: with an outlier or two in its window it flips to the other block at a step, and then
flags, and "corrects", clean pings by the size of the step.) σ_p is the stated per-ping, per-axis σ
(the datasheet's, as the Hampel screen takes it) and ŝ the normal-consistent MAD of all ε (the
realised spread; it governs when the datasheet states less than the data show). For a clean ping
z is (at most) χ-distributed with 3 degrees of freedom, so the threshold ``k`` = its upper
``p`` quantile flags a clean ping with probability at most ``p`` (``false_flag_probability``,
default 1e-3: k = 4.03). This is a hard redescending loss: weight 1 below k, 0 above. A flagged
ping's velocity is replaced, for Eq. 10's integral and Eq. 8, by the value that puts its ẋ̂ on the
side's median that agrees with the centred median over ±w (its own stretch of signal; at a step the
choice may be the neighbouring block's: measured on `paper`, 64 of 624 outliers at 5 σ), and the
screen is run once more on the replaced series (runs of adjacent outliers). The replacement is
harmless where a clean ping is flagged: it moves that ping's velocity by at most its own residual,
so Eq. 10's displacement by at most ``k s_p × Δt`` (≈ 0.1 mm at 5 Hz).

Measured (5 % outliers, seeds 1, 2, 9 together; the truth's fault flags): on `paper` 1721 of 1873
caught at 3 σ, all at 5 and 10 σ, with 0–2 clean pings flagged; on the own scenario of
reports/faults/hard 1480/1589/1590 of 1590, 0–1 false. What once moved a screened survey's map was
not a missed outlier but the loop pairs: the replaced velocities (a median 0.03 σ from the clean
ones on seed 9) tipped the DVL-track rate search between two minima of its nearest-point ripple
(``pairs.closure_distance``, :func:`estimator.pairs.closure.polyline_closure_value`).

Nothing is deleted: the survey is not altered; :func:`screen_pings` returns a copy of it with the
replaced velocities, and the flags per recorded ping (``Estimate.flags["dvl_ping_rejected"]``).
The copy is in the vehicle frame (the sensors' mounts applied, :func:`estimator.mounting.in_vehicle_frame`),
which the fit then takes as is.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.special import chdtri

from estimator import dvl_screen, robust
from estimator.errors import EstimatorError
from estimator.frames import attitude_interpolator
from estimator.io import Survey
from estimator.mounting import in_vehicle_frame

#: per-pass probability that a clean ping is flagged (sets the threshold; module doc)
DEFAULT_FALSE_FLAG_PROBABILITY = 1e-3


@dataclass(frozen=True, eq=False)
class PingScreen:
    """What :func:`screen_pings` found. ``rejected`` and ``z`` are per ping of ``survey.dvl`` as
    recorded (NaN z for pings the fit never uses: sentinels, duplicates)."""

    survey: Survey                 # the survey with the flagged pings' velocities replaced (a copy)
    rejected: np.ndarray           # (m,) bool
    z: np.ndarray                  # (m,) the whitened residual norm of the first pass
    threshold: float               # k, dimensionless
    scale_m_s: float               # ŝ, the MAD of the residuals, m/s

    def diagnostics(self) -> dict:
        return {"n_rejected": int(np.count_nonzero(self.rejected)), "threshold": self.threshold,
                "residual_scale_m_s": self.scale_m_s}


def stated_ping_sigma_m_s(dvl, vel_v_m_s: np.ndarray) -> np.ndarray:
    """The stated per-ping, per-axis DVL velocity σ (m/s): f |u| (noise model "paper"),
    √(σ_w² + (s |u|)²) ("physical"); 0 where nothing is stated (the data's spread governs then)."""
    speed = np.linalg.norm(vel_v_m_s, axis=1)
    frac = dvl.displacement_noise_fraction or 0.0
    white = dvl.velocity_noise_m_s or 0.0
    if dvl.noise_model == "physical":
        return np.hypot(white, (dvl.scale_factor_sigma or 0.0) * speed)
    return np.hypot(frac * speed, white if dvl.noise_model != "paper" else 0.0)


def threshold(false_flag_probability: float, dims: int = 3) -> float:
    """The χ quantile of ``dims`` degrees of freedom: a clean ``dims``-D residual of unit σ per axis
    exceeds it with probability p (2-D: the Rayleigh quantile √(−2 ln p))."""
    p = false_flag_probability
    if isinstance(p, bool) or not isinstance(p, int | float) or not (0 < p < 1):
        raise EstimatorError(f"false_flag_probability = {p!r}: must be a number in (0, 1)")
    return float(np.sqrt(chdtri(dims, p)))   # scipy.stats.chi2.isf(p, dims), bit for bit, without scipy.stats


def inertial_ice_velocity(survey: Survey) -> tuple[np.ndarray, np.ndarray, object]:
    """Eq. 8 at every valid ping of a survey in the vehicle frame: (indices into ``survey.dvl``,
    ẋ̂ (m, 2) horizontal NED m/s, the attitudes R_Iv at those pings)."""
    dvl, index = survey.dvl.clean()
    nav = survey.nav
    t = np.clip(dvl.t_s, nav.t_s[0], nav.t_s[-1])
    vel = np.column_stack([np.interp(t, nav.t_s, nav.vel_ned_m_s[:, a]) for a in range(3)])
    rot = attitude_interpolator(nav)(t)
    return index, vel + rot.apply(dvl.vel_v_m_s), rot


def _residuals(x: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray]:
    """Per ping, (the residual that flags, the one that replaces), both against one-sided running
    medians of ``x`` (the ``window`` pings before, and the ``window`` after, the ping left out).

    Flagging takes the nearer of the two sides: a clean ping at a step of the signal (a DVL noise
    block's edge, the beam jumping to another face) matches one side exactly, an outlier neither.
    Replacing takes the side that agrees with the centred median over ±``window`` (the ping's own
    stretch of signal, unless it sits right at a step). Ends: the nearest full window."""
    size = window if window % 2 else window + 1
    med = dvl_screen.running_median(x, size)
    centred = dvl_screen.running_median(x, 2 * window + 1)
    shift = size // 2 + 1
    idx = np.arange(x.shape[0])
    left_med = med[np.clip(idx - shift, 0, None)]
    right_med = med[np.clip(idx + shift, None, x.shape[0] - 1)]
    near_left = np.linalg.norm(x - left_med, axis=1) <= np.linalg.norm(x - right_med, axis=1)
    agree_left = np.linalg.norm(centred - left_med, axis=1) <= np.linalg.norm(centred - right_med, axis=1)
    return (x - np.where(near_left[:, None], left_med, right_med),
            x - np.where(agree_left[:, None], left_med, right_med))


def screen_pings(survey: Survey, *, false_flag_probability: float = DEFAULT_FALSE_FLAG_PROBABILITY,
                 window: int = dvl_screen.ScreenConfig().window, passes: int = 2) -> PingScreen:
    """Flag and replace DVL velocity outliers on the inertial velocity of the ice (module doc)."""
    if not isinstance(window, int) or isinstance(window, bool) or window < 1:
        raise EstimatorError(f"window = {window!r}: must be an integer >= 1")
    if not isinstance(passes, int) or isinstance(passes, bool) or passes < 1:
        raise EstimatorError(f"passes = {passes!r}: must be an integer >= 1")
    k = threshold(false_flag_probability)
    sv = in_vehicle_frame(survey)
    index, xdot, rot = inertial_ice_velocity(sv)
    m = sv.dvl.t_s.size
    rejected = np.zeros(m, dtype=bool)
    z_first = np.full(m, np.nan)
    if index.size < 2 * window + 1:
        return PingScreen(survey=sv, rejected=rejected, z=z_first, threshold=k, scale_m_s=0.0)
    u = np.array(sv.dvl.vel_v_m_s, dtype=np.float64)
    sigma = stated_ping_sigma_m_s(sv.dvl, u[index])
    scale = 0.0
    for step in range(passes):
        eps, shift = _residuals(xdot, window)
        s_hat = robust.mad_scale(eps, floor=1e-12)
        z = np.linalg.norm(eps, axis=1) / np.maximum(sigma, s_hat)
        if step == 0:
            z_first[index], scale = z, s_hat
        bad = z > k
        if not bad.any():
            break
        rejected[index[bad]] = True
        # put the flagged pings' ẋ̂ on the running median: u ← u − R_vI [ε, 0]   (Eq. 8 inverted)
        u[index[bad]] -= rot[bad].inv().apply(shift[bad])
        xdot[bad] -= shift[bad]
    if not rejected.any():
        return PingScreen(survey=sv, rejected=rejected, z=z_first, threshold=k, scale_m_s=scale)
    dvl = dataclasses.replace(sv.dvl, vel_v_m_s=u)
    return PingScreen(survey=dataclasses.replace(sv, dvl=dvl), rejected=rejected, z=z_first,
                      threshold=k, scale_m_s=scale)
