"""The ``auto`` method: the position and heading splines chosen from the survey's data alone.

The paper's 4 + 4 cubic elements suit its own 38-min loop at a few deg/h; a longer mission, or an
iceberg turning faster or unevenly, needs more, and too many let the position spline x_b(t) trade
with the heading ψ(t) (a rotation of the vehicle's point about the iceberg is locally a translation),
so that the heading, and with it the map, is poorly determined. ``auto`` chooses the element counts
(Eqs. 2–5, cubic) by the score, in metres,

    score = √( h² + s² ),

- h, the **held-out DVL displacements** (:mod:`estimator.auto_cv`): blocks of the A3 rows are left
  out in turn, and h is the RMS by which the rest of the data, through the candidate's motion
  splines, mispredicts the displacement the DVL measured over each block. It sees a spline too stiff
  to follow the motion (bias), but not a map mode that every row fits equally well;
- s, the **stated map RMS**: √(mean_i trace Σ_i) over the soundings' 2 × 2 shape covariances Σ_i
  (rigid gauge removed; the analytic covariance, :mod:`estimator.uncertainty`). It sees exactly those
  modes: with too many position elements x_b(t) trades with ψ(t) and the map's shape is poorly
  determined (variance), which no held-out residual can show, since the trade fits every row.

Measured during development (truth used only to evaluate; ``docs/method.md``, "The auto method"):
h alone runs to the most flexible candidates and s alone to the stiffest; together they track the
map error on the paper's and faster-turning scenarios.

Each candidate is a cheap fit: a sounding every ``auto.selection_interval_s``, the analytic covariance,
weights 1/σ² (the DVL's as the survey states them, the INS's by ``weights.variance_iterations`` passes
of variance components); its held-out refits keep those σ's and its loop pairs. The candidates scale
with the mission: element counts 2, 3, 4, 6, 9, … (ratio ``auto.growth``) up to the mission's duration
over ``auto.min_span_s``. The search is coordinate descent over that grid (heading counts, then position
counts, until neither moves; heading first, since position elements can absorb a heading misfit that
neither h nor s sees), each one-dimensional sweep from the current count up (then, if nothing there was
lower, down) until ``auto.patience`` candidates in a row do not lower the score. Then one final fit with
the chosen splines and the config's own uncertainty (``auto`` preset: sampled); with ``auto.full_rate``
``"always"`` at every DVL ping (``weights.correlated_noise``, as ``full``), with ``"select"`` at both
rates, keeping the one whose score is lower.

The choices and every candidate's score go into ``estimate.diagnostics["auto"]``. Nothing but the
survey and the fit is read; never the truth.

What the fits share, with the same numbers as fitting each alone: one pair search per set of
soundings (the fits of one ``fit()`` call share it through :mod:`estimator.fit_memo`: the pairs
depend on the soundings and ``config.pairs``, not on a candidate's splines or σ's), where the some
60 fits of a selection (3 variance passes per candidate) would each repeat it; the held-out
refits take the candidate's pairs without the ``"given"`` source's closing-rate search, whose rate
only starts an outer loop they start from the candidate's heading; and the final fit, the chosen
candidate but for its uncertainty, runs only its last variance pass (:meth:`Scorer.final_fit`).

This module does not import :mod:`estimator.fit` (which calls it); the fit hands it its own one-fit
function ``fit_once(survey, config, pairs, heading, pair_source) -> (Estimate, report)`` and its
``prepare(survey, config, pairs, pair_source) -> Prepared``.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from estimator.auto_cv import held_out_displacement_rms_m
from estimator.config import FitConfig
from estimator.errors import EstimatorError
from estimator.io import Survey
from estimator.pairs.types import LoopPairs

# fit_once(survey, config, pairs, heading, pair_source) -> (Estimate, pair report);
# prepare(survey, config, pairs, pair_source) -> estimator.fit.Prepared
FitOnce = Callable[..., tuple[Any, Any]]
Prepare = Callable[..., Any]


def element_ladder(duration_s: float, min_span_s: float, growth: float) -> list[int]:
    """Candidate element counts 2, 3, … (each ≥ the last + 1, about ``growth`` times it), ending at
    the largest, ``duration_s / min_span_s`` rounded down (at least [2])."""
    if not np.isfinite(duration_s) or duration_s <= 0:
        raise EstimatorError(f"auto: the mission's duration {duration_s!r} s must be a finite number > 0")
    top = max(2, int(duration_s // min_span_s))
    ladder, n = [], 2
    while n < top:
        ladder.append(n)
        n = max(n + 1, round(n * growth))
    return [*ladder, top]


def stated_map_rms_m(estimate) -> float:
    """√(mean trace) of the soundings' shape covariances (m): the fit's own statement of its map
    error, rigid gauge removed; inf when the fit has none."""
    cov = estimate.sounding_shape_cov_b_m2
    if cov is None:
        return float("inf")
    value = float(np.sqrt(np.mean(np.trace(cov, axis1=1, axis2=2))))
    return value if np.isfinite(value) else float("inf")


def candidate_key(config: FitConfig) -> tuple[int, int, float]:
    """What tells the selection's candidates apart: (position, heading elements, sounding interval)."""
    return config.position_elements, config.heading_elements, config.sounding_interval_s


def held_out_pairs(pairs: np.ndarray):
    """The pair source of a candidate's held-out refits: the candidate's own pairs (k, j, α), as the
    ``"given"`` source returns them but without its closing rate (and the gaps on that rate's track):
    the refits start from the candidate's heading, so that rate, the outer loop's start, goes unused."""
    k, j, alpha = pairs[:, 0].astype(int), pairs[:, 1].astype(int), pairs[:, 2]

    def source(survey, obs, config, given):
        loop = LoopPairs(k=k, j=j, alpha=alpha, distance_m=np.full(k.size, np.nan), rate_rad_s=float("nan"),
                         source="given")
        return loop, None
    return source


@dataclass
class Scorer:
    """Fits and scores candidates, each (config) once: √(held-out² + stated²) (module docstring)."""

    survey: Survey
    fit_once: FitOnce
    prepare: Prepare
    pairs: Any
    heading: Any
    pair_source: Any
    folds: int
    block_s: float
    scores: dict[tuple[int, int, float], float] = field(default_factory=dict)
    rows: list[dict[str, Any]] = field(default_factory=list)
    sigmas: dict[tuple[int, int, float], dict[str, float]] = field(default_factory=dict)

    def fit_and_score(self, config: FitConfig) -> tuple[float, Any]:
        """The candidate fit of ``config`` and its score (m; inf if it cannot be fitted)."""
        start = time.perf_counter()
        key = candidate_key(config)
        row: dict[str, Any] = {"position_elements": key[0], "heading_elements": key[1],
                               "sounding_interval_s": key[2]}
        est, value = None, float("inf")
        try:
            est, _ = self.fit_once(self.survey, config, self.pairs, self.heading, self.pair_source)
            held_out, row["blocks"] = self._held_out(config, est)
            stated = stated_map_rms_m(est)
            value = float(np.hypot(held_out, stated))
            row.update(held_out_m=held_out, stated_m=stated,
                       sigma_position_m=est.diagnostics["sigmas"].get("sigma_position_m"))
            self.sigmas[key] = est.diagnostics["sigmas"]
        except EstimatorError as exc:        # e.g. a knot span without soundings: not a candidate
            row["error"] = str(exc)
        row.update(score_m=value, seconds=time.perf_counter() - start)
        self.scores[key] = value
        self.rows.append(row)
        return value, est

    def score(self, config: FitConfig) -> float:
        key = candidate_key(config)
        return self.scores[key] if key in self.scores else self.fit_and_score(config)[0]

    def final_fit(self, config: FitConfig, scored: FitConfig):
        """The fit of ``config``, a candidate's splines with the config's own uncertainty; ``scored``:
        that candidate as it was scored. When the two differ in nothing but their uncertainty, every
        variance pass but the last is the one the candidate ran (no pass before the last reads the
        uncertainty), so only the last is run, at the σ's the passes before it gave, as the variance
        components (:func:`estimator.fit._fit_variance_components`) would run it: the same config,
        the same numbers, a third of the work. (Not with ``weights.correlated_noise``: its last pass
        also takes the DVL correlation time of the one before.)"""
        w = config.weights
        sig = self.sigmas.get(candidate_key(scored), {})
        # the σ's the variance components set for the last pass (those the config leaves None)
        names = [name for name, given in (("sigma_position_m", w.sigma_position_m is None),
                                          ("sigma_velocity_m_s", w.sigma_velocity_m_s is None
                                           and "A2" in config.objectives)) if given]
        if (w.scheme != "sigma" or w.variance_iterations == 0 or w.correlated_noise
                or any(name not in sig for name in names)
                or dataclasses.replace(config, uncertainty=scored.uncertainty) != scored):
            return self.fit_once(self.survey, config, self.pairs, self.heading, self.pair_source)
        last = config.replace(**{"weights.variance_iterations": 0},
                              **{f"weights.{name}": sig[name] for name in names})
        est, report = self.fit_once(self.survey, last, self.pairs, self.heading, self.pair_source)
        est.diagnostics["variance_iterations"] = w.variance_iterations
        return est, report

    def _held_out(self, config: FitConfig, est) -> tuple[float, int]:
        sig = est.diagnostics["sigmas"]
        fixed = config.replace(**{"weights.variance_iterations": 0, "uncertainty.covariance": False,
                                  "weights.sigma_position_m": sig["sigma_position_m"],
                                  "weights.sigma_velocity_m_s": sig["sigma_velocity_m_s"]})
        if est.pairs.shape[0]:     # the candidate's own pairs
            prepared = self.prepare(self.survey, fixed, None, held_out_pairs(est.pairs))
        else:
            prepared = self.prepare(self.survey, fixed, self.pairs, self.pair_source)
        heading_ping = None
        if self.heading is not None:          # the heading given at every ping, as the fit uses it
            t_h, psi_h, rate_h = (np.asarray(a, dtype=np.float64) for a in self.heading)
            t = prepared.obs.t_ping_s
            heading_ping = (np.interp(t, t_h, psi_h), np.interp(t, t_h, rate_h))
        return held_out_displacement_rms_m(prepared, fixed, est.heading_control_rad[1:], self.folds,
                                           self.block_s, heading_ping)

    def sweep(self, base: FitConfig, ladder: list[int], patience: int, current: tuple[int, int],
              axis: int) -> int:
        """The count along ``axis`` (0: position, 1: heading) with the lowest score, the other count
        fixed at ``current``'s: from ``current`` up the ladder, then (if that found nothing lower)
        down, each way until ``patience`` candidates in a row score no lower."""
        def at(i: int) -> FitConfig:
            pe, he = (ladder[i], current[1]) if axis == 0 else (current[0], ladder[i])
            return base.replace(position_elements=pe, heading_elements=he)

        start = best = ladder.index(current[axis])
        best_score = self.score(at(best))
        for step in (1, -1):
            i, worse = start + step, 0
            while 0 <= i < len(ladder) and worse < patience:
                value = self.score(at(i))
                if value < best_score:
                    best, best_score, worse = i, value, 0
                else:
                    worse += 1
                i += step
            if best != start:
                break
        return ladder[best]


def fit_auto(survey: Survey, config: FitConfig, pairs, heading, pair_source, fit_once: FitOnce,
             prepare: Prepare):
    """Choose the splines (see the module's docstring), then fit with them; returns
    ``(estimate, pair report)`` with ``estimate.diagnostics["auto"]``."""
    start = time.perf_counter()
    auto = config.auto
    if pairs is not None and (auto.full_rate != "never"
                              or config.sounding_interval_s != auto.selection_interval_s):
        raise EstimatorError(
            f"auto: given pairs index the soundings of one interval, but the selection fits a sounding every "
            f"auto.selection_interval_s = {auto.selection_interval_s} s and the final fit every "
            f"{config.sounding_interval_s} s (auto.full_rate = {auto.full_rate!r}); use equal intervals and "
            f"full_rate 'never', or a pair source (pairs.source)")
    t = np.asarray(survey.dvl.t_s, dtype=np.float64)
    duration = float(t[-1] - t[0]) if t.size else float("nan")
    ladder = element_ladder(duration, auto.min_span_s, auto.growth)
    off = config.replace(**{"auto.enabled": False})
    select = off.replace(sounding_interval_s=auto.selection_interval_s,
                         **{"weights.correlated_noise": False, "uncertainty.covariance": True,
                            "uncertainty.samples": 0})
    scorer = Scorer(survey, fit_once, prepare, pairs, heading, pair_source, auto.folds, auto.block_s)
    pe = he = ladder[0]
    for _ in range(len(ladder)):      # coordinate descent; each round moves or stops
        old = (pe, he)
        if heading is None:           # a given heading leaves nothing to choose for its spline
            he = scorer.sweep(select, ladder, auto.patience, (pe, he), axis=1)
        pe = scorer.sweep(select, ladder, auto.patience, (pe, he), axis=0)
        if (pe, he) == old:
            break
    chosen = {"position_elements": pe, "heading_elements": he}
    score = scorer.score(select.replace(**chosen))
    if not np.isfinite(score):
        raise EstimatorError(f"auto: no candidate spline could be fitted; the candidates' errors: "
                             f"{[r.get('error') for r in scorer.rows]}")
    final = off.replace(**chosen)
    rates = {"never": [final], "always": [], "select": [final]}[auto.full_rate]
    if auto.full_rate in ("always", "select"):
        rates.append(final.replace(sounding_interval_s=0.0, **{"weights.correlated_noise": True}))
    if len(rates) == 1:
        est, report = scorer.final_fit(rates[0], select.replace(**chosen))
        finals = {}
    else:   # the full-rate candidate is scored like the others, at its own soundings
        at_full = rates[1].replace(**{"uncertainty.covariance": True, "uncertainty.samples": 0})
        finals = {"selection interval": score, "every ping": scorer.score(at_full)}
        pick = rates[1] if finals["every ping"] < score else rates[0]
        est, report = scorer.final_fit(pick, select.replace(**chosen) if pick is rates[0] else at_full)
    rate = {"sounding_interval_s": est.config.sounding_interval_s,
            "weights.correlated_noise": est.config.weights.correlated_noise}
    est = dataclasses.replace(est, config=config.replace(**chosen, **rate))
    est.diagnostics["auto"] = {
        "criterion": "hypot(held-out DVL displacement RMS, stated map RMS) (m)",
        "duration_s": duration, "ladder": ladder, "folds": auto.folds, "block_s": auto.block_s,
        "candidates": scorer.rows, **chosen, "score_m": score,
        "final_rate": "every ping" if rate["sounding_interval_s"] == 0.0 else "selection interval",
        "final_scores_m": finals,
        "selection_seconds": time.perf_counter() - start - est.diagnostics.get("fit_seconds", 0.0),
    }
    est.diagnostics["fit_seconds"] = time.perf_counter() - start
    return est, report
