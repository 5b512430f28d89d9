"""Fit configuration: one frozen, validated dataclass, and the named method presets.

Every method we compare is a :class:`FitConfig`; sweeps set its fields by name
(``config.replace(position_elements=8)``). The presets:

- ``paper``: Kimball & Rock's extended method as published: 4-element cubic position and heading
  splines, μ2..μ5 = 5e6, 1e5, 1e4, 1e-2 (Eq. 1), all five objectives.
- ``baseline``: the method of the paper's ref. [1]: constant translation velocity and constant
  yaw rate (degree-1, single-element splines), identified from loop closure alone (A1, A4, A5).
  The map is the INS-cast soundings corrected by that constant-rate motion.
- ``matched``: the paper's splines, with per-row weights 1/σ² (``weighting="sigma"``): the DVL's
  from the survey's stated noise, the INS's re-estimated from the fit's residuals by two
  variance-component passes (see :mod:`estimator.weights` and ``estimator.fit``).

- ``full``: every DVL ping is a sounding (``sounding_interval_s = 0``; n ≈ 12 000 at 5 Hz), weights
  from the sensors' σ's with the noise of each derived row scaled to its interval, and the σ of rows
  that share one noise draw inflated so that they carry that draw's information once
  (``correlated_noise``, see :mod:`estimator.weights`); its covariance is sampled from the sensors'
  noise model (``covariance_samples``), which honours the DVL's correlated noise.

The other presets select a sounding every 2 s (the paper does not state its selection; n ≈ 1250 for
its 38-min loop).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from estimator.errors import EstimatorError

OBJECTIVES = ("A1", "A2", "A3", "A4", "A5")
_CHOICES = {
    "weighting": ("mu", "sigma"),
    "outer": ("varpro", "gradient"),
    "eq10": ("corrected", "literal"),
    # "icp" (multibeam alignment) is registered by estimator.pairs_icp; see estimator.loop_closure
    "pair_source": ("auto", "track", "given", "icp", "survey"),
    "robust_loss": ("linear", "huber", "cauchy"),
}


def _bad(name: str, value: Any, why: str) -> None:
    raise EstimatorError(f"FitConfig.{name} = {value!r}: {why}")


@dataclass(frozen=True)
class FitConfig:
    """How to fit a survey. Units are in the names; rates in rad/s, times in s, lengths in m.

    Weights (Eq. 1): with ``weighting="mu"`` A1 has weight 1 and A2..A5 have ``mu2..mu5``. With
    ``weighting="sigma"`` every row has weight 1/σ² (so μ_k = σ_1²/σ_k²); a σ left ``None`` is
    derived from the survey's stated noise (see :func:`estimator.config.derive_sigmas`).
    ``sigma_displacement_fraction`` is σ of each A3 row as a fraction of the ice-relative distance
    travelled in its interval.
    """

    position_elements: int = 4
    position_degree: int = 3
    heading_elements: int = 4
    heading_degree: int = 3
    sounding_interval_s: float = 2.0
    weighting: str = "mu"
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
    objectives: tuple[str, ...] = OBJECTIVES
    outer: str = "varpro"
    eq10: str = "corrected"
    # "auto": multibeam alignment ("icp") when the survey recorded multibeam, else the DVL track
    pair_source: str = "auto"
    # outer loop
    outer_max_iterations: int = 200
    outer_tolerance: float = 1e-12
    gradient_max_iterations: int = 20000
    heading_start: str = "loop"  # "loop": constant rate from loop closure; "zeros"
    # loop closure from the DVL track ("track" pair source)
    loop_rate_bound_rad_s: float = 1e-3  # the peak measured iceberg yaw rate
    loop_rate_grid: int = 201
    loop_early_fraction: float = 0.3
    loop_late_fraction: float = 0.3
    loop_pair_distance_m: float = 10.0
    loop_cap_m: float = 20.0
    loop_max_pairs: int = 2000
    loop_heading_model: str = "constant"  # "track" pairing heading: "constant" or "quadratic" rate
    # weighting="sigma": re-estimate the σ's of A1 and A2 that the config leaves None from the
    # residuals of the previous fit, this many times (variance-component estimation)
    variance_iterations: int = 0
    loop_refine_iterations: int = 1  # "track": re-pair on the DVL track under the fitted heading, refit
    # uncertainty (estimator.uncertainty): sounding, position and heading covariances in the Estimate
    covariance: bool = True
    # > 0: the covariance by linearised sampling of the sensors' noise model, this many draws
    # (estimator.uncertainty.sampled_covariance: honours correlated DVL and INS noise); 0: analytic
    covariance_samples: int = 0
    # weighting="sigma": account for time-correlated noise (see estimator.weights): inflate the σ of
    # rows that share one noise draw (DVL noise blocks; INS residual correlation time)
    correlated_noise: bool = False
    # DVL screening before the fit (estimator.dvl_screen): velocity outliers flagged and replaced by
    # the local median in Eq. 10's integral, dropouts bridged; sentinel and duplicate pings are
    # always left out (survey.dvl.ping_flags)
    dvl_screen: bool = True
    # robust loss on the DVL objectives (A2, A3) and the loop pairs (A4) by IRLS (estimator.robust)
    robust_loss: str = "linear"
    robust_iterations: int = 8
    robust_objectives: tuple[str, ...] = ("A2", "A4")
    name: str = "custom"

    def __post_init__(self) -> None:
        if isinstance(self.robust_objectives, list | str):
            object.__setattr__(self, "robust_objectives", tuple([self.robust_objectives] if isinstance(
                self.robust_objectives, str) else self.robust_objectives))
        for obj in self.robust_objectives:
            if obj not in ("A2", "A3", "A4"):
                _bad("robust_objectives", self.robust_objectives,
                     f"unknown objective {obj!r}; robust losses apply to 'A2', 'A3', 'A4'")
        if isinstance(self.objectives, list | str):
            object.__setattr__(self, "objectives", tuple([self.objectives] if isinstance(
                self.objectives, str) else self.objectives))
        for name in ("position_elements", "position_degree", "heading_elements", "heading_degree",
                     "outer_max_iterations", "gradient_max_iterations", "loop_rate_grid",
                     "loop_max_pairs"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                _bad(name, value, "must be an integer >= 1")
        if not isinstance(self.variance_iterations, int) or self.variance_iterations < 0:
            _bad("variance_iterations", self.variance_iterations, "must be an integer >= 0")
        if not isinstance(self.loop_refine_iterations, int) or self.loop_refine_iterations < 0:
            _bad("loop_refine_iterations", self.loop_refine_iterations, "must be an integer >= 0")
        if self.loop_rate_grid < 3:
            _bad("loop_rate_grid", self.loop_rate_grid, "must be >= 3")
        if not _is_number(self.sounding_interval_s) or self.sounding_interval_s < 0:
            _bad("sounding_interval_s", self.sounding_interval_s,
                 "must be a finite number >= 0 (0: every DVL ping is a sounding)")
        if not isinstance(self.covariance_samples, int) or self.covariance_samples < 0 \
                or self.covariance_samples == 1:
            _bad("covariance_samples", self.covariance_samples, "must be 0 (analytic) or an integer >= 2")
        if not isinstance(self.robust_iterations, int) or self.robust_iterations < 1:
            _bad("robust_iterations", self.robust_iterations, "must be an integer >= 1")
        for name in ("covariance", "correlated_noise", "dvl_screen"):
            if not isinstance(getattr(self, name), bool):
                _bad(name, getattr(self, name), "must be true or false")
        positive = ["mu2", "mu3", "mu4", "mu5", "outer_tolerance",
                    "loop_rate_bound_rad_s", "loop_pair_distance_m", "loop_cap_m"]
        for name in positive:
            value = getattr(self, name)
            if not _is_number(value) or not value > 0:
                _bad(name, value, "must be a finite number > 0")
        for name in ("sigma_position_m", "sigma_velocity_m_s", "sigma_displacement_fraction",
                     "sigma_loop_m", "sigma_loop_along_m", "sigma_center_m"):
            value = getattr(self, name)
            if value is not None and (not _is_number(value) or not value > 0):
                _bad(name, value, "must be None (derived from the survey) or a finite number > 0")
        for name in ("loop_early_fraction", "loop_late_fraction"):
            value = getattr(self, name)
            if not _is_number(value) or not 0 < value < 1:
                _bad(name, value, "must be a fraction in (0, 1)")
        for name, choices in _CHOICES.items():
            if getattr(self, name) not in choices:
                _bad(name, getattr(self, name), f"unknown option; expected one of {list(choices)}")
        if self.loop_heading_model not in ("constant", "quadratic"):
            _bad("loop_heading_model", self.loop_heading_model,
                 "unknown option; expected 'constant' or 'quadratic'")
        if self.heading_start not in ("loop", "zeros"):
            _bad("heading_start", self.heading_start, "unknown option; expected 'loop' or 'zeros'")
        if not self.objectives or len(set(self.objectives)) != len(self.objectives):
            _bad("objectives", self.objectives, "must be a non-empty tuple without repeats")
        for obj in self.objectives:
            if obj not in OBJECTIVES:
                _bad("objectives", self.objectives, f"unknown objective {obj!r}; expected {OBJECTIVES}")
        if "A1" not in self.objectives:
            _bad("objectives", self.objectives, "A1 (inertial positions, Eq. 12) is required")

    def replace(self, **overrides: Any) -> FitConfig:
        """A copy with fields replaced by name; unknown names raise :class:`EstimatorError`."""
        known = {f.name for f in dataclasses.fields(self)}
        for key, value in overrides.items():
            if key not in known:
                raise EstimatorError(f"FitConfig has no field {key!r} (= {value!r}); fields are "
                                     f"{sorted(known)}")
        return dataclasses.replace(self, **overrides)

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["objectives"] = list(self.objectives)
        out["robust_objectives"] = list(self.robust_objectives)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FitConfig:
        data = dict(data)
        for key in ("objectives", "robust_objectives"):
            if key in data:
                data[key] = tuple(data[key])
        return cls().replace(**data)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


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
                FitConfig(name="matched", weighting="sigma", variance_iterations=2)),
    "full": ("full rate: every DVL ping a sounding, weights 1/sigma^2 from the sensors, the sigma of "
             "rows sharing one noise draw inflated (DVL noise blocks, INS residual correlation time), "
             "INS sigmas by variance components, covariance sampled from the sensors' noise model",
             FitConfig(name="full", sounding_interval_s=0.0, weighting="sigma", variance_iterations=2,
                       correlated_noise=True, covariance_samples=200)),
}


def list_methods() -> dict[str, str]:
    """Preset names and one-line descriptions."""
    return {name: doc for name, (doc, _) in _PRESETS.items()}


def method_preset(name: str) -> FitConfig:
    """The named preset (see :func:`list_methods`)."""
    if name not in _PRESETS:
        raise EstimatorError(f"unknown method {name!r}; methods are {list(_PRESETS)}")
    return _PRESETS[name][1]
