"""Fit configuration: a frozen :class:`FitConfig` composed of small frozen component configs, and
the named method presets.

Every method we compare is a :class:`FitConfig`. Its own fields say *what* is estimated: the
position and heading splines, the soundings, the objectives (Eq. 1) and the form of Eq. 10. Its
components say *how*, each of them something a sweep can vary on its own:

- ``weights`` (:class:`WeightsConfig`): μ or 1/σ² weights of the objectives (Eq. 1);
- ``pairs`` (:class:`PairsConfig`): where the loop-closure pairs of A4 (Eq. 15) come from;
- ``search`` (:class:`SearchConfig`): the outer search over the heading spline;
- ``robust`` (:class:`RobustConfig`): a robust loss by IRLS;
- ``screening`` (:class:`ScreeningConfig`): DVL screening before the fit;
- ``uncertainty`` (:class:`UncertaintyConfig`): the covariances in the Estimate;
- ``calibration`` (:class:`CalibrationConfig`): sensor errors estimated in the fit (off by default).
- ``auto`` (:class:`~estimator.auto_config.AutoConfig`): the ``auto`` preset's spline selection.

A field is set by its dotted name, ``config.replace(**{"pairs.cap_m": 20})`` or
``config.with_overrides({"pairs": {"cap_m": 20}})``, and read as ``config.pairs.cap_m`` (or
``config.get("pairs.cap_m")``). The flat names of the previous release (``loop_cap_m``, ``mu3``,
``pair_source``, …; the table is :data:`ALIASES`) are **deprecated aliases**, kept for one release:
``config.loop_cap_m`` reads and ``config.replace(loop_cap_m=20)`` sets ``pairs.cap_m``, each with a
:class:`DeprecationWarning` that points at the line using the old name.

The presets:

- ``paper``: Kimball & Rock's extended method as published: 4-element cubic position and heading
  splines, μ2..μ5 = 5e6, 1e5, 1e4, 1e-2 (Eq. 1), all five objectives.
- ``baseline``: the method of the paper's ref. [1]: constant translation velocity and constant
  yaw rate (degree-1, single-element splines), identified from loop closure alone (A1, A4, A5).
  The map is the INS-cast soundings corrected by that constant-rate motion. Its loop pairs come
  from the pair source ``auto`` (multibeam ICP seeded by the DVL track, else the DVL track).
- ``baseline-icp``: ref. [1] as it ran: the same constant-rate model, with loop pairs from aligning
  the multibeam swaths seeded by the INS poses alone (``pairs.source = "icp"``,
  ``pairs.icp_track = "ins"``) and no DVL velocity anywhere (DVL screening off: it reads the
  velocities). A1 still uses the DVL ranges (the soundings).
- ``matched``: the paper's splines, with per-row weights 1/σ² (``weights.scheme = "sigma"``): the
  DVL's from the survey's stated noise, the INS's re-estimated from the fit's residuals by two
  variance-component passes (see :mod:`estimator.weights` and ``estimator.fit``).
- ``full``: every DVL ping is a sounding (``sounding_interval_s = 0``; n ≈ 12 000 at 5 Hz), weights
  from the sensors' σ's with the noise of each derived row scaled to its interval, and the σ of rows
  that share one noise draw inflated so that they carry that draw's information once
  (``weights.correlated_noise``, see :mod:`estimator.weights`); its covariance is sampled from the
  sensors' noise model (``uncertainty.samples``), which honours the DVL's correlated noise.
- ``robust``: ``paper`` with every DVL ping screened on the ice's inertial velocity
  (``robust.pings``, :mod:`estimator.ping_robust`), INS position jumps taken out
  (``robust.nav_jumps = "remove"``, :mod:`estimator.fault_checks`), a Cauchy loss on A2 and A4, and
  the loop's constant rate found on the early polyline (``pairs.closure_distance = "segment"``).

The other presets select a sounding every 2 s (the paper does not state its selection; n ≈ 1250
for its 38-min loop).
"""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from estimator.auto_config import AutoConfig
from estimator.config_aliases import ALIASES, install_alias_properties, warn_deprecated
from estimator.config_checks import ConfigError
from estimator.config_checks import choice as _choice
from estimator.config_checks import fail as _fail
from estimator.config_checks import flag as _flag
from estimator.config_checks import integer as _integer
from estimator.config_checks import is_number as _is_number
from estimator.config_checks import objective_tuple as _objective_tuple
from estimator.config_checks import positive as _positive
from estimator.errors import EstimatorError

OBJECTIVES = ("A1", "A2", "A3", "A4", "A5")
# the names PairsConfig.source accepts: "auto" and the pair sources of estimator.pairs.sources.PAIR_SOURCES
PAIR_SOURCE_NAMES = ("auto", "track", "given", "icp", "survey", "passes")


# ---- the components ------------------------------------------------------------------------------
@dataclass(frozen=True)
class WeightsConfig:
    """Weights of the objectives (Eq. 1), see :mod:`estimator.weights`.

    ``scheme="mu"``: A1 rows weigh 1 and A2..A5 rows ``mu2..mu5``. ``scheme="sigma"``: every row
    weighs 1/σ² (so μ_k = σ_1²/σ_k²); a σ left ``None`` is derived from the survey's stated noise.
    ``sigma_displacement_fraction`` is σ of each A3 row as a fraction of the ice-relative distance
    travelled in its interval; ``sigma_loop_along_m`` is σ of A4 along the early track.
    """

    scheme: str = "mu"
    mu2: float = 5e6
    mu3: float = 1e5
    mu4: float = 1e4
    mu5: float = 1e-2
    sigma_position_m: float | None = None
    sigma_velocity_m_s: float | None = None
    sigma_displacement_fraction: float | None = None
    sigma_loop_m: float | None = None
    sigma_loop_along_m: float | None = None
    sigma_center_m: float | None = None
    # scheme "sigma": re-estimate the σ's of A1 and A2 that are left None from the residuals of the
    # previous fit, this many times (variance-component estimation, estimator.fit)
    variance_iterations: int = 0
    # scheme "sigma": inflate the σ of rows that share one noise draw (DVL noise blocks; INS
    # residual correlation time), so that they carry that draw's information once
    correlated_noise: bool = False

    def __post_init__(self) -> None:
        _choice(self, "scheme", ("mu", "sigma"))
        for name in ("mu2", "mu3", "mu4", "mu5"):
            _positive(self, name)
        for name in ("sigma_position_m", "sigma_velocity_m_s", "sigma_displacement_fraction",
                     "sigma_loop_m", "sigma_loop_along_m", "sigma_center_m"):
            _positive(self, name, optional=True)
        _integer(self, "variance_iterations", 0)
        _flag(self, "correlated_noise")


@dataclass(frozen=True)
class PairsConfig:
    """Loop closure: the source of the pairs of A4 (Eq. 15) and the DVL-track search for them.

    ``source``: ``"auto"`` (multibeam alignment, ``"icp"``, when the survey recorded multibeam, else
    ``"track"``), ``"track"`` (the DVL dead-reckoned track), ``"given"`` (``fit(pairs=...)``),
    ``"icp"``, ``"survey"`` (the survey's loop_closure record); see ``estimator.pairs.sources``.
    The other fields drive ``"track"``: the constant yaw rate in [-rate_bound_rad_s,
    rate_bound_rad_s] (a grid of at least ``rate_grid`` rates) that best closes the loop, the early
    and late fractions of the track compared, a late sounding paired when it lies within
    ``max_distance_m`` of the early track (gaps capped at ``cap_m`` in the rate search), at most
    ``max_count`` pairs, and ``refine_iterations`` re-pairings under the fitted heading.

    ``icp_track``: the motion under which ``"icp"`` casts the multibeam and finds its pairs:
    ``"dvl"`` (the DVL dead-reckoned constant-rate track, the default) or ``"ins"`` (the INS poses
    alone under the constant translation velocity and yaw rate that best close the INS-cast loop;
    no DVL velocity is used, as in ref. [1]; see :mod:`estimator.pairs.ins_track`).
    """

    source: str = "auto"
    rate_bound_rad_s: float = 1e-3  # the peak measured iceberg yaw rate
    rate_grid: int = 201
    early_fraction: float = 0.3
    late_fraction: float = 0.3
    max_distance_m: float = 10.0
    cap_m: float = 20.0
    max_count: int = 2000
    heading_model: str = "constant"  # the pairing heading: "constant" or "quadratic" rate
    refine_iterations: int = 1
    icp_track: str = "dvl"  # the "icp" source's seed motion: "dvl" (DVL track) or "ins" (INS poses only)
    track_matching: str = "nearest"  # "track": "nearest", "register" or "checked" (estimator.pairs.register)
    closure_distance: str = "point"  # the rate search's distances: "point" or "segment" (pairs.closure)

    def __post_init__(self) -> None:
        _choice(self, "source", PAIR_SOURCE_NAMES)
        _choice(self, "icp_track", ("dvl", "ins"))
        _choice(self, "track_matching", ("nearest", "register", "checked"))
        _choice(self, "closure_distance", ("point", "segment"))
        for name in ("rate_bound_rad_s", "max_distance_m", "cap_m"):
            _positive(self, name)
        for name, low in (("rate_grid", 3), ("max_count", 1), ("refine_iterations", 0)):
            _integer(self, name, low)
        for name in ("early_fraction", "late_fraction"):
            if not _is_number(getattr(self, name)) or not 0 < getattr(self, name) < 1:
                _fail(self, name, "must be a fraction in (0, 1)")
        _choice(self, "heading_model", ("constant", "quadratic"))


@dataclass(frozen=True)
class SearchConfig:
    """The outer search over the heading spline (estimator.outer): ``method="varpro"`` (variable
    projection) or ``"gradient"`` (the paper's gradient descent), its iteration limits and
    tolerance, and its start (``"loop"``: the constant rate from loop closure; ``"zeros"``)."""

    method: str = "varpro"
    max_iterations: int = 200
    tolerance: float = 1e-12
    gradient_max_iterations: int = 20000
    start: str = "loop"

    def __post_init__(self) -> None:
        _choice(self, "method", ("varpro", "gradient"))
        _integer(self, "max_iterations", 1)
        _positive(self, "tolerance")
        _integer(self, "gradient_max_iterations", 1)
        _choice(self, "start", ("loop", "zeros"))


@dataclass(frozen=True)
class RobustConfig:
    """A robust loss on A2, A3, A4 by IRLS (estimator.robust; ``loss`` linear, huber or cauchy);
    ``pings``: screen every DVL ping on the ice's inertial velocity (estimator.ping_robust);
    ``dvl_clock_offset_s``: a known DVL-to-INS clock offset, s, applied (estimator.clock);
    ``nav_jumps``: INS position jumps "flag"ged or "remove"d (estimator.fault_checks)."""

    loss: str = "linear"
    iterations: int = 8
    objectives: tuple[str, ...] = ("A2", "A4")
    pings: bool = False
    dvl_clock_offset_s: float = 0.0
    nav_jumps: str = "flag"

    def __post_init__(self) -> None:
        _objective_tuple(self, "objectives", ("A2", "A3", "A4"), "robust losses apply to")
        _choice(self, "loss", ("linear", "huber", "cauchy"))
        _integer(self, "iterations", 1)
        _flag(self, "pings")
        _choice(self, "nav_jumps", ("flag", "remove"))
        if not (_is_number(self.dvl_clock_offset_s) and abs(self.dvl_clock_offset_s) <= 10):
            _fail(self, "dvl_clock_offset_s", "must be a number of seconds in [-10, 10]")


@dataclass(frozen=True)
class ScreeningConfig:
    """DVL screening before the fit (estimator.dvl_screen): with ``dvl`` on, velocity outliers are
    flagged and replaced by the local median in Eq. 10's integral and dropouts bridged. Sentinel
    and duplicate pings are always left out (``survey.dvl.ping_flags``)."""

    dvl: bool = True

    def __post_init__(self) -> None:
        _flag(self, "dvl")


@dataclass(frozen=True)
class UncertaintyConfig:
    """The sounding, position and heading covariances of the Estimate (estimator.uncertainty):
    ``covariance`` on or off; ``samples`` > 0 computes them by linearised sampling of the sensors'
    noise model, this many draws (honours correlated DVL and INS noise), 0 analytically."""

    covariance: bool = True
    samples: int = 0

    def __post_init__(self) -> None:
        _flag(self, "covariance")
        if not isinstance(self.samples, int) or isinstance(self.samples, bool) or self.samples < 0 \
                or self.samples == 1:
            _fail(self, "samples", "must be 0 (analytic) or an integer >= 2")


@dataclass(frozen=True)
class CalibrationConfig:
    """Sensor errors estimated in the fit beside the heading (estimator.calibration), each on or off:
    ``dvl_scale``, the DVL velocity scale-factor error k (reported = (1 + k) × true); ``dvl_yaw``, the
    DVL's yaw misalignment (rad) about the vehicle's down axis; ``ins_heading_bias``, a constant
    error (rad) of the INS's recorded yaw. ``iterations``: at most this many Gauss–Newton steps."""

    dvl_scale: bool = False
    dvl_yaw: bool = False
    ins_heading_bias: bool = False
    iterations: int = 4

    def __post_init__(self) -> None:
        for name in ("dvl_scale", "dvl_yaw", "ins_heading_bias"):
            _flag(self, name)
        _integer(self, "iterations", 1)


COMPONENTS: dict[str, type] = {
    "weights": WeightsConfig, "pairs": PairsConfig, "search": SearchConfig, "robust": RobustConfig,
    "screening": ScreeningConfig, "uncertainty": UncertaintyConfig, "calibration": CalibrationConfig,
    "auto": AutoConfig,
}


# ---- the configuration -----------------------------------------------------------------------------
@dataclass(frozen=True)
class FitConfig:
    """How to fit a survey. Units are in the names; rates in rad/s, times in s, lengths in m.

    What is estimated: position and heading B-splines of ``*_elements`` elements of degree
    ``*_degree``; a sounding every ``sounding_interval_s`` (0: every DVL ping); the ``objectives``
    of Eq. 1 (A1 required); Eq. 10 as ``"corrected"`` or as printed (``"literal"``). How: the
    components ``weights``, ``pairs``, ``search``, ``robust``, ``screening``, ``uncertainty``,
    ``calibration``.

    Keyword arguments (and :meth:`replace`, :meth:`with_overrides`) take the fields by name, a
    component as its config or as a mapping of its fields, a component's field by its dotted name
    (``**{"pairs.cap_m": 20}``), or a deprecated flat name (:data:`ALIASES`). Each deprecated flat
    name also reads as an attribute (``config.loop_cap_m`` is ``config.pairs.cap_m``). A deprecated
    name, set or read, warns (:class:`DeprecationWarning`, at the caller's line).
    """

    name: str = "custom"
    position_elements: int = 4
    position_degree: int = 3
    heading_elements: int = 4
    heading_degree: int = 3
    sounding_interval_s: float = 2.0
    objectives: tuple[str, ...] = OBJECTIVES
    eq10: str = "corrected"
    weights: WeightsConfig = WeightsConfig()
    pairs: PairsConfig = PairsConfig()
    search: SearchConfig = SearchConfig()
    robust: RobustConfig = RobustConfig()
    screening: ScreeningConfig = ScreeningConfig()
    uncertainty: UncertaintyConfig = UncertaintyConfig()
    calibration: CalibrationConfig = CalibrationConfig()
    auto: AutoConfig = AutoConfig()  # noqa: RUF009 - frozen; the auto method's selection, off by default

    def __init__(self, **values: Any) -> None:
        # stacklevel 3: _merge, __init__, the caller
        self._set(_merge({f.name: f.default for f in dataclasses.fields(FitConfig)}, values, 3))

    def _set(self, fields: dict[str, Any]) -> None:
        for key, value in fields.items():
            object.__setattr__(self, key, value)
        self._check()

    def _check(self) -> None:
        if not isinstance(self.name, str):
            _fail(self, "name", "must be a string")
        for name in ("position_elements", "position_degree", "heading_elements", "heading_degree"):
            _integer(self, name, 1)
        if not _is_number(self.sounding_interval_s) or self.sounding_interval_s < 0:
            _fail(self, "sounding_interval_s",
                  "must be a finite number >= 0 (0: every DVL ping is a sounding)")
        _objective_tuple(self, "objectives", OBJECTIVES, "expected")
        if not self.objectives:
            _fail(self, "objectives", "must be a non-empty tuple without repeats")
        if "A1" not in self.objectives:
            _fail(self, "objectives", "A1 (inertial positions, Eq. 12) is required")
        _choice(self, "eq10", ("corrected", "literal"))

    def replace(self, **overrides: Any) -> FitConfig:
        """A copy with fields replaced by name (see :meth:`with_overrides`)."""
        return self._overridden(overrides, 4)   # stacklevel: _merge, _overridden, replace, the caller

    def with_overrides(self, overrides: Mapping[str, Any]) -> FitConfig:
        """A copy with fields replaced: ``{"pairs.cap_m": 20}``, ``{"pairs": {"cap_m": 20}}``,
        ``{"position_elements": 8}``, or a deprecated flat name (``{"loop_cap_m": 20}``). An unknown
        name raises :class:`EstimatorError` listing the close matches; a bad value raises
        :class:`ConfigError` naming the field as given. A deprecated name warns
        (:class:`DeprecationWarning`)."""
        return self._overridden(overrides, 4)   # stacklevel: _merge, _overridden, with_overrides, the caller

    def _overridden(self, overrides: Mapping[str, Any], stacklevel: int) -> FitConfig:
        """A copy with ``overrides`` applied; a deprecated name warns at ``stacklevel`` (of _merge)."""
        top = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        new = object.__new__(type(self))
        new._set(_merge(top, overrides, stacklevel))
        return new

    def get(self, name: str) -> Any:
        """The value of a field by any of its names (``"pairs.cap_m"``, ``"loop_cap_m"``, ``"name"``);
        a deprecated name warns (:class:`DeprecationWarning`)."""
        path = canonical_name(name)
        if name in ALIASES:
            warn_deprecated(name, 3)   # stacklevel: warn_deprecated, get, the caller
        group, _, leaf = path.partition(".")
        return getattr(getattr(self, group), leaf) if leaf else getattr(self, group)

    @staticmethod
    def names() -> tuple[str, ...]:
        """Every settable field by its dotted name: the own fields, then each component's."""
        return _NAMES

    def to_dict(self) -> dict[str, Any]:
        """A plain nested dict (tuples as lists), for JSON: ``{"name": ..., "pairs": {"cap_m": ...}}``."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name in COMPONENTS:
                out[f.name] = {k: list(v) if isinstance(v, tuple) else v
                               for k, v in dataclasses.asdict(value).items()}
            else:
                out[f.name] = list(value) if isinstance(value, tuple) else value
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> FitConfig:
        """The config of :meth:`to_dict`; also reads dotted keys and the flat dict of the previous
        release (``{"loop_cap_m": 20, ...}``; each flat name warns). Missing fields take the defaults."""
        if not isinstance(data, Mapping):
            raise EstimatorError(f"FitConfig.from_dict: expected a mapping of fields, got {data!r}")
        return cls()._overridden(data, 4)   # stacklevel: _merge, _overridden, from_dict, the caller


install_alias_properties(FitConfig)

_NAMES: tuple[str, ...] = (
    *(f.name for f in dataclasses.fields(FitConfig) if f.name not in COMPONENTS),
    *(f"{group}.{f.name}" for group, cls in COMPONENTS.items() for f in dataclasses.fields(cls)),
)


def canonical_name(name: str, value: Any = ...) -> str:
    """The dotted name of a field given by any of its names (``"loop_cap_m"`` → ``"pairs.cap_m"``);
    a component's name stays as is. An unknown name raises :class:`EstimatorError` with the close
    matches (``value``, if given, is quoted in the message)."""
    if name in ALIASES:
        return ALIASES[name]
    if name in _NAMES or name in COMPONENTS:
        return name
    shown = "" if value is ... else f" (= {value!r})"
    raise EstimatorError(f"FitConfig has no field {name!r}{shown}; {_suggest(str(name))}")


def _suggest(name: str) -> str:
    candidates: dict[str, str] = {n: n for n in _NAMES}
    candidates.update({n.partition(".")[2]: n for n in _NAMES if "." in n})
    candidates.update(ALIASES)
    close = difflib.get_close_matches(name, list(candidates), n=8, cutoff=0.6)
    matches = list(dict.fromkeys(candidates[c] for c in close))[:4]
    if matches:
        return "close matches: " + ", ".join(matches)
    own = [n for n in _NAMES if "." not in n]
    return f"no close match; fields are {', '.join(own)} and {', '.join(f'{g}.*' for g in COMPONENTS)}"


def _merge(top: dict[str, Any], overrides: Mapping[str, Any], stacklevel: int) -> dict[str, Any]:
    """``top`` (FitConfig's own fields, components as configs) with ``overrides`` applied. A
    deprecated flat name warns at ``stacklevel`` (counted from this function: its caller is 2)."""
    flat: list[tuple[str, Any]] = []
    for key, value in overrides.items():
        if key in COMPONENTS and isinstance(value, Mapping):
            flat += [(f"{key}.{k}", v) for k, v in value.items()]
        else:
            flat.append((key, value))
    out = dict(top)
    changes: dict[str, dict[str, Any]] = {}
    given_as: dict[str, str] = {}
    for key, value in flat:
        if not isinstance(key, str):
            raise EstimatorError(f"FitConfig has no field {key!r} (= {value!r}); names are strings")
        path = canonical_name(key, value)
        if key in ALIASES:
            warn_deprecated(key, stacklevel + 1)
        if path in given_as:
            raise EstimatorError(f"FitConfig.{path} is set twice, as {given_as[path]!r} and {key!r}")
        given_as[path] = key
        group, _, leaf = path.partition(".")
        if leaf:
            changes.setdefault(group, {})[leaf] = value
        elif group in COMPONENTS and not isinstance(value, COMPONENTS[group]):
            raise ConfigError("FitConfig", group, value,
                              f"must be a {COMPONENTS[group].__name__} or a table of its fields")
        else:
            out[group] = value
    for group, fields in changes.items():
        try:
            out[group] = dataclasses.replace(out[group], **fields)
        except ConfigError as exc:
            path = f"{group}.{exc.field}"
            spelled = given_as.get(path, path)
            why = exc.why if spelled == path else f"{exc.why} ({spelled} is the deprecated name of {path})"
            raise ConfigError("FitConfig", spelled, exc.value, why) from None
    return out


_PRESETS: dict[str, tuple[str, FitConfig]] = {
    "paper": ("Kimball & Rock's extended method: 4-element cubic position and heading splines, "
              "mu = 5e6, 1e5, 1e4, 1e-2, objectives A1-A5",
              FitConfig(name="paper")),
    "baseline": ("ref. [1]: constant translation velocity and yaw rate (degree-1, 1-element splines) "
                 "from loop closure alone: objectives A1, A4, A5",
                 FitConfig(name="baseline", position_elements=1, position_degree=1, heading_elements=1,
                           heading_degree=1, objectives=("A1", "A4", "A5"))),
    "matched": ("the paper's splines, weights 1/sigma^2: the DVL's from the survey's stated noise, "
                "the INS's re-estimated from the residuals (2 variance-component passes)",
                FitConfig(name="matched", weights=WeightsConfig(scheme="sigma", variance_iterations=2))),
    "full": ("full rate: every DVL ping a sounding, weights 1/sigma^2 from the sensors, the sigma of "
             "rows sharing one noise draw inflated (DVL noise blocks, INS residual correlation time), "
             "INS sigmas by variance components, covariance sampled from the sensors' noise model",
             FitConfig(name="full", sounding_interval_s=0.0,
                       weights=WeightsConfig(scheme="sigma", variance_iterations=2, correlated_noise=True),
                       uncertainty=UncertaintyConfig(samples=200))),
    "baseline-icp": ("ref. [1] as it ran: constant translation velocity and yaw rate from loop closure "
                     "alone (A1, A4, A5), loop pairs from multibeam ICP seeded by the INS poses only, "
                     "no DVL velocity anywhere",
                     FitConfig(name="baseline-icp", position_elements=1, position_degree=1,
                               heading_elements=1, heading_degree=1, objectives=("A1", "A4", "A5"),
                               pairs=PairsConfig(source="icp", icp_track="ins"),
                               screening=ScreeningConfig(dvl=False))),
    "robust": ("paper, with every DVL ping screened on the ice's inertial velocity, INS position jumps "
               "taken out, a Cauchy loss on A2 and A4 and the loop's rate found on the early polyline",
               FitConfig(name="robust", robust=RobustConfig(loss="cauchy", pings=True, nav_jumps="remove"),
                         pairs=PairsConfig(closure_distance="segment"))),
    # the recommended method (estimator.auto); hook: switch the DVL calibration (calibration.*) on here
    "auto": ("the splines chosen from the data (least stated map RMS over a mission-scaled grid), "
             "weights 1/sigma^2 with 2 variance-component passes, covariance sampled (200 draws); "
             "every DVL ping screened on the ice's inertial velocity and INS position jumps taken out, "
             "as in robust",
             FitConfig(name="auto", weights=WeightsConfig(scheme="sigma", variance_iterations=2),
                       uncertainty=UncertaintyConfig(samples=200), auto=AutoConfig(enabled=True),
                       robust=RobustConfig(pings=True, nav_jumps="remove"))),
}


def list_methods() -> dict[str, str]:
    """Preset names and one-line descriptions."""
    return {name: doc for name, (doc, _) in _PRESETS.items()}


def method_preset(name: str) -> FitConfig:
    """The named preset (see :func:`list_methods`)."""
    if name not in _PRESETS:
        raise EstimatorError(f"unknown method {name!r}; methods are {list(_PRESETS)}")
    return _PRESETS[name][1]
