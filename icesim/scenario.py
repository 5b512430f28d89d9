"""Scenario configuration: the :class:`Scenario` of frozen, validated sections (one per TOML table,
in :mod:`icesim.sections`), presets, and TOML round trips.

A scenario fully describes the simulated world (iceberg, its motion, the vehicle, the sensors).
Together with an integer seed it determines a survey bit for bit.

Units are in the key names. Angles in configuration files are degrees (``*_deg``) and rates are
degrees per hour (``*_deg_h``), because that is how oceanographers quote them; they are converted
to radians and rad/s in exactly one place, the sections' ``*_rad*`` properties.

TOML layout (every table and key optional; a missing key takes the preset's value, an unknown key
is an error)::

    name = "paper"
    [iceberg]   perimeter_m, area_m2, shape_seed (unset: drawn per run seed), draft_m, taper_fraction,
                n_harmonics, family = "fourier" | "irregular" | "tabular" | "mixed",
                perimeter_range_m = [lo, hi], aspect_ratio_range = [lo, hi],
                bay_count_range = [lo, hi], undercut_m, undercut_depth_m, ram_length_m,
                ram_depth_m, ram_width_m
    [motion]    speed_range_m_s = [lo, hi], heading_rate_range_deg_h = [lo, hi],
                drift_direction_deg, variation_period_range_s = [lo, hi],
                reversal_count_range = [lo, hi], reversal_duration_s,
                tidal_rate_amplitude_deg_h, inertial_rate_amplitude_deg_h, latitude_deg,
                tidal_speed_amplitude_m_s, inertial_speed_amplitude_m_s, drift_direction_change_deg
    [vehicle]   speed_m_s, standoff_m, depth_m, overlap_m, side = "starboard" | "port",
                standoff_range_m = [lo, hi], depth_range_m = [lo, hi], speed_range_m_s = [lo, hi]
                ([0, 0]: constant at the single-value key), variation_period_range_s = [lo, hi]
    [nav]       rate_hz, noise_enabled, model = "grade" | "legacy" (unset: "legacy" if a legacy key
                is set, else "grade"), grade = "phins" | "hg9900" | "kvh1775" | "hg1700",
                attitude_error, current_sigma_m_s, current_correlation_s, current_model = "gm2" |
                "gm1"; legacy keys: drift_fraction, schuler_ratio, random_error_ratio,
                error_correlation_s
    [dvl]       rate_hz, noise_model = "paper" | "physical", displacement_noise_fraction,
                velocity_noise_m_s, range_noise_m, scale_factor_sigma, noise_block_s (drives the
                "paper" noise; not stated in the survey), max_range_m, noise_enabled,
                misalignment_yaw_deg, misalignment_pitch_deg, scale_factor_error,
                beams = "vector" | "janus", beam_angle_deg, beam_dropout_fraction
    [multibeam] rate_hz, n_beams, fan_deg, range_noise_m, max_range_m, enabled, noise_enabled,
                sound_speed_m_s, sound_speed_error_m_s, sound_speed_gradient_s_1,
                beam_timing = "ping" | "sequential"
    [faults]    dvl_outlier_fraction, dvl_outlier_sigma, dvl_dropout_count, dvl_dropout_duration_s,
                dvl_dropout_start_s = [t0, t1, ...], dvl_dropout_mode = "missing" | "lock_loss",
                dvl_sentinel_fraction, time_jitter_s, duplicate_fraction,
                multibeam_spike_fraction, multibeam_spike_m, loop_closures,
                loop_closure_spacing_s, false_pair_fraction, false_pair_min_offset_m,
                false_pair_max_offset_m, gps_fix_sigma_m, gps_gross_fix_m,
                gps_gross_fix = "start" | "end", dvl_clock_offset_s, dvl_clock_drift_ppm,
                abort_fraction, ins_jump_m, ins_jump_at_fraction,
                multibeam_water_column_fraction, multibeam_second_side_fraction
                (every default means "no fault"; see :class:`Faults` and :mod:`icesim.faults`)
    [mission]   epoch_utc (the UTC date-time of t = 0, ISO 8601; default :data:`DEFAULT_EPOCH_UTC`)
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import tomli_w

from icesim.sections import (
    DEFAULT_EPOCH_UTC,
    Dvl,
    Faults,
    Iceberg,
    MissionTime,
    Motion,
    Multibeam,
    Nav,
    ScenarioError,
    Vehicle,
    fail,
)

__all__ = [
    "DEFAULT_EPOCH_UTC",
    "PRESETS",
    "SECTIONS",
    "Dvl",
    "Faults",
    "Iceberg",
    "MissionTime",
    "Motion",
    "Multibeam",
    "Nav",
    "Scenario",
    "ScenarioError",
    "Vehicle",
    "from_dict",
    "from_toml",
    "list_presets",
    "load",
    "preset",
]

SECTIONS: dict[str, type] = {
    "iceberg": Iceberg,
    "motion": Motion,
    "vehicle": Vehicle,
    "nav": Nav,
    "dvl": Dvl,
    "multibeam": Multibeam,
    "faults": Faults,
    "mission": MissionTime,
}


@dataclass(frozen=True)
class Scenario:
    """The whole simulated world. Build from a preset with :func:`preset` or :func:`load`."""

    name: str = "paper"
    iceberg: Iceberg = field(default_factory=Iceberg)
    motion: Motion = field(default_factory=Motion)
    vehicle: Vehicle = field(default_factory=Vehicle)
    nav: Nav = field(default_factory=Nav)
    dvl: Dvl = field(default_factory=Dvl)
    multibeam: Multibeam = field(default_factory=Multibeam)
    faults: Faults = field(default_factory=Faults)
    mission: MissionTime = field(default_factory=MissionTime)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            fail("name", self.name, "must be a non-empty string")
        shortest_perimeter_m = (self.iceberg.perimeter_m if self.iceberg.family == "fourier"
                                else self.iceberg.perimeter_range_m[0])
        if self.vehicle.overlap_m >= shortest_perimeter_m:
            fail("vehicle.overlap_m", self.vehicle.overlap_m,
                 f"must be shorter than the (shortest) perimeter {shortest_perimeter_m} m")
        if self.vehicle.depth_m >= self.iceberg.draft_m:
            fail("vehicle.depth_m", self.vehicle.depth_m,
                  f"must be shallower than the keel draft {self.iceberg.draft_m} m")
        if self.vehicle.depth_range_m[1] >= self.iceberg.draft_m:
            fail("vehicle.depth_range_m", list(self.vehicle.depth_range_m),
                  f"must stay shallower than the keel draft {self.iceberg.draft_m} m")
        for i, z in enumerate(self.vehicle.loop_depths_m):
            if z >= self.iceberg.draft_m:
                fail(f"vehicle.loop_depths_m[{i}]", z,
                     f"must be shallower than the keel draft {self.iceberg.draft_m} m")

    # ---- dict / TOML -------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (tuples as lists), suitable for TOML or JSON."""
        out: dict[str, Any] = {"name": self.name}
        for section in SECTIONS:
            sub = dataclasses.asdict(getattr(self, section))
            # a key at None means "not set" (TOML has no null): it is left out, and reads back as None
            out[section] = {k: list(v) if isinstance(v, tuple) else v for k, v in sub.items()
                            if v is not None}
        return out

    def to_toml(self) -> str:
        return tomli_w.dumps(self.to_dict())

    def with_overrides(self, overrides: Mapping[str, Any]) -> Scenario:
        """Return a copy with nested overrides, given as ``{"dvl": {"rate_hz": 10}}`` or as dotted
        keys ``{"dvl.rate_hz": 10}``. Unknown keys raise :class:`ScenarioError`."""
        nested = _nest(overrides)
        changes: dict[str, Any] = {}
        for key, value in nested.items():
            if key == "name":
                changes["name"] = value
                continue
            if key not in SECTIONS:
                fail(key, value, f"unknown table; expected one of {sorted(SECTIONS)} or 'name'")
            if not isinstance(value, Mapping):
                fail(key, value, "must be a table")
            cls = SECTIONS[key]
            known = {f.name: f for f in fields(cls)}
            sub: dict[str, Any] = {}
            for k, v in value.items():
                if k not in known:
                    fail(f"{key}.{k}", v, f"unknown key; expected one of {sorted(known)}")
                sub[k] = _coerce(f"{key}.{k}", v, getattr(getattr(self, key), k))
            changes[key] = replace(getattr(self, key), **sub)
        return replace(self, **changes)


def _nest(overrides: Mapping[str, Any]) -> dict[str, Any]:
    nested: dict[str, Any] = {}
    for key, value in overrides.items():
        if "." in key:
            section, sub = key.split(".", 1)
            nested.setdefault(section, {})
            if not isinstance(nested[section], dict):
                fail(section, nested[section], "given both as a value and as a table")
            nested[section][sub] = value
        elif isinstance(value, Mapping):
            nested.setdefault(key, {}).update(value)
        else:
            nested[key] = value
    return nested


# variable-length lists; other tuples are pairs
_LIST_KEYS = frozenset({"faults.dvl_dropout_start_s", "vehicle.loop_depths_m"})


def _coerce(key: str, value: Any, template: Any) -> Any:
    """Bring a TOML value to the type of the default it replaces (lists → tuples, int → float)."""
    if isinstance(template, tuple):
        if not isinstance(value, list | tuple):
            fail(key, value, "must be a list" if key in _LIST_KEYS else "must be a pair [lo, hi]")
        return tuple(float(v) if isinstance(v, int) and not isinstance(v, bool) else v
                     for v in value)
    if isinstance(template, bool) or template is None:  # None: a "not set" default takes the value as is
        return value
    if isinstance(template, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(template, int) and isinstance(value, float) and value.is_integer():
        return int(value)
    return value


# ---- presets -----------------------------------------------------------------------------------
_PAPER = Scenario()

PRESETS: dict[str, tuple[str, Scenario]] = {
    "paper": (
        "Kimball & Rock's simulated survey: P = 3.36 km, A = 0.61 km² (the outline drawn per seed),"
        " 1.5 m/s, iceberg 0.046–0.047 m/s, 2.4–4.8 deg/h (the text's 'rad/s' read as deg/h), a"
        " navigation-grade DVL-aided INS (PHINS class) under a 0.04 m/s varying current, DVL 5 Hz, 1 %"
        " displacement noise",
        _PAPER,
    ),
    "paper-fast": (
        "as 'paper', but the iceberg turns ten times faster: 24–48 deg/h (typical measured rates)",
        _PAPER.with_overrides({"name": "paper-fast", "motion.heading_rate_range_deg_h": [24, 48]}),
    ),
    "spin": (
        "as 'paper', but the text's rates read as rad/h: 137.5–275 deg/h",
        _PAPER.with_overrides(
            {"name": "spin",
             "motion.heading_rate_range_deg_h": [math.degrees(2.4), math.degrees(4.8)]}
        ),
    ),
    "paper-physical": (
        "as 'paper', with the physical DVL noise model (white velocity noise + scale factor)",
        _PAPER.with_overrides({"name": "paper-physical", "dvl.noise_model": "physical",
                               "dvl.range_noise_m": 0.05}),
    ),
    "typical": (
        "an iceberg as surveys meet them: outline drawn per seed (irregular or tabular, P 1.5–6 km,"
        " aspect 1–3, bays, a 3 m undercut), 15–30 deg/h with tidal and inertial wobble and a sign"
        " reversal in some seeds, drift 0.05–0.15 m/s turning; stand-off 30–60 m and speed"
        " 1.3–1.7 m/s varying; a 4-beam Janus DVL (white noise, scale factor, 0.3° yaw and 0.2° pitch"
        " misalignment, 2 % beam dropouts); multibeam with a 2 m/s sound-speed error, a 0.03 1/s"
        " gradient and per-beam times",
        _PAPER.with_overrides({
            "name": "typical",
            "iceberg": {"family": "mixed", "perimeter_range_m": [1500.0, 6000.0],
                        "aspect_ratio_range": [1.0, 3.0], "bay_count_range": [0, 3],
                        "undercut_m": 3.0, "draft_m": 150.0},
            "motion": {"speed_range_m_s": [0.05, 0.15], "heading_rate_range_deg_h": [15.0, 30.0],
                       "reversal_count_range": [0, 1], "tidal_rate_amplitude_deg_h": 5.0,
                       "inertial_rate_amplitude_deg_h": 5.0, "tidal_speed_amplitude_m_s": 0.05,
                       "inertial_speed_amplitude_m_s": 0.05, "drift_direction_change_deg": 20.0},
            "vehicle": {"standoff_m": 40.0, "standoff_range_m": [30.0, 60.0],
                        "speed_range_m_s": [1.3, 1.7], "overlap_m": 200.0},
            "dvl": {"noise_model": "physical", "range_noise_m": 0.05, "beams": "janus",
                    "beam_dropout_fraction": 0.02, "misalignment_yaw_deg": 0.3,
                    "misalignment_pitch_deg": 0.2, "scale_factor_error": 0.001},
            "multibeam": {"sound_speed_error_m_s": 2.0, "sound_speed_gradient_s_1": 0.03,
                          "beam_timing": "sequential"},
        }),
    ),
    "small": (
        "a small, quick iceberg for tests and demos: P = 800 m, A = 0.035 km², 32-beam multibeam at"
        " 1 Hz, otherwise as 'paper-fast'",
        _PAPER.with_overrides({
            "name": "small",
            "iceberg": {"perimeter_m": 800.0, "area_m2": 35000.0, "draft_m": 80.0},
            "motion.heading_rate_range_deg_h": [24, 48],
            "vehicle": {"standoff_m": 20.0, "depth_m": 30.0, "overlap_m": 80.0},
            "multibeam": {"rate_hz": 1.0, "n_beams": 32},
        }),
    ),
}


def list_presets() -> dict[str, str]:
    """Preset names and one-line descriptions, in the order they are defined."""
    return {name: doc for name, (doc, _) in PRESETS.items()}


def preset(name: str) -> Scenario:
    if name not in PRESETS:
        raise ScenarioError(f"unknown scenario preset {name!r}; presets are {list(PRESETS)}")
    return PRESETS[name][1]


def from_dict(data: Mapping[str, Any], base: str | Scenario | None = None) -> Scenario:
    """Build a scenario from a nested dict. ``base`` (default: the dict's ``base`` key, else
    ``"paper"``) supplies every missing key."""
    data = dict(data)
    base_name = data.pop("base", None)
    if base is None:
        base = base_name if base_name is not None else "paper"
    start = preset(base) if isinstance(base, str) else base
    return start.with_overrides(data)


def from_toml(text: str, base: str | Scenario | None = None) -> Scenario:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"scenario TOML does not parse: {exc}") from exc
    return from_dict(data, base=base)


def load(spec: str | Path | Scenario) -> Scenario:
    """A preset name, a path to a TOML file, or a Scenario (returned as is)."""
    if isinstance(spec, Scenario):
        return spec
    text_spec = str(spec)
    if text_spec in PRESETS:
        return preset(text_spec)
    path = Path(text_spec)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise ScenarioError(f"scenario file {text_spec!r} does not exist")
        try:
            return from_toml(path.read_text(encoding="utf-8"))
        except ScenarioError as exc:
            raise ScenarioError(f"scenario file {text_spec!r}: {exc}") from None
    raise ScenarioError(
        f"scenario {text_spec!r} is neither a preset ({', '.join(PRESETS)}) nor a TOML file"
    )
