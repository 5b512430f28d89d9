"""The return survey as the filter's steps: what the vehicle's own sensors say, step by step.

From a standard :class:`~estimator.io.Survey` (its nav and DVL records; the sensors' mounts applied
first by :func:`estimator.mounting.in_vehicle_frame`), the valid DVL pings are cut into steps of
``step_s``. For step k (pings t_{k,0} … t_{k,m}, trapezoid weights Δt):

- ``disp_ned_m[k]`` = Σ Δt (−u_I): the vehicle's displacement relative to the ensonified ice, in
  NED axes (m; ``u_I = R_Iv u_v``, the DVL's velocity of the ice relative to the vehicle, Eq. 8);
- ``lever_ned_m_s[k]`` = Σ Δt J r_I: the lever of the iceberg's turn (m·s; ``r_I = R_Iv r_v``, the
  range vector, Eq. 6), so that the displacement in the iceberg frame b over the step is

      Δx_b = R(ψ)ᵀ (disp + ψ̇ lever)

  (b turns at ψ̇ about the vehicle's view of the ice: the vehicle moves relative to the ice point
  by −u_I, and the ice point moves relative to b's axes by ψ̇ J r_I);
- ``range_ned_m[k]`` = r_I at the step's last ping (m), horizontal: the ensonified wall point lies
  at x_b + R(ψ)ᵀ r_I;
- ``pos_ned_m[k]``, ``yaw_ned_rad[k]`` and ``t_s[k]``: the INS position (the survey's
  back-smoothed ``nav.pos_ned_m``) and yaw at that ping (m, NED; rad) and its time (s).

The stated noise: ``disp_sigma_m[k]``, the per-axis 1-σ of the displacement from the survey's DVL
statement (its displacement fraction of the step's length, or its white velocity noise
σ_v √(Δt_ping · step)), and ``range_sigma_m`` (the stated range noise, else ``default_range_sigma_m``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimator.errors import EstimatorError
from estimator.frames import attitude_interpolator
from estimator.io import Survey
from estimator.mounting import in_vehicle_frame


@dataclass(frozen=True, eq=False)
class ReturnSteps:
    """The filter's inputs, one row per step (see the module docstring; NED, m, s)."""

    t_s: np.ndarray              # (K,) time of the step's last ping, s
    disp_ned_m: np.ndarray       # (K, 2) Σ Δt (−u_I), m
    lever_ned_m_s: np.ndarray    # (K, 2) Σ Δt J r_I, m·s
    range_ned_m: np.ndarray      # (K, 2) r_I at the step's end, m
    pos_ned_m: np.ndarray        # (K, 3) INS position at the step's end, m
    yaw_ned_rad: np.ndarray      # (K,) INS yaw at the step's end, rad
    disp_sigma_m: np.ndarray     # (K,) per-axis 1-σ of the displacement, m
    range_sigma_m: float         # the DVL range's stated 1-σ, m
    depth_m: float               # the vehicle's median depth over the steps, m
    heading_sigma_rad: float     # the INS heading's stated 1-σ (0 if not stated), rad
    gps_sigma_m: float           # the stated GPS σ, m (0 if not stated)

    @property
    def n(self) -> int:
        return int(self.t_s.size)


def return_steps(survey: Survey, step_s: float = 1.0, *, default_range_sigma_m: float = 0.3,
                 default_velocity_sigma_m_s: float = 0.01) -> ReturnSteps:
    """Cut a survey's valid DVL pings into steps of ``step_s`` (s); see the module docstring."""
    if not (np.isfinite(step_s) and step_s > 0):
        raise EstimatorError(f"step_s = {step_s!r} must be a positive number of seconds")
    survey = in_vehicle_frame(survey)
    nav = survey.nav
    dvl, _ = survey.dvl.clean()
    t = dvl.t_s
    inside = (t >= nav.t_s[0]) & (t <= nav.t_s[-1])
    t, r_v, u_v = t[inside], dvl.range_v_m[inside], dvl.vel_v_m_s[inside]
    if t.size < 3:
        raise EstimatorError(f"the survey has {t.size} valid DVL pings inside its nav record; at least 3 "
                             "are needed")
    rot = attitude_interpolator(nav)(t)
    r_i, u_i = rot.apply(r_v)[:, :2], rot.apply(u_v)[:, :2]
    pos = np.stack([np.interp(t, nav.t_s, nav.pos_ned_m[:, a]) for a in range(3)], axis=1)
    # trapezoid weights of each ping interval, summed per step
    dt = np.diff(t)
    neg_u = -0.5 * (u_i[1:] + u_i[:-1]) * dt[:, None]
    lever = 0.5 * (r_i[1:] + r_i[:-1])[:, ::-1] * np.array([-1.0, 1.0]) * dt[:, None]   # J r
    edges = np.arange(t[0], t[-1] + step_s, step_s)
    end = np.searchsorted(t, edges[1:], side="right") - 1          # the last ping of each step
    end = np.unique(np.clip(end, 1, t.size - 1))
    cum_u = np.vstack([np.zeros((1, 2)), np.cumsum(neg_u, axis=0)])
    cum_l = np.vstack([np.zeros((1, 2)), np.cumsum(lever, axis=0)])
    start = np.concatenate([[0], end[:-1]])
    disp = cum_u[end] - cum_u[start]
    lev = cum_l[end] - cum_l[start]
    span = t[end] - t[start]
    ping_dt = float(np.median(dt))
    if dvl.displacement_noise_fraction is not None:
        sig = dvl.displacement_noise_fraction * np.linalg.norm(disp, axis=1)
    else:
        sv = dvl.velocity_noise_m_s if dvl.velocity_noise_m_s is not None else default_velocity_sigma_m_s
        sig = sv * np.sqrt(ping_dt * span)
    return ReturnSteps(
        t_s=t[end], disp_ned_m=disp, lever_ned_m_s=lev, range_ned_m=r_i[end], pos_ned_m=pos[end],
        yaw_ned_rad=rot[end].as_euler("ZYX")[:, 0],
        disp_sigma_m=sig, range_sigma_m=float(dvl.range_noise_m if dvl.range_noise_m is not None
                                               else default_range_sigma_m),
        depth_m=float(np.median(pos[:, 2])), heading_sigma_rad=float(nav.heading_sigma_rad or 0.0),
        gps_sigma_m=float(nav.gps_sigma_m or 0.0))
