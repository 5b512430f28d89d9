"""The return mission's truth (:class:`ReturnTruth`) and its NetCDF file.

The file is NetCDF-4, root ``format = "iceberg-auv-return-truth"``, variables in the group
``/truth`` with CF ``units`` and ``long_name``, times in seconds since the *return* survey's epoch
(``attrs["epoch_utc"]``: the mapping survey's epoch + T + Δ, so that t = 0 is the return's first
nav sample), vectors on labelled axes of their frame (``axis_ned``, ``axis_b``, ``axis_v``), as
the mapping truth (:mod:`icesim.survey`). The estimator never opens it.

Frames: b (= B, the iceberg frame: z down, origin at the waterline outline's centroid; the same b as
the mapping truth's), I = NED (the same origin as the mapping survey's: its first GPS fix), v =
vehicle FRD; metres, seconds, radians. The field names of the trajectories are the mapping truth's
(``motion_*`` the iceberg, ``vehicle_*`` the vehicle), so :func:`icesim.truth_tum.write_truth_tum`
writes either.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from estimator.io import (
    AXES,
    CONVENTIONS,
    TIME,
    Variable,
    read_netcdf,
    time_units,
)
from icesim.survey import read_truth_group

RETURN_TRUTH_FORMAT = "iceberg-auv-return-truth"

_VARS: dict[str, Variable] = {
    "outline_b_m": Variable(("outline_vertex", "axis_b_xy"), "m",
                            "waterline outline in b, clockwise seen from above"),
    "mesh_vertices_b_m": Variable(("mesh_vertex", "axis_b"), "m", "keel mesh vertices in b (z down)"),
    "mesh_faces": Variable(("mesh_face", "corner"), "1", "keel mesh triangles (vertex indices, outward)"),
    "motion_t_s": Variable(("time",), TIME, "time of the samples (the return's nav clock)", "time"),
    "mapping_t_s": Variable(("time",), "s", "the same times on the mapping survey's clock (t + T + delta)"),
    "motion_pos_ned_m": Variable(("time", "axis_ned"), "m", "position of the b origin in I (NED)"),
    "motion_vel_ned_m_s": Variable(("time", "axis_ned"), "m s-1", "velocity of the b origin in I (NED)"),
    "motion_heading_rad": Variable(("time",), "rad", "iceberg heading psi (yaw of b in I), unwrapped"),
    "motion_rate_rad_s": Variable(("time",), "rad s-1", "iceberg yaw rate dpsi/dt"),
    "vehicle_pos_b_m": Variable(("time", "axis_b"), "m", "true vehicle position in b"),
    "vehicle_vel_b_m_s": Variable(("time", "axis_b"), "m s-1",
                                  "true vehicle velocity relative to the ice, in b"),
    "vehicle_yaw_b_rad": Variable(("time",), "rad", "true vehicle yaw in b (direction of travel)"),
    "vehicle_pos_ned_m": Variable(("time", "axis_ned"), "m", "true vehicle position in I (NED)"),
    "vehicle_vel_ned_m_s": Variable(("time", "axis_ned"), "m s-1", "true vehicle velocity in I (NED)"),
    "vehicle_rpy_rad": Variable(("time", "angle"), "rad", "true vehicle roll, pitch, yaw (ZYX) in I"),
    "dvl_t_s": Variable(("dvl_ping",), TIME, "time of each DVL ping", "time"),
    "dvl_point_b_m": Variable(("dvl_ping", "axis_b"), "m", "true b-frame point ensonified by each DVL ping"),
    "dvl_range_v_m": Variable(("dvl_ping", "axis_v"), "m", "noise-free DVL range vector, vehicle frame"),
    "dvl_vel_v_m_s": Variable(("dvl_ping", "axis_v"), "m s-1", "noise-free DVL velocity, vehicle frame"),
    "multibeam_point_b_m": Variable(("mb_ping", "beam", "axis_b"), "m",
                                    "true b-frame point of each multibeam return; NaN = no return"),
    "gps_fix_error_ned_m": Variable(("gps_fix", "axis_ned"), "m",
                                    "error of the deployment and recovery GPS fixes"),
}

_AXES: dict[str, tuple[tuple[str, ...], str]] = {
    **AXES,
    "axis_b": (("x", "y", "z"), "axis of the iceberg frame b: x, y horizontal, z down (origin at the "
               "waterline outline's centroid)"),
    "axis_b_xy": (("x", "y"), "horizontal axis of the iceberg frame b"),
    "angle": (("roll", "pitch", "yaw"), "Euler angle of v in I, R_Iv = Rz(yaw) Ry(pitch) Rx(roll)"),
}


@dataclass(frozen=True, eq=False)
class ReturnTruth:
    """Ground truth of one return mission (float64 arrays; ``mesh_faces`` int64).

    At the nav times ``motion_t_s`` (n,) (s, the return's clock, from 0; ``mapping_t_s`` = the same
    on the mapping clock, t + T + Δ): the iceberg's pose and rates in I (``motion_pos_ned_m`` (n, 3)
    m: b's origin; ``motion_heading_rad`` (n,) ψ, unwrapped; ``motion_vel_ned_m_s`` (n, 3) m/s;
    ``motion_rate_rad_s`` (n,) rad/s), the vehicle's pose in b (``vehicle_pos_b_m`` (n, 3) m,
    ``vehicle_yaw_b_rad`` (n,) rad, ``vehicle_vel_b_m_s`` (n, 3) m/s relative to the ice) and in I
    (``vehicle_pos_ned_m``, ``vehicle_vel_ned_m_s``, ``vehicle_rpy_rad`` (n, 3): roll, pitch, yaw in
    I). Per DVL ping (as logged; ``dvl_t_s``): the true ensonified point in b, the noise-free range
    and velocity (v). ``multibeam_point_b_m`` (P, B, 3), (0, 0, 3) without a multibeam.
    ``gps_fix_error_ned_m`` (2, 3) m: the errors of the deployment and recovery fixes. The outline
    (b, (k, 2)) and keel mesh are the mapping truth's.

    ``attrs``: seed, scenario_name, scenario_toml, return_toml (the plan's keys), track,
    hours_after, mapping_duration_s (T, as flown), start_on_mapping_clock_s (T + Δ), duration_s,
    distance_m (travelled relative to I), loop_length_m (the return's loop; a transit: its length),
    start_arc_m (where on the loop it starts; NaN for a transit), epoch_utc (the return survey's),
    mapping_epoch_utc."""

    outline_b_m: np.ndarray
    mesh_vertices_b_m: np.ndarray
    mesh_faces: np.ndarray
    motion_t_s: np.ndarray
    mapping_t_s: np.ndarray
    motion_pos_ned_m: np.ndarray
    motion_vel_ned_m_s: np.ndarray
    motion_heading_rad: np.ndarray
    motion_rate_rad_s: np.ndarray
    vehicle_pos_b_m: np.ndarray
    vehicle_vel_b_m_s: np.ndarray
    vehicle_yaw_b_rad: np.ndarray
    vehicle_pos_ned_m: np.ndarray
    vehicle_vel_ned_m_s: np.ndarray
    vehicle_rpy_rad: np.ndarray
    dvl_t_s: np.ndarray
    dvl_point_b_m: np.ndarray
    dvl_range_v_m: np.ndarray
    dvl_vel_v_m_s: np.ndarray
    multibeam_point_b_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 3)))
    gps_fix_error_ned_m: np.ndarray = field(default_factory=lambda: np.zeros((2, 3)))
    attrs: dict[str, Any] = field(default_factory=dict)

    def mesh(self):
        """The keel as a trimesh.Trimesh (b frame)."""
        import trimesh

        return trimesh.Trimesh(self.mesh_vertices_b_m, self.mesh_faces, process=False, validate=False)

    def outline(self):
        """The waterline outline as a shapely Polygon (b frame)."""
        import shapely

        return shapely.Polygon(self.outline_b_m)


def write_return_truth(truth: ReturnTruth, path: str | Path) -> Path:
    """Write ``truth`` as NetCDF-4 (module docstring). Returns the path."""
    import xarray as xr

    units_of_time = time_units(truth.attrs.get("epoch_utc"))
    data_vars = {}
    for name, var in _VARS.items():
        attrs = {"units": units_of_time if var.units == TIME else var.units, "long_name": var.long_name}
        if var.standard_name is not None:
            attrs["standard_name"] = var.standard_name
        data_vars[name] = xr.Variable(var.dims, np.asarray(getattr(truth, name)), attrs)
    used = {d for v in data_vars.values() for d in v.dims}
    coords = {axis: xr.Variable((axis,), np.array(labels), {"long_name": long_name})
              for axis, (labels, long_name) in _AXES.items() if axis in used}
    attrs = {"format": RETURN_TRUTH_FORMAT, "Conventions": CONVENTIONS}
    attrs.update({k: v for k, v in truth.attrs.items() if v is not None})
    tree = xr.DataTree.from_dict({"/": xr.Dataset(attrs=attrs),
                                  "/truth": xr.Dataset(data_vars, coords=coords)})
    path = Path(path)
    tree.to_netcdf(path, engine="netcdf4")
    return path


def read_return_truth(path: str | Path) -> ReturnTruth:
    """Read a file written by :func:`write_return_truth`. SurveyError naming the file and the
    variable for a missing, damaged or foreign file, a missing variable, or one of the wrong number
    of dimensions, data type or ``units``."""
    return read_netcdf(path, "return truth file", _from_netcdf)


def _from_netcdf(ds: Any, file_size: int) -> ReturnTruth:
    return read_truth_group(ds, file_size, ReturnTruth, _VARS, RETURN_TRUTH_FORMAT, defaults_optional=False)
