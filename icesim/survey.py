"""Survey (re-exported from the format module) and Truth: what really happened, with NetCDF I/O.

Truth is written to its own file (convention: survey ``X.nc`` → truth ``X.truth.nc``), in the
NetCDF-4 group ``/truth``, with CF ``units`` and ``long_name`` on every variable, times in seconds
since the survey's epoch (``attrs["epoch_utc"]``) and vectors on labelled axes of their frame
(``axis_ned``, ``axis_b``, ``axis_v``). The estimator never opens it.

Frames: b = iceberg (z down, origin at the outline centroid), I = NED, v = vehicle FRD; metres,
seconds, radians.
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from estimator.errors import SurveyError
from estimator.io import (
    AXES,
    CONVENTIONS,
    TIME,
    EpochCheck,
    Survey,
    Variable,
    check_format,
    read_netcdf,
    read_survey,
    read_time_variable,
    read_variable,
    time_units,
    write_survey,
)

__all__ = ["Survey", "Truth", "read_survey", "read_truth", "truth_path_for", "write_survey",
           "write_truth"]

TRUTH_FORMAT = "iceberg-auv-truth"

# name: Variable(dims, units (TIME: seconds since the survey's epoch), long_name, standard_name)
_TRUTH_VARS: dict[str, Variable] = {
    "outline_b_m": Variable(("outline_vertex", "axis_b_xy"), "m",
                            "waterline outline in b, clockwise seen from above"),
    "mesh_vertices_b_m": Variable(("mesh_vertex", "axis_b"), "m", "keel mesh vertices in b (z down)"),
    "mesh_faces": Variable(("mesh_face", "corner"), "1", "keel mesh triangles (vertex indices, outward)"),
    "motion_t_s": Variable(("time",), TIME, "time of the motion samples (the nav clock)", "time"),
    "motion_pos_ned_m": Variable(("time", "axis_ned"), "m", "position of the b origin in I (NED)"),
    "motion_vel_ned_m_s": Variable(("time", "axis_ned"), "m s-1", "velocity of the b origin in I (NED)"),
    "motion_heading_rad": Variable(("time",), "rad", "iceberg heading psi (yaw of b in I), unwrapped"),
    "motion_rate_rad_s": Variable(("time",), "rad s-1", "iceberg yaw rate dpsi/dt"),
    "vehicle_pos_ned_m": Variable(("time", "axis_ned"), "m", "true vehicle position in I (NED)"),
    "vehicle_vel_ned_m_s": Variable(("time", "axis_ned"), "m s-1", "true vehicle velocity in I (NED)"),
    "vehicle_pos_b_m": Variable(("time", "axis_b"), "m", "true vehicle position in b"),
    "vehicle_rpy_rad": Variable(("time", "angle"), "rad", "true vehicle roll, pitch, yaw (ZYX) in I"),
    "dvl_point_b_m": Variable(("dvl_ping", "axis_b"), "m", "true b-frame point ensonified by each DVL ping"),
    "dvl_range_v_m": Variable(("dvl_ping", "axis_v"), "m", "noise-free DVL range vector, vehicle frame"),
    "dvl_vel_v_m_s": Variable(("dvl_ping", "axis_v"), "m s-1", "noise-free DVL velocity, vehicle frame"),
    "multibeam_point_b_m": Variable(("mb_ping", "beam", "axis_b"), "m",
                                    "true b-frame point of each multibeam return; NaN = no return"),
    "dvl_t_true_s": Variable(("dvl_ping",), TIME, "true time of each logged DVL ping (before time jitter)",
                             "time"),
    "dvl_source_index": Variable(("dvl_ping",), "1",
                                 "index of each logged DVL ping on the simulator's ping clock"),
    "dvl_fault_flags": Variable(("dvl_ping",), "1", "injected DVL faults per logged ping: 1 outlier, "
                                "2 sentinel, 4 lock loss, 8 duplicate copy"),
    "dvl_dropout_windows_s": Variable(("dropout", "bound"), TIME,
                                      "DVL dropout windows [start, end), true clock"),
    "multibeam_fault_flags": Variable(("mb_ping", "beam"), "1",
                                      "injected multibeam faults per beam: 1 range spike, 2 water "
                                      "column return, 4 second-side return"),
    "loop_closure_t_late_s": Variable(("lc_pair",), TIME, "loop-closure record: late time (as in the survey)",
                                      "time"),
    "loop_closure_t_early_s": Variable(("lc_pair",), TIME,
                                       "loop-closure record: early time (as in the survey)", "time"),
    "loop_closure_true_t_early_s": Variable(("lc_pair",), TIME, "the true early partner's time of each pair",
                                            "time"),
    "loop_closure_false": Variable(("lc_pair",), "1", "1 where the pair's early time is a false partner"),
    "loop_closure_distance_m": Variable(("lc_pair",), "m",
                                        "true distance of the late ice point to the early pass"),
    "gps_fix_error_ned_m": Variable(("gps_fix", "axis_ned"), "m",
                                    "injected error of the deployment and recovery GPS fixes"),
    "ins_jump_t_s": Variable(("ins_jump",), TIME, "time of each injected INS position jump", "time"),
    "ins_jump_ned_m": Variable(("ins_jump", "axis_ned"), "m", "injected INS position jump"),
}

_TRUTH_AXES: dict[str, tuple[tuple[str, ...], str]] = {
    **AXES,
    "axis_b": (("x", "y", "z"), "axis of the iceberg frame b: x, y horizontal, z down (origin at the "
               "waterline outline's centroid)"),
    "axis_b_xy": (("x", "y"), "horizontal axis of the iceberg frame b"),
    "angle": (("roll", "pitch", "yaw"), "Euler angle of v in I, R_Iv = Rz(yaw) Ry(pitch) Rx(roll)"),
}

_BOOL_VARS = frozenset({"loop_closure_false"})


@dataclass(frozen=True, eq=False)
class Truth:
    """Ground truth of one simulated survey. Arrays are float64 except ``mesh_faces`` (int64).

    Motion and vehicle samples are at the nav times ``motion_t_s``; DVL and multibeam arrays are
    per ping of the survey's records *as logged* (one DVL row per logged ping, also when faults drop
    or duplicate pings: ``dvl_source_index`` maps them to the simulator's ping clock; multibeam
    (P, B, 3); (0, 0, 3) when it is disabled). ``dvl_range_v_m``/``dvl_vel_v_m_s`` are true values,
    also for sentinel pings. Fault truth (see :mod:`icesim.faults`): ``dvl_fault_flags`` (uint8
    FAULT_* bits per logged ping), ``dvl_dropout_windows_s`` (k, 2), ``multibeam_fault_flags``
    (uint8 (P, B)), and the loop-closure record's pairs with ``loop_closure_false`` (bool) marking
    the false ones; the navigation faults (:mod:`icesim.nav_faults`): ``gps_fix_error_ned_m``
    (2, 3) (deployment, recovery fix), ``ins_jump_t_s`` (k,) and ``ins_jump_ned_m`` (k, 3). These
    have defaults (no faults), so older truth files still read.
    ``attrs``: seed, scenario_name, scenario_toml, loop_length_m, duration_s (as flown),
    planned_duration_s (before an abort), distance_m.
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
    dvl_t_true_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    dvl_source_index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    dvl_fault_flags: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.uint8))
    dvl_dropout_windows_s: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    multibeam_fault_flags: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=np.uint8))
    loop_closure_t_late_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    loop_closure_t_early_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    loop_closure_true_t_early_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    loop_closure_false: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    loop_closure_distance_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gps_fix_error_ned_m: np.ndarray = field(default_factory=lambda: np.zeros((2, 3)))
    ins_jump_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ins_jump_ned_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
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
    """Write ``truth`` as NetCDF-4 (group /truth; CF units, times in seconds since
    ``truth.attrs["epoch_utc"]``, the survey's epoch, when it is given). Returns the path."""
    import xarray as xr

    units_of_time = time_units(truth.attrs.get("epoch_utc"))
    data_vars = {}
    for name, var in _TRUTH_VARS.items():
        value = np.asarray(getattr(truth, name))
        if value.dtype == bool:  # NetCDF has no bool: store int8, restore on read
            value = value.astype(np.int8)
        attrs = {"units": units_of_time if var.units == TIME else var.units, "long_name": var.long_name}
        if var.standard_name is not None:
            attrs["standard_name"] = var.standard_name
        data_vars[name] = xr.Variable(var.dims, value, attrs)
    used = {d for v in data_vars.values() for d in v.dims}
    coords = {axis: xr.Variable((axis,), np.array(labels), {"long_name": long_name})
              for axis, (labels, long_name) in _TRUTH_AXES.items() if axis in used}
    attrs = {"format": TRUTH_FORMAT, "Conventions": CONVENTIONS}
    attrs.update({k: v for k, v in truth.attrs.items() if v is not None})
    tree = xr.DataTree.from_dict({"/": xr.Dataset(attrs=attrs),
                                  "/truth": xr.Dataset(data_vars, coords=coords)})
    path = Path(path)
    tree.to_netcdf(path, engine="netcdf4")
    return path


def read_truth(path: str | Path) -> Truth:
    """Read a file written by :func:`write_truth`.

    Raises SurveyError, naming the file and the variable, for a missing, damaged or foreign file
    (root ``format`` not ``"iceberg-auv-truth"``, no ``/truth`` group), a missing variable (except
    those added after the first format, which default to "no faults"), and a variable of the wrong
    number of dimensions, data type or ``units``.
    """
    return read_netcdf(path, "truth file", _truth_from_netcdf)


def _truth_from_netcdf(ds: Any, file_size: int) -> Truth:
    return read_truth_group(ds, file_size, Truth, _TRUTH_VARS, TRUTH_FORMAT, defaults_optional=True,
                            bool_vars=_BOOL_VARS)


def read_truth_group(ds: Any, file_size: int, cls: type, table: dict[str, Variable], fmt: str, *,
                     defaults_optional: bool, bool_vars: frozenset[str] = frozenset()) -> Any:
    """A truth dataclass ``cls`` read from the ``/truth`` group of the open file ``ds`` (root
    ``format`` ``fmt``), one variable per field as ``table`` declares it (units, dims; times on the
    file's epoch), the root attributes in ``attrs``. With ``defaults_optional`` a field with a
    default may be absent (written before it existed); ``bool_vars`` are read as booleans.
    SurveyError naming the variable otherwise."""
    root = check_format(ds, fmt, None)
    if "truth" not in ds.groups:
        raise SurveyError(f"no group '/truth' (format {fmt!r})")
    variables = dict(ds.groups["truth"].variables)
    epochs = EpochCheck(root)
    kwargs: dict[str, Any] = {}
    for f in fields(cls):
        if f.name == "attrs":
            continue
        var = table[f.name]
        if f.name not in variables:
            if defaults_optional and f.default_factory is not MISSING:  # written before the field existed
                continue
            raise SurveyError(f"truth.{f.name}: variable '/truth/{f.name}' is missing")
        label = f"truth.{f.name} (variable '/truth/{f.name}')"
        if var.units == TIME:
            value = read_time_variable(variables[f.name], label, ndim=len(var.dims), file_size=file_size,
                                       epochs=epochs)
        else:
            value = read_variable(variables[f.name], label, ndim=len(var.dims), units=var.units,
                                  file_size=file_size, as_float=False)
        kwargs[f.name] = value.astype(bool) if f.name in bool_vars else value
    attrs = {k: v for k, v in root.items() if k not in ("format", "Conventions")}
    return cls(**kwargs, attrs=attrs)
