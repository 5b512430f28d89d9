"""The localisation's result: the filter's trace with its reported σ's, convergence and rates.

:class:`Localization` holds, per step (time ``t_s``, s since the return survey's start):

- the vehicle in the map's iceberg frame b: ``pos_b_m`` (x, y, m; z is the INS depth ``depth_m``),
  ``pos_b_cov_m2`` and ``yaw_b_rad`` (yaw_I − ψ, rad);
- the iceberg in NED: its heading ``heading_rad`` ψ (rad, the map's gauge: ψ = 0 is the map's b
  at its first sounding), ``heading_sigma_rad``, ``rate_rad_s`` (the filter's ψ̇) and the position
  of b's origin ``origin_ned_m`` (north, east; m) = p_I − R(ψ) x_b with ``origin_cov_m2``;
- the filter's state of mind: ``mode_mass`` (weight of the heaviest mode), ``n_modes``, ``ess``,
  ``fit_share``, ``lost`` and ``converged``.

The reported σ's are the heaviest mode's particle spread plus floors the spread cannot show, since
the filter weighs every range as if the map were exact up to its σ: the vehicle's position adds the
map's median per-axis σ and the range σ (the map's error moves the vehicle with it), the heading
adds the INS's stated heading σ and √2 σ_map / ℓ (ℓ the wall seen so far, 10 m up to
``shape_corr_m`` = 100 m: the map's shape error is correlated along the wall, so a longer stretch of
wall does not average it away; the map's local piece may be turned by that much), and that heading
floor's lever on the range vector goes into the position too; the origin adds the stated GPS σ.

``status`` at the end: ``"converged"`` (one mode of mass ≥ ``converged_mass``, its spread within
``converged_sigma_m`` and ``converged_heading_rad``, not lost), ``"multimodal"`` (more than one
mode, or the heaviest too light: the pose is ambiguous; ``modes`` lists them), ``"lost"`` (the
ranges no longer fit the map where the particles are) or ``"not converged"``. ``converged_t_s`` is
where the final converged run starts (None unless converged). The iceberg's rates over the converged
span, by least squares lines through ψ(t) and the origin's track: ``rate_fit_rad_s`` and
``velocity_ned_m_s`` with σ's from the residuals (one independent residual per ``rate_corr_s``).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from estimator.localize.map_field import MapField
from estimator.localize.particles import FilterTrace, LocalizeConfig
from estimator.localize.steps import ReturnSteps

LOCALIZE_FORMAT = "iceberg-auv-localization"
LOCALIZE_FORMAT_VERSION = "1"


@dataclass(frozen=True, eq=False)
class Localization:
    """The result of :func:`estimator.localize.localize` (see the module docstring; m, s, rad)."""

    t_s: np.ndarray
    pos_b_m: np.ndarray
    pos_b_cov_m2: np.ndarray
    depth_m: np.ndarray
    yaw_b_rad: np.ndarray
    heading_rad: np.ndarray
    heading_sigma_rad: np.ndarray
    rate_rad_s: np.ndarray
    rate_sigma_rad_s: np.ndarray
    origin_ned_m: np.ndarray
    origin_cov_m2: np.ndarray
    mode_mass: np.ndarray
    n_modes: np.ndarray
    ess: np.ndarray
    fit_share: np.ndarray
    lost: np.ndarray
    converged: np.ndarray
    status: str
    converged_t_s: float | None
    rate_fit_rad_s: float | None
    rate_fit_sigma_rad_s: float | None
    velocity_ned_m_s: np.ndarray | None
    velocity_sigma_m_s: np.ndarray | None
    modes: list = field(default_factory=list)
    config: dict = field(default_factory=dict)
    epoch_utc: str | None = None

    @property
    def pos_sigma_m(self) -> np.ndarray:
        """√(trace Σ_pos): the horizontal 1-σ radius of the vehicle's position in b, m."""
        return np.sqrt(np.trace(self.pos_b_cov_m2, axis1=1, axis2=2))

    @property
    def multimodal(self) -> bool:
        return self.status == "multimodal"

    # ---- files ----------------------------------------------------------------------------------
    def to_dataset(self):
        import xarray as xr

        def var(dims, value, units, long_name):
            return xr.Variable(dims, np.asarray(value), {"units": units, "long_name": long_name})

        t2, t22 = ("time", "axis"), ("time", "axis", "axis2")
        data = {
            "t_s": var("time", self.t_s, "s", "time since the return survey's start"),
            "pos_b_m": var(t2, self.pos_b_m, "m", "vehicle position in the map's iceberg frame b (x, y)"),
            "pos_b_cov_m2": var(t22, self.pos_b_cov_m2, "m2", "covariance of pos_b_m"),
            "depth_m": var("time", self.depth_m, "m", "vehicle depth (INS), b's z, down"),
            "yaw_b_rad": var("time", self.yaw_b_rad, "rad", "vehicle yaw in b"),
            "heading_rad": var("time", self.heading_rad, "rad", "iceberg heading in NED (map gauge)"),
            "heading_sigma_rad": var("time", self.heading_sigma_rad, "rad", "1-sigma of heading_rad"),
            "rate_rad_s": var("time", self.rate_rad_s, "rad/s", "iceberg heading rate (filter state)"),
            "rate_sigma_rad_s": var("time", self.rate_sigma_rad_s, "rad/s", "1-sigma of rate_rad_s"),
            "origin_ned_m": var(t2, self.origin_ned_m, "m", "b's origin in NED (north, east)"),
            "origin_cov_m2": var(t22, self.origin_cov_m2, "m2", "covariance of origin_ned_m"),
            "mode_mass": var("time", self.mode_mass, "1", "weight share of the heaviest mode"),
            "n_modes": var("time", self.n_modes.astype(np.int32), "1", "modes above the minimum mass"),
            "ess": var("time", self.ess, "1", "effective sample size / particles"),
            "fit_share": var("time", self.fit_share, "1", "weight share whose range fits the map"),
            "lost": var("time", self.lost.astype(np.int8), "1", "1: the ranges no longer fit the map"),
            "converged": var("time", self.converged.astype(np.int8), "1", "1: one confident mode"),
        }
        summary = {"status": self.status, "converged_t_s": self.converged_t_s,
                   "rate_fit_rad_s": self.rate_fit_rad_s, "rate_fit_sigma_rad_s": self.rate_fit_sigma_rad_s,
                   "velocity_ned_m_s": (None if self.velocity_ned_m_s is None
                                        else self.velocity_ned_m_s.tolist()),
                   "velocity_sigma_m_s": (None if self.velocity_sigma_m_s is None
                                          else self.velocity_sigma_m_s.tolist())}
        attrs = {"format": LOCALIZE_FORMAT, "format_version": LOCALIZE_FORMAT_VERSION,
                 "summary": json.dumps(summary), "modes": json.dumps(self.modes),
                 "config": json.dumps(self.config), "frames": "b: the map's iceberg frame (its gauge); "
                 "NED: the survey's I; axis = (x|north, y|east)"}
        if self.epoch_utc:
            attrs["epoch_utc"] = self.epoch_utc
        return xr.Dataset(data, attrs=attrs)

    def summary(self) -> dict:
        """The scalars: status, convergence, the fitted rates, the final pose and σ's."""
        return {"status": self.status, "converged_t_s": self.converged_t_s,
                "final_pos_b_m": self.pos_b_m[-1].tolist(), "final_pos_sigma_m": float(self.pos_sigma_m[-1]),
                "final_heading_rad": float(self.heading_rad[-1]),
                "final_heading_sigma_rad": float(self.heading_sigma_rad[-1]),
                "rate_fit_rad_s": self.rate_fit_rad_s, "rate_fit_sigma_rad_s": self.rate_fit_sigma_rad_s,
                "velocity_ned_m_s": None if self.velocity_ned_m_s is None else self.velocity_ned_m_s.tolist(),
                "velocity_sigma_m_s": (None if self.velocity_sigma_m_s is None
                                       else self.velocity_sigma_m_s.tolist()),
                "modes": self.modes}

    def write_netcdf(self, path: str | Path) -> Path:
        path = Path(path)
        self.to_dataset().to_netcdf(path, engine="netcdf4")
        return path

    def write_tum(self, directory: str | Path) -> tuple[Path, Path]:
        """TUM ``t tx ty tz qx qy qz qw`` (as :meth:`estimator.Estimate.write_tum`): the vehicle in
        b (``vehicle_in_b.tum``: x, y, depth, Rz(yaw_b)) and the iceberg in NED
        (``iceberg_in_ned.tum``: b's origin, 0, Rz(ψ))."""
        from scipy.spatial.transform import Rotation

        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        rows = {"vehicle_in_b.tum": (np.column_stack([self.pos_b_m, self.depth_m]), self.yaw_b_rad),
                "iceberg_in_ned.tum": (np.column_stack([self.origin_ned_m, np.zeros(self.t_s.size)]),
                                       self.heading_rad)}
        out = []
        for name, (pos, yaw) in rows.items():
            q = Rotation.from_euler("z", yaw[:, None]).as_quat()
            np.savetxt(directory / name, np.column_stack([self.t_s, pos, q]), fmt="%.9f")
            out.append(directory / name)
        return out[0], out[1]


def _line_fit(t: np.ndarray, y: np.ndarray, corr_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Least squares slope of y (k, m) on t and its σ, one independent residual per corr_s."""
    tc = t - t.mean()
    sxx = float(tc @ tc)
    slope = tc @ (y - y.mean(axis=0)) / sxx
    resid = y - y.mean(axis=0) - np.outer(tc, slope)
    n_eff = max((t[-1] - t[0]) / corr_s, 3.0)
    var = (resid ** 2).sum(axis=0) / max(t.size - 2, 1)
    sigma = np.sqrt(var * t.size / n_eff / sxx)
    return slope, sigma


def summarise(trace: FilterTrace, steps: ReturnSteps, field_: MapField, cfg: LocalizeConfig, *,
              rate_corr_s: float = 60.0, min_span_s: float = 60.0, shape_corr_m: float = 100.0,
              epoch_utc: str | None = None) -> Localization:
    """The trace with the reported σ's, the convergence, the status and the fitted rates."""
    k_n = trace.t_s.size
    spread_pos = np.sqrt(np.maximum(np.linalg.eigvalsh(trace.pos_b_cov_m2)[:, -1], 0.0))
    converged = ((trace.mode_mass >= cfg.converged_mass) & (trace.n_modes <= 1) & ~trace.lost
                 & (spread_pos <= cfg.converged_sigma_m)
                 & (trace.heading_sigma_rad <= cfg.converged_heading_rad))
    floor_pos = field_.map_sigma_m ** 2 + steps.range_sigma_m ** 2
    pos_cov = trace.pos_b_cov_m2 + floor_pos * np.eye(2)
    travelled = np.concatenate([[0.0], np.cumsum(np.linalg.norm(steps.disp_ned_m[1:], axis=1))])
    seen = np.clip(travelled, 10.0, shape_corr_m)
    heading_floor2 = steps.heading_sigma_rad ** 2 + 2.0 * (field_.map_sigma_m / seen) ** 2
    heading_sigma = np.sqrt(trace.heading_sigma_rad ** 2 + heading_floor2)
    # the heading floor turns the range vector: its lever on the wall point
    lever2 = heading_floor2 * np.sum(steps.range_ned_m ** 2, axis=1) / 2.0
    pos_cov = pos_cov + lever2[:, None, None] * np.eye(2)
    origin_cov = trace.origin_cov_m2 + (floor_pos + steps.gps_sigma_m ** 2) * np.eye(2)
    if trace.lost[-1]:
        status = "lost"
    elif trace.n_modes[-1] > 1 or trace.mode_mass[-1] < cfg.converged_mass:
        status = "multimodal"
    elif converged[-1]:
        status = "converged"
    else:
        status = "not converged"
    t_conv = rate = rate_s = vel = vel_s = None
    if status == "converged":
        k0 = k_n - 1
        while k0 > 0 and converged[k0 - 1]:
            k0 -= 1
        t_conv = float(trace.t_s[k0])
        span = slice(k0, k_n)
        if trace.t_s[-1] - trace.t_s[k0] >= min_span_s and k_n - k0 >= 3:
            slope, sig = _line_fit(trace.t_s[span], trace.heading_rad[span, None], rate_corr_s)
            rate, rate_s = float(slope[0]), float(sig[0])
            vel, vel_s = _line_fit(trace.t_s[span], trace.origin_ned_m[span], rate_corr_s)
    yaw_b = np.unwrap(steps.yaw_ned_rad - trace.heading_rad)
    return Localization(
        t_s=trace.t_s, pos_b_m=trace.pos_b_m, pos_b_cov_m2=pos_cov, depth_m=steps.pos_ned_m[:, 2],
        yaw_b_rad=yaw_b, heading_rad=trace.heading_rad, heading_sigma_rad=heading_sigma,
        rate_rad_s=trace.rate_rad_s, rate_sigma_rad_s=trace.rate_sigma_rad_s, origin_ned_m=trace.origin_ned_m,
        origin_cov_m2=origin_cov, mode_mass=trace.mode_mass, n_modes=trace.n_modes, ess=trace.ess,
        fit_share=trace.fit_share, lost=trace.lost, converged=converged, status=status,
        converged_t_s=t_conv, rate_fit_rad_s=rate, rate_fit_sigma_rad_s=rate_s, velocity_ned_m_s=vel,
        velocity_sigma_m_s=vel_s, modes=trace.final_modes,
        config={k: (float(v) if isinstance(v, float) else v) for k, v in asdict(cfg).items()},
        epoch_utc=epoch_utc)
