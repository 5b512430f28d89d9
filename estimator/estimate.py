"""The Estimate: the fitted iceberg motion, the b-frame map, residuals and diagnostics.

Frames: the iceberg position ``position_ned_m(t)`` is the b-frame origin in I (north, east; m);
``heading_rad(t)`` is the yaw of b in I (rad, north → east positive), gauge ψ(t_1) = 0;
``sounding_b_m`` are the soundings in b (north-like, east-like, down; m). The vehicle trajectory in
b is at the sounding times.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.interpolate import BSpline
from scipy.spatial.transform import Rotation

from estimator.config import FitConfig
from estimator.errors import EstimatorError
from estimator.io import CONVENTIONS, TIME, time_units

ESTIMATE_FORMAT_VERSION = "2"
"""Version 2: CF-1.10, times in seconds since the survey's epoch, labelled frame axes. The reader
also reads version 1 (times in ``s``, axes ``axis``/``axis2``)."""

_OBJECTIVES = ("A1", "A2", "A3", "A4", "A5")


@dataclass(frozen=True, eq=False)
class Estimate:
    """Result of :func:`estimator.fit`. Arrays are read-only by convention."""

    config: FitConfig
    t_s: np.ndarray                    # (n,) sounding times, s
    ping_index: np.ndarray             # (n,) into survey.dvl
    sounding_b_m: np.ndarray           # (n, 3) in b, m
    position_knots_s: np.ndarray
    position_degree: int
    position_control_m: np.ndarray     # (N_x, 2), NED north/east, m
    heading_knots_s: np.ndarray
    heading_degree: int
    heading_control_rad: np.ndarray    # (N_ψ,), rad
    costs: dict[str, float]
    pairs: np.ndarray                  # (p, 3): k, j, α
    vehicle_t_s: np.ndarray            # (n,)
    vehicle_pos_b_m: np.ndarray        # (n, 3)
    vehicle_yaw_b_rad: np.ndarray      # (n,)
    diagnostics: dict[str, Any] = field(default_factory=dict)
    # uncertainty (estimator.uncertainty); None when the fit was asked not to compute it
    sounding_cov_b_m2: np.ndarray | None = None        # (n, 2, 2) in b, gauge of the fit
    sounding_shape_cov_b_m2: np.ndarray | None = None  # (n, 2, 2) in b, rigid gauge removed
    position_control_cov_m2: np.ndarray | None = None  # (2 N_x, 2 N_x), (north, east) per point
    heading_control_cov_rad2: np.ndarray | None = None  # (N_ψ, N_ψ); the gauge c_1 has zero variance
    # robust-loss flags, kept (not deleted): "A2_rejected" (n,), "A3_rejected" (n−1,), "A4_rejected"
    # (p,) booleans and the matching "*_robust_weight" IRLS weights in (0, 1]; "dvl_ping_rejected"
    # (pings of survey.dvl as recorded): the ping screen's (estimator.ping_robust)
    flags: dict[str, np.ndarray] = field(default_factory=dict)
    # the survey's epoch (UTC instant of t = 0, ISO 8601) or None: the files' times are seconds since it
    epoch_utc: str | None = None

    # ---- motion ---------------------------------------------------------------------------------
    def _check(self, t_s) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
        lo, hi = self.position_knots_s[0], self.position_knots_s[-1]
        bad = ~((t >= lo) & (t <= hi))
        if bad.any():
            i = int(np.argmax(bad))
            raise EstimatorError(f"t_s[{i}] = {t[i]!r} s is outside the fitted span [{lo}, {hi}] s")
        return t

    def position_ned_m(self, t_s) -> np.ndarray:
        """b-frame origin in I, (m, 2) north/east metres (Eq. 2)."""
        t = self._check(t_s)
        return BSpline(self.position_knots_s, self.position_control_m, self.position_degree)(t)

    def velocity_ned_m_s(self, t_s) -> np.ndarray:
        t = self._check(t_s)
        return BSpline(self.position_knots_s, self.position_control_m, self.position_degree
                       ).derivative()(t)

    def heading_rad(self, t_s) -> np.ndarray:
        """Yaw of b in I (Eq. 3), rad."""
        t = self._check(t_s)
        return BSpline(self.heading_knots_s, self.heading_control_rad, self.heading_degree)(t)

    def rate_rad_s(self, t_s) -> np.ndarray:
        """Heading rate ψ̇ (Eq. 5), rad/s."""
        t = self._check(t_s)
        return BSpline(self.heading_knots_s, self.heading_control_rad, self.heading_degree
                       ).derivative()(t)

    def heading_sigma_rad(self, t_s) -> np.ndarray:
        """1-σ uncertainty of ψ(t) relative to the gauge ψ(t_1) = 0 (rad): √(B_ψ Σ_c B_ψᵀ)."""
        if self.heading_control_cov_rad2 is None:
            raise EstimatorError("this estimate has no covariance (fit with uncertainty.covariance=True)")
        t = self._check(t_s)
        basis = BSpline.design_matrix(t, self.heading_knots_s, self.heading_degree).toarray()
        return np.sqrt(np.maximum(np.einsum("ti,ij,tj->t", basis, self.heading_control_cov_rad2,
                                            basis), 0.0))

    def sounding_sigma_m(self, shape: bool = True) -> np.ndarray:
        """Per-sounding horizontal 1-σ radius √(trace Σ_i) (m); ``shape``: with the rigid gauge
        removed (the uncertainty of the map's shape, as rms_warp_m measures it)."""
        cov = self.sounding_shape_cov_b_m2 if shape else self.sounding_cov_b_m2
        if cov is None:
            raise EstimatorError("this estimate has no covariance (fit with uncertainty.covariance=True)")
        return np.sqrt(np.trace(cov, axis1=1, axis2=2))

    @property
    def total_cost(self) -> float:
        return float(sum(self.costs.values()))

    @property
    def n(self) -> int:
        return int(self.t_s.size)

    def loop_gaps_m(self, window: int = 25) -> np.ndarray:
        """How far apart the map's two passes over the loop-closure ice are, per pair (m, in b).

        For pair (k, j, α) it is the distance from the late sounding b_k to the early pass's
        estimated polyline b_{j−window} … b_{j+1+window}. Where the partner's along-wall place is
        pinned (isotropic Eq. 15) this equals |b_k − [(1−α) b_j + α b_{j+1}]| or less; where only the
        across-wall component is constrained it is the gap that the constraint closes.
        """
        return track_gaps_m(self.sounding_b_m[:, :2], self.pairs, window)

    # ---- files ----------------------------------------------------------------------------------
    def to_dataset(self):
        """The estimate as an ``xarray.Dataset`` (format ``iceberg-auv-estimate``, version 2): CF-1.10
        ``units`` and ``long_name`` on every variable, times in seconds since the survey's epoch,
        iceberg-frame vectors on ``axis_b`` (x, y, z down) and ``axis_b_xy``, NED ones on ``axis_ne``."""
        import xarray as xr

        time = time_units(self.epoch_utc)

        def var(dims, value, units, long_name, standard_name=None):
            attrs = {"units": units, "long_name": long_name}
            if standard_name is not None:
                attrs["standard_name"] = standard_name
            return xr.Variable(dims, np.asarray(value), attrs)

        data = {
            "t_s": var(("sounding",), self.t_s, time, "sounding time", "time"),
            "ping_index": var(("sounding",), self.ping_index.astype(np.int64), "1",
                              "index of the sounding in the survey's DVL record"),
            "sounding_b_m": var(("sounding", "axis_b"), self.sounding_b_m, "m",
                                "DVL sounding in the iceberg frame b (x, y, z down)"),
            "position_knots_s": var(("position_knot",), self.position_knots_s, time,
                                    "iceberg position spline knots"),
            "position_control_m": var(("position_control", "axis_ne"), self.position_control_m, "m",
                                      "iceberg position spline control points, NED north/east"),
            "heading_knots_s": var(("heading_knot",), self.heading_knots_s, time,
                                   "iceberg heading spline knots"),
            "heading_control_rad": var(("heading_control",), self.heading_control_rad, "rad",
                                       "iceberg heading spline control points (yaw of b in I)"),
            "pairs": var(("pair", "pair_field"), self.pairs.reshape(-1, 3), "1",
                         "loop-closure pairs: k, j, alpha (b_k = (1-alpha) b_j + alpha b_j+1)"),
            "vehicle_t_s": var(("sounding",), self.vehicle_t_s, time, "vehicle trajectory time", "time"),
            "vehicle_pos_b_m": var(("sounding", "axis_b"), self.vehicle_pos_b_m, "m",
                                   "vehicle position in the iceberg frame b"),
            "vehicle_yaw_b_rad": var(("sounding",), self.vehicle_yaw_b_rad, "rad",
                                     "vehicle yaw in the iceberg frame b"),
        }
        if self.sounding_cov_b_m2 is not None:
            data["sounding_cov_b_m2"] = var(("sounding", "axis_b_xy", "axis_b_xy_"), self.sounding_cov_b_m2,
                                            "m2", "sounding covariance in b (x, y), gauge of the fit")
            data["sounding_shape_cov_b_m2"] = var(("sounding", "axis_b_xy", "axis_b_xy_"),
                                                  self.sounding_shape_cov_b_m2, "m2",
                                                  "sounding covariance in b (x, y), rigid gauge removed")
            data["position_control_cov_m2"] = var(("position_dof", "position_dof_"),
                                                  self.position_control_cov_m2, "m2",
                                                  "position control point covariance (north, east per point)")
            data["heading_control_cov_rad2"] = var(("heading_control", "heading_control_"),
                                                   self.heading_control_cov_rad2, "rad2",
                                                   "heading control point covariance")
        flag_dims = {"A2": "sounding", "A3": "interval", "A4": "pair", "dv": "dvl_ping", "gp": "gps_fix"}
        for name, value in self.flags.items():
            data[f"flag_{name}"] = var((flag_dims[name[:2]],), np.asarray(value).astype(
                np.int8 if name.endswith("_rejected") else np.float64), "1", f"robust-loss {name}")
        attrs = {"format": "iceberg-auv-estimate", "format_version": ESTIMATE_FORMAT_VERSION,
                 "Conventions": CONVENTIONS}
        if self.epoch_utc is not None:
            attrs["epoch_utc"] = self.epoch_utc
        attrs.update({"config": json.dumps(self.config.to_dict()), "costs": json.dumps(self.costs),
                      "diagnostics": json.dumps(_jsonable(self.diagnostics)),
                      "position_degree": int(self.position_degree),
                      "heading_degree": int(self.heading_degree)})
        b_axis = "axis of the iceberg frame b: x, y horizontal (north, east at the first sounding, the "
        coords = {"axis_b": ("axis_b", ["x", "y", "z"], {"long_name": b_axis + "heading gauge), z down"}),
                  "axis_ne": ("axis_ne", ["north", "east"],
                              {"long_name": "horizontal axis of I: north, east"})}
        used = {d for v in data.values() for d in v.dims}
        for dim in ("axis_b_xy", "axis_b_xy_"):
            if dim in used:
                coords[dim] = (dim, ["x", "y"], {"long_name": "horizontal " + b_axis + "heading gauge)"})
        return xr.Dataset(data, coords=coords, attrs=attrs)

    def write_netcdf(self, path: str | Path) -> Path:
        """Write as NetCDF-4 (xarray, engine netcdf4)."""
        path = Path(path)
        self.to_dataset().to_netcdf(path, engine="netcdf4")
        return path

    def write_ply(self, path: str | Path) -> Path:
        """The b-frame soundings as a PLY point cloud (trimesh)."""
        import trimesh

        path = Path(path)
        trimesh.PointCloud(self.sounding_b_m).export(str(path))
        return path

    def write_tum(self, directory: str | Path) -> tuple[Path, Path]:
        """TUM trajectories ``t tx ty tz qx qy qz qw``: the iceberg in I (``iceberg_in_ned.tum``) and
        the vehicle in b (``vehicle_in_b.tum``), at the sounding times."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        t = self.t_s
        pos = np.column_stack([self.position_ned_m(t), np.zeros(t.size)])
        q_ice = Rotation.from_euler("z", self.heading_rad(t)[:, None]).as_quat()
        q_veh = Rotation.from_euler("z", self.vehicle_yaw_b_rad[:, None]).as_quat()
        out = []
        for name, tt, p, q in (("iceberg_in_ned.tum", t, pos, q_ice),
                               ("vehicle_in_b.tum", self.vehicle_t_s, self.vehicle_pos_b_m, q_veh)):
            path = directory / name
            np.savetxt(path, np.column_stack([tt, p, q]), fmt="%.9f")
            out.append(path)
        return out[0], out[1]


def track_gaps_m(xy_m: np.ndarray, pairs: np.ndarray, window: int = 25) -> np.ndarray:
    """Distance from each late sounding ``xy_m[k]`` to the polyline ``xy_m[j−window : j+window+2]``
    (without the segments that end at k) for the pairs (p, ≥2: k, j, …). See
    :meth:`Estimate.loop_gaps_m`.

    All pairs at once: the (p, 2 window + 1) segments around each j (those past either end of the
    polyline, or ending at k, masked; a pair left without any segment uses segment j alone), the
    clamped projection of b_k onto each, the smallest distance per pair (m, in the frame of xy_m)."""
    pairs = np.asarray(pairs, dtype=float).reshape(-1, np.shape(pairs)[-1] if np.size(pairs) else 3)
    if pairs.shape[0] == 0:
        return np.zeros(0)
    k, j = pairs[:, :2].astype(int).T
    seg = j[:, None] + np.arange(-max(window, 0), max(window, 0) + 1)   # (p, 2 window + 1)
    use = ((seg >= 0) & (seg <= len(xy_m) - 2)
           & (seg != k[:, None]) & (seg != k[:, None] - 1))           # not the segments ending at k
    empty = ~use.any(axis=1)
    seg[empty, 0], use[empty, 0] = j[empty], True
    seg = np.where(use, seg, j[:, None])                                # masked: any valid index
    ax, ay = xy_m[seg, 0], xy_m[seg, 1]
    abx, aby = xy_m[seg + 1, 0] - ax, xy_m[seg + 1, 1] - ay
    px, py = xy_m[k, 0][:, None] - ax, xy_m[k, 1][:, None] - ay
    t = np.clip((px * abx + py * aby) / np.maximum(abx * abx + aby * aby, 1e-300), 0.0, 1.0)
    dx, dy = ax + t * abx - xy_m[k, 0][:, None], ay + t * aby - xy_m[k, 1][:, None]
    return np.where(use, np.sqrt(dx * dx + dy * dy), np.inf).min(axis=1)


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, float) and not np.isfinite(value):
        return str(value)
    return value


# the estimate file's variables: name → (dimensions, units; None: not checked; TIME: "s" or seconds
# since the epoch), as written by Estimate.to_dataset; the covariances and flags are optional
_ESTIMATE_VARIABLES = {
    "t_s": (1, TIME), "ping_index": (1, None), "sounding_b_m": (2, "m"), "position_knots_s": (1, TIME),
    "position_control_m": (2, "m"), "heading_knots_s": (1, TIME), "heading_control_rad": (1, "rad"),
    "pairs": (2, None), "vehicle_t_s": (1, TIME), "vehicle_pos_b_m": (2, "m"),
    "vehicle_yaw_b_rad": (1, "rad"),
}
_ESTIMATE_OPTIONAL = {"sounding_cov_b_m2": 3, "sounding_shape_cov_b_m2": 3, "position_control_cov_m2": 2,
                      "heading_control_cov_rad2": 2}


def read_estimate(path: str | Path) -> Estimate:
    """Read an estimate written by :meth:`Estimate.write_netcdf`.

    Opened through :func:`estimator.io.read_netcdf`, like surveys and truths: a missing,
    empty, truncated, damaged or foreign file, or a variable of the wrong type, dimensionality or
    units, raises :class:`~estimator.errors.SurveyError` (an EstimatorError) naming the file and
    the variable or attribute; no descriptor leaks and a damaged HDF5 heap does not hang. Reads
    format versions 1 and 2.
    """
    from estimator.errors import SurveyError
    from estimator.io import EpochCheck, check_format, read_netcdf, read_time_variable, read_variable

    def parse(ds, file_size: int) -> Estimate:
        root = check_format(ds, "iceberg-auv-estimate", ESTIMATE_FORMAT_VERSION, "1")
        epochs = EpochCheck(root)

        def variable(name: str, ndim: int, units: str | None, as_float: bool = True) -> np.ndarray:
            if name not in ds.variables:
                raise SurveyError(f"variable {name!r} is missing")
            if units == TIME:
                return read_time_variable(ds.variables[name], f"variable {name!r}", ndim=ndim,
                                          file_size=file_size, epochs=epochs)
            return read_variable(ds.variables[name], f"variable {name!r}", ndim=ndim, units=units,
                                 file_size=file_size, as_float=as_float)

        def attribute(name: str):
            if name not in root:
                raise SurveyError(f"root attribute {name!r} is missing")
            return root[name]

        def json_attribute(name: str):
            value = attribute(name)
            try:
                return json.loads(value)
            except (TypeError, ValueError) as exc:
                raise SurveyError(f"root attribute {name!r} is not JSON ({exc})") from exc

        a = {name: variable(name, ndim, units) for name, (ndim, units) in _ESTIMATE_VARIABLES.items()}
        a.update({name: variable(name, ndim, None) for name, ndim in _ESTIMATE_OPTIONAL.items()
                  if name in ds.variables})
        flags = {str(name)[5:]: variable(str(name), 1, None, as_float=False)
                 for name in ds.variables if str(name).startswith("flag_")}
        for name, value in a.items():
            bad = ~np.isfinite(value)
            if bad.any():
                index = tuple(int(i) for i in np.argwhere(bad)[0])
                raise SurveyError(f"variable {name!r}{list(index)} = {value[index]!r} is not finite")
        try:
            config = FitConfig.from_dict(json_attribute("config"))
        except EstimatorError as exc:
            raise SurveyError(f"root attribute 'config': {exc}") from exc
        return Estimate(
            config=config, t_s=a["t_s"], ping_index=a["ping_index"].astype(np.int64),
            sounding_b_m=a["sounding_b_m"], position_knots_s=a["position_knots_s"],
            position_degree=int(attribute("position_degree")), position_control_m=a["position_control_m"],
            heading_knots_s=a["heading_knots_s"], heading_degree=int(attribute("heading_degree")),
            heading_control_rad=a["heading_control_rad"], costs=json_attribute("costs"),
            pairs=a["pairs"].reshape(-1, 3), vehicle_t_s=a["vehicle_t_s"],
            vehicle_pos_b_m=a["vehicle_pos_b_m"], vehicle_yaw_b_rad=a["vehicle_yaw_b_rad"],
            diagnostics=json_attribute("diagnostics"),
            sounding_cov_b_m2=a.get("sounding_cov_b_m2"),
            sounding_shape_cov_b_m2=a.get("sounding_shape_cov_b_m2"),
            position_control_cov_m2=a.get("position_control_cov_m2"),
            heading_control_cov_rad2=a.get("heading_control_cov_rad2"),
            flags={name: (value.astype(bool) if name.endswith("_rejected") else value.astype(np.float64))
                   for name, value in flags.items()},
            epoch_utc=epochs.epoch_utc,
        )

    return read_netcdf(path, "estimate file", parse)
