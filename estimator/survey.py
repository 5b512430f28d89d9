"""The survey: what the AUV's sensors recorded. The one data contract between a data source
(the simulator, or a user's own dive) and the estimator.

Frames and units (see METHOD.md):
- ``I``: local-level NED (north, east, down), metres, origin at the deployment GPS fix.
- ``v``: vehicle body frame FRD (forward, starboard, down).
- time ``t_s``: seconds since the start of the mission, strictly increasing per sensor.
- attitude: ``rpy_rad`` = (roll, pitch, yaw) of ``v`` in ``I``, intrinsic Z-Y-X (yaw first),
  radians, so ``R_Iv = Rz(yaw) Ry(pitch) Rx(roll)``.

On disk (NetCDF-4, one group per sensor; see the README's "Bring your own data")::

    /            attrs: format = "iceberg-auv-survey", format_version, source, ...
    /nav         dims (time, axis)  t_s, pos_ned_m, vel_ned_m_s, rpy_rad, [pos_raw_ned_m]
                 dims (fix, axis)   gps_t_s, gps_pos_ned_m
                 attrs: drift_fraction (stated INS drift, fraction of distance), optional
    /dvl         dims (ping, axis)  t_s, range_v_m, vel_v_m_s
                 attrs: noise_model, displacement_noise_fraction, velocity_noise_m_s,
                        range_noise_m, scale_factor_sigma, noise_block_s  (stated sensor noise)
    /multibeam   dims (ping, beam)  t_s, beam_angle_rad, range_m (NaN = no return)
                 attrs: range_noise_m

``range_v_m`` is the DVL's range vector from the vehicle to the ensonified point on the ice, in
``v``. ``vel_v_m_s`` is the velocity of that point of ice relative to the vehicle, expressed in
``v`` (so that the point's inertial velocity is ``vel_ned + R_Iv vel_v``, Eq. 8). A multibeam
beam ``k`` points along ``(0, cos a_k, sin a_k)`` in ``v``: ``a`` is measured in the y–z plane from
starboard (+y) towards down (+z).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from estimator.errors import SurveyError

FORMAT_NAME = "iceberg-auv-survey"
FORMAT_VERSION = "1"


def check_finite(name: str, array: np.ndarray) -> None:
    """Raise SurveyError naming the first non-finite element of ``array``."""
    bad = ~np.isfinite(array)
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        raise SurveyError(f"{name}[{', '.join(map(str, index))}] = {array[index].item()!r} is not finite")


def check_time(name: str, t: np.ndarray) -> None:
    """Raise SurveyError unless ``t`` is 1-D, finite and strictly increasing."""
    if t.ndim != 1:
        raise SurveyError(f"{name} must be 1-D, has shape {t.shape}")
    check_finite(name, t)
    step = np.diff(t)
    if (step <= 0).any():
        i = int(np.argmax(step <= 0)) + 1
        what = "duplicate" if step[i - 1] == 0 else "unsorted"
        raise SurveyError(
            f"{name}[{i}] = {t[i].item()!r} is {what}: previous {name}[{i - 1}] = {t[i - 1].item()!r} "
            "(times must be strictly increasing)"
        )


def check_shape(name: str, array: np.ndarray, shape: tuple[int | None, ...]) -> None:
    ok = array.ndim == len(shape) and all(s is None or s == a for s, a in zip(shape, array.shape,
                                                                             strict=True))
    if not ok:
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise SurveyError(f"{name} has shape {array.shape}, expected {want}")


def _f64(x: Any) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


@dataclass(frozen=True, eq=False)
class NavRecord:
    """INS navigation in ``I`` (GPS-fixed, back-smoothed), plus the raw INS and the fixes."""

    t_s: np.ndarray
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    rpy_rad: np.ndarray
    pos_raw_ned_m: np.ndarray | None = None
    gps_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gps_pos_ned_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    drift_fraction: float | None = None

    def __post_init__(self) -> None:
        for name in ("t_s", "pos_ned_m", "vel_ned_m_s", "rpy_rad", "gps_t_s", "gps_pos_ned_m"):
            object.__setattr__(self, name, _f64(getattr(self, name)))
        if self.pos_raw_ned_m is not None:
            object.__setattr__(self, "pos_raw_ned_m", _f64(self.pos_raw_ned_m))
        check_time("nav.t_s", self.t_s)
        n = self.t_s.size
        if n < 2:
            raise SurveyError(f"nav.t_s has {n} samples; at least 2 are needed")
        for name in ("pos_ned_m", "vel_ned_m_s", "rpy_rad", "pos_raw_ned_m"):
            value = getattr(self, name)
            if value is not None:
                check_shape(f"nav.{name}", value, (n, 3))
                check_finite(f"nav.{name}", value)
        check_shape("nav.gps_pos_ned_m", self.gps_pos_ned_m, (self.gps_t_s.size, 3))
        check_finite("nav.gps_t_s", self.gps_t_s)
        check_finite("nav.gps_pos_ned_m", self.gps_pos_ned_m)

    def rotation_iv(self) -> Rotation:
        """R_Iv at the nav samples (v → I)."""
        return Rotation.from_euler("ZYX", self.rpy_rad[:, ::-1])


@dataclass(frozen=True, eq=False)
class DvlRecord:
    """DVL pings: range vector to the ice and velocity of the ice relative to the vehicle, in v."""

    t_s: np.ndarray
    range_v_m: np.ndarray
    vel_v_m_s: np.ndarray
    noise_model: str = "unknown"
    displacement_noise_fraction: float | None = None
    velocity_noise_m_s: float | None = None
    range_noise_m: float | None = None
    scale_factor_sigma: float | None = None
    noise_block_s: float | None = None

    def __post_init__(self) -> None:
        for name in ("t_s", "range_v_m", "vel_v_m_s"):
            object.__setattr__(self, name, _f64(getattr(self, name)))
        check_time("dvl.t_s", self.t_s)
        n = self.t_s.size
        check_shape("dvl.range_v_m", self.range_v_m, (n, 3))
        check_shape("dvl.vel_v_m_s", self.vel_v_m_s, (n, 3))
        check_finite("dvl.range_v_m", self.range_v_m)
        check_finite("dvl.vel_v_m_s", self.vel_v_m_s)
        for name in ("displacement_noise_fraction", "velocity_noise_m_s", "range_noise_m",
                     "scale_factor_sigma", "noise_block_s"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value >= 0):
                raise SurveyError(f"dvl.{name} = {value!r} must be a finite number >= 0")

    def stated_sigmas(self) -> dict[str, float | str | None]:
        return {name: getattr(self, name) for name in (
            "noise_model", "displacement_noise_fraction", "velocity_noise_m_s", "range_noise_m",
            "scale_factor_sigma", "noise_block_s")}


@dataclass(frozen=True, eq=False)
class MultibeamRecord:
    """Multibeam pings: ranges along a fan of beams in the v y–z plane; NaN means no return."""

    t_s: np.ndarray
    beam_angle_rad: np.ndarray
    range_m: np.ndarray
    range_noise_m: float | None = None

    def __post_init__(self) -> None:
        for name in ("t_s", "beam_angle_rad", "range_m"):
            object.__setattr__(self, name, _f64(getattr(self, name)))
        check_time("multibeam.t_s", self.t_s)
        check_shape("multibeam.beam_angle_rad", self.beam_angle_rad, (None,))
        check_finite("multibeam.beam_angle_rad", self.beam_angle_rad)
        check_shape("multibeam.range_m", self.range_m, (self.t_s.size, self.beam_angle_rad.size))
        if np.isinf(self.range_m).any() or (self.range_m <= 0).any():
            bad = np.isinf(self.range_m) | (self.range_m <= 0)
            index = tuple(int(i) for i in np.argwhere(bad)[0])
            raise SurveyError(
                f"multibeam.range_m[{index[0]}, {index[1]}] = {self.range_m[index].item()!r}: ranges must "
                "be > 0 and finite (NaN marks no return)"
            )

    def beam_dirs_v(self) -> np.ndarray:
        """Unit beam directions in v, shape (n_beams, 3)."""
        a = self.beam_angle_rad
        return np.stack([np.zeros_like(a), np.cos(a), np.sin(a)], axis=1)


@dataclass(frozen=True, eq=False)
class Survey:
    """Everything the vehicle recorded. The estimator sees only this."""

    nav: NavRecord
    dvl: DvlRecord
    multibeam: MultibeamRecord | None = None
    attrs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.dvl.t_s[0] < self.nav.t_s[0] or self.dvl.t_s[-1] > self.nav.t_s[-1]:
            raise SurveyError(
                f"dvl.t_s spans [{self.dvl.t_s[0]:.6g}, {self.dvl.t_s[-1]:.6g}] s, outside the nav "
                f"record [{self.nav.t_s[0]:.6g}, {self.nav.t_s[-1]:.6g}] s"
            )


# ---- NetCDF ------------------------------------------------------------------------------------
_AXIS = np.array(["north_or_x", "east_or_y", "down_or_z"])

_VARS: dict[str, dict[str, tuple[tuple[str, ...], str, str]]] = {
    "nav": {
        "t_s": (("time",), "s", "time since mission start"),
        "pos_ned_m": (("time", "axis"), "m", "INS vehicle position, GPS-fixed and back-smoothed, NED"),
        "vel_ned_m_s": (("time", "axis"), "m s-1", "INS vehicle velocity, NED"),
        "rpy_rad": (("time", "axis"), "rad", "vehicle roll, pitch, yaw (ZYX) of FRD in NED"),
        "pos_raw_ned_m": (("time", "axis"), "m", "raw INS dead-reckoned position, NED"),
        "gps_t_s": (("fix",), "s", "time of GPS fix"),
        "gps_pos_ned_m": (("fix", "axis"), "m", "GPS fix position, NED"),
    },
    "dvl": {
        "t_s": (("ping",), "s", "DVL ping time since mission start"),
        "range_v_m": (("ping", "axis"), "m", "range vector vehicle to ice, vehicle frame FRD"),
        "vel_v_m_s": (("ping", "axis"), "m s-1",
                      "velocity of the ensonified ice relative to the vehicle, vehicle frame FRD"),
    },
    "multibeam": {
        "t_s": (("ping",), "s", "multibeam ping time since mission start"),
        "beam_angle_rad": (("beam",), "rad", "beam angle in the vehicle y-z plane from +y to +z"),
        "range_m": (("ping", "beam"), "m", "slant range along the beam; NaN = no return"),
    },
}

_ATTRS = {
    "nav": ("drift_fraction",),
    "dvl": ("noise_model", "displacement_noise_fraction", "velocity_noise_m_s", "range_noise_m",
            "scale_factor_sigma", "noise_block_s"),
    "multibeam": ("range_noise_m",),
}

_RECORDS = {"nav": NavRecord, "dvl": DvlRecord, "multibeam": MultibeamRecord}


def _group_dataset(group: str, record: Any):
    import xarray as xr

    data_vars = {}
    for name, (dims, units, long_name) in _VARS[group].items():
        value = getattr(record, name)
        if value is None:
            continue
        data_vars[name] = xr.Variable(dims, value, {"units": units, "long_name": long_name})
    coords = {"axis": ("axis", _AXIS)} if any("axis" in v.dims for v in data_vars.values()) else {}
    attrs = {}
    for name in _ATTRS[group]:
        value = getattr(record, name)
        if value is not None:
            attrs[name] = value
    return xr.Dataset(data_vars, coords=coords, attrs=attrs)


def to_netcdf_tree(survey: Survey):
    """The survey as an ``xarray.DataTree`` with groups nav, dvl and multibeam."""
    import xarray as xr

    root_attrs = {"format": FORMAT_NAME, "format_version": FORMAT_VERSION,
                  "Conventions": "CF-1.8"}
    root_attrs.update({k: v for k, v in survey.attrs.items() if v is not None})
    tree = {"/": xr.Dataset(attrs=root_attrs), "/nav": _group_dataset("nav", survey.nav),
            "/dvl": _group_dataset("dvl", survey.dvl)}
    if survey.multibeam is not None:
        tree["/multibeam"] = _group_dataset("multibeam", survey.multibeam)
    return xr.DataTree.from_dict(tree)


def write_survey(survey: Survey, path: str | Path) -> Path:
    """Write ``survey`` as NetCDF-4 (netCDF4 engine). Returns the path."""
    path = Path(path)
    to_netcdf_tree(survey).to_netcdf(path, engine="netcdf4")
    return path


def read_survey(path: str | Path) -> Survey:
    """Read a survey written by :func:`write_survey` (or converted to the same layout).

    Raises :class:`SurveyError` for a missing file, a file that is not NetCDF-4/HDF5, a missing
    group or variable, and any content that fails the records' validation.
    """
    import xarray as xr

    path = Path(path)
    if not path.is_file():
        raise SurveyError(f"survey file {str(path)!r} does not exist")
    try:
        tree = xr.open_datatree(path, engine="netcdf4")
    except Exception as exc:  # h5py / h5netcdf raise many types for damaged files
        raise SurveyError(f"survey file {str(path)!r} is not a readable NetCDF-4 file: {exc}") from exc
    with tree:
        root = dict(tree.attrs)
        if root.get("format") != FORMAT_NAME:
            raise SurveyError(
                f"survey file {str(path)!r}: root attribute format = {root.get('format')!r}, "
                f"expected {FORMAT_NAME!r}"
            )
        records: dict[str, Any] = {}
        for group, cls in _RECORDS.items():
            if group not in tree.children:
                if group == "multibeam":
                    records[group] = None
                    continue
                raise SurveyError(f"survey file {str(path)!r} has no group '/{group}'")
            ds = tree[group].to_dataset()
            kwargs: dict[str, Any] = {}
            for name in _VARS[group]:
                if name in ds:
                    kwargs[name] = np.array(ds[name].values)
                elif name in ("pos_raw_ned_m", "gps_t_s", "gps_pos_ned_m"):
                    continue
                else:
                    raise SurveyError(f"survey file {str(path)!r}: variable '/{group}/{name}' "
                                      "is missing")
            for name in _ATTRS[group]:
                if name in ds.attrs:
                    value = ds.attrs[name]
                    kwargs[name] = value.item() if hasattr(value, "item") else value
            records[group] = cls(**kwargs)
    attrs = {k: (v.item() if hasattr(v, "item") else v) for k, v in root.items()
             if k not in ("format", "format_version", "Conventions")}
    return Survey(nav=records["nav"], dvl=records["dvl"], multibeam=records["multibeam"],
                  attrs=attrs)
