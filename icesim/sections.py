"""The scenario's sections: frozen, validated dataclasses, one per TOML table (iceberg, motion,
vehicle, nav, dvl, multibeam, faults, mission; dvl and multibeam live in
:mod:`icesim.sensor_sections`, faults in :mod:`icesim.fault_sections`, the checks that name the bad
key and value in :mod:`icesim.section_checks`, all re-exported here).
:mod:`icesim.scenario` composes them into a :class:`~icesim.scenario.Scenario` with presets and
TOML round trips; its docstring lists every key. Units are in the key names; angles are degrees
(``*_deg``), rates degrees per hour (``*_deg_h``), converted to radians and rad/s in the ``*_rad*``
properties only.
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass

from estimator.errors import SurveyError
from estimator.io.epoch import normalise_epoch_utc
from icesim.fault_sections import Faults as Faults  # the faults section, re-exported
from icesim.ins_grades import GRADES
from icesim.section_checks import ScenarioError as ScenarioError  # the sections' checks, re-exported
from icesim.section_checks import (
    check_bool,
    check_fraction,
    check_loops,
    check_positive,
    check_range,
    fail,
)
from icesim.sensor_sections import Dvl as Dvl  # the sensor sections, re-exported
from icesim.sensor_sections import Multibeam as Multibeam

DEG_H_TO_RAD_S = math.pi / 180.0 / 3600.0


@dataclass(frozen=True)
class Iceberg:
    """Planform and keel of the iceberg, in the iceberg frame b (metres, z down).

    ``family`` picks the outline: ``"fourier"`` (the smooth outline matched to ``perimeter_m`` and
    ``area_m2``), ``"irregular"`` or ``"tabular"`` (the drawn population of
    :mod:`icesim.shape_family`, sized by ``perimeter_range_m``, ``aspect_ratio_range`` and
    ``bay_count_range``; ``perimeter_m`` and ``area_m2`` are then unused), or ``"mixed"`` (irregular
    or tabular, drawn per shape). ``shape_seed = None`` draws the shape from the run seed's "shape"
    stream; an integer pins it. The keel tapers (``taper_fraction``), may be undercut at the
    waterline (``undercut_m`` over ``undercut_depth_m``) and may carry a ram (``ram_length_m``,
    ``ram_depth_m``, ``ram_width_m``); see :mod:`icesim.shapes`.
    """

    perimeter_m: float = 3360.0
    area_m2: float = 0.61e6
    shape_seed: int | None = None  # None: drawn per run seed from the "shape" stream
    draft_m: float = 120.0
    taper_fraction: float = 0.15  # the keel's horizontal shrinkage at draft, as a fraction of size
    n_harmonics: int = 8  # Fourier harmonics in the outline's log-radius
    family: str = "fourier"
    perimeter_range_m: tuple[float, float] = (1000.0, 8000.0)  # non-fourier families, log-uniform
    aspect_ratio_range: tuple[float, float] = (1.0, 3.0)  # length/width of the area's 2nd moments
    bay_count_range: tuple[int, int] = (0, 3)  # concave bays per outline, drawn uniformly
    undercut_m: float = 0.0  # how far the keel below the notch reaches beyond the waterline
    undercut_depth_m: float = 10.0  # the notch's height: full reach from this depth down
    ram_length_m: float = 0.0  # the ram's horizontal reach beyond the keel wall
    ram_depth_m: float = 60.0  # the ram starts at this depth; full length halfway to the draft
    ram_width_m: float = 200.0  # the ram's width along the wall at its base

    def __post_init__(self) -> None:
        check_positive("iceberg", self, "perimeter_m", "area_m2", "draft_m")
        check_fraction("iceberg", self, "taper_fraction")
        if self.shape_seed is not None and (
                not isinstance(self.shape_seed, int) or isinstance(self.shape_seed, bool)
                or self.shape_seed < 0):
            fail("iceberg.shape_seed", self.shape_seed, "must be an integer >= 0 (or left unset)")
        if not isinstance(self.n_harmonics, int) or not 2 <= self.n_harmonics <= 64:
            fail("iceberg.n_harmonics", self.n_harmonics, "must be an integer in [2, 64]")
        if 4.0 * math.pi * self.area_m2 > self.perimeter_m**2:
            fail(
                "iceberg.area_m2",
                self.area_m2,
                f"no outline with perimeter {self.perimeter_m} m can enclose it "
                f"(4*pi*A = {4 * math.pi * self.area_m2:.6g} > P^2 = {self.perimeter_m**2:.6g})",
            )
        check_iceberg_population(self)
        check_iceberg_keel(self)


ICEBERG_FAMILIES = ("fourier", "irregular", "tabular", "mixed")
MAX_BAYS = 8


def check_iceberg_population(ib: Iceberg) -> None:
    """The keys of the drawn outline population (family, size, aspect, bays)."""
    if ib.family not in ICEBERG_FAMILIES:
        fail("iceberg.family", ib.family, f"must be one of {list(ICEBERG_FAMILIES)}")
    check_range("iceberg", ib, "perimeter_range_m")
    if ib.perimeter_range_m[0] <= 0:
        fail("iceberg.perimeter_range_m", list(ib.perimeter_range_m), "perimeters must be > 0")
    check_range("iceberg", ib, "aspect_ratio_range")
    if ib.aspect_ratio_range[0] < 1 or ib.aspect_ratio_range[1] > 10:
        fail("iceberg.aspect_ratio_range", list(ib.aspect_ratio_range),
             "aspect ratios (length/width) must lie in [1, 10]")
    check_range("iceberg", ib, "bay_count_range")
    lo, hi = ib.bay_count_range
    if not (float(lo).is_integer() and float(hi).is_integer()) or hi > MAX_BAYS:
        fail("iceberg.bay_count_range", list(ib.bay_count_range),
             f"bay counts must be whole numbers in [0, {MAX_BAYS}]")
    object.__setattr__(ib, "bay_count_range", (int(lo), int(hi)))


def check_iceberg_keel(ib: Iceberg) -> None:
    """The keel's undercut and ram keys; depths are checked against the draft when in use."""
    check_positive("iceberg", ib, "undercut_m", "ram_length_m", allow_zero=True)
    check_positive("iceberg", ib, "undercut_depth_m", "ram_depth_m", "ram_width_m")
    if ib.undercut_m > 0 and ib.undercut_depth_m >= ib.draft_m:
        fail("iceberg.undercut_depth_m", ib.undercut_depth_m,
             f"must be shallower than the keel draft {ib.draft_m} m")
    if ib.ram_length_m > 0 and ib.ram_depth_m >= ib.draft_m:
        fail("iceberg.ram_depth_m", ib.ram_depth_m,
             f"must be shallower than the keel draft {ib.draft_m} m")


@dataclass(frozen=True)
class Motion:
    """True iceberg motion (see :mod:`icesim.motion`): a drift and a yaw rate that vary slowly
    inside given ranges, with optional sign reversals of the yaw rate, tidal and inertial
    oscillations of the rate and of the drift velocity, and a turning drift direction.

    ``drift_direction_deg`` is the direction of travel, clockwise from north (NED). Positive yaw
    rate turns the iceberg from north towards east (clockwise seen from above).

    Added keys (every default leaves the motion exactly as before they existed):

    - ``reversal_count_range = (0, 0)``: the number of sign reversals of the slowly varying yaw
      rate, drawn per seed uniformly from the integers in [lo, hi]; their times are drawn inside
      the mission, each a smooth (raised-cosine) pass through zero lasting ``reversal_duration_s``
      (default 900 s). The reversals' windows never overlap and lie inside the mission; when n
      windows do not fit in a mission of duration T, each lasts T/n instead (the count is kept).
    - ``tidal_rate_amplitude_deg_h = 0``, ``inertial_rate_amplitude_deg_h = 0``: amplitudes of a
      sinusoidal yaw-rate oscillation at the M2 tide (12.42 h) and at the inertial frequency
      |f| = 2 Ω sin|latitude| (period ≈ 11.97 h / sin|latitude|), added to the rate.
    - ``latitude_deg = 70``: sets the inertial period and, by its sign, the sense of the inertial
      drift oscillation (clockwise seen from above in the north, anticlockwise in the south).
    - ``tidal_speed_amplitude_m_s = 0``: a rectilinear M2 tidal current along a drawn axis;
      ``inertial_speed_amplitude_m_s = 0``: a circular inertial oscillation; both added to the drift
      velocity.
    - ``drift_direction_change_deg = 0``: the mean drift direction turns linearly by this angle over
      the mission (positive clockwise seen from above).
    """

    speed_range_m_s: tuple[float, float] = (0.046, 0.047)
    heading_rate_range_deg_h: tuple[float, float] = (2.4, 4.8)
    drift_direction_deg: float = 60.0
    variation_period_range_s: tuple[float, float] = (1500.0, 4000.0)
    reversal_count_range: tuple[int, int] = (0, 0)
    reversal_duration_s: float = 900.0
    tidal_rate_amplitude_deg_h: float = 0.0
    inertial_rate_amplitude_deg_h: float = 0.0
    latitude_deg: float = 70.0
    tidal_speed_amplitude_m_s: float = 0.0
    inertial_speed_amplitude_m_s: float = 0.0
    drift_direction_change_deg: float = 0.0

    def __post_init__(self) -> None:
        check_range("motion", self, "speed_range_m_s")
        check_range("motion", self, "heading_rate_range_deg_h", allow_negative=True)
        check_range("motion", self, "variation_period_range_s")
        if self.variation_period_range_s[0] <= 0:
            fail("motion.variation_period_range_s", list(self.variation_period_range_s),
                  "periods must be > 0")
        if not math.isfinite(self.drift_direction_deg):
            fail("motion.drift_direction_deg", self.drift_direction_deg, "must be finite")
        check_range("motion", self, "reversal_count_range")
        if not all(float(v).is_integer() for v in self.reversal_count_range):
            fail("motion.reversal_count_range", list(self.reversal_count_range),
                  "bounds must be whole numbers")
        object.__setattr__(self, "reversal_count_range",
                           tuple(int(v) for v in self.reversal_count_range))
        check_positive("motion", self, "reversal_duration_s")
        check_positive("motion", self, "tidal_rate_amplitude_deg_h", "inertial_rate_amplitude_deg_h",
                        "tidal_speed_amplitude_m_s", "inertial_speed_amplitude_m_s", allow_zero=True)
        for name in ("latitude_deg", "drift_direction_change_deg"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or isinstance(value, bool) or not math.isfinite(value):
                fail(f"motion.{name}", value, "must be a finite number")
        if not -90.0 <= self.latitude_deg <= 90.0:
            fail("motion.latitude_deg", self.latitude_deg, "must be in [-90, 90]")
        inertial = self.inertial_rate_amplitude_deg_h > 0 or self.inertial_speed_amplitude_m_s > 0
        if inertial and self.latitude_deg == 0:
            fail("motion.latitude_deg", self.latitude_deg,
                  "there is no inertial oscillation at the equator (set the inertial amplitudes to 0)")

    @property
    def heading_rate_range_rad_s(self) -> tuple[float, float]:
        lo, hi = self.heading_rate_range_deg_h
        return lo * DEG_H_TO_RAD_S, hi * DEG_H_TO_RAD_S

    @property
    def drift_direction_rad(self) -> float:
        return math.radians(self.drift_direction_deg)

    @property
    def tidal_rate_amplitude_rad_s(self) -> float:
        return self.tidal_rate_amplitude_deg_h * DEG_H_TO_RAD_S

    @property
    def inertial_rate_amplitude_rad_s(self) -> float:
        return self.inertial_rate_amplitude_deg_h * DEG_H_TO_RAD_S

    @property
    def latitude_rad(self) -> float:
        return math.radians(self.latitude_deg)

    @property
    def drift_direction_change_rad(self) -> float:
        return math.radians(self.drift_direction_change_deg)


@dataclass(frozen=True)
class Vehicle:
    """The AUV's wall-following loop: speed relative to the ice, stand-off, depth, end overlap.

    ``side``: which side the ice is on. "starboard" (the default, as before): the vehicle circles
    clockwise seen from above, DVL and multibeam looking to starboard; "port": anticlockwise, both
    looking to port. ``standoff_range_m``, ``depth_range_m``, ``speed_range_m_s`` = (lo, hi): (0, 0)
    (the default) keeps the value constant at ``standoff_m`` / ``depth_m`` / ``speed_m_s``; any
    other pair makes it vary smoothly inside [lo, hi] along the mission, as a mean of two
    sinusoids with periods drawn per seed from ``variation_period_range_s`` (default 600–1800 s).
    The vehicle stays level (roll = pitch = 0) also while it changes depth. ``loops``,
    ``loop_depths_m``, ``surface_between_loops``, ``surface_duration_s``: :mod:`icesim.mission_loops`.
    """

    speed_m_s: float = 1.5
    standoff_m: float = 30.0
    depth_m: float = 40.0
    overlap_m: float = 200.0
    side: str = "starboard"
    standoff_range_m: tuple[float, float] = (0.0, 0.0)
    depth_range_m: tuple[float, float] = (0.0, 0.0)
    speed_range_m_s: tuple[float, float] = (0.0, 0.0)
    variation_period_range_s: tuple[float, float] = (600.0, 1800.0)
    # several loops (icesim.mission_loops): circuits, their depths ((): all at depth_m), surfacing
    loops: int = 1
    loop_depths_m: tuple[float, ...] = ()
    surface_between_loops: bool = False
    surface_duration_s: float = 300.0

    def __post_init__(self) -> None:
        check_positive("vehicle", self, "speed_m_s", "standoff_m", "depth_m")
        check_loops(self)
        check_positive("vehicle", self, "overlap_m", allow_zero=True)
        if self.side not in ("starboard", "port"):
            fail("vehicle.side", self.side, "must be 'starboard' or 'port'")
        for name in ("standoff_range_m", "depth_range_m", "speed_range_m_s", "variation_period_range_s"):
            check_range("vehicle", self, name)
            if getattr(self, name) != (0.0, 0.0) and getattr(self, name)[0] <= 0:
                fail(f"vehicle.{name}", list(getattr(self, name)),
                     "must be [0, 0] (constant) or have lo > 0" if name != "variation_period_range_s"
                     else "periods must be > 0")
        if self.variation_period_range_s == (0.0, 0.0):
            fail("vehicle.variation_period_range_s", [0.0, 0.0], "periods must be > 0")

    @property
    def side_sign(self) -> int:
        """+1 for ice to starboard (clockwise loop seen from above), −1 for ice to port."""
        return 1 if self.side == "starboard" else -1

    def span(self, name: str) -> tuple[float, float]:
        """The (lo, hi) range of ``standoff``, ``depth`` or ``speed`` (SI units): the range key if
        set, else the constant key twice."""
        constant = {"standoff": "standoff_m", "depth": "depth_m", "speed": "speed_m_s"}[name]
        rng = getattr(self, {"standoff": "standoff_range_m", "depth": "depth_range_m",
                             "speed": "speed_range_m_s"}[name])
        if rng == (0.0, 0.0):
            value = float(getattr(self, constant))
            return value, value
        return float(rng[0]), float(rng[1])

    @property
    def varies(self) -> bool:
        """Whether any of stand-off, depth or speed varies along the mission."""
        return any(r != (0.0, 0.0) for r in (self.standoff_range_m, self.depth_range_m, self.speed_range_m_s))


@dataclass(frozen=True)
class Nav:
    """INS dead reckoning, fixed by GPS at the start and end and linearly back-smoothed
    (:mod:`icesim.nav`).

    ``model``: ``"grade"`` (a DVL-aided INS from physics, figures of the named ``grade`` in
    :data:`icesim.ins_grades.GRADES`), ``"legacy"`` (today's invented model: velocity error = bias
    + Schuler + Gauss–Markov, rescaled to end at ``drift_fraction`` × distance), or None (default:
    "legacy" if any legacy key ``drift_fraction``, ``schuler_ratio``, ``random_error_ratio``,
    ``error_correlation_s`` is set, else "grade"). Unset legacy keys take today's values 0.035,
    1.0, 0.1, 600.0 (``legacy_*`` properties). Setting a legacy key with ``model = "grade"`` is an
    error (the key would mean nothing).
    Grade model only: ``grade`` (default "phins"), ``attitude_error`` (default true: the INS has
    a heading error, which rotates its aided velocity and its recorded yaw, and tilts that rotate
    the recorded roll and pitch; false: a perfect attitude, the same draws), and the water's
    velocity variation that the water-track-aided INS cannot see: a Gauss–Markov process of σ
    ``current_sigma_m_s`` per axis (default 0.04 m/s), correlation time ``current_correlation_s``
    (default 1800 s) and order ``current_model`` ("gm2", default: second order, smooth, like tidal
    and inertial currents; "gm1": first order, rough). The heading σ scales with sec latitude
    (``motion.latitude_deg``; 70° where the motion section has no latitude).

    GPS at the surface (:mod:`icesim.nav_faults`): ``gps_fixes_per_surfacing`` (default 1, today's
    surveys) fixes ``gps_fix_interval_s`` (default 1 s, at least one nav sample) apart at the
    deployment (the first nav samples) and at the recovery (the last ones); a mid-mission surfacing
    (:mod:`icesim.mission_loops`) keeps one fix.
    """

    drift_fraction: float | None = None  # raw INS end error / distance travelled (legacy)
    rate_hz: float = 10.0
    noise_enabled: bool = True
    # legacy: the INS velocity error is a constant bias (removed exactly by the back-smoothing),
    # plus a Schuler oscillation (84.4 min) and an Ornstein–Uhlenbeck part, sized relative to the bias
    schuler_ratio: float | None = None
    random_error_ratio: float | None = None
    error_correlation_s: float | None = None
    model: str | None = None
    grade: str = "phins"
    attitude_error: bool = True
    current_sigma_m_s: float = 0.04
    current_correlation_s: float = 1800.0
    current_model: str = "gm2"
    gps_fixes_per_surfacing: int = 1
    gps_fix_interval_s: float = 1.0

    def __post_init__(self) -> None:
        for name in LEGACY_NAV_KEYS:
            value = getattr(self, name)
            if value is None:
                continue
            if isinstance(value, int) and not isinstance(value, bool):
                object.__setattr__(self, name, float(value))
            check_positive("nav", self, name, allow_zero=name != "error_correlation_s")
        if self.drift_fraction is not None:
            check_fraction("nav", self, "drift_fraction")
        check_positive("nav", self, "rate_hz", "current_correlation_s")
        k = self.gps_fixes_per_surfacing
        if not isinstance(k, int) or isinstance(k, bool) or k < 1:
            fail("nav.gps_fixes_per_surfacing", k, "must be an integer >= 1")
        check_positive("nav", self, "gps_fix_interval_s")
        if k > 1 and self.gps_fix_interval_s * self.rate_hz < 1 - 1e-9:
            fail("nav.gps_fix_interval_s", self.gps_fix_interval_s,
                 f"must be at least one nav sample interval (1 / nav.rate_hz = {1 / self.rate_hz:.6g} s)")
        check_positive("nav", self, "current_sigma_m_s", allow_zero=True)
        check_bool("nav", self, "noise_enabled")
        check_bool("nav", self, "attitude_error")
        if self.current_model not in ("gm1", "gm2"):
            fail("nav.current_model", self.current_model, "must be 'gm1' or 'gm2'")
        if self.model not in (None, "grade", "legacy"):
            fail("nav.model", self.model, "must be 'grade' or 'legacy' (or left out)")
        if not isinstance(self.grade, str) or self.grade not in GRADES:
            fail("nav.grade", self.grade, f"must be one of {sorted(GRADES)}")
        set_keys = [name for name in LEGACY_NAV_KEYS if getattr(self, name) is not None]
        if self.model == "grade" and set_keys:
            fail(f"nav.{set_keys[0]}", getattr(self, set_keys[0]),
                 "is a key of the legacy INS model; with nav.model = 'grade' leave it out")

    @property
    def resolved_model(self) -> str:
        """"grade" or "legacy" (``model``, or the default rule when it is None)."""
        if self.model is not None:
            return self.model
        return "legacy" if any(getattr(self, k) is not None for k in LEGACY_NAV_KEYS) else "grade"

    def _legacy(self, name: str) -> float:
        value = getattr(self, name)
        return LEGACY_NAV_DEFAULTS[name] if value is None else float(value)

    @property
    def legacy_drift_fraction(self) -> float:
        return self._legacy("drift_fraction")

    @property
    def legacy_schuler_ratio(self) -> float:
        return self._legacy("schuler_ratio")

    @property
    def legacy_random_error_ratio(self) -> float:
        return self._legacy("random_error_ratio")

    @property
    def legacy_error_correlation_s(self) -> float:
        return self._legacy("error_correlation_s")


LEGACY_NAV_DEFAULTS = {"drift_fraction": 0.035, "schuler_ratio": 1.0, "random_error_ratio": 0.1,
                       "error_correlation_s": 600.0}
"""The legacy INS model's values of its keys when a scenario leaves them unset (today's)."""
LEGACY_NAV_KEYS = tuple(LEGACY_NAV_DEFAULTS)


DEFAULT_EPOCH_UTC = "2000-01-01T00:00:00Z"
"""The simulator's mission epoch unless ``[mission] epoch_utc`` says otherwise: a fixed, plainly
synthetic date, so that a survey's times decode to date-times (and the same seed gives the same
file)."""


@dataclass(frozen=True)
class MissionTime:
    """When the simulated mission happened. ``epoch_utc``: the UTC date-time of t = 0 (ISO 8601;
    a TOML date-time literal is accepted), written as the survey's epoch (its times' ``units``
    are ``seconds since`` it). It moves nothing in the simulated world."""

    epoch_utc: str = DEFAULT_EPOCH_UTC

    def __post_init__(self) -> None:
        value = self.epoch_utc
        if isinstance(value, dt.date):       # a TOML date or date-time literal
            value = value.isoformat()
        try:
            object.__setattr__(self, "epoch_utc", normalise_epoch_utc(value, "mission.epoch_utc"))
        except SurveyError as exc:
            fail("mission.epoch_utc", self.epoch_utc, str(exc))
