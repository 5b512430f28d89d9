"""Survey (re-exported from the format module) and Truth: what really happened, with NetCDF I/O.

Truth is written to its own file (convention: survey ``X.nc`` → truth ``X.truth.nc``), in the
NetCDF-4 group ``/truth``, with CF ``units`` and ``long_name`` on every variable. The estimator
never opens it.

Frames: b = iceberg (z down, origin at the outline centroid), I = NED, v = vehicle FRD; metres,
seconds, radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from estimator.errors import SurveyError
from estimator.survey import Survey, read_survey, write_survey

__all__ = ["Survey", "Truth", "read_survey", "read_truth", "truth_path_for", "write_survey",
           "write_truth"]

TRUTH_FORMAT = "iceberg-auv-truth"

# name: (dims, units, long_name)
_TRUTH_VARS: dict[str, tuple[tuple[str, ...], str, str]] = {
    "outline_b_m": (("outline_vertex", "xy"), "m", "waterline outline in b, clockwise seen from above"),
    "mesh_vertices_b_m": (("mesh_vertex", "axis"), "m", "keel mesh vertices in b (z down)"),
    "mesh_faces": (("mesh_face", "corner"), "1", "keel mesh triangles (vertex indices, outward)"),
    "motion_t_s": (("time",), "s", "time of the motion samples (the nav clock)"),
    "motion_pos_ned_m": (("time", "axis"), "m", "position of the b origin in I (NED)"),
    "motion_vel_ned_m_s": (("time", "axis"), "m s-1", "velocity of the b origin in I (NED)"),
    "motion_heading_rad": (("time",), "rad", "iceberg heading psi (yaw of b in I), unwrapped"),
    "motion_rate_rad_s": (("time",), "rad s-1", "iceberg yaw rate dpsi/dt"),
    "vehicle_pos_ned_m": (("time", "axis"), "m", "true vehicle position in I (NED)"),
    "vehicle_vel_ned_m_s": (("time", "axis"), "m s-1", "true vehicle velocity in I (NED)"),
    "vehicle_pos_b_m": (("time", "axis"), "m", "true vehicle position in b"),
    "vehicle_rpy_rad": (("time", "axis"), "rad", "true vehicle roll, pitch, yaw (ZYX) in I"),
    "dvl_point_b_m": (("dvl_ping", "axis"), "m", "true b-frame point ensonified by each DVL ping"),
    "dvl_range_v_m": (("dvl_ping", "axis"), "m", "noise-free DVL range vector, vehicle frame"),
    "dvl_vel_v_m_s": (("dvl_ping", "axis"), "m s-1", "noise-free DVL velocity, vehicle frame"),
    "multibeam_point_b_m": (("mb_ping", "beam", "axis"), "m",
                            "true b-frame point of each multibeam return; NaN = no return"),
}


@dataclass(frozen=True, eq=False)
class Truth:
    """Ground truth of one simulated survey. Arrays are float64 except ``mesh_faces`` (int64).

    Motion and vehicle samples are at the nav times ``motion_t_s``; DVL and multibeam arrays are
    per ping of the survey's records (multibeam (P, B, 3); (0, 0, 3) when it is disabled).
    ``attrs``: seed, scenario_name, scenario_toml, loop_length_m, duration_s, distance_m.
    """

    outline_b_m: np.ndarray
    mesh_vertices_b_m: np.ndarray
    mesh_faces: np.ndarray
    motion_t_s: np.ndarray
    motion_pos_ned_m: np.ndarray
    motion_vel_ned_m_s: np.ndarray
    motion_heading_rad: np.ndarray
    motion_rate_rad_s: np.ndarray
    vehicle_pos_ned_m: np.ndarray
    vehicle_vel_ned_m_s: np.ndarray
    vehicle_pos_b_m: np.ndarray
    vehicle_rpy_rad: np.ndarray
    dvl_point_b_m: np.ndarray
    dvl_range_v_m: np.ndarray
    dvl_vel_v_m_s: np.ndarray
    multibeam_point_b_m: np.ndarray
    attrs: dict[str, Any] = field(default_factory=dict)

    def mesh(self):
        """The keel as a trimesh.Trimesh (b frame)."""
        import trimesh

        return trimesh.Trimesh(self.mesh_vertices_b_m, self.mesh_faces, process=False, validate=False)

    def outline(self):
        """The waterline outline as a shapely Polygon (b frame)."""
        import shapely

        return shapely.Polygon(self.outline_b_m)

    def heading_at(self, t_s: np.ndarray) -> np.ndarray:
        """ψ(t) (rad, unwrapped), linearly interpolated between the motion samples."""
        return np.interp(t_s, self.motion_t_s, self.motion_heading_rad)


def truth_path_for(survey_path: str | Path) -> Path:
    """``X.nc`` → ``X.truth.nc``."""
    p = Path(survey_path)
    return p.with_name(p.stem + ".truth" + (p.suffix or ".nc"))


def write_truth(truth: Truth, path: str | Path) -> Path:
    """Write ``truth`` as NetCDF-4 (group /truth). Returns the path."""
    import xarray as xr

    data_vars = {}
    for name, (dims, units, long_name) in _TRUTH_VARS.items():
        data_vars[name] = xr.Variable(dims, getattr(truth, name), {"units": units, "long_name": long_name})
    attrs = {"format": TRUTH_FORMAT, "Conventions": "CF-1.8"}
    attrs.update({k: v for k, v in truth.attrs.items() if v is not None})
    tree = xr.DataTree.from_dict({"/": xr.Dataset(attrs=attrs), "/truth": xr.Dataset(data_vars)})
    path = Path(path)
    tree.to_netcdf(path, engine="netcdf4")
    return path


def read_truth(path: str | Path) -> Truth:
    """Read a file written by :func:`write_truth`. Raises SurveyError for a missing/bad file."""
    import xarray as xr

    path = Path(path)
    if not path.is_file():
        raise SurveyError(f"truth file {str(path)!r} does not exist")
    try:
        tree = xr.open_datatree(path, engine="netcdf4")
    except Exception as exc:
        raise SurveyError(f"truth file {str(path)!r} is not a readable NetCDF-4 file: {exc}") from exc
    with tree:
        if tree.attrs.get("format") != TRUTH_FORMAT or "truth" not in tree.children:
            raise SurveyError(f"truth file {str(path)!r} has no '/truth' group of format {TRUTH_FORMAT!r}")
        ds = tree["truth"].to_dataset()
        kwargs: dict[str, Any] = {}
        for f in fields(Truth):
            if f.name == "attrs":
                continue
            if f.name not in ds:
                raise SurveyError(f"truth file {str(path)!r}: variable '/truth/{f.name}' is missing")
            kwargs[f.name] = np.array(ds[f.name].values)
        attrs = {k: (v.item() if hasattr(v, "item") else v) for k, v in tree.attrs.items()
                 if k not in ("format", "Conventions")}
    return Truth(**kwargs, attrs=attrs)
