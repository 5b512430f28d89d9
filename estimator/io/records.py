"""The survey's sensor records: what the AUV's sensors recorded, held in memory and validated on
construction. With :class:`~estimator.io.survey.Survey`, which gathers them, the one data contract
between a data source (the simulator, or a user's own dive) and the estimator;
:mod:`estimator.io.netcdf_layout` writes it to NetCDF-4 and :mod:`estimator.io.reader` reads it back.

Frames and units (see docs/method.md; the mounts in :mod:`estimator.io.geometry`):
- ``I``: local-level NED (north, east, down), metres, origin at the deployment GPS fix
  (``Survey.origin`` states where that is on Earth, when known).
- ``v``: vehicle body frame FRD (forward, starboard, down), origin at the vehicle reference point.
- ``s_ins``, ``s_dvl``, ``s_mb``: the sensors' frames, placed in ``v`` by ``Survey.mounting``
  (by default each is ``v``).
- time ``t_s``: seconds since the start of the mission, strictly increasing per sensor (the DVL
  alone may repeat a time: a logged duplicate, flagged, see below).
- attitude: ``rpy_rad`` = (roll, pitch, yaw) of ``s_ins`` in ``I``, intrinsic Z-Y-X (yaw first),
  radians, so ``R_I,ins = Rz(yaw) Ry(pitch) Rx(roll)``; the nav's positions and velocities are the
  INS's (the origin of ``s_ins``). For the default INS mount these are the vehicle's, ``R_Iv``.

``range_v_m`` is the DVL's range vector from the DVL to the ensonified point on the ice, in
``s_dvl``. ``vel_v_m_s`` is the velocity of that point of ice relative to the DVL, expressed in
``s_dvl`` (so that, for the default mounts, the point's inertial velocity is
``vel_ned + R_Iv vel_v``, Eq. 8). A multibeam beam ``k`` points along ``(0, cos a_k, sin a_k)`` in
``s_mb``: ``a`` is measured in the y–z plane from starboard (+y) towards down (+z). The estimator
moves everything to ``v`` first (:mod:`estimator.mounting`).

DVL pings as logged (``DvlRecord``): a ping whose range or velocity holds an RDI no-data value
(:data:`DVL_SENTINELS`: −32768.0, or −32.768 after a mm/s → m/s scaling) in any component, and a
ping whose time equals the previous ping's (a logged duplicate; the later copy), are not errors:
they are flagged in ``DvlRecord.ping_flags`` (:data:`FLAG_SENTINEL`, :data:`FLAG_DUPLICATE_TIME`),
computed from the data on construction (so not stored on disk). ``DvlRecord.clean()`` drops them.
NaN/inf and decreasing times remain errors. The nav record admits no sentinels.

A loop-closure record (``LoopClosureRecord``, optional) is an external place-recognition result:
pairs of times (t_late_s, t_early_s) at which the DVL saw the same ice, late pass and early pass.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from estimator.errors import SurveyError

if TYPE_CHECKING:
    from scipy.spatial.transform import Rotation

DVL_SENTINELS: tuple[float, ...] = (-32768.0, -32.768)
"""RDI no-data values: −32768 (raw, also used by other vendors) and −32.768 (after mm/s → m/s)."""

FLAG_SENTINEL = 1
"""``DvlRecord.ping_flags`` bit: a component of range_v_m or vel_v_m_s is a :data:`DVL_SENTINELS`."""
FLAG_DUPLICATE_TIME = 2
"""``DvlRecord.ping_flags`` bit: the ping's time equals the previous ping's (the later copy)."""


def check_finite(name: str, array: np.ndarray) -> None:
    """Raise SurveyError naming the first non-finite element of ``array``."""
    bad = ~np.isfinite(array)
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        raise SurveyError(f"{name}[{', '.join(map(str, index))}] = {array[index].item()!r} is not finite")


def check_time(name: str, t: np.ndarray, *, allow_equal: bool = False) -> None:
    """Raise SurveyError unless ``t`` is 1-D, finite and strictly increasing (non-decreasing if
    ``allow_equal``)."""
    if t.ndim != 1:
        raise SurveyError(f"{name} must be 1-D, has shape {t.shape}")
    check_finite(name, t)
    step = np.diff(t)
    bad = step < 0 if allow_equal else step <= 0
    if bad.any():
        i = int(np.argmax(bad)) + 1
        what = "duplicate" if step[i - 1] == 0 else "unsorted"
        rule = "non-decreasing" if allow_equal else "strictly increasing"
        raise SurveyError(
            f"{name}[{i}] = {t[i].item()!r} is {what}: previous {name}[{i - 1}] = {t[i - 1].item()!r} "
            f"(times must be {rule})"
        )


def sentinel_mask(array: np.ndarray) -> np.ndarray:
    """Boolean mask of the elements of ``array`` equal to one of :data:`DVL_SENTINELS`."""
    return np.isin(array, np.asarray(DVL_SENTINELS, dtype=array.dtype))


def check_no_sentinel(name: str, array: np.ndarray,
                      rule: str = "the nav record must hold real values only") -> None:
    """Raise SurveyError naming the first element of ``array`` that is a no-data sentinel."""
    bad = sentinel_mask(array)
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        raise SurveyError(f"{name}[{', '.join(map(str, index))}] = {array[index].item()!r} is a no-data "
                          f"sentinel {DVL_SENTINELS}; {rule}")


def check_shape(name: str, array: np.ndarray, shape: tuple[int | None, ...]) -> None:
    ok = array.ndim == len(shape) and all(s is None or s == a for s, a in zip(shape, array.shape,
                                                                             strict=True))
    if not ok:
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise SurveyError(f"{name} has shape {array.shape}, expected {want}")


def _f64(name: str, x: Any) -> np.ndarray:
    """``x`` as a float64 array; SurveyError naming ``name`` if it is not real numbers."""
    if np.iscomplexobj(x):
        raise SurveyError(f"{name} is complex; a real number type is expected")
    try:
        return np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise SurveyError(f"{name} cannot be converted to float64 ({exc})") from exc


def check_scalar(name: str, value: Any, *, positive: bool = False) -> None:
    """Raise SurveyError unless ``value`` (a stated σ or fraction) is None or a real, finite number
    >= 0 (> 0 if ``positive``). Booleans, strings and arrays are rejected."""
    if value is None:
        return
    rule = "> 0" if positive else ">= 0"
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.integer | np.floating):
        raise SurveyError(f"{name} = {value!r} must be a finite number {rule}, not a {type(value).__name__}")
    if not np.isfinite(value) or value < 0 or (positive and value == 0):
        raise SurveyError(f"{name} = {value!r} must be a finite number {rule}")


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
    # the stated INS velocity error (before the GPS back-smoothing, horizontal, per axis): the
    # amplitude of its Schuler oscillation (84.4 min), and the σ and correlation time of a
    # first-order Gauss–Markov part. The sampled covariance propagates it (estimator.uncertainty).
    schuler_velocity_m_s: float | None = None
    velocity_error_m_s: float | None = None
    velocity_error_tau_s: float | None = None
    # that part's Gauss–Markov order: 1 (None; rough, spectrum ∝ ω⁻²) or 2 (smooth, ∝ ω⁻⁴, e.g. tidal
    # and inertial currents; velocity_error_tau_s is then its integral time scale, twice the pole's),
    # and the scale-factor σ (fraction) of the aiding velocity: an error s × the vehicle's velocity
    velocity_error_order: int | None = None
    velocity_scale_sigma: float | None = None
    # the INS's datasheet identity and heading figures (all optional, stated, never a realised
    # draw): the grade's name, the heading σ at the start (rad) and the gyro bias (rad/s)
    ins_grade: str | None = None
    heading_sigma_rad: float | None = None
    heading_drift_rad_s: float | None = None
    # the stated σ (m) per horizontal axis of each GPS fix (the receiver's datasheet figure), and
    # of each fix's own error on top of the error its surfacing's fixes share (a burst's scatter)
    gps_sigma_m: float | None = None
    gps_jitter_sigma_m: float | None = None

    def __post_init__(self) -> None:
        for name in ("t_s", "pos_ned_m", "vel_ned_m_s", "rpy_rad", "gps_t_s", "gps_pos_ned_m"):
            object.__setattr__(self, name, _f64(f"nav.{name}", getattr(self, name)))
        if self.pos_raw_ned_m is not None:
            object.__setattr__(self, "pos_raw_ned_m", _f64("nav.pos_raw_ned_m", self.pos_raw_ned_m))
        check_time("nav.t_s", self.t_s)
        n = self.t_s.size
        if n < 2:
            raise SurveyError(f"nav.t_s has {n} samples; at least 2 are needed")
        for name in ("pos_ned_m", "vel_ned_m_s", "rpy_rad", "pos_raw_ned_m"):
            value = getattr(self, name)
            if value is not None:
                check_shape(f"nav.{name}", value, (n, 3))
                check_finite(f"nav.{name}", value)
        check_time("nav.gps_t_s", self.gps_t_s)
        check_shape("nav.gps_pos_ned_m", self.gps_pos_ned_m, (self.gps_t_s.size, 3))
        check_finite("nav.gps_pos_ned_m", self.gps_pos_ned_m)
        check_scalar("nav.drift_fraction", self.drift_fraction)
        check_scalar("nav.schuler_velocity_m_s", self.schuler_velocity_m_s)
        check_scalar("nav.velocity_error_m_s", self.velocity_error_m_s)
        check_scalar("nav.velocity_error_tau_s", self.velocity_error_tau_s, positive=True)
        check_scalar("nav.velocity_scale_sigma", self.velocity_scale_sigma)
        order = self.velocity_error_order
        if order is not None:
            if isinstance(order, bool | np.bool_) or not isinstance(order, int | np.integer) \
                    or order not in (1, 2):
                raise SurveyError(f"nav.velocity_error_order = {order!r} must be 1 or 2 "
                                  f"(the Gauss–Markov order)")
            object.__setattr__(self, "velocity_error_order", int(order))
        check_scalar("nav.heading_sigma_rad", self.heading_sigma_rad)
        check_scalar("nav.heading_drift_rad_s", self.heading_drift_rad_s)
        check_scalar("nav.gps_sigma_m", self.gps_sigma_m)
        check_scalar("nav.gps_jitter_sigma_m", self.gps_jitter_sigma_m)
        if self.ins_grade is not None and not isinstance(self.ins_grade, str):
            raise SurveyError(f"nav.ins_grade = {self.ins_grade!r} must be a string")
        for name in ("t_s", "pos_ned_m", "vel_ned_m_s", "rpy_rad", "pos_raw_ned_m", "gps_t_s",
                     "gps_pos_ned_m"):
            value = getattr(self, name)
            if value is not None:
                check_no_sentinel(f"nav.{name}", value)

    @property
    def roll_rad(self) -> np.ndarray:
        """Roll of v in I (rad), ``rpy_rad[:, 0]`` (a view)."""
        return self.rpy_rad[:, 0]

    @property
    def pitch_rad(self) -> np.ndarray:
        """Pitch of v in I (rad), ``rpy_rad[:, 1]`` (a view)."""
        return self.rpy_rad[:, 1]

    @property
    def yaw_rad(self) -> np.ndarray:
        """Yaw of v in I (rad, from north towards east), ``rpy_rad[:, 2]`` (a view)."""
        return self.rpy_rad[:, 2]

    def rotation_iv(self) -> Rotation:
        """R_Iv at the nav samples (v → I)."""
        from scipy.spatial.transform import Rotation

        return Rotation.from_euler("ZYX", self.rpy_rad[:, ::-1])


BEAM_FIELDS = ("beam_dir_v", "beam_range_m", "beam_vel_m_s")
"""The optional beam records of a :class:`DvlRecord` (all or none)."""


@dataclass(frozen=True, eq=False)
class DvlRecord:
    """DVL pings as logged: range vector to the ice and velocity of the ice relative to the
    vehicle, in v (m, m/s); times in s since the mission start, non-decreasing.

    ``ping_flags`` (uint8, one per logged ping, computed on construction) marks the pings that
    carry no usable measurement: :data:`FLAG_SENTINEL` (an RDI no-data value, :data:`DVL_SENTINELS`,
    in any component of range_v_m or vel_v_m_s) and :data:`FLAG_DUPLICATE_TIME` (the same time
    as the previous ping; the later copy is flagged). ``valid`` is ``ping_flags == 0``;
    :meth:`clean` keeps only those. NaN/inf anywhere, and a decreasing time, raise SurveyError,
    as does a record with fewer than 2 valid pings.

    Beam records (optional, all three or none; a beam-level DVL such as a 4-beam Janus array):
    ``beam_dir_v`` (B, 3), the unit direction of each beam in the DVL frame; ``beam_range_m``
    (n, B), the slant range along each beam to the ice, m; ``beam_vel_m_s`` (n, B), the radial
    velocity, the component along the beam of the ice's velocity relative to the DVL, m/s
    (positive: the ice recedes). NaN marks a beam with no return (then in both). ``range_v_m`` and
    ``vel_v_m_s`` stay the DVL's own derived vectors, which the estimator uses.
    """

    t_s: np.ndarray
    range_v_m: np.ndarray
    vel_v_m_s: np.ndarray
    noise_model: str = "unknown"
    displacement_noise_fraction: float | None = None
    velocity_noise_m_s: float | None = None
    range_noise_m: float | None = None
    scale_factor_sigma: float | None = None
    noise_block_s: float | None = None
    beam_dir_v: np.ndarray | None = None
    beam_range_m: np.ndarray | None = None
    beam_vel_m_s: np.ndarray | None = None
    ping_flags: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("t_s", "range_v_m", "vel_v_m_s"):
            object.__setattr__(self, name, _f64(f"dvl.{name}", getattr(self, name)))
        check_time("dvl.t_s", self.t_s, allow_equal=True)
        check_no_sentinel("dvl.t_s", self.t_s, "times must be real (a sentinel may flag a range or velocity)")
        n = self.t_s.size
        check_shape("dvl.range_v_m", self.range_v_m, (n, 3))
        check_shape("dvl.vel_v_m_s", self.vel_v_m_s, (n, 3))
        check_finite("dvl.range_v_m", self.range_v_m)
        check_finite("dvl.vel_v_m_s", self.vel_v_m_s)
        if not isinstance(self.noise_model, str):
            raise SurveyError(f"dvl.noise_model = {self.noise_model!r} must be a string")
        for name in ("displacement_noise_fraction", "velocity_noise_m_s", "range_noise_m",
                     "scale_factor_sigma", "noise_block_s"):
            check_scalar(f"dvl.{name}", getattr(self, name))
        self._check_beams(n)
        flags = np.zeros(n, dtype=np.uint8)
        sentinel = sentinel_mask(self.range_v_m).any(axis=1) | sentinel_mask(self.vel_v_m_s).any(axis=1)
        flags[sentinel] |= FLAG_SENTINEL
        flags[1:][np.diff(self.t_s) == 0] |= FLAG_DUPLICATE_TIME
        flags.setflags(write=False)
        object.__setattr__(self, "ping_flags", flags)
        n_valid = int(np.count_nonzero(flags == 0))
        if n_valid < 2:
            raise SurveyError(
                f"dvl has {n_valid} valid pings of {n} (sentinel: {int(sentinel.sum())}, duplicate time: "
                f"{int(np.count_nonzero(flags & FLAG_DUPLICATE_TIME))}); at least 2 are needed")

    def _check_beams(self, n: int) -> None:
        given = [name for name in BEAM_FIELDS if getattr(self, name) is not None]
        if not given:
            return
        if len(given) != len(BEAM_FIELDS):
            raise SurveyError(f"dvl has {', '.join(given)} but not all of {', '.join(BEAM_FIELDS)}: the beam "
                              "records come together")
        for name in BEAM_FIELDS:
            object.__setattr__(self, name, _f64(f"dvl.{name}", getattr(self, name)))
        n_beams = self.beam_dir_v.shape[0] if self.beam_dir_v.ndim == 2 else -1
        check_shape("dvl.beam_dir_v", self.beam_dir_v, (None, 3))
        check_finite("dvl.beam_dir_v", self.beam_dir_v)
        norm = np.linalg.norm(self.beam_dir_v, axis=1)
        if (np.abs(norm - 1.0) > 1e-6).any():
            k = int(np.argmax(np.abs(norm - 1.0)))
            raise SurveyError(f"dvl.beam_dir_v[{k}] has length {norm[k]!r}; beam directions must be unit "
                              "vectors")
        for name in ("beam_range_m", "beam_vel_m_s"):
            value = getattr(self, name)
            check_shape(f"dvl.{name}", value, (n, n_beams))
            bad = np.isinf(value)
            if bad.any():
                i, k = (int(x) for x in np.argwhere(bad)[0])
                raise SurveyError(f"dvl.{name}[{i}, {k}] = {value[i, k].item()!r} is not finite (NaN marks "
                                  "no return)")
        odd = np.isnan(self.beam_range_m) != np.isnan(self.beam_vel_m_s)
        if odd.any():
            i, k = (int(x) for x in np.argwhere(odd)[0])
            raise SurveyError(f"dvl.beam_range_m[{i}, {k}] and dvl.beam_vel_m_s[{i}, {k}]: one is NaN, the "
                              "other not (NaN marks a beam with no return, in both)")
        if (self.beam_range_m <= 0).any():
            i, k = (int(x) for x in np.argwhere(self.beam_range_m <= 0)[0])
            raise SurveyError(f"dvl.beam_range_m[{i}, {k}] = {self.beam_range_m[i, k].item()!r} must be > 0")

    @property
    def valid(self) -> np.ndarray:
        """Boolean mask of the pings with no flag (a real measurement at a new time)."""
        return self.ping_flags == 0

    @property
    def has_beams(self) -> bool:
        """Whether the record carries beam records (``beam_dir_v``, ``beam_range_m``, ``beam_vel_m_s``)."""
        return self.beam_dir_v is not None

    def select(self, index: np.ndarray) -> DvlRecord:
        """The record of the pings ``index`` (in that order), beam records included."""
        beams = {} if not self.has_beams else {"beam_range_m": self.beam_range_m[index],
                                               "beam_vel_m_s": self.beam_vel_m_s[index]}
        return replace(self, t_s=self.t_s[index], range_v_m=self.range_v_m[index],
                       vel_v_m_s=self.vel_v_m_s[index], **beams)

    def clean(self) -> tuple[DvlRecord, np.ndarray]:
        """The record of the valid pings only (strictly increasing times), and their indices
        into this record (int64), so that ``clean.t_s == self.t_s[index]``."""
        index = np.flatnonzero(self.valid).astype(np.int64)
        return self.select(index), index

    def stated_sigmas(self) -> dict[str, float | str | None]:
        return {name: getattr(self, name) for name in (
            "noise_model", "displacement_noise_fraction", "velocity_noise_m_s", "range_noise_m",
            "scale_factor_sigma", "noise_block_s")}


@dataclass(frozen=True, eq=False)
class MultibeamRecord:
    """Multibeam pings: ranges along a fan of beams in the multibeam frame's y–z plane (the
    vehicle's, unless ``Survey.mounting.multibeam`` says otherwise); NaN means no return.

    ``t_s`` (P,): ping times, s. ``beam_angle_rad`` (B,): beam ``k`` points along
    ``(0, cos a_k, sin a_k)`` in the multibeam frame. ``range_m`` (P, B): slant ranges, m.
    ``beam_t_s`` (P, B), optional: each beam's own time (s, on the survey's clock), where a sonar
    fires or receives its beams at different instants; None means every beam at its ping's time.
    It may be NaN only where ``range_m`` is (no return). ``sound_speed_m_s`` (P,), optional: the
    sound speed the sonar used to turn travel times into ranges, m/s (> 0)."""

    t_s: np.ndarray
    beam_angle_rad: np.ndarray
    range_m: np.ndarray
    range_noise_m: float | None = None
    beam_t_s: np.ndarray | None = None
    sound_speed_m_s: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in ("t_s", "beam_angle_rad", "range_m"):
            object.__setattr__(self, name, _f64(f"multibeam.{name}", getattr(self, name)))
        check_time("multibeam.t_s", self.t_s)
        check_no_sentinel("multibeam.t_s", self.t_s, "times must be real")
        check_shape("multibeam.beam_angle_rad", self.beam_angle_rad, (None,))
        check_finite("multibeam.beam_angle_rad", self.beam_angle_rad)
        outside = np.abs(self.beam_angle_rad) > np.pi
        if outside.any():
            k = int(np.argmax(outside))
            raise SurveyError(f"multibeam.beam_angle_rad[{k}] = {self.beam_angle_rad[k].item()!r} lies "
                              "outside [-pi, pi] rad")
        check_scalar("multibeam.range_noise_m", self.range_noise_m)
        check_shape("multibeam.range_m", self.range_m, (self.t_s.size, self.beam_angle_rad.size))
        if np.isinf(self.range_m).any() or (self.range_m <= 0).any():
            bad = np.isinf(self.range_m) | (self.range_m <= 0)
            index = tuple(int(i) for i in np.argwhere(bad)[0])
            raise SurveyError(
                f"multibeam.range_m[{index[0]}, {index[1]}] = {self.range_m[index].item()!r}: ranges must "
                "be > 0 and finite (NaN marks no return)"
            )
        if self.beam_t_s is not None:
            beam_t = _f64("multibeam.beam_t_s", self.beam_t_s)
            check_shape("multibeam.beam_t_s", beam_t, self.range_m.shape)
            returned = ~np.isnan(self.range_m)
            bad = ~np.isfinite(beam_t) & (returned | np.isinf(beam_t))
            if bad.any():
                i, k = (int(x) for x in np.argwhere(bad)[0])
                raise SurveyError(f"multibeam.beam_t_s[{i}, {k}] = {beam_t[i, k].item()!r} is not finite "
                                  "(NaN is allowed only where range_m is NaN, no return)")
            check_no_sentinel("multibeam.beam_t_s", beam_t, "times must be real")
            object.__setattr__(self, "beam_t_s", beam_t)
        if self.sound_speed_m_s is not None:
            speed = _f64("multibeam.sound_speed_m_s", self.sound_speed_m_s)
            check_shape("multibeam.sound_speed_m_s", speed, (self.t_s.size,))
            check_finite("multibeam.sound_speed_m_s", speed)
            if (speed <= 0).any():
                i = int(np.argmax(speed <= 0))
                raise SurveyError(f"multibeam.sound_speed_m_s[{i}] = {speed[i].item()!r} must be > 0")
            object.__setattr__(self, "sound_speed_m_s", speed)

    def beam_dirs_v(self) -> np.ndarray:
        """Unit beam directions ``(0, cos a, sin a)`` in the multibeam frame (the vehicle frame v
        for the default mount), shape (n_beams, 3)."""
        a = self.beam_angle_rad
        return np.stack([np.zeros_like(a), np.cos(a), np.sin(a)], axis=1)

    def beams_at_ping_time(self) -> bool:
        """True when every beam's time is its ping's (``beam_t_s`` None, or equal to ``t_s`` wherever
        it is not NaN)."""
        if self.beam_t_s is None:
            return True
        known = ~np.isnan(self.beam_t_s)
        return bool(np.array_equal(self.beam_t_s[known], np.broadcast_to(self.t_s[:, None],
                                                                          self.beam_t_s.shape)[known]))

    def beam_times_s(self) -> np.ndarray:
        """(P, B): each beam's time, s (its ping's where ``beam_t_s`` is None or NaN)."""
        ping = np.broadcast_to(self.t_s[:, None], self.range_m.shape)
        if self.beam_t_s is None:
            return np.array(ping)
        return np.where(np.isnan(self.beam_t_s), ping, self.beam_t_s)


@dataclass(frozen=True, eq=False)
class LoopClosureRecord:
    """External loop closures (e.g. from a place-recognition front end): pair i says that the DVL
    ensonified the same ice at ``t_late_s[i]`` (late pass) as at ``t_early_s[i]`` (early pass).
    Times in s since the mission start, on the survey's clock; ``t_early_s`` may fall between pings.
    ``source`` names who found the pairs. Pairs may be wrong (the estimator must be robust)."""

    t_late_s: np.ndarray
    t_early_s: np.ndarray
    source: str = "unknown"

    def __post_init__(self) -> None:
        for name in ("t_late_s", "t_early_s"):
            object.__setattr__(self, name, _f64(f"loop_closure.{name}", getattr(self, name)))
            value = getattr(self, name)
            if value.ndim != 1:
                raise SurveyError(f"loop_closure.{name} must be 1-D, has shape {value.shape}")
            check_finite(f"loop_closure.{name}", value)
        if self.t_early_s.size != self.t_late_s.size:
            raise SurveyError(f"loop_closure.t_early_s has {self.t_early_s.size} pairs, "
                              f"loop_closure.t_late_s has {self.t_late_s.size}; they must match")
        bad = ~(self.t_late_s > self.t_early_s)
        if bad.any():
            i = int(np.argmax(bad))
            raise SurveyError(f"loop_closure.t_late_s[{i}] = {self.t_late_s[i].item()!r} must be later than "
                              f"loop_closure.t_early_s[{i}] = {self.t_early_s[i].item()!r}")
        if not isinstance(self.source, str):
            raise SurveyError(f"loop_closure.source = {self.source!r} must be a string")

    @property
    def size(self) -> int:
        return int(self.t_late_s.size)

    def check_span(self, t_lo: float, t_hi: float, what: str = "the DVL record") -> None:
        """Raise SurveyError naming the first pair time outside ``[t_lo, t_hi]``."""
        for name in ("t_late_s", "t_early_s"):
            value = getattr(self, name)
            bad = (value < t_lo) | (value > t_hi)
            if bad.any():
                i = int(np.argmax(bad))
                raise SurveyError(f"loop_closure.{name}[{i}] = {value[i].item()!r} lies outside {what} "
                                  f"[{t_lo!r}, {t_hi!r}] s")
