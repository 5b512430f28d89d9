"""Where truth meets estimate: map-error metrics.

All positions are in the iceberg frame b (metres). The b frame's origin and initial yaw are gauges
that the data cannot see, so every comparison first removes the best 2-D rigid motion
(rotation about the down axis + horizontal translation; Umeyama/Kabsch without scale).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Rigid2D:
    """x_dst ≈ R(angle_rad) x_src + offset_m, in the horizontal plane."""

    angle_rad: float
    offset_m: np.ndarray

    def apply(self, xy_m: np.ndarray) -> np.ndarray:
        c, s = np.cos(self.angle_rad), np.sin(self.angle_rad)
        rot = np.array([[c, -s], [s, c]])
        return xy_m @ rot.T + self.offset_m


def rigid_align_2d(src_xy_m: np.ndarray, dst_xy_m: np.ndarray) -> Rigid2D:
    """Least-squares rotation + translation taking ``src`` onto ``dst`` (2-D Kabsch/Umeyama).

    The 2-D problem has the closed form angle = atan2(Σ a×b, Σ a·b) over the centred pairs, which,
    unlike a 3-D Kabsch on padded points, can never return a mirror image.
    """
    src = np.asarray(src_xy_m, dtype=float)
    dst = np.asarray(dst_xy_m, dtype=float)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 2 or src.shape[0] < 2:
        raise ValueError(f"rigid_align_2d needs two (n>=2, 2) arrays, got {src.shape} and {dst.shape}")
    mu_src, mu_dst = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - mu_src, dst - mu_dst
    angle = float(np.arctan2(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), np.sum(a * b)))
    c, s = np.cos(angle), np.sin(angle)
    offset = mu_dst - np.array([[c, -s], [s, c]]) @ mu_src
    return Rigid2D(angle, offset)


def rms_warp_m(est_xy_m: np.ndarray, true_xy_m: np.ndarray) -> float:
    """RMS distance between estimated and true b-frame points after the best rigid alignment."""
    aligned = rigid_align_2d(est_xy_m, true_xy_m).apply(est_xy_m)
    return float(np.sqrt(np.mean(np.sum((aligned - true_xy_m) ** 2, axis=1))))


def heading_rmse_rad(est_heading_rad: np.ndarray, true_heading_rad: np.ndarray) -> float:
    """RMS heading error after removing the best constant offset (the heading gauge)."""
    diff = np.angle(np.exp(1j * (np.asarray(est_heading_rad) - np.asarray(true_heading_rad))))
    offset = np.angle(np.mean(np.exp(1j * diff)))
    return float(np.sqrt(np.mean(np.angle(np.exp(1j * (diff - offset))) ** 2)))


def aligned_errors_m(est_xy_m: np.ndarray, true_xy_m: np.ndarray) -> np.ndarray:
    """Per-point map errors (n, 2) after the best rigid alignment, expressed in the *estimate's*
    frame (the frame its covariance is in): R⁻¹ (aligned − true)."""
    align = rigid_align_2d(est_xy_m, true_xy_m)
    err = align.apply(est_xy_m) - true_xy_m
    c, s = np.cos(align.angle_rad), np.sin(align.angle_rad)
    return err @ np.array([[c, -s], [s, c]])     # row-vector form of R(−angle) e


def consistency(est_xy_m: np.ndarray, true_xy_m: np.ndarray, shape_cov_m2: np.ndarray) -> dict[str, float]:
    """NEES of the soundings against truth: the mean over soundings of eᵢᵀ Σᵢ⁻¹ eᵢ with e the rigidly
    aligned error and Σᵢ the shape covariance (rigid gauge removed; estimator.uncertainty). A
    consistent estimator gives a mean of 2 (the dimension). Also the covariance's predicted RMS
    map error √(mean trace Σᵢ), to compare with rms_warp_m."""
    from estimator.uncertainty import nees as nees_per_point

    nees = nees_per_point(aligned_errors_m(est_xy_m, true_xy_m), shape_cov_m2)
    return {"nees_mean": float(np.mean(nees)), "nees_dof": 2,
            "predicted_rms_m": float(np.sqrt(np.mean(np.trace(shape_cov_m2, axis1=1, axis2=2))))}


def evaluate(estimate: Any, truth: Any) -> dict[str, float | int]:
    """One flat row of named, unit-suffixed figures for an estimate against the truth.

    ``estimate`` is an :class:`estimator.Estimate`; ``truth`` an :class:`icesim.Truth`.
    """
    ping = np.asarray(estimate.ping_index, dtype=int)
    est_xy = np.asarray(estimate.sounding_b_m)[:, :2]
    true_xy = np.asarray(truth.dvl_point_b_m)[ping, :2]
    gaps = estimate.loop_gaps_m()
    t_s = np.asarray(estimate.t_s)
    heading_err = heading_rmse_rad(estimate.heading_rad(t_s), truth.heading_at(t_s))
    out = {}
    shape_cov = getattr(estimate, "sounding_shape_cov_b_m2", None)
    if shape_cov is not None:
        out.update(consistency(est_xy, true_xy, np.asarray(shape_cov)))
    return out | {
        "rms_warp_m": rms_warp_m(est_xy, true_xy),
        "loop_gap_max_m": float(gaps.max()) if gaps.size else float("nan"),
        "loop_gap_rms_m": float(np.sqrt(np.mean(gaps**2))) if gaps.size else float("nan"),
        "heading_rmse_deg": float(np.degrees(heading_err)),
        "n_soundings": int(ping.size),
        "n_pairs": int(np.asarray(estimate.pairs).shape[0]),
    }
