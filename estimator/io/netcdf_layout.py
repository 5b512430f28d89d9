"""The survey's NetCDF-4 layout and its writer; :mod:`estimator.io.reader` reads it back. The layout
is documented, variable by variable, in docs/survey-format.md.

One group per sensor; CF-1.10 ``units`` and ``long_name`` on every variable, ``standard_name``
where CF has one (``time``; the attitude's signed names ``platform_roll_starboard_down``,
``platform_pitch_fore_up``, ``platform_yaw_fore_starboard``, which CF asks for in place of
``platform_roll``/``_pitch``/``_yaw`` when the sign convention is known); times as
``seconds since <epoch>`` (:mod:`estimator.io.epoch`); vectors on a labelled axis of their frame
(``axis_ned`` = north, east, down for ``I``; ``axis_v`` = forward, starboard, down for ``v``)::

    /            attrs: format = "iceberg-auv-survey", format_version = "2", Conventions,
                        [epoch_utc, time_coverage_start, time_coverage_end], source, ...
    /nav         dims (time, axis_ned)  t_s, pos_ned_m, vel_ned_m_s, roll_rad, pitch_rad, yaw_rad,
                                        [pos_raw_ned_m]
                 dims (fix, axis_ned)   [gps_t_s, gps_pos_ned_m]
                 attrs: drift_fraction, schuler_velocity_m_s, velocity_error_m_s,
                        velocity_error_tau_s, ins_grade, heading_sigma_rad,
                        heading_drift_rad_s, velocity_error_order, velocity_scale_sigma,
                        gps_sigma_m, gps_jitter_sigma_m (stated INS and GPS errors, all optional)
    /dvl         dims (ping, axis_v)    t_s, range_v_m, vel_v_m_s
                 dims (ping, beam)      [beam_range_m, beam_vel_m_s] (NaN = no return),
                 dims (beam, axis_v)    [beam_dir_v]  (optional beam records, all or none)
                 attrs: noise_model, displacement_noise_fraction, velocity_noise_m_s,
                        range_noise_m, scale_factor_sigma, noise_block_s  (stated sensor noise)
    /multibeam   dims (ping, beam)      t_s, beam_angle_rad, range_m (NaN = no return),
                                        [beam_t_s, sound_speed_m_s]  (optional group)
                 attrs: range_noise_m
    /loop_closure  dims (pair)          t_late_s, t_early_s   (optional group)
                 attrs: source (who found the pairs, e.g. "icesim", "place-recognition")
    /mounting    dims (axis_v, angle)   ins_, dvl_, multibeam_ lever_arm_v_m and rpy_vs_rad
                                        (optional group: absent = every sensor frame is v)

The root also states the geodetic origin of ``I`` (``origin_lat_deg``, ``origin_lon_deg``,
``origin_height_m``) when it is known. Format version 1 (still read) differs in three ways: times
have ``units = "s"`` (no epoch), the attitude is one variable ``/nav/rpy_rad`` (time, axis), and
every vector is on one unlabelled ``axis`` dimension; it has no mounting and no origin. Frames and
units in memory as in :mod:`estimator.io.records` and :mod:`estimator.io.geometry`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from estimator.io.epoch import iso_at, parse_epoch_utc, time_units
from estimator.io.geometry import SENSORS, Mounting
from estimator.io.records import DvlRecord, LoopClosureRecord, MultibeamRecord, NavRecord

if TYPE_CHECKING:
    from estimator.io.survey import Survey

FORMAT_NAME = "iceberg-auv-survey"
FORMAT_VERSION = "2"
OLDEST_FORMAT_VERSION = "1"
"""The oldest format version the reader reads."""
CONVENTIONS = "CF-1.10"

TIME = "seconds since <epoch>"
"""``Variable.units`` of a time variable: written as :func:`estimator.io.epoch.time_units`."""


@dataclass(frozen=True)
class Variable:
    """One variable of the layout: its dimensions, ``units`` (:data:`TIME` for a time),
    ``long_name`` and CF ``standard_name`` (None where CF has none). ``field`` and ``column``:
    the record field it holds when that differs from its name (a column of an (n, 3) field)."""

    dims: tuple[str, ...]
    units: str
    long_name: str
    standard_name: str | None = None
    field: str | None = None
    column: int | None = None


AXES: dict[str, tuple[tuple[str, ...], str]] = {
    "axis_ned": (("north", "east", "down"),
                 "axis of the local-level frame I: north, east, down (origin at the deployment GPS fix)"),
    "axis_v": (("forward", "starboard", "down"), "axis of the vehicle body frame v (FRD): forward, "
               "starboard, down"),
    "angle": (("roll", "pitch", "yaw"), "Euler angle of a sensor frame s in the vehicle frame v: "
              "R_vs = Rz(yaw) Ry(pitch) Rx(roll), intrinsic Z-Y-X"),
}
"""Labelled axis coordinates of the frames' vectors: name → (labels, long_name)."""

_ATTITUDE = "R_I,ins = Rz(yaw) Ry(pitch) Rx(roll), intrinsic Z-Y-X; the vehicle's R_Iv for the default mount"

# group → variable → Variable (format version 2)
VARIABLES: dict[str, dict[str, Variable]] = {
    "nav": {
        "t_s": Variable(("time",), TIME, "time of the INS sample", "time"),
        "pos_ned_m": Variable(("time", "axis_ned"), "m",
                              "INS position in I (NED), GPS-fixed and back-smoothed (the vehicle's for the "
                              "default INS mount)"),
        "vel_ned_m_s": Variable(("time", "axis_ned"), "m s-1", "INS velocity in I (NED)"),
        "roll_rad": Variable(("time",), "rad",
                             f"roll of the INS frame in I, positive starboard down ({_ATTITUDE})",
                             "platform_roll_starboard_down", "rpy_rad", 0),
        "pitch_rad": Variable(("time",), "rad", f"pitch of the INS frame in I, positive bow up ({_ATTITUDE})",
                              "platform_pitch_fore_up", "rpy_rad", 1),
        "yaw_rad": Variable(("time",), "rad", "yaw of the INS frame in I, from north towards east "
                            f"({_ATTITUDE})", "platform_yaw_fore_starboard", "rpy_rad", 2),
        "pos_raw_ned_m": Variable(("time", "axis_ned"), "m",
                                  "raw INS dead-reckoned position in I (NED), before the GPS fix"),
        "gps_t_s": Variable(("fix",), TIME, "time of the GPS fix", "time"),
        "gps_pos_ned_m": Variable(("fix", "axis_ned"), "m", "GPS fix of the vehicle position in I (NED)"),
    },
    "dvl": {
        "t_s": Variable(("ping",), TIME, "time of the DVL ping", "time"),
        "range_v_m": Variable(("ping", "axis_v"), "m",
                              "range vector from the DVL to the ensonified ice, in the DVL frame (the "
                              "vehicle frame v for the default mount)"),
        "vel_v_m_s": Variable(("ping", "axis_v"), "m s-1",
                              "velocity of the ensonified ice relative to the DVL, in the DVL frame (the "
                              "vehicle frame v for the default mount)"),
        "beam_dir_v": Variable(("beam", "axis_v"), "1", "unit direction of the DVL beam in the DVL frame"),
        "beam_range_m": Variable(("ping", "beam"), "m", "slant range along the DVL beam to the ice; NaN = "
                                 "no return"),
        "beam_vel_m_s": Variable(("ping", "beam"), "m s-1", "radial velocity along the DVL beam of the ice "
                                 "relative to the DVL, positive receding; NaN = no return"),
    },
    "multibeam": {
        "t_s": Variable(("ping",), TIME, "time of the multibeam ping", "time"),
        "beam_angle_rad": Variable(("beam",), "rad", "beam angle in the y-z plane of the multibeam frame "
                                   "(the vehicle's for the default mount), from starboard (+y) towards "
                                   "down (+z)"),
        "range_m": Variable(("ping", "beam"), "m", "slant range along the beam; NaN = no return"),
        "beam_t_s": Variable(("ping", "beam"), TIME, "time of the beam (its own, where the sonar fires "
                             "or receives its beams at different instants)", "time"),
        "sound_speed_m_s": Variable(("ping",), "m s-1", "sound speed the sonar used to turn travel "
                                    "times into ranges", "speed_of_sound_in_sea_water"),
    },
    "loop_closure": {
        "t_late_s": Variable(("pair",), TIME, "time of the late-pass DVL ping of a loop-closure pair",
                             "time"),
        "t_early_s": Variable(("pair",), TIME, "time on the early pass at which the DVL saw the same ice",
                              "time"),
    },
}

_SENSOR_NAMES = {"ins": "INS", "dvl": "DVL", "multibeam": "multibeam"}
MOUNTING_VARIABLES: dict[str, Variable] = {}
for _sensor in SENSORS:
    _what = _SENSOR_NAMES[_sensor]
    MOUNTING_VARIABLES[f"{_sensor}_lever_arm_v_m"] = Variable(
        ("axis_v",), "m", f"lever arm of the {_what}: origin of its frame relative to the vehicle reference "
        "point, in the vehicle frame v")
    MOUNTING_VARIABLES[f"{_sensor}_rpy_vs_rad"] = Variable(
        ("angle",), "rad", f"roll, pitch, yaw of the {_what} frame s in the vehicle frame v "
        "(R_vs = Rz(yaw) Ry(pitch) Rx(roll))")
VARIABLES["mounting"] = MOUNTING_VARIABLES

V1_ATTITUDE = Variable(("time", "axis"), "rad", "vehicle roll, pitch, yaw (ZYX) of FRD in NED",
                       field="rpy_rad")
"""Format version 1's attitude, ``/nav/rpy_rad`` (in place of roll_rad, pitch_rad, yaw_rad)."""


def variables(group: str, version: int) -> dict[str, Variable]:
    """The variables of ``group`` in format ``version`` (1 or 2), in reading order."""
    if version >= 2 or group != "nav":
        return VARIABLES[group]
    out: dict[str, Variable] = {}
    for name, var in VARIABLES["nav"].items():
        if var.field == "rpy_rad":
            out.setdefault("rpy_rad", V1_ATTITUDE)
        else:
            out[name] = var
    return out


# group → the record fields stored as group attributes (stated σ's and provenance)
ATTRIBUTES = {
    "nav": ("drift_fraction", "schuler_velocity_m_s", "velocity_error_m_s", "velocity_error_tau_s",
            "ins_grade", "heading_sigma_rad", "heading_drift_rad_s", "velocity_error_order",
            "velocity_scale_sigma", "gps_sigma_m", "gps_jitter_sigma_m"),
    "dvl": ("noise_model", "displacement_noise_fraction", "velocity_noise_m_s", "range_noise_m",
            "scale_factor_sigma", "noise_block_s"),
    "multibeam": ("range_noise_m",),
    "loop_closure": ("source",),
    "mounting": (),
}

RECORDS = {"nav": NavRecord, "dvl": DvlRecord, "multibeam": MultibeamRecord,
           "loop_closure": LoopClosureRecord}
"""The groups that hold one sensor record each (``/mounting`` holds the survey's Mounting)."""
OPTIONAL_GROUPS = ("multibeam", "loop_closure", "mounting")
OPTIONAL_VARIABLES = frozenset({("nav", "pos_raw_ned_m"), ("nav", "gps_t_s"), ("nav", "gps_pos_ned_m"),
                                ("multibeam", "beam_t_s"), ("multibeam", "sound_speed_m_s"),
                                ("dvl", "beam_dir_v"), ("dvl", "beam_range_m"), ("dvl", "beam_vel_m_s")})
"""Variables of the layout that a file may leave out (in ``/mounting`` all are required)."""

ORIGIN_ATTRIBUTES = {"origin_lat_deg": "lat_deg", "origin_lon_deg": "lon_deg", "origin_height_m": "height_m"}
"""Root attributes of the geodetic origin of I → the GeoOrigin field each holds."""

RESERVED_ATTRS = frozenset({"format", "format_version", "Conventions", "epoch_utc", "time_coverage_start",
                            "time_coverage_end", *ORIGIN_ATTRIBUTES})
"""Root attributes that the file layout writes itself; ``Survey.attrs`` may not hold them."""


def group_dataset(group: str, record: Any, epoch_utc: str | None = None):
    """One record (``RECORDS[group]``) as an ``xarray.Dataset`` of the layout: its variables with
    ``units``, ``long_name`` and ``standard_name``, the labelled axes they use, and its stated
    values as attributes. Times get ``units = "seconds since <epoch_utc>"``."""
    import xarray as xr

    data_vars = {}
    for name, var in VARIABLES[group].items():
        value = getattr(record, var.field or name)
        if value is None:
            continue
        if var.column is not None:
            value = np.ascontiguousarray(value[:, var.column])
        data_vars[name] = _variable(var, value, epoch_utc)
    attrs = {}
    for name in ATTRIBUTES[group]:
        value = getattr(record, name)
        if value is not None:
            attrs[name] = value
    return xr.Dataset(data_vars, coords=_coords(data_vars), attrs=attrs)


def _variable(var: Variable, value: np.ndarray, epoch_utc: str | None):
    import xarray as xr

    units = time_units(epoch_utc) if var.units == TIME else var.units
    attrs = {"units": units, "long_name": var.long_name}
    if var.standard_name is not None:
        attrs["standard_name"] = var.standard_name
    return xr.Variable(var.dims, value, attrs)


def _coords(data_vars: dict) -> dict:
    import xarray as xr

    used = {d for v in data_vars.values() for d in v.dims}
    return {axis: xr.Variable((axis,), np.array(labels), {"long_name": long_name})
            for axis, (labels, long_name) in AXES.items() if axis in used}


def mounting_dataset(mounting: Mounting):
    """The survey's Mounting as the ``/mounting`` group (an ``xarray.Dataset``)."""
    import xarray as xr

    data_vars = {}
    for sensor in SENSORS:
        mount = getattr(mounting, sensor)
        for part in ("lever_arm_v_m", "rpy_vs_rad"):
            name = f"{sensor}_{part}"
            data_vars[name] = _variable(MOUNTING_VARIABLES[name], np.array(getattr(mount, part)), None)
    return xr.Dataset(data_vars, coords=_coords(data_vars))


def root_attributes(survey: Survey) -> dict[str, Any]:
    """The root group's attributes: the format, the conventions, the epoch (when known: with the
    ACDD ``time_coverage_start``/``_end`` of the nav record), the geodetic origin of I (when
    known) and ``survey.attrs``."""
    root: dict[str, Any] = {"format": FORMAT_NAME, "format_version": FORMAT_VERSION,
                            "Conventions": CONVENTIONS}
    if survey.epoch_utc is not None:
        epoch = parse_epoch_utc(survey.epoch_utc)
        root["epoch_utc"] = survey.epoch_utc
        for key, t in (("time_coverage_start", survey.nav.t_s[0]), ("time_coverage_end", survey.nav.t_s[-1])):
            when = iso_at(epoch, t)
            if when is not None:
                root[key] = when
    if survey.origin is not None:
        for key, name in ORIGIN_ATTRIBUTES.items():
            root[key] = getattr(survey.origin, name)
    root.update({k: v for k, v in survey.attrs.items() if v is not None})
    return root


def to_netcdf_tree(survey: Survey):
    """The survey as an ``xarray.DataTree`` with groups nav, dvl, multibeam and loop_closure (those
    two when present) and mounting (always written)."""
    import xarray as xr

    epoch = survey.epoch_utc
    tree = {"/": xr.Dataset(attrs=root_attributes(survey)), "/nav": group_dataset("nav", survey.nav, epoch),
            "/dvl": group_dataset("dvl", survey.dvl, epoch)}
    if survey.multibeam is not None:
        tree["/multibeam"] = group_dataset("multibeam", survey.multibeam, epoch)
    if survey.loop_closure is not None:
        tree["/loop_closure"] = group_dataset("loop_closure", survey.loop_closure, epoch)
    tree["/mounting"] = mounting_dataset(survey.mounting)
    return xr.DataTree.from_dict(tree)


def write_survey(survey: Survey, path: str | Path) -> Path:
    """Write ``survey`` as NetCDF-4 (netCDF4 engine), format version 2. Returns the path."""
    path = Path(path)
    to_netcdf_tree(survey).to_netcdf(path, engine="netcdf4")
    return path
