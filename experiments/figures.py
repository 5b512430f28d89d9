"""Figures 1–7 of Kimball & Rock, "Estimation of Iceberg Motion for Mapping by AUVs", and the
paper-reproduction report.

Command line::

    python -m experiments.figures --out reports/paper            # the full report (20 seeds)
    python -m experiments.figures --out /tmp/fig --quick         # 3 seeds of the 'small' preset

Layers (as in evo): a pure core that turns a Survey, a Truth and Estimates into the quantities
plotted (Eqs. 6–9 of the paper, rigid alignment, loop-closure pairs); one ``plot_fig*`` function
per figure that draws into given matplotlib Axes; and the CLI (:func:`main`) that simulates,
fits, lays out the pages, runs the seed table and writes ``README.md``. Library functions never
print; only :func:`main` reports progress, on stderr.

Colours are fixed per method in every figure: :data:`COLOURS`.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

COLOURS: dict[str, str] = {
    "paper": "tab:blue",
    "baseline": "tab:red",
    "matched": "tab:green",
    "truth": "black",
    "measured": "0.55",
}
LABELS: dict[str, str] = {
    "paper": "extended method (paper)",
    "baseline": "baseline (constant rates, ref. [1])",
    "matched": "matched weights",
    "truth": "truth",
}
DPI = 120
PNG_METADATA = {"Software": None}  # no version string, no timestamp: byte-identical reruns

# The paper's numbers (Section V).
PAPER_RMS_EXTENDED_M = 0.84
PAPER_RMS_BASELINE_M = 4.83
PAPER_LOOP_GAP_M = 0.25

FIGURES: dict[int, tuple[str, str]] = {
    1: ("fig1_trajectory.png", "Circumnavigation in NED"),
    2: ("fig2_nav_error.png", "Magnitude of the navigation error"),
    3: ("fig3_position_fit.png", "Least-squares fit of the inertial positions of surface points"),
    4: ("fig4_velocity_fit.png", "Least-squares fit of the inertial velocities of surface points"),
    5: ("fig5_map.png", "Estimated iceberg-frame soundings against the true shape"),
    6: ("fig6_loop_closure.png", "Detail at loop closure"),
    7: ("fig7_side_detail.png", "Detail along one side: extended method vs baseline"),
}


# ---- small geometry ----------------------------------------------------------------------------
def rot_z(angle_rad: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """Rz(angle) applied to vectors (..., 3) or (..., 2); the angle broadcasts over leading axes."""
    vec = np.asarray(vec, dtype=float)
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    out = vec.copy()
    out[..., 0] = c * vec[..., 0] - s * vec[..., 1]
    out[..., 1] = s * vec[..., 0] + c * vec[..., 1]
    return out


def j_times(vec: np.ndarray) -> np.ndarray:
    """J x, J = [[0, −1], [1, 0]] on the horizontal part; z becomes 0."""
    vec = np.asarray(vec, dtype=float)
    out = np.zeros_like(vec)
    out[..., 0] = -vec[..., 1]
    out[..., 1] = vec[..., 0]
    return out


def _paper_block_s() -> float:
    """The paper preset's DVL noise block (s), for the captions."""
    from icesim.scenario import preset

    return preset("paper").dvl.noise_block_s


def _attr(obj: Any, *names: str, default: Any = None) -> Any:
    """The first of ``names`` that ``obj`` has (the containers' spellings may differ)."""
    for name in names:
        if obj is not None and hasattr(obj, name):
            value = getattr(obj, name)
            if value is not None:
                return value
    return default


def _interp_rows(t_new: np.ndarray, t: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Linear interpolation of each column of ``values`` (len(t), m) at ``t_new``. Where the new
    times are a subset of ``t`` (the DVL clock is a divisor of the nav clock) this is exact."""
    values = np.asarray(values, dtype=float)
    return np.column_stack([np.interp(t_new, t, values[:, c]) for c in range(values.shape[1])])


def nav_at(survey: Any, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """INS position, velocity (NED) and (roll, pitch, yaw) at ``t_s`` (angles interpolated
    unwrapped)."""
    nav = survey.nav
    pos = _interp_rows(t_s, nav.t_s, nav.pos_ned_m)
    vel = _interp_rows(t_s, nav.t_s, nav.vel_ned_m_s)
    rpy = _interp_rows(t_s, nav.t_s, np.unwrap(nav.rpy_rad, axis=0))
    return pos, vel, rpy


def rotate_iv(rpy_rad: np.ndarray, vec_v: np.ndarray) -> np.ndarray:
    """R_Iv vec, with R_Iv = Rz(yaw) Ry(pitch) Rx(roll) (the survey's convention)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("ZYX", np.asarray(rpy_rad)[:, ::-1]).apply(vec_v)


# ---- the derived measurements and the model (Eqs. 6–9) -----------------------------------------
def measured_point_positions(survey: Any, ping_index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 6: x̂_i = x_v(t_i) + R_Iv(t_i) r_i at the selected DVL pings. Returns (t_s, x̂ (n, 3))."""
    ping_index = np.asarray(ping_index, dtype=int)
    t = np.asarray(survey.dvl.t_s)[ping_index]
    pos, _, rpy = nav_at(survey, t)
    return t, pos + rotate_iv(rpy, np.asarray(survey.dvl.range_v_m)[ping_index])


def measured_point_velocities(survey: Any, ping_index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 8 (as corrected in METHOD.md): ẋ̂_i = ẋ_v(t_i) + R_Iv(t_i) u_i."""
    ping_index = np.asarray(ping_index, dtype=int)
    t = np.asarray(survey.dvl.t_s)[ping_index]
    _, vel, rpy = nav_at(survey, t)
    return t, vel + rotate_iv(rpy, np.asarray(survey.dvl.vel_v_m_s)[ping_index])


def _as3(xyz: np.ndarray) -> np.ndarray:
    xyz = np.asarray(xyz, dtype=float)
    if xyz.ndim == 1:
        xyz = xyz[None, :]
    if xyz.shape[1] == 2:
        xyz = np.column_stack([xyz, np.zeros(xyz.shape[0])])
    return xyz


def estimate_velocity_ned(estimate: Any, t_s: np.ndarray) -> np.ndarray:
    """ẋ_b(t) (Eq. 5): the position spline's time derivative. Uses the Estimate's own velocity
    method or its spline (knots, control points, degree) when it has them; otherwise a central
    difference of ``position_ned_m`` (exact to O(h²) for a smooth spline)."""
    for name in ("velocity_ned_m_s", "position_rate_ned_m_s", "velocity_m_s"):
        fn = getattr(estimate, name, None)
        if callable(fn):
            return _as3(fn(t_s))
    spline = _attr(estimate, "position_spline")
    if spline is not None and hasattr(spline, "derivative"):
        return _as3(spline.derivative()(t_s))
    knots = _attr(estimate, "position_knots_s", "position_knots")
    ctrl = _attr(estimate, "position_control_ned_m", "position_control_points_m", "position_control_points")
    degree = _attr(estimate, "position_degree")
    if knots is not None and ctrl is not None:
        from scipy.interpolate import BSpline

        knots = np.asarray(knots, dtype=float)
        ctrl = np.asarray(ctrl, dtype=float)
        k = int(degree) if degree is not None else knots.size - ctrl.shape[0] - 1
        if knots.size == ctrl.shape[0] + k + 1:
            t_c = np.clip(t_s, knots[k], knots[-k - 1])
            return _as3(BSpline(knots, ctrl, k).derivative()(t_c))
    t_s = np.asarray(t_s, dtype=float)
    span = float(np.ptp(t_s)) if t_s.size > 1 else 1.0
    h = max(1e-3, 1e-5 * span)
    lo, hi = float(np.min(t_s)), float(np.max(t_s))
    t_minus = np.clip(t_s - h, lo, hi)
    t_plus = np.clip(t_s + h, lo, hi)
    dt = np.where(t_plus - t_minus > 0, t_plus - t_minus, 1.0)
    return (_as3(estimate.position_ned_m(t_plus)) - _as3(estimate.position_ned_m(t_minus))) / dt[:, None]


def modelled_point_positions(estimate: Any) -> np.ndarray:
    """Eq. 7: x_b(t_i) + R_Ib(ψ(t_i)) b_i, from the estimate, at its own soundings."""
    t = np.asarray(estimate.t_s, dtype=float)
    return _as3(estimate.position_ned_m(t)) + rot_z(estimate.heading_rad(t), _as3(estimate.sounding_b_m))


def modelled_point_velocities(estimate: Any) -> np.ndarray:
    """Eq. 9: ẋ_b(t_i) + ψ̇(t_i) J R_Ib(ψ(t_i)) b_i."""
    t = np.asarray(estimate.t_s, dtype=float)
    rb = rot_z(estimate.heading_rad(t), _as3(estimate.sounding_b_m))
    return estimate_velocity_ned(estimate, t) + np.asarray(estimate.rate_rad_s(t))[:, None] * j_times(rb)


# ---- truth-side helpers -------------------------------------------------------------------------
def truth_vehicle_ned(truth: Any) -> np.ndarray:
    return np.asarray(_attr(truth, "vehicle_pos_ned_m", "vehicle_ned_m"), dtype=float)


def truth_points_b(truth: Any, ping_index: np.ndarray) -> np.ndarray:
    return np.asarray(_attr(truth, "dvl_point_b_m", "dvl_points_b_m"), dtype=float)[np.asarray(ping_index)]


def truth_outline_xy(truth: Any) -> np.ndarray | None:
    """The true waterline outline (K, 2) in b, or None."""
    outline = _attr(truth, "outline_b_m", "outline_xy_m", "outline")
    if outline is None:
        return None
    if hasattr(outline, "exterior"):
        return np.asarray(outline.exterior.coords)[:, :2]
    return np.asarray(outline, dtype=float)[:, :2]


def truth_section_segments(truth: Any, depth_m: float) -> np.ndarray | None:
    """Segments (m, 2, 2) of the true keel cut at ``depth_m`` (b, z down), or None without a mesh."""
    verts = _attr(truth, "mesh_vertices_b_m")
    faces = _attr(truth, "mesh_faces")
    if verts is None or faces is None:
        return None
    try:
        import trimesh

        mesh = trimesh.Trimesh(
            vertices=np.asarray(verts), faces=np.asarray(faces), process=False, validate=False
        )
        lines = trimesh.intersections.mesh_plane(mesh, [0.0, 0.0, 1.0], [0.0, 0.0, float(depth_m)])
    except Exception:  # a figure must not die on a cosmetic outline
        return None
    lines = np.asarray(lines)
    return lines[:, :, :2] if lines.size else None


def true_point_kinematics(truth: Any, ping_index: np.ndarray, t_s: np.ndarray):
    """True inertial position and velocity (NED, (n, 3)) of the ensonified points at ``t_s``:
    p(t) + R_Ib(ψ) b and ṗ(t) + ψ̇ J R_Ib(ψ) b, from the truth's motion samples; None without them."""
    t_m = _attr(truth, "motion_t_s")
    names = ("motion_pos_ned_m", "motion_vel_ned_m_s", "motion_heading_rad", "motion_rate_rad_s")
    arrays = [_attr(truth, n) for n in names]
    if t_m is None or any(a is None for a in arrays):
        return None
    pos_m, vel_m, psi_m, rate_m = (np.asarray(a, dtype=float) for a in arrays)
    b = _as3(truth_points_b(truth, ping_index))
    rb = rot_z(np.interp(t_s, t_m, psi_m), b)
    pos = _as3(_interp_rows(t_s, t_m, pos_m)) + rb
    vel = _as3(_interp_rows(t_s, t_m, vel_m)) + np.interp(t_s, t_m, rate_m)[:, None] * j_times(rb)
    return pos, vel


def pairs_of(estimate: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The loop-closure pairs (k late, j early, α), indices into the estimate's soundings."""
    pairs = _attr(estimate, "pairs")
    if pairs is not None and _attr(estimate, "pair_k") is None:
        pairs = np.asarray(pairs, dtype=float).reshape(-1, 3)
        return pairs[:, 0].astype(int), pairs[:, 1].astype(int), pairs[:, 2]
    k = np.asarray(_attr(estimate, "pair_k", default=np.zeros(0)), dtype=int)
    j = np.asarray(_attr(estimate, "pair_j", default=np.zeros(0)), dtype=int)
    a = np.asarray(_attr(estimate, "pair_alpha", default=np.zeros(k.size)), dtype=float)
    return k, j, a


def loop_gaps(estimate: Any) -> np.ndarray:
    """|b_k − [(1−α) b_j + α b_{j+1}]| per loop-closure pair (Eq. 15, interpolated form): the
    Estimate's own ``loop_gaps_m()`` when it has one (as the metrics use), else computed here."""
    fn = getattr(estimate, "loop_gaps_m", None)
    if callable(fn):
        return np.asarray(fn(), dtype=float)
    k, j, alpha = pairs_of(estimate)
    if k.size == 0:
        return np.zeros(0)
    b = np.asarray(estimate.sounding_b_m, dtype=float)[:, :2]
    j1 = np.minimum(j + 1, b.shape[0] - 1)
    return np.linalg.norm(b[k] - ((1 - alpha)[:, None] * b[j] + alpha[:, None] * b[j1]), axis=1)


@dataclass(frozen=True)
class AlignedMap:
    """An estimate's b-frame soundings after the best rigid alignment to the true ones."""

    xy_m: np.ndarray  # aligned estimated soundings (n, 2)
    true_xy_m: np.ndarray  # true b-frame points of the same pings (n, 2)
    t_s: np.ndarray
    rms_m: float
    error_m: np.ndarray  # per-sounding distance after alignment


def aligned_map(estimate: Any, truth: Any) -> AlignedMap:
    """Align ``estimate.sounding_b_m`` to the truth (experiments.metrics.rigid_align_2d)."""
    from experiments.metrics import rigid_align_2d

    est = np.asarray(estimate.sounding_b_m, dtype=float)[:, :2]
    true = truth_points_b(truth, estimate.ping_index)[:, :2]
    xy = rigid_align_2d(est, true).apply(est)
    err = np.linalg.norm(xy - true, axis=1)
    return AlignedMap(xy, true, np.asarray(estimate.t_s, dtype=float), float(np.sqrt(np.mean(err**2))), err)


# ---- Eq. 10, as printed vs as corrected ---------------------------------------------------------
def eq10_displacements(survey: Any, ping_index: np.ndarray, heading_rad, rate_rad_s) -> dict[str, np.ndarray]:
    """The iceberg-frame displacements d̂_i between consecutive selected soundings, computed two
    ways under a given heading ψ(t) (callables of t):

    - ``printed``: Eq. 10 as printed, R_bv(t_{i−1}) (d_v − r_{i−1}) + R_bv(t_i) r_i, with d_v the
      DVL displacement integrated in the *vehicle* frame;
    - ``corrected``: METHOD.md, Σ_k [R_bv(t_k)(−u_k) + ψ̇ J R_bv(t_k) r_k] Δt_k + R_bv r_i − R_bv r_{i−1},
      integrated at the ping rate in b with the ω×r lever arm.
    """
    dvl_t = np.asarray(survey.dvl.t_s, dtype=float)
    r_v = np.asarray(survey.dvl.range_v_m, dtype=float)
    u_v = np.asarray(survey.dvl.vel_v_m_s, dtype=float)
    _, _, rpy = nav_at(survey, dvl_t)
    psi = np.asarray(heading_rad(dvl_t), dtype=float)
    rate = np.asarray(rate_rad_s(dvl_t), dtype=float)
    r_b = rot_z(-psi, rotate_iv(rpy, r_v))  # R_bv r = R_bI R_Iv r
    vdot_b = rot_z(-psi, rotate_iv(rpy, -u_v)) + rate[:, None] * j_times(r_b)
    dt = np.diff(dvl_t, prepend=dvl_t[0])
    corr_cum = np.cumsum(vdot_b * dt[:, None], axis=0)
    # The printed form: integrate −u in v, rotate the whole sum with the attitude at t_{i−1}.
    dv_cum = np.cumsum(-u_v * dt[:, None], axis=0)
    idx = np.asarray(ping_index, dtype=int)
    a, b = idx[:-1], idx[1:]
    corrected = corr_cum[b] - corr_cum[a] + r_b[b] - r_b[a]
    d_v = dv_cum[b] - dv_cum[a]
    rot_prev = rot_z(-psi[a], rotate_iv(rpy[a], d_v - r_v[a]))
    printed = rot_prev + r_b[b]
    return {"printed": printed, "corrected": corrected}


def eq10_check(survey: Any, truth: Any, ping_index: np.ndarray) -> dict[str, float]:
    """Errors of both Eq. 10 forms against the true displacements b_i − b_{i−1}, under the true
    heading. The noise is common to both; the difference between them is systematic."""
    heading = truth.heading_at
    rate_fn = getattr(truth, "rate_at", None)
    t_m, rate_m = _attr(truth, "motion_t_s"), _attr(truth, "motion_rate_rad_s")
    if not callable(rate_fn) and t_m is not None and rate_m is not None:

        def rate_fn(t):
            return np.interp(t, t_m, rate_m)

    if not callable(rate_fn):

        def rate_fn(t, h=0.5):
            return (np.asarray(heading(np.asarray(t) + h)) - np.asarray(heading(np.asarray(t) - h))) / (2 * h)

    d = eq10_displacements(survey, ping_index, heading, rate_fn)
    true = np.diff(truth_points_b(truth, ping_index), axis=0)
    out: dict[str, float] = {}
    for name, est in d.items():
        err = (est - true)[:, :2]
        out[f"{name}_step_rms_m"] = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
        out[f"{name}_loop_drift_m"] = float(np.linalg.norm(err.sum(axis=0)))
    diff = (d["printed"] - d["corrected"])[:, :2]
    out["difference_loop_m"] = float(np.linalg.norm(diff.sum(axis=0)))
    out["step_length_median_m"] = float(np.median(np.linalg.norm(true[:, :2], axis=1)))
    out["n_steps"] = int(true.shape[0])
    return out


# ---- the figures -------------------------------------------------------------------------------
def _minutes(t_s: np.ndarray) -> np.ndarray:
    return np.asarray(t_s, dtype=float) / 60.0


def _map_axes(ax, xlabel: str = "b-frame y (m)", ylabel: str = "b-frame x (m)") -> None:
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, lw=0.3, alpha=0.5)


def plot_fig1_trajectory(ax, survey: Any, truth: Any) -> None:
    """Fig. 1: true vehicle path, raw dead reckoning and the GPS-fixed, back-smoothed INS path,
    in NED (east right, north up, equal aspect)."""
    nav = survey.nav
    true = truth_vehicle_ned(truth)
    ax.plot(true[:, 1], true[:, 0], color=COLOURS["truth"], lw=1.6, label="true vehicle path")
    if nav.pos_raw_ned_m is not None:
        raw = np.asarray(nav.pos_raw_ned_m)
        ax.plot(raw[:, 1], raw[:, 0], color="tab:orange", lw=1.0, ls="--", label="raw dead reckoning")
    ax.plot(
        nav.pos_ned_m[:, 1],
        nav.pos_ned_m[:, 0],
        color="tab:purple",
        lw=1.0,
        ls=":",
        label="GPS-fixed, back-smoothed INS",
    )
    gps = np.asarray(nav.gps_pos_ned_m)
    if gps.size:
        ax.plot(gps[:, 1], gps[:, 0], "o", ms=6, mfc="none", mec="tab:purple", label="GPS fixes")
    ax.plot(true[0, 1], true[0, 0], "k^", ms=7, label="start")
    _map_axes(ax, "east (m)", "north (m)")
    ax.legend(loc="best", fontsize=8)


def plot_fig2_nav_error(ax, survey: Any, truth: Any) -> dict[str, float]:
    """Fig. 2: |INS position − true position| vs time, raw and after the GPS fix. Returns the
    maxima (m)."""
    nav = survey.nav
    true = truth_vehicle_ned(truth)
    t = _minutes(nav.t_s)
    out = {}
    if nav.pos_raw_ned_m is not None:
        e_raw = np.linalg.norm(np.asarray(nav.pos_raw_ned_m) - true, axis=1)
        ax.plot(t, e_raw, color="tab:orange", lw=1.2, ls="--", label="raw dead reckoning")
        out["raw_max_m"] = float(e_raw.max())
    e_fix = np.linalg.norm(np.asarray(nav.pos_ned_m) - true, axis=1)
    ax.plot(t, e_fix, color="tab:purple", lw=1.2, label="after GPS fix and back-smoothing")
    out["fixed_max_m"] = float(e_fix.max())
    ax.set_xlabel("time (min)")
    ax.set_ylabel("position error magnitude (m)")
    ax.set_xlim(t[0], t[-1])
    ax.set_ylim(bottom=0)
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(loc="upper left", fontsize=8)
    return out


def plot_fig3_position_fit(
    ax,
    survey: Any,
    estimate: Any,
    *,
    ax_resid=None,
    others: Mapping[str, Any] | None = None,
    method: str = "paper",
    truth: Any = None,
) -> dict[str, float]:
    """Fig. 3: measured inertial positions of the ensonified points (Eq. 6) and the fit
    x_b(t_i) + R_Ib(ψ_i) b_i (Eq. 7), north and east vs time. With ``ax_resid``: the residual
    magnitude, also for the ``others`` (e.g. the baseline). Returns RMS residuals (m)."""
    t, meas = measured_point_positions(survey, estimate.ping_index)
    model = modelled_point_positions(estimate)
    tm = _minutes(t)
    step = max(1, t.size // 1500)
    for c, (name, ls) in enumerate((("north", "-"), ("east", "--"))):
        ax.plot(
            tm[::step],
            meas[::step, c],
            ".",
            ms=2.5,
            color=COLOURS["measured"],
            label="measured, Eq. 6" if c == 0 else None,
        )
        ax.plot(tm, model[:, c], ls, color=COLOURS[method], lw=1.1, label=f"fit, Eq. 7: {name}")
    ax.set_ylabel("inertial position of point (m)")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(loc="best", fontsize=8)
    out = {method: float(np.sqrt(np.mean(np.sum((model - meas)[:, :2] ** 2, axis=1))))}
    if ax_resid is not None:
        series = {method: estimate, **dict(others or {})}
        for name, est in series.items():
            t_o, meas_o = measured_point_positions(survey, est.ping_index)
            res = np.linalg.norm((modelled_point_positions(est) - meas_o)[:, :2], axis=1)
            out[name] = float(np.sqrt(np.mean(res**2)))
            ax_resid.plot(
                _minutes(t_o),
                res,
                color=COLOURS.get(name, "0.3"),
                lw=0.8,
                label=f"{LABELS.get(name, name)} (RMS {out[name]:.2f} m)",
            )
        kin = true_point_kinematics(truth, estimate.ping_index, t) if truth is not None else None
        if kin is not None:
            err = np.linalg.norm((meas - kin[0])[:, :2], axis=1)
            out["measurement_error"] = float(np.sqrt(np.mean(err**2)))
            ax_resid.plot(
                tm,
                err,
                color=COLOURS["truth"],
                lw=0.9,
                ls=":",
                label=f"error of the Eq. 6 data themselves, vs truth (RMS {out['measurement_error']:.1f} m)",
            )
        ax_resid.set_ylabel("|residual| (m), log scale")
        ax_resid.set_xlabel("time (min)")
        ax_resid.set_yscale("log")
        ax_resid.set_ylim(0.01, None)
        ax_resid.grid(True, lw=0.3, alpha=0.5)
        ax_resid.legend(loc="upper center", bbox_to_anchor=(0.5, -0.3), ncol=1, fontsize=8, frameon=False)
    else:
        ax.set_xlabel("time (min)")
    return out


def plot_fig4_velocity_fit(
    ax,
    survey: Any,
    estimate: Any,
    *,
    ax_east=None,
    others: Mapping[str, Any] | None = None,
    method: str = "paper",
    truth: Any = None,
) -> dict[str, float]:
    """Fig. 4: measured inertial velocities of the ensonified points (Eq. 8) and the fit
    ẋ_b + ψ̇ J R_Ib b_i (Eq. 9); north on ``ax``, east on ``ax_east`` (or both on ``ax``).
    ``others`` (e.g. the baseline) are drawn thin. Returns RMS residuals (m/s)."""
    t, meas = measured_point_velocities(survey, estimate.ping_index)
    tm = _minutes(t)
    series = {method: estimate, **dict(others or {})}
    models = {name: modelled_point_velocities(est) for name, est in series.items()}
    axes = [(ax, 0, "north"), (ax_east if ax_east is not None else ax, 1, "east")]
    kin = true_point_kinematics(truth, estimate.ping_index, t) if truth is not None else None
    for a, c, name in axes:
        ls = "-" if (c == 0 or ax_east is not None) else "--"
        if kin is not None:
            a.plot(
                tm,
                kin[1][:, c],
                ls,
                color=COLOURS["truth"],
                lw=1.0,
                label="truth" + ("" if ax_east is not None else f", {name}"),
            )
        a.plot(
            tm,
            meas[:, c],
            ".",
            ms=2.0,
            color=COLOURS["measured"],
            label="measured, Eq. 8" if (c == 0 or ax_east is not None) else None,
        )
        for mname, est in series.items():
            model = models[mname]
            a.plot(
                _minutes(est.t_s),
                model[:, c],
                ls,
                color=COLOURS.get(mname, "0.3"),
                lw=1.6 if mname == method else 1.0,
                label=f"fit, Eq. 9: {LABELS.get(mname, mname)}"
                + ("" if ax_east is not None else f", {name}"),
            )
        a.set_ylabel(f"{name} velocity of point (m/s)")
        a.grid(True, lw=0.3, alpha=0.5)
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=2, fontsize=8, frameon=False)
    (ax_east if ax_east is not None else ax).set_xlabel("time (min)")
    out = {}
    for mname, est in series.items():
        _, meas_m = measured_point_velocities(survey, est.ping_index)
        out[mname] = float(np.sqrt(np.mean(np.sum((models[mname] - meas_m)[:, :2] ** 2, axis=1))))
        if kin is not None and np.array_equal(est.ping_index, estimate.ping_index):
            out[f"{mname}_vs_truth"] = float(
                np.sqrt(np.mean(np.sum((models[mname] - kin[1])[:, :2] ** 2, axis=1)))
            )
    if kin is not None:
        out["measurement_error"] = float(np.sqrt(np.mean(np.sum((meas - kin[1])[:, :2] ** 2, axis=1))))
    # Keep the axes on the signal: clip the view to the measured spread, not to outliers.
    for a, c, _ in axes:
        lo, hi = np.percentile(meas[:, c], [0.5, 99.5])
        pad = 0.15 * (hi - lo + 1e-9)
        if a is ax or ax_east is not None:
            lo_all, hi_all = lo, hi
            if ax_east is None:
                lo2, hi2 = np.percentile(meas[:, 1 - c], [0.5, 99.5])
                lo_all, hi_all = min(lo, lo2), max(hi, hi2)
            a.set_ylim(lo_all - pad, hi_all + pad)
    return out


def _draw_truth_shape(ax, truth: Any, true_xy: np.ndarray, depth_m: float | None) -> None:
    segments = truth_section_segments(truth, depth_m) if depth_m is not None else None
    if segments is not None:
        from matplotlib.collections import LineCollection

        # swap to (y, x) for the map view
        ax.add_collection(
            LineCollection(
                segments[:, :, ::-1],
                colors=COLOURS["truth"],
                linewidths=1.0,
                label=f"true keel outline at {depth_m:.0f} m depth",
            )
        )
    outline = truth_outline_xy(truth)
    if outline is not None:
        closed = np.vstack([outline, outline[:1]])
        ax.plot(
            closed[:, 1],
            closed[:, 0],
            color=COLOURS["truth"],
            lw=0.7,
            ls="--" if segments is not None else "-",
            alpha=0.6,
            label="true waterline outline",
        )


def _sounding_depth(truth: Any, estimate: Any) -> float | None:
    pts = _attr(truth, "dvl_point_b_m")
    if pts is None:
        return None
    z = np.asarray(pts, dtype=float)[np.asarray(estimate.ping_index), 2]
    return float(np.median(z)) if z.size else None


def plot_fig5_map(ax, estimate: Any, truth: Any, *, method: str = "paper") -> float:
    """Fig. 5: the estimate's b-frame soundings (aligned rigidly to the truth) over the true shape
    and the true soundings. Returns the RMS (m), also in the title."""
    am = aligned_map(estimate, truth)
    _draw_truth_shape(ax, truth, am.true_xy_m, _sounding_depth(truth, estimate))
    ax.plot(
        am.true_xy_m[:, 1], am.true_xy_m[:, 0], ".", ms=3.0, color=COLOURS["truth"], label="true soundings"
    )
    ax.plot(
        am.xy_m[:, 1],
        am.xy_m[:, 0],
        ".",
        ms=1.5,
        color=COLOURS[method],
        label=f"estimated soundings, {LABELS.get(method, method)}",
    )
    _map_axes(ax)
    ax.set_title(
        f"{LABELS.get(method, method)}: RMS error {am.rms_m:.2f} m ({am.xy_m.shape[0]} soundings)",
        fontsize=10,
    )
    ax.legend(loc="best", fontsize=8, markerscale=3)
    return am.rms_m


def plot_fig6_loop_closure(
    ax, estimate: Any, truth: Any, *, ax_zoom=None, method: str = "paper"
) -> dict[str, float]:
    """Fig. 6: the twice-seen points at loop closure. Early soundings (start of the loop) and late
    ones (end) of the estimate, aligned to the truth as in Fig. 5, with the pair links
    (late sounding ↔ its α-interpolated early partner, Eq. 15) and the true soundings; ``ax`` is
    zoomed on the overlap, ``ax_zoom`` (optional) on a few metres around the median pair."""
    am = aligned_map(estimate, truth)
    k, j, _alpha = pairs_of(estimate)
    out: dict[str, float] = {"n_pairs": int(k.size)}
    if k.size == 0:
        ax.text(
            0.5,
            0.5,
            "no loop-closure pairs in this estimate",
            ha="center",
            va="center",
            transform=ax.transAxes,
        )
        _map_axes(ax)
        return out
    gaps = loop_gaps(estimate)
    out.update(gap_max_m=float(gaps.max()), gap_rms_m=float(np.sqrt(np.mean(gaps**2))))
    j1 = np.minimum(j + 1, am.xy_m.shape[0] - 1)
    late = am.xy_m[k]
    early_idx = np.arange(j.min(), j1.max() + 1)
    # Where each late sounding meets the early pass: the nearest point of the early polyline (the
    # gap the metrics report, Estimate.loop_gaps_m; for a pinned α-partner it is no larger).
    seg_a = am.xy_m[early_idx[:-1]]
    seg_d = am.xy_m[early_idx[1:]] - seg_a
    early = np.empty_like(late)
    for n, q in enumerate(late):
        t = np.clip(
            np.einsum("ij,ij->i", q - seg_a, seg_d) / np.maximum(np.einsum("ij,ij->i", seg_d, seg_d), 1e-300),
            0.0,
            1.0,
        )
        foot = seg_a + t[:, None] * seg_d
        early[n] = foot[np.argmin(np.linalg.norm(foot - q, axis=1))]
    late_idx = np.arange(k.min(), k.max() + 1)

    def draw(a, size, detail):
        _draw_truth_shape(a, truth, am.true_xy_m, _sounding_depth(truth, estimate))
        both = np.concatenate([early_idx, late_idx])
        a.plot(
            am.true_xy_m[both, 1],
            am.true_xy_m[both, 0],
            "+",
            ms=size + 3,
            mew=1.2,
            color=COLOURS["truth"],
            label="true soundings",
            zorder=3,
        )
        a.plot(
            am.xy_m[early_idx, 1],
            am.xy_m[early_idx, 0],
            "o-",
            ms=size,
            lw=0.6,
            mfc="none",
            mec=COLOURS[method],
            color=COLOURS[method],
            label="estimate, early soundings (start of loop)",
        )
        a.plot(
            am.xy_m[late_idx, 1],
            am.xy_m[late_idx, 0],
            "x--",
            ms=size + 1,
            lw=0.6,
            mew=1.5,
            color=COLOURS[method],
            label="estimate, late soundings (end of loop)",
        )
        if detail:
            a.plot(
                early[:, 1],
                early[:, 0],
                "D",
                ms=size - 1,
                mfc="none",
                mec="tab:orange",
                mew=1.2,
                label="nearest point of the early pass",
            )
        for e, lt in zip(early, late, strict=True):
            a.plot([e[1], lt[1]], [e[0], lt[0]], "-", color="tab:orange", lw=1.2 if detail else 0.8)
        a.plot([], [], "-", color="tab:orange", lw=0.8, label="loop-closure gap: late sounding → early pass")
        _map_axes(a)

    draw(ax, 3, False)
    box = np.vstack([am.xy_m[early_idx], am.xy_m[late_idx], am.true_xy_m[early_idx], am.true_xy_m[late_idx]])
    _set_view(ax, box, pad_frac=0.08)
    ax.set_title(
        f"loop closure, {k.size} pairs: gap max {out['gap_max_m']:.2f} m, RMS {out['gap_rms_m']:.2f} m",
        fontsize=10,
    )
    _legend_below(ax)
    if ax_zoom is not None:
        draw(ax_zoom, 7, True)
        mid = int(np.argsort(gaps)[gaps.size // 2])
        centre = 0.5 * (early[mid] + late[mid])
        # Sized to make the gap visible (the paper's point: the two estimates agree); the truth,
        # typically metres away (the map error), is pointed at when it falls outside.
        half = max(0.25, 3.0 * float(max(gaps[mid], 0.5 * gaps.max())))
        ax_zoom.set_xlim(centre[1] - half, centre[1] + half)
        ax_zoom.set_ylim(centre[0] - half, centre[0] + half)
        ax_zoom.set_aspect("equal", adjustable="box")
        true_pt = am.true_xy_m[k[mid]]
        offset = true_pt - centre
        dist = float(np.linalg.norm(offset))
        out["zoom_truth_offset_m"] = dist
        if dist > 0.9 * half:
            d = offset / dist
            tip, tail = centre + 0.92 * half * d, centre + 0.55 * half * d
            ax_zoom.annotate(
                f"true point: {dist:.2f} m",
                xy=(tip[1], tip[0]),
                xytext=(tail[1], tail[0]),
                arrowprops={"arrowstyle": "->", "color": COLOURS["truth"]},
                fontsize=8,
                ha="center",
                va="center",
                bbox={"boxstyle": "round", "fc": "white", "ec": "0.6", "lw": 0.5},
            )
        ax_zoom.set_title(f"zoom ±{half:.2f} m on the median-gap pair: gap {gaps[mid]:.2f} m", fontsize=10)
        _legend_below(ax_zoom, ncol=2)
        from matplotlib.patches import Rectangle

        ax.add_patch(
            Rectangle(
                (centre[1] - half, centre[0] - half),
                2 * half,
                2 * half,
                fill=False,
                ec="0.2",
                lw=1.0,
                ls="-.",
            )
        )
        ax.plot(centre[1], centre[0], "o", ms=16, mfc="none", mec="0.2", mew=1.0, ls="none")
        ax.annotate(
            "zoom (right)",
            xy=(centre[1], centre[0]),
            xytext=(-70, -25),
            textcoords="offset points",
            fontsize=8,
            arrowprops={"arrowstyle": "-", "color": "0.2", "lw": 0.8},
        )
        out["zoom_half_m"] = half
        out["zoom_gap_m"] = float(gaps[mid])
    return out


def _legend_below(ax, ncol: int = 2) -> None:
    """A legend under the axes (outside the data), for the zoomed map views."""
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.11), ncol=ncol, fontsize=7, frameon=False)


def _set_view(ax, xy: np.ndarray, pad_frac: float = 0.1, min_half_m: float = 5.0) -> None:
    """Zoom the (y right, x up) map view on the points ``xy`` (b-frame (x, y))."""
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    centre = 0.5 * (lo + hi)
    half = max(min_half_m, 0.5 * float(np.max(hi - lo)) * (1 + 2 * pad_frac))
    ax.set_xlim(centre[1] - half, centre[1] + half)
    ax.set_ylim(centre[0] - half, centre[0] + half)
    ax.set_aspect("equal", adjustable="box")


def side_window(
    truth_xy: np.ndarray, t_s: np.ndarray, baseline_err_m: np.ndarray | None, length_m: float
) -> np.ndarray:
    """Indices of a stretch of about ``length_m`` of the true sounding track: centred on the
    largest (smoothed) baseline error if given, else on the middle of the mission."""
    seg = np.linalg.norm(np.diff(truth_xy, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if baseline_err_m is not None and baseline_err_m.size == s.size:
        width = max(1, int(np.searchsorted(s, length_m / 2)))
        kern = np.ones(width) / width
        smooth = np.convolve(baseline_err_m, kern, mode="same")
        # keep away from the loop closure, where the overlap doubles the track
        inner = (s > 0.1 * s[-1]) & (s < 0.85 * s[-1])
        centre = int(np.argmax(np.where(inner, smooth, -np.inf)))
    else:
        centre = int(np.searchsorted(t_s, 0.5 * (t_s[0] + t_s[-1])))
    return np.flatnonzero(np.abs(s - s[centre]) <= length_m / 2)


def plot_fig7_side_detail(
    ax, estimates: Mapping[str, Any], truth: Any, *, length_m: float | None = None, ax_err=None
) -> dict[str, float]:
    """Fig. 7: a stretch along one side, where the baseline is most warped: truth, the extended
    method and the baseline (each aligned rigidly to the truth over the whole loop). With
    ``ax_err``: each method's per-sounding error along the whole loop, the stretch shaded."""
    maps = {name: aligned_map(est, truth) for name, est in estimates.items()}
    ref = maps.get("paper", next(iter(maps.values())))
    perim = float(np.sum(np.linalg.norm(np.diff(ref.true_xy_m, axis=0), axis=1)))
    length = length_m if length_m is not None else max(40.0, 0.06 * perim)
    base = maps.get("baseline")
    if base is not None and base.true_xy_m.shape == ref.true_xy_m.shape:
        idx = side_window(ref.true_xy_m, ref.t_s, base.error_m, length)
    else:
        idx = side_window(ref.true_xy_m, ref.t_s, None, length)
    window_t = (ref.t_s[idx[0]], ref.t_s[idx[-1]])
    _draw_truth_shape(
        ax,
        truth,
        ref.true_xy_m,
        _sounding_depth(truth, estimates.get("paper", next(iter(estimates.values())))),
    )
    ax.plot(
        ref.true_xy_m[idx, 1],
        ref.true_xy_m[idx, 0],
        ".",
        ms=4,
        color=COLOURS["truth"],
        label="true soundings",
    )
    out: dict[str, float] = {"window_start_min": window_t[0] / 60, "window_end_min": window_t[1] / 60}
    box = [ref.true_xy_m[idx]]
    for name, am in maps.items():
        sel = (am.t_s >= window_t[0]) & (am.t_s <= window_t[1])
        local = float(np.sqrt(np.mean(am.error_m[sel] ** 2))) if sel.any() else float("nan")
        out[f"{name}_local_rms_m"] = local
        out[f"{name}_rms_m"] = am.rms_m
        ax.plot(
            am.xy_m[sel, 1],
            am.xy_m[sel, 0],
            ".-",
            ms=4,
            lw=0.7,
            color=COLOURS.get(name, "0.3"),
            label=f"{LABELS.get(name, name)}: here {local:.2f} m, loop {am.rms_m:.2f} m RMS",
        )
        box.append(am.xy_m[sel])
    _map_axes(ax)
    _set_view(ax, np.vstack(box), pad_frac=0.1)
    _legend_below(ax)
    ax.set_title(
        f"{length:.0f} m of track, t = {out['window_start_min']:.1f}–{out['window_end_min']:.1f} min",
        fontsize=10,
    )
    if ax_err is not None:
        for name, am in maps.items():
            ax_err.plot(
                _minutes(am.t_s),
                am.error_m,
                color=COLOURS.get(name, "0.3"),
                lw=0.9,
                label=LABELS.get(name, name),
            )
        ax_err.axvspan(
            out["window_start_min"],
            out["window_end_min"],
            color="0.85",
            zorder=0,
            label="stretch shown above",
        )
        ax_err.set_xlabel("time (min)")
        ax_err.set_ylabel("sounding error after\nrigid alignment (m)")
        ax_err.set_ylim(bottom=0)
        ax_err.grid(True, lw=0.3, alpha=0.5)
        ax_err.legend(loc="upper left", fontsize=7)
    return out


# ---- pages ---------------------------------------------------------------------------------------
@dataclass
class Case:
    """One simulated survey, its truth and the estimates of several methods."""

    scenario: str
    seed: int
    survey: Any
    truth: Any
    estimates: dict[str, Any] = field(default_factory=dict)


def load_case(scenario: str = "paper", seed: int = 0, methods: Sequence[str] = ("paper", "baseline")) -> Case:
    """Simulate (multibeam off, as in experiments.run, so the DVL and nav records are the same
    bytes as in the seed table) and fit each method."""
    from estimator import fit, method_preset
    from icesim import simulate
    from icesim.scenario import load

    sc = load(scenario).with_overrides({"multibeam.enabled": False})
    survey, truth = simulate(sc, seed)
    return Case(scenario, seed, survey, truth, {m: fit(survey, method_preset(m)) for m in methods})


def _new_figure(size=(7.0, 5.5)):
    from matplotlib.figure import Figure

    return Figure(figsize=size, dpi=DPI, layout="constrained")


def _save(fig, path: Path) -> None:
    fig.savefig(path, dpi=DPI, metadata=PNG_METADATA, bbox_inches="tight", pad_inches=0.08)


def draw_all(case: Case, out_dir: Path) -> dict[int, dict[str, Any]]:
    """Draw Figs. 1–7 of ``case`` into ``out_dir``. Returns per-figure numbers for the captions."""
    out_dir.mkdir(parents=True, exist_ok=True)
    info: dict[int, dict[str, Any]] = {}
    paper = case.estimates["paper"]
    others = {m: e for m, e in case.estimates.items() if m == "baseline"}

    fig = _new_figure((6.5, 6.5))
    plot_fig1_trajectory(fig.add_subplot(), case.survey, case.truth)
    _save(fig, out_dir / FIGURES[1][0])

    fig = _new_figure((7.5, 4.0))
    info[2] = plot_fig2_nav_error(fig.add_subplot(), case.survey, case.truth)
    _save(fig, out_dir / FIGURES[2][0])

    fig = _new_figure((7.5, 7.0))
    gs = fig.add_gridspec(2, 1, height_ratios=[2.0, 1])
    ax = fig.add_subplot(gs[0])
    info[3] = plot_fig3_position_fit(
        ax, case.survey, paper, ax_resid=fig.add_subplot(gs[1], sharex=ax), others=others, truth=case.truth
    )
    _save(fig, out_dir / FIGURES[3][0])

    fig = _new_figure((7.5, 6.5))
    ax = fig.add_subplot(2, 1, 1)
    info[4] = plot_fig4_velocity_fit(
        ax, case.survey, paper, ax_east=fig.add_subplot(2, 1, 2, sharex=ax), others=others, truth=case.truth
    )
    _save(fig, out_dir / FIGURES[4][0])

    fig = _new_figure((7.0, 7.0))
    info[5] = {"rms_m": plot_fig5_map(fig.add_subplot(), paper, case.truth)}
    _save(fig, out_dir / FIGURES[5][0])

    fig = _new_figure((11.0, 7.0))
    info[6] = plot_fig6_loop_closure(
        fig.add_subplot(1, 2, 1), paper, case.truth, ax_zoom=fig.add_subplot(1, 2, 2)
    )
    _save(fig, out_dir / FIGURES[6][0])

    fig = _new_figure((7.5, 9.0))
    gs = fig.add_gridspec(2, 1, height_ratios=[2.6, 1])
    info[7] = plot_fig7_side_detail(
        fig.add_subplot(gs[0]), case.estimates, case.truth, ax_err=fig.add_subplot(gs[1])
    )
    _save(fig, out_dir / FIGURES[7][0])
    return info


# ---- the seed table ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Job:
    """One (scenario, overrides, seed) for every method in ``methods``; rows get ``label``."""

    label: str
    scenario: str
    seed: int
    methods: tuple[str, ...]
    overrides: tuple[tuple[str, Any], ...] = ()


_WORKER_FINGERPRINT: str | None = None


def _run_group(job: Job) -> list[dict[str, Any]]:
    """All methods on one survey in one worker, so run_one's simulation cache is shared."""
    from experiments.run import run_one

    global _WORKER_FINGERPRINT
    rows = []
    for method in job.methods:
        spec = {
            "scenario": job.scenario,
            "method": method,
            "seed": job.seed,
            "scenario_overrides": dict(job.overrides),
        }
        row = run_one(spec)
        # The sources this process runs: hashed once, right after its first run has imported them
        # (later edits to the tree do not reach modules already imported).
        if _WORKER_FINGERPRINT is None:
            _WORKER_FINGERPRINT = source_fingerprint()
        rows.append({**row, "label": job.label, "source_fingerprint": _WORKER_FINGERPRINT})
    return rows


def table_jobs(presets: Sequence[str], seeds: Sequence[int], methods: Sequence[str]) -> list[Job]:
    return [Job(p, p, s, tuple(methods)) for p in presets for s in seeds]


ATTRIBUTION_VARIANTS: list[tuple[str, dict[str, Any]]] = [
    ("INS (nav) noise off", {"nav.noise_enabled": False}),
    ("DVL noise off", {"dvl.noise_enabled": False}),
]


def attribution_jobs(
    preset: str, seeds: Sequence[int], methods: Sequence[str] = ("paper", "baseline")
) -> list[Job]:
    """The same surveys with one noise source switched off (each sensor has its own random
    stream, so the others record exactly the same noise)."""
    return [
        Job(f"{preset}: {name}", preset, s, tuple(methods), tuple(ov.items()))
        for name, ov in ATTRIBUTION_VARIANTS
        for s in seeds
    ]


def run_jobs(jobs: Sequence[Job], workers: int = 2, progress=None) -> list[dict[str, Any]]:
    """run_one over the jobs (ProcessPoolExecutor with ``workers`` processes). Rows in job order."""
    results: dict[int, list[dict[str, Any]]] = {}
    if workers <= 1:
        for n, job in enumerate(jobs):
            results[n] = _run_group(job)
            if progress:
                progress(n + 1, len(jobs))
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            futures = {pool.submit(_run_group, job): n for n, job in enumerate(jobs)}
            for done, fut in enumerate(as_completed(futures), 1):
                results[futures[fut]] = fut.result()
                if progress:
                    progress(done, len(jobs))
    return [row for n in range(len(jobs)) for row in results[n]]


def run_table(
    presets: Sequence[str], seeds: Sequence[int], methods: Sequence[str], workers: int = 2, progress=None
) -> list[dict[str, Any]]:
    """run_one over presets × seeds × methods."""
    return run_jobs(table_jobs(presets, seeds, methods), workers, progress)


def summarise(
    rows: Sequence[Mapping[str, Any]], label: str, method: str, key: str, seeds: Sequence[int] | None = None
) -> dict[str, float]:
    """Median, quartiles and counts of ``key`` over the ok rows of (label, method[, seeds])."""
    sel = [
        r
        for r in rows
        if r.get("label", r["scenario"]) == label
        and r["method"] == method
        and (seeds is None or r["seed"] in seeds)
    ]
    vals = np.array([float(r.get(key, np.nan)) for r in sel if r.get("status") == "ok"], dtype=float)
    vals = vals[np.isfinite(vals)]
    if vals.size == 0:
        return {"median": math.nan, "q25": math.nan, "q75": math.nan, "n": 0, "total": len(sel)}
    q25, med, q75 = np.percentile(vals, [25, 50, 75])
    return {
        "median": float(med),
        "q25": float(q25),
        "q75": float(q75),
        "n": int(vals.size),
        "total": len(sel),
    }


def attribution_markdown(rows: Sequence[Mapping[str, Any]], preset: str, seeds: Sequence[int]) -> str:
    lines = [
        f"| `{preset}`, seeds {seeds[0]}..{seeds[-1]}: map RMS (m) | extended method | baseline |",
        "|---|---|---|",
    ]
    variants = [("all noise on (as in the table)", preset)] + [
        (n, f"{preset}: {n}") for n, _ in ATTRIBUTION_VARIANTS
    ]
    for name, label in variants:
        cells = [_cell(summarise(rows, label, m, "rms_warp_m", seeds)) for m in ("paper", "baseline")]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def source_fingerprint(root: Path | None = None) -> str:
    """sha256 (first 12 hex) over the sources of icesim/, estimator/ and experiments/: which code
    made the numbers (the work tree may hold uncommitted changes)."""
    import hashlib

    root = root or Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for pkg in ("icesim", "estimator", "experiments"):
        for path in sorted((root / pkg).rglob("*.py")):
            h.update(str(path.relative_to(root)).encode())
            h.update(path.read_bytes())
    return h.hexdigest()[:12]


def _cell(s: Mapping[str, float]) -> str:
    if s["n"] == 0:
        return f"failed (0/{s['total']} runs ok)"
    text = f"{s['median']:.2f} [{s['q25']:.2f}–{s['q75']:.2f}]"
    if s["n"] < s["total"]:
        text += f" ({s['n']}/{s['total']} ok)"
    return text


TABLE_ROWS: list[tuple[str, str, str, str]] = [
    # (row label, method, metric key, the paper's value)
    ("map RMS, extended method (m)", "paper", "rms_warp_m", f"{PAPER_RMS_EXTENDED_M:.2f}"),
    ("map RMS, baseline [1] (m)", "baseline", "rms_warp_m", f"{PAPER_RMS_BASELINE_M:.2f}"),
    ("map RMS, matched weights (m)", "matched", "rms_warp_m", "—"),
    ("loop-closure gap max, extended (m)", "paper", "loop_gap_max_m", f"within {PAPER_LOOP_GAP_M:.2f}"),
    ("loop-closure gap max, matched (m)", "matched", "loop_gap_max_m", "—"),
    ("loop-closure gap max, baseline (m)", "baseline", "loop_gap_max_m", "—"),
]


def table_markdown(rows: Sequence[Mapping[str, Any]], presets: Sequence[str], seeds: Sequence[int]) -> str:
    head = "| quantity | paper | " + " | ".join(f"ours: `{p}`" for p in presets) + " |"
    sep = "|---|---|" + "---|" * len(presets)
    lines = [head, sep]
    for label, method, key, paper_value in TABLE_ROWS:
        cells = [_cell(summarise(rows, p, method, key)) for p in presets]
        lines.append(f"| {label} | {paper_value} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def error_lines(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    return [
        f"- `{r['scenario']}` / `{r['method']}` / seed {r['seed']}: {r.get('error', '')}"
        for r in rows
        if r.get("status") != "ok"
    ]


# ---- the README ----------------------------------------------------------------------------------
def _captions(case: Case, info: Mapping[int, Mapping[str, Any]]) -> dict[int, str]:
    src = f"Preset `{case.scenario}`, seed {case.seed} (one survey; all seven figures use it)."
    f2, f3, f4, f5, f6, f7 = (info.get(i, {}) for i in range(2, 8))
    raw = f" The raw error reaches {f2['raw_max_m']:.1f} m;" if "raw_max_m" in f2 else ""
    cap = {
        1: f"The AUV's circumnavigation in NED (north up, east right, metres): the true vehicle path "
        f"(black), the raw dead-reckoned INS path (orange, dashed) and the INS path after the GPS fixes "
        f"at the start and end and linear back-smoothing (purple, dotted). The loop is not closed in "
        f"NED because the iceberg drifts and turns under the vehicle. {src}",
        2: f"Magnitude of the vehicle position error vs time, before (orange) and after (purple) the "
        f"GPS fix and linear back-smoothing.{raw} after the fix it is at most "
        f"{f2.get('fixed_max_m', float('nan')):.1f} m and vanishes at both fixes. {src}",
        3: f"Top: measured inertial positions of the selected DVL-ensonified points (Eq. 6, grey dots) "
        f"and the extended method's fit x_b(t_i) + R_Ib(ψ_i) b_i (Eq. 7, blue; north solid, east "
        f"dashed). At this scale the fit and the data coincide. Bottom: the horizontal residual "
        f"magnitude, extended (blue, RMS {f3.get('paper', float('nan')):.2f} m) and baseline (red, RMS "
        f"{f3.get('baseline', float('nan')):.2f} m). The baseline (objectives A1, A4, A5 only) has a "
        f"free b_i for every sounding, so it fits Eq. 6 exactly except near the loop closure, where A4 "
        f"pulls; a small residual here says nothing about its map. {src}",
        4: f"Measured inertial velocities of the ensonified points (Eq. 8, grey), their true values "
        f"(black, from the simulator's truth) and the fits ẋ_b + ψ̇ J R_Ib b_i (Eq. 9), north (top) "
        f"and east (bottom): extended method (blue) and baseline (red; constant velocity and rate, it "
        f"does not use these data). RMS of fit − data: extended {f4.get('paper', float('nan')):.3f} "
        f"m/s, baseline {f4.get('baseline', float('nan')):.3f} m/s; RMS of fit − truth: extended "
        f"{f4.get('paper_vs_truth', float('nan')):.3f} m/s, baseline "
        f"{f4.get('baseline_vs_truth', float('nan')):.3f} m/s; RMS error of the data themselves "
        f"{f4.get('measurement_error', float('nan')):.3f} m/s. That error is the INS velocity error "
        f"left after the GPS back-smoothing (a few cm/s, slowly varying, so not averaged out) plus the "
        f"DVL velocity noise (paper model: constant over {_paper_block_s():g} s blocks, σ = 1 % of "
        f"the speed over the ice). The extended fit is "
        f"{'closer to' if f4.get('paper_vs_truth', 1) < f4.get('measurement_error', 0) else 'no closer to'} "
        f"the truth than the data themselves are. {src}",
        5: f"Iceberg-frame soundings estimated by the extended method (blue), rigidly aligned to the "
        f"truth (rotation + translation), over the true soundings (black dots) and the true keel "
        f"outline at the soundings' depth (black line; the waterline outline dashed). RMS error "
        f"{f5.get('rms_m', float('nan')):.2f} m (the paper: {PAPER_RMS_EXTENDED_M} m). {src}",
        6: f"Loop closure. Left: the overlap at the start/end of the loop; early soundings (blue "
        f"circles, start of the loop) and late soundings (blue crosses, end of the loop) of the extended "
        f"estimate, aligned to the truth as in Fig. 5, and the true soundings (black +). For each of "
        f"the {f6.get('n_pairs', 0)} loop-closure pairs an orange link joins the late sounding to the "
        f"nearest point of the early pass: that distance is the loop-closure gap as the metrics measure "
        f"it (Estimate.loop_gaps_m). Right: a ±{f6.get('zoom_half_m', float('nan')):.2f} m zoom (marked "
        f"on the left) on the pair with the median gap; an arrow points to the true position of that "
        f"sounding when it lies outside the zoom (here {f6.get('zoom_truth_offset_m', float('nan')):.2f} "
        f"m away, vs a gap of {f6.get('zoom_gap_m', float('nan')):.2f} m: the passes agree more closely "
        f"than either agrees with the truth). The two passes are at most "
        f"{f6.get('gap_max_m', float('nan')):.2f} m apart (RMS {f6.get('gap_rms_m', float('nan')):.2f} m; "
        f"the paper: within {PAPER_LOOP_GAP_M} m). {src}",
        7: f"A stretch along one side, chosen automatically where the baseline's smoothed error is "
        f"largest (t = {f7.get('window_start_min', float('nan')):.1f}–"
        f"{f7.get('window_end_min', float('nan')):.1f} min): truth (black), extended method (blue, "
        f"{f7.get('paper_local_rms_m', float('nan')):.2f} m RMS here) and baseline (red, "
        f"{f7.get('baseline_local_rms_m', float('nan')):.2f} m RMS here), each rigidly aligned to the "
        f"truth over the whole loop. Bottom: each method's per-sounding error along the loop, the "
        f"stretch shaded. Choosing the baseline's worst stretch flatters the comparison; the "
        f"whole-loop numbers are in the table. {src}",
    }
    return cap


def _eq10_section(eq10: Mapping[str, float] | None, case: Case) -> str:
    text = (
        "## Corrected Eq. 10 (iceberg-frame displacement between soundings)\n\n"
        "The paper's Eq. 10, d̂_i = R_bv(t_{i−1})(d_v(t_i) − r_{i−1}) + R_bv(t_i) r_i, rotates the whole "
        "DVL-integrated displacement d_v with the vehicle-to-iceberg attitude at t_{i−1}. That is only "
        "right while the vehicle's heading relative to the ice does not change between the two soundings. "
        "But the vehicle turns through 2π relative to the ice in one loop, always in the same sense, so "
        "the printed form makes a systematic error at every step, and these errors add up along the loop. "
        "We integrate at the DVL ping rate in the iceberg frame under the heading the outer loop supplies, "
        "and add the ω×r lever arm (the ice turning under the beam), which is exact:\n\n"
        "    d̂_i = Σ_k [R_bI(ψ(t_k)) R_Iv(t_k)(−u_k) + ψ̇(t_k) J R_bv(t_k) r_k] Δt_k\n"
        "          + R_bv(t_i) r_i − R_bv(t_{i−1}) r_{i−1}\n\n"
        "with the sum over the DVL pings in (t_{i−1}, t_i].\n"
    )
    if eq10:
        text += (
            f"\nOn the figure survey (preset `{case.scenario}`, seed {case.seed}), under the *true* heading "
            f"and with the estimator's {eq10['n_steps']} selected-sounding steps (median step "
            f"{eq10['step_length_median_m']:.1f} m), against the true displacements of the DVL points:\n\n"
            "| form | per-step RMS error (m) | error summed over the loop (m) |\n|---|---|---|\n"
            f"| printed Eq. 10 | {eq10['printed_step_rms_m']:.3f} | {eq10['printed_loop_drift_m']:.2f} |\n"
            f"| corrected (ping rate, in b, with ω×r) | {eq10['corrected_step_rms_m']:.3f} | "
            f"{eq10['corrected_loop_drift_m']:.2f} |\n\n"
            "Both contain the same simulated DVL noise (1 % of distance); the difference between the two "
            f"forms, summed over the loop, is {eq10['difference_loop_m']:.2f} m and is pure model error.\n"
        )
    return text


ERRATUM = """## The heading-rate unit erratum

The paper's text gives the iceberg's heading rate as "between 2.4 and 4.8 rad/s". Taken literally that
is 137–275 deg/s: over one 38-minute loop (≈ 2280 s) the iceberg would turn 5 500–11 000 rad, i.e.
roughly 870–1 740 revolutions. No iceberg does that (measured icebergs average 15–30 deg/h and peak near
1e-3 rad/s ≈ 200 deg/h). The unit must be per hour. We read it as **deg/h**: 2.4–4.8 deg/h (1.2–2.3e-5
rad/s), i.e. 1.5–3 degrees of turn per loop, the reading that METHOD.md adopts because a constant-rate
baseline only 4.83 m wrong is hard to square with rate variations of order 1e-4 rad/s. This is the
`paper` preset. `paper-fast` turns ten times faster (24–48 deg/h, typical measured rates); the `spin`
preset (not in the table) reads the text as rad/h (137–275 deg/h). In the code, rates are rad/s
everywhere; deg/h appears only in the scenario configuration and in reports, converted in one place
(`icesim/scenario.py`).
"""


def _erratum(rows: Sequence[Mapping[str, Any]], presets: Sequence[str], attr_seeds: Sequence[int]) -> str:
    text = ERRATUM
    if "paper" in presets and "paper-fast" in presets:
        slow = summarise(rows, "paper", "baseline", "rms_warp_m")
        fast = summarise(rows, "paper-fast", "baseline", "rms_warp_m")
        nav_off = summarise(rows, f"paper: {ATTRIBUTION_VARIANTS[0][0]}", "baseline", "rms_warp_m")
        if slow["n"] and fast["n"]:
            text += (
                f"\nOur runs cannot confirm the reading from the baseline's error alone: at 2.4–4.8 deg/h "
                f"(`paper`) our baseline is {slow['median']:.2f} m RMS (median), at 24–48 deg/h "
                f"(`paper-fast`) {fast['median']:.2f} m, against the paper's {PAPER_RMS_BASELINE_M} m. "
            )
            if nav_off["n"]:
                text += (
                    f"In our simulation the baseline's error at the slow rates is dominated by the INS error "
                    f"that the INS-cast map inherits, not by the rotation: with the INS noise switched off "
                    f"(seeds {attr_seeds[0]}..{attr_seeds[-1]}, table above) it drops to "
                    f"{nav_off['median']:.2f} m.\n"
                )
            else:
                text += "\n"
    return text


def write_readme(
    out_dir: Path,
    case: Case,
    info: Mapping[int, Mapping[str, Any]],
    rows: Sequence[Mapping[str, Any]],
    presets: Sequence[str],
    seeds: Sequence[int],
    command: str,
    eq10: Mapping[str, float] | None,
    quick: bool,
    attr_seeds: Sequence[int] = (),
    fingerprint: tuple[str, str] | None = None,
) -> Path:
    caps = _captions(case, info)
    seed_text = f"seeds {seeds[0]}..{seeds[-1]} ({len(seeds)} seeds)" if seeds else "no seeds"
    parts = [
        '# Reproduction of Kimball & Rock, "Estimation of Iceberg Motion for Mapping by AUVs"\n',
        "Generated by `experiments/figures.py`; do not edit by hand.\n",
    ]
    if quick:
        parts.append("**Quick mode**: few seeds and a small preset; a smoke test, not the reproduction.\n")
    if fingerprint and fingerprint[0] != fingerprint[1]:
        parts.append(
            f"**Warning**: the sources changed while this report was being made (the processes ran "
            f"sources with fingerprints {fingerprint[1]}): the numbers may mix versions. Rerun the "
            "command below.\n"
        )
    parts += [
        "## The paper's numbers and ours\n",
        f"Ours: median [interquartile range] over {seed_text}, one simulated survey per seed, from "
        "`experiments.run.run_one` (simulate, fit, evaluate). Map RMS is the RMS distance between the "
        "estimated and true iceberg-frame DVL soundings after the best 2-D rigid alignment; the loop-closure "
        "gap is the largest distance between the map's two passes over the twice-seen ice (each late "
        "sounding to the early pass's estimated track, Eq. 15; `Estimate.loop_gaps_m`). `paper` is the "
        "paper's scenario with the heading rate read as 2.4–4.8 deg/h; "
        '`paper-fast` is the same at 24–48 deg/h. "matched" is the extended method with weights derived '
        "from the stated sensor noise instead of the paper's μ.\n",
        table_markdown(rows, presets, seeds) + "\n",
        f"The survey of the figures below (`{case.scenario}`, seed {case.seed}"
        + (", one of the table's runs" if case.scenario in presets and case.seed in seeds else "")
        + "): "
        f"extended method {info.get(7, {}).get('paper_rms_m', float('nan')):.2f} m, baseline "
        f"{info.get(7, {}).get('baseline_rms_m', float('nan')):.2f} m RMS; loop-closure gap max "
        f"{info.get(6, {}).get('gap_max_m', float('nan')):.2f} m.\n",
    ]
    if attr_seeds and presets:
        parts += [
            "### Where the error comes from\n",
            f"The same surveys of `{presets[0]}` with one noise source switched off (each sensor draws from "
            "its own random stream, so the other sensors record exactly the same noise):\n",
            attribution_markdown(rows, presets[0], attr_seeds) + "\n",
        ]
    errs = error_lines(rows)
    if errs:
        parts.append("Failed runs (counted out of the table):\n\n" + "\n".join(errs) + "\n")
    parts.append("## Figures\n")
    for i, (fname, title) in FIGURES.items():
        parts.append(f"### Fig. {i}. {title}\n\n![Fig. {i}]({fname})\n\n{caps[i]}\n")
    parts.append(_erratum(rows, presets, attr_seeds))
    parts.append(_eq10_section(eq10, case))
    fp = (
        f" Source fingerprint (sha256 of icesim/, estimator/, experiments/): `{fingerprint[1]}`."
        if fingerprint
        else ""
    )
    parts.append(
        "## How this was made\n\nThe exact command that regenerated this folder:\n\n"
        f"```bash\n{command}\n```\n\n"
        "The figures are byte-identical on a rerun of the same sources (fixed seeds, no timestamps in "
        f"the PNGs).{fp}\n"
    )
    path = out_dir / "README.md"
    path.write_text("\n".join(parts), encoding="utf-8")
    return path


# ---- CLI -----------------------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m experiments.figures",
        description="Reproduce Figs. 1-7 of Kimball & Rock and write a report (README.md with the figures, "
        "captions and a table of the paper's numbers beside ours). The figures use one survey "
        "(--figure-scenario, --figure-seed); the table runs experiments.run.run_one over seeds 0..N-1 "
        "for each preset and method.",
        epilog="Example: python -m experiments.figures --out reports/paper   "
        "(quick smoke test: --quick --out /tmp/fig)",
    )
    p.add_argument("--out", required=True, type=Path, help="output folder (created)")
    p.add_argument(
        "--quick",
        action="store_true",
        help="3 seeds of the 'small' preset, figures from 'small': a fast smoke test",
    )
    p.add_argument(
        "--seeds", type=int, default=None, help="number of seeds 0..N-1 for the table (default 20)"
    )
    p.add_argument(
        "--presets",
        nargs="+",
        default=None,
        help="scenario presets for the table (default: paper paper-fast)",
    )
    p.add_argument(
        "--methods",
        nargs="+",
        default=["paper", "baseline", "matched"],
        help="methods for the table (default: paper baseline matched)",
    )
    p.add_argument("--figure-scenario", default=None, help="preset for the figures (default paper)")
    p.add_argument("--figure-seed", type=int, default=0, help="seed for the figures (default 0)")
    p.add_argument("--workers", type=int, default=2, help="processes for the table (default 2)")
    p.add_argument(
        "--attribution-seeds",
        type=int,
        default=None,
        help="seeds (the first N of the table's) for the noise-attribution table (default 5; quick 1)",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    seeds_n = args.seeds if args.seeds is not None else (3 if args.quick else 20)
    presets = args.presets or (["small"] if args.quick else ["paper", "paper-fast"])
    fig_scenario = args.figure_scenario or ("small" if args.quick else "paper")
    seeds = list(range(seeds_n))
    if args.attribution_seeds is None:
        args.attribution_seeds = 1 if args.quick else 5
    argv_list = list(sys.argv[1:] if argv is None else argv)
    command = "python -m experiments.figures " + " ".join(argv_list)

    import matplotlib

    matplotlib.use("Agg")
    start = time.perf_counter()

    def say(msg: str) -> None:
        print(f"[figures {time.perf_counter() - start:7.1f} s] {msg}", file=sys.stderr, flush=True)

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    say(f"simulating and fitting {fig_scenario} seed {args.figure_seed}")
    case = load_case(fig_scenario, args.figure_seed, ("paper", "baseline"))
    fingerprint_start = source_fingerprint()  # the sources this process has imported
    say("drawing figures")
    info = draw_all(case, out)
    try:
        eq10 = eq10_check(case.survey, case.truth, case.estimates["paper"].ping_index)
    except Exception as exc:  # the check is a bonus; the report must still be written
        say(f"Eq. 10 check skipped: {type(exc).__name__}: {exc}")
        eq10 = None
    attr_seeds = seeds[: min(len(seeds), args.attribution_seeds)]
    jobs = table_jobs(presets, seeds, args.methods)
    if attr_seeds and presets:
        jobs += attribution_jobs(presets[0], attr_seeds)
    say(
        f"seed table: {len(presets)} presets x {len(seeds)} seeds x {len(args.methods)} methods, "
        f"+ noise attribution on {len(attr_seeds)} seeds"
    )
    rows = run_jobs(jobs, workers=args.workers, progress=lambda n, total: say(f"table {n}/{total}"))
    used = sorted({fingerprint_start} | {r.get("source_fingerprint", fingerprint_start) for r in rows})
    fingerprint = (fingerprint_start, used[0] if len(used) == 1 else ", ".join(used))
    write_readme(out, case, info, rows, presets, seeds, command, eq10, args.quick, attr_seeds, fingerprint)
    if fingerprint[0] != fingerprint[1]:
        say(f"warning: the runs used different sources ({fingerprint[1]}); rerun")
    say(f"done: {out / 'README.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
