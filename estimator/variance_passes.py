"""Variance-component passes (``weights.variance_iterations``) and what one pass hands the next.

A pass before the last (and the pilot fit of ``weights.correlated_noise``) is read for its costs, its
row σ's and its DVL noise correlation time only; :class:`PassSummary` carries exactly those, from
the inner solution the heading search ends on, so such a pass builds no Estimate (the map, its
heading, its diagnostics: the condition estimate's solves, the loop gaps) that the next pass would
throw away. Its heading searches stop at ``estimator.fit.LOOSE_TOLERANCE`` (1e-8 relative: a cost
that close to its minimum moves the next pass's σ̂ by ~5e-9 relative), its inner solution goes
without the refinement step (< 1e-14 of the cost), and the correlation time is measured only when a
pass with ``weights.correlated_noise`` reads it. The last pass is an ordinary fit.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from estimator.config import FitConfig
from estimator.errors import EstimatorError
from estimator.uncertainty import dvl_noise_correlation_s


@dataclass(frozen=True, eq=False)
class PassSummary:
    """What a fit hands the next variance pass: the same fields an Estimate has for it."""

    n: int                              # soundings
    position_control_m: np.ndarray      # (N_x, 2)
    costs: dict[str, float]             # each objective's whitened cost (Eq. 1)
    diagnostics: dict                   # "sigmas" (the rows' σ's) and "dvl_correlation_s"

    @classmethod
    def of(cls, sol, obs, weights, heading_c: np.ndarray) -> PassSummary:
        """From the fit's refined inner solution ``sol`` (Eq. 17), its observations, row weights
        and heading control points: the checks an Estimate's construction makes, then the fields."""
        for name, value in (("sounding_b_m", sol.sounding_b_m), ("position control points",
                                                                 sol.control_points_m),
                            ("heading control points", heading_c)):
            if not np.all(np.isfinite(value)):
                raise EstimatorError(f"the fit produced a non-finite {name}; the problem is ill-posed")
        costs = {k: float(v) for k, v in sol.costs.items()}
        if not np.isfinite(sum(costs.values())):
            raise EstimatorError("the fit produced a non-finite cost")
        # the DVL noise's correlation time as residual_correlation_s(sol, obs)["dvl"] gives it, from
        # the A2 residuals alone (the summary keeps no more of the solution)
        a2 = sol.residual[sol.rows["A2"]].reshape(-1, 2) if "A2" in sol.rows else None
        t_s, ping_s = obs.t_s, obs.ping_interval_s
        return cls(n=obs.n, position_control_m=sol.control_points_m, costs=costs,
                   diagnostics=_Diagnostics(weights.sigmas, lambda: ping_s if a2 is None
                                            else dvl_noise_correlation_s(a2, t_s)))


class _Diagnostics(dict):
    """A summary's diagnostics: "sigmas", and "dvl_correlation_s" (s) measured when first read (by
    ``[...]``): only a pass before one with ``weights.correlated_noise``, and the pilot fit, read it."""

    def __init__(self, sigmas: dict, correlation: Callable[[], float]) -> None:
        super().__init__(sigmas=sigmas)
        self._correlation = correlation

    def __missing__(self, key: str):
        if key != "dvl_correlation_s":
            raise KeyError(key)
        self[key] = value = self._correlation()
        return value


FitOnce = Callable[..., tuple]      # estimator.fit._fit: (survey, config, pairs, heading, pair_source,
                                    # dvl_tau_s, summary=...) -> (Estimate or PassSummary, report)


def fit_variance_components(survey, config: FitConfig, pairs, start: float, heading, pair_source,
                            fit_once: FitOnce):
    """Variance-component estimation for the inertial objectives A1 and A2.

    The INS error after back-smoothing is smooth, and the part of it that the position spline can
    follow is absorbed by x_b(t) without harming the map (x̂ and ẋ̂ err consistently, Eqs. 6, 8).
    So the stated drift says little about the error A1 and A2 actually see. Each pass sets the σ of
    A1 (and A2) that the config leaves ``None`` to σ̂² = (residual sum of squares) / (rows − spline
    dof) of the previous fit, then refits: a simplified variance-component estimate (no redundancy
    numbers, a fixed number of passes, so not iterated to its fixed point). The DVL σ's stay as
    stated, since they come from the sensor's specification.

    The INS residuals are not white (the fit reports their integrated autocorrelation time as
    ``diagnostics["residual_correlation_s"]``). Inflating σ̂ by √(τ/Δt) to match the information of
    one row per correlation time was tried for the ``full`` preset and doubled its map error on the
    paper surveys (0.45 → 0.71 m, seeds 0–2), so σ̂ is used as estimated.
    """
    # the last pass computes the covariance. With weights.correlated_noise the first pass runs
    # without the inflation, and each later pass inflates by the DVL noise correlation time that the
    # previous pass's A2 residuals show (see estimator.fit._fit). Passes before the last hand on a
    # PassSummary, not an Estimate; the passes share one pair search, as they share the observations
    # and bases (estimator.fit_memo: the passes change only fields no pair source reads)
    base = config.replace(**{"weights.variance_iterations": 0, "uncertainty.covariance": False})
    correlated = config.weights.correlated_noise
    passes = config.weights.variance_iterations
    est, report = fit_once(survey, base.replace(**{"weights.correlated_noise": False}), pairs, heading,
                           pair_source, None, summary=passes > 0)
    n_rows = 2 * est.n
    dof = max(n_rows - 2 * est.position_control_m.shape[0], 1)
    for index in range(passes):
        sig = est.diagnostics["sigmas"]
        updates = {}
        if config.weights.sigma_position_m is None:
            updates["weights.sigma_position_m"] = float(sig["sigma_position_m"]
                                                        * np.sqrt(est.costs["A1"] / dof))
        if config.weights.sigma_velocity_m_s is None and "A2" in config.objectives:
            updates["weights.sigma_velocity_m_s"] = float(sig["sigma_velocity_m_s"]
                                                          * np.sqrt(est.costs["A2"] / max(n_rows, 1)))
        updates = {k: max(v, 1e-6) for k, v in updates.items()}
        last = index == passes - 1
        covariance = config.uncertainty.covariance if last else False
        tau = est.diagnostics["dvl_correlation_s"] if correlated else None
        est, report = fit_once(survey, base.replace(**updates, **{"uncertainty.covariance": covariance}),
                               pairs, heading, pair_source, tau, summary=not last)
    est.diagnostics["variance_iterations"] = passes
    est.diagnostics["fit_seconds"] = time.perf_counter() - start
    return dataclasses.replace(est, config=config), report
