"""``fit(survey, config) -> Estimate``: the whole method, Survey in, Estimate out.

1. Select soundings and derive x̂, ẋ̂ (Eqs. 6, 8) and the ping series for d̂ (Eq. 10).
2. Position and heading bases over exactly [t_1, t_n] (Eqs. 2–5); every knot span must hold soundings.
3. Loop-closure pairs (Eq. 15) from the configured pair source (:mod:`estimator.pairs.sources`),
   and a constant heading rate that closes the DVL track.
4. Row weights from μ's or σ's (Eq. 1).
5. Outer heading search (Section IV-I, Eq. 18) around the sparse inner solve (Eqs. 12–17).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from estimator import auto, calibration, fit_memo, inner, robust_inputs, uncertainty, variance_passes
from estimator.blas_threads import single_blas_thread
from estimator.config import FitConfig, method_preset
from estimator.errors import EstimatorError
from estimator.estimate import Estimate
from estimator.frames import rotate
from estimator.io import Survey
from estimator.observations import Observations
from estimator.outer import HeadingSearch, outer_search
from estimator.pairs import passes as several_loops
from estimator.pairs.closure import closure_objective
from estimator.pairs.tracks import sounding_track
from estimator.pairs.types import LoopPairs, PairSource, SourceReport
from estimator.preload import preload
from estimator.splines import SplineBasis
from estimator.weights import RowWeights, residual_correlation_s, row_weights, stated_noise_model

preload()   # numba's kernels, scipy.signal, the BLAS controller: paid here, not by the first fit


def resolve_config(config: str | FitConfig) -> FitConfig:
    if isinstance(config, FitConfig):
        return config
    if isinstance(config, str):
        return method_preset(config)
    raise EstimatorError(f"config = {config!r} must be a method name or a FitConfig")


def resolve_pair_source(config: FitConfig, survey: Survey, pairs=None) -> FitConfig:
    """``pairs.source="auto"``: multibeam alignment ("icp") when the survey recorded multibeam,
    else the DVL track ("track"). Given pairs always win."""
    if config.pairs.source != "auto" or pairs is not None:
        return config
    return config.replace(**{"pairs.source": "icp" if survey.multibeam is not None else "track"})


Fitted = tuple[Estimate, SourceReport | None]    # an Estimate and its pair source's report

# The relative cost reduction below which a heading search (Eq. 18) whose end the map is not built
# on stops: a variance pass before the last, a pilot fit (read for their costs, σ's and residuals'
# correlation time) and the search without loop closure (read for the DVL-only track it re-pairs
# on). Stopped there, a cost is within ~1e-8 relative of its minimum (the σ̂ of the next pass move by
# ~5e-9 relative) and the heading within ~1e-4 of its whitened error. Measured on the paper
# surveys (seeds 0–2) and typical seed 0 against search.tolerance everywhere: rms_warp_m moves by
# < 2e-5 m, the soundings by < 4e-5 m (auto on typical: 3.5e-4 m), paper and robust not at all,
# for ≈ 20 % fewer inner solves of matched, full and auto (the map's own search keeps 1e-12)
LOOSE_TOLERANCE = 1e-8


@dataclass(frozen=True, eq=False)
class Prepared:
    """Steps 1–4 of the fit (:func:`prepare`): what the heading search starts from."""

    obs: Observations               # the selected soundings and the DVL ping series (Eqs. 6, 8)
    pos_basis: SplineBasis          # position spline over [t_1, t_n] (Eqs. 2, 4)
    psi_basis: SplineBasis          # heading spline over [t_1, t_n] (Eqs. 3, 5)
    loop: LoopPairs | None          # the loop-closure pairs (Eq. 15); None: none found, A4 not used
    weights: RowWeights             # the rows' weights (Eq. 1)
    problem: inner.InnerProblem     # the inner least-squares problem (Eqs. 12–17)
    search: HeadingSearch           # the outer heading search over it (Eq. 18)
    warnings: tuple[str, ...]       # what the fit should report
    pair_report: SourceReport | None = None   # the pair source's report (None: no pairs)


def prepare(survey: Survey, config: FitConfig, pairs=None, pair_source: PairSource | None = None,
            dvl_correlation_s: float | None = None) -> Prepared:
    """Steps 1–4: observations, bases, pairs, the inner problem and the heading search.

    ``pair_source`` replaces the source ``config.pairs.source`` names (given ``pairs`` win).
    ``dvl_correlation_s``: the DVL noise's correlation time (s) that ``weights.correlated_noise``
    inflates by, estimated from an earlier fit's residuals (None: no inflation; see :func:`_fit`).
    Within one :func:`fit` steps 1–3 (observations, bases, pairs) and the search's ping-level
    operators are built by the first pass and shared by the later ones (:mod:`estimator.fit_memo`)."""
    config = resolve_pair_source(config, survey, pairs)
    shared = fit_memo.shared_parts(survey, config, pairs, pair_source)   # steps 1-3, once per fit
    obs, pos_basis, psi_basis, loop = shared.obs, shared.pos_basis, shared.psi_basis, shared.loop
    warnings = list(shared.warnings)
    from_track = loop is not None and loop.source.startswith("track")
    weights = row_weights(config, survey, obs, pairs_from_track=from_track,
                          dvl_correlation_s=dvl_correlation_s)
    warnings.extend(weights.warnings)
    problem = inner.InnerProblem(
        pos_ned_m=obs.pos_ned_m[:, :2], vel_ned_m_s=obs.vel_ned_m_s[:, :2],
        basis=shared.basis, dbasis=shared.dbasis,
        objectives=config.objectives, w1=weights.w1, w2=weights.w2, w3=weights.w3, w4=weights.w4,
        w5=weights.w5, **_pair_rows(loop, weights))
    search = fit_memo.heading_search(shared, problem, config.eq10)
    return Prepared(obs=obs, pos_basis=pos_basis, psi_basis=psi_basis, loop=loop, weights=weights,
                    problem=problem, search=search, warnings=tuple(warnings), pair_report=shared.report)


def fit(survey: Survey, config: str | FitConfig = "paper", *, pairs=None, heading=None,
        pair_source: PairSource | None = None) -> Estimate:
    """Fit ``survey`` with ``config`` (a method name from :func:`list_methods` or a FitConfig).

    ``pairs`` (p × 3: k, j, α over the selected soundings) replaces the loop-closure search.
    ``pair_source``: a pair source (:class:`~estimator.pairs.types.PairSource`, e.g.
    ``IcpPairSource(IcpPairsConfig(...))`` from :mod:`estimator.pairs.sources`) to use instead of
    the one ``config.pairs.source`` names; its report's diagnostics join the Estimate's.
    ``heading`` = (t_s, heading_rad, rate_rad_s) samples of a heading known from elsewhere (an
    iceberg-mounted compass; or the truth, for an accuracy floor) replaces the outer search: the map
    is the inner solution (Eq. 17) under that heading, interpolated linearly to the DVL pings.
    Raises :class:`EstimatorError` on bad input; never returns a non-finite map.
    """
    with single_blas_thread(), fit_memo.fit_scope():   # fit_memo: what the passes share, built once
        inputs = robust_inputs.prepare_survey(survey, resolve_config(config))   # config.robust
        est, report = _fit(inputs.survey, config, pairs, heading, pair_source)
    # the Estimate's times are on the survey's clock: it carries the survey's epoch
    return _with_report(inputs.annotate(dataclasses.replace(est, epoch_utc=survey.epoch_utc)), report)


def _with_report(est: Estimate, report: SourceReport | None) -> Estimate:
    """``est`` with the pair source's diagnostics and warnings added (last, after the fit's own)."""
    if report is not None:
        est.diagnostics.update(report.diagnostics())
        est.diagnostics.setdefault("warnings", []).extend(report.warnings)
    return est


def _fit(survey: Survey, config: str | FitConfig, pairs, heading, pair_source,
         dvl_tau_s: float | None = None, summary: bool = False) -> Fitted:
    """The fit; ``dvl_tau_s``: the DVL noise correlation time (s) for ``weights.correlated_noise``.
    ``summary``: a variance pass or pilot fit, which returns a :class:`~estimator.variance_passes.
    PassSummary` in place of the Estimate (with a heading search; a given heading still builds one).

    The survey states no correlation time of its DVL noise (a datasheet does not), so with
    ``weights.correlated_noise`` it is measured on the fit's own A2 residuals
    (:func:`estimator.uncertainty.dvl_noise_correlation_s`): by the previous pass of the variance
    components, or, with none, by a pilot fit without the inflation."""
    start = time.perf_counter()
    config = resolve_config(config)
    if not isinstance(survey, Survey):
        raise EstimatorError(f"survey must be an estimator.Survey, got {type(survey).__name__}")
    if config.auto.enabled:     # the auto method: the splines chosen from the data (estimator.auto)
        return auto.fit_auto(survey, config, pairs, heading, pair_source, _fit, prepare)
    config = resolve_pair_source(config, survey, pairs)
    sigma = config.weights.scheme == "sigma"
    if sigma and config.weights.variance_iterations > 0:
        return variance_passes.fit_variance_components(survey, config, pairs, start, heading,
                                                       pair_source, _fit)
    if sigma and config.weights.correlated_noise and dvl_tau_s is None:
        pilot, _ = _fit(survey, config.replace(**{"weights.correlated_noise": False,
                                                   "uncertainty.covariance": False}),
                        pairs, heading, pair_source, summary=True)
        dvl_tau_s = pilot.diagnostics["dvl_correlation_s"]
    if heading is not None:
        return _fit_known_heading(survey, config, pairs, heading, start, pair_source, dvl_tau_s)
    prep = prepare(survey, config, pairs, pair_source, dvl_correlation_s=dvl_tau_s)
    obs, pos_basis, psi_basis, loop = prep.obs, prep.pos_basis, prep.psi_basis, prep.loop
    weights, problem, search, warnings = prep.weights, prep.problem, prep.search, list(prep.warnings)
    # start: the constant-rate heading ψ = ω (t − t_1), exact in the spline via Greville abscissae
    rate0 = 0.0 if loop is None else loop.rate_rad_s
    if config.search.method == "gradient" or config.search.start == "zeros":
        c0 = np.zeros(search.n_free)
    else:
        c0 = rate0 * (psi_basis.greville_s()[1:] - obs.t_s[0])
    solves, refinements, notes = 0, 0, []
    # what a search's end is for sets how far it is converged (search.tolerance is the map's): a pass
    # read only for its costs and residuals (summary) and the search without loop closure (read only
    # for the track it re-pairs on) stop at LOOSE_TOLERANCE (see there)
    loose = config if config.search.method != "varpro" else \
        config.replace(**{"search.tolerance": max(config.search.tolerance, LOOSE_TOLERANCE)})
    search_config = loose if summary else config
    refine = (loop is not None and loop.source in several_loops.REPAIRED and "A4" in config.objectives
              and config.pairs.refine_iterations > 0)
    if refine and {"A2", "A3"} & set(config.objectives):
        # Pairs from a constant-rate track can be off when the rate varies. Fit the heading without
        # loop closure first; keep whichever heading's DVL-only track closes better (truth-free).
        free = dataclasses.replace(problem, objectives=tuple(o for o in config.objectives if o != "A4"))
        free_search = search.with_problem(free)
        free_result = outer_search(free_search, loose, c0)
        solves += free_result.inner_solves
        loop, problem, search, c_new = _repair(obs, config, loop, problem, search, free_result.c_free,
                                              weights)
        if c_new is not None:
            c0 = c_new
            notes.append("loop pairs from the track of the heading fitted without loop closure")
    result = outer_search(search, search_config, c0)
    solves += result.inner_solves
    for _ in range(config.pairs.refine_iterations if refine else 0):
        loop, problem, search, c_new = _repair(obs, config, loop, problem, search, result.c_free, weights)
        if c_new is None:
            break
        result = outer_search(search, search_config, c_new)
        solves += result.inner_solves
        refinements += 1
    calib = None
    if calibration.enabled(config):   # sensor calibration beside the heading (estimator.calibration)
        search, result, calib = calibration.calibrate(search, config, result, config.weights.scheme)
        solves, problem, obs = solves + result.inner_solves, search.problem, search.obs
    flags: dict[str, np.ndarray] = {}
    if config.robust.loss != "linear":
        problem, search, result, flags, irls_notes = _irls(obs, config, problem, search, result)
        solves += result.inner_solves
        notes.extend(irls_notes)
    result = dataclasses.replace(result, inner_solves=solves)
    if not result.converged:
        warnings.append(f"outer loop ({config.search.method}) did not converge: {result.message}")
    # a summary's costs and residuals go without the inner solve's refinement step (it moves the
    # cost by < 1e-14 relative: estimator.inner.solve), the map's with it
    sol, _ = search.evaluate(result.c_free, refine=not summary)
    heading_c = search.full(result.c_free)
    if summary:     # what the next variance pass reads: no Estimate (estimator.variance_passes)
        return variance_passes.PassSummary.of(sol, obs, weights, heading_c), prep.pair_report
    cov = None
    if config.uncertainty.covariance:
        if config.uncertainty.samples > 0:
            noise = stated_noise_model(survey, obs, sol, weights)
            cov = uncertainty.sampled_covariance(search, result.c_free, noise, config.uncertainty.samples)
        else:
            jac, dtheta = search.jacobian_and_dtheta(result.c_free)
            try:
                cov = uncertainty.fit_covariance(sol, jac, dtheta, psi_basis.n_basis, config.weights.scheme)
            except uncertainty.NoDegreesOfFreedom as exc:
                warnings.append(str(exc))
    est = _build_estimate(config, obs, pos_basis, psi_basis, heading_c, sol, loop, weights, result,
                          warnings, search, time.perf_counter() - start, cov)
    est.diagnostics["loop_refinements"] = refinements
    est.diagnostics["notes"] = notes
    calibration.record(est.diagnostics, calib)
    if flags:
        est.flags.update(flags)
        est.diagnostics["rejected"] = {name: int(np.count_nonzero(v)) for name, v in flags.items()
                                       if name.endswith("_rejected")}
    return est, prep.pair_report


# the median of a χ_d variable: robust scale of row norms of d-dimensional unit-σ residuals
_CHI_MEDIAN = {1: 0.6744897501960817, 2: 1.1774100225154747}


def _irls(obs, config: FitConfig, problem, search, result):
    """Robust losses on ``config.robust.objectives`` (of A2, A3: DVL; A4: loop pairs; by default A2
    and A4) by iteratively reweighted least squares.

    Each pass takes the rows' residuals whitened by their base weights, divides them by a robust
    scale (the median row norm over that of a χ_d of unit σ: the σ's may be only relative), sets
    per-row weights w(‖z‖) of ``config.robust.loss`` (:mod:`estimator.robust`) and refits the
    heading from the last one. It stops when no weight moves by more than 1e-3, or after
    ``robust.iterations`` passes. Returns the reweighted problem and search, the result, the flags
    (robust weights and the rows the loss rejects, kept in the Estimate) and notes.
    """
    from estimator import robust

    base = problem
    base_whiten = problem.pair_whiten
    if base_whiten is None and problem.pair_k.size:
        base_whiten = np.broadcast_to(np.sqrt(problem.w4) * np.eye(2), (problem.pair_k.size, 2, 2))
    omega = {name: None for name in config.robust.objectives}
    solves, notes, c_free = 0, [], result.c_free
    dims = {"A2": 2, "A3": 2, "A4": 1 if (base.pair_whiten is not None and problem.pair_k.size and
                                          np.linalg.matrix_rank(base.pair_whiten[0]) == 1) else 2}
    flags: dict[str, np.ndarray] = {}
    passes = 0
    for passes in range(1, config.robust.iterations + 1):  # noqa: B007 - reported below
        sol, _ = search.evaluate(c_free)
        moved = 0.0
        for name in omega:
            if name not in sol.rows:
                continue
            z = sol.residual[sol.rows[name]].reshape(-1, 2)
            if omega[name] is not None:                       # back to the base whitening
                z = z / np.sqrt(np.maximum(omega[name], 1e-300))[:, None]
            norms = robust.row_norms(z)
            scale = max(float(np.median(norms)) / _CHI_MEDIAN[dims[name]], 1e-12)
            new = robust.row_weights(z / scale, config.robust.loss)
            if omega[name] is not None:
                moved = max(moved, float(np.abs(new - omega[name]).max()))
            else:
                moved = np.inf
            omega[name] = new
            flags[f"{name}_robust_weight"] = new
            flags[f"{name}_rejected"] = robust.rejected_rows(z / scale, config.robust.loss)
        if moved <= 1e-3:
            break
        changes = {}
        if omega.get("A2") is not None:
            changes["w2"] = base.w2 * omega["A2"]
        if omega.get("A3") is not None:
            changes["w3"] = base.w3 * omega["A3"]
        if omega.get("A4") is not None and base_whiten is not None:
            changes["pair_whiten"] = base_whiten * np.sqrt(omega["A4"])[:, None, None]
        problem = dataclasses.replace(base, **changes)
        search = search.with_problem(problem)
        result = outer_search(search, config, c_free)
        solves += result.inner_solves
        c_free = result.c_free
    notes.append(f"robust loss {config.robust.loss}: {passes} IRLS passes")
    result = dataclasses.replace(result, inner_solves=solves)
    return problem, search, result, flags, notes


def _pair_rows(loop: LoopPairs | None, weights) -> dict:
    """The InnerProblem's A4 fields for ``loop``: pair indices, α and, when the loop weight is
    anisotropic, each pair's whitening built from the early track's direction at the pair."""
    if loop is None:
        empty = np.zeros(0, dtype=np.int64)
        return {"pair_k": empty, "pair_j": empty, "pair_alpha": np.zeros(0), "pair_whiten": None}
    whiten = None
    if loop.track_b_m is not None:
        whiten = weights.pair_whitening(loop.track_b_m[loop.j + 1] - loop.track_b_m[loop.j])
    return {"pair_k": loop.k, "pair_j": loop.j, "pair_alpha": loop.alpha, "pair_whiten": whiten}


def _repair(obs, config, loop, problem, search, c_free, weights):
    """Re-pair on the DVL-only track under heading ``c_free`` if it closes better than the current
    pairs' track; returns (loop, problem, search, c_free or None if nothing changed)."""
    c = search.full(c_free)
    points = sounding_track(obs, search.basis_ping @ c, search.dbasis_ping @ c, search.integrator)
    current = closure_objective(obs, config, loop.rate_rad_s, points=loop.track_b_m)
    if closure_objective(obs, config, loop.rate_rad_s, points=points) >= current:
        return loop, problem, search, None
    try:
        new = several_loops.repair(obs, config, loop, points)
    except EstimatorError:
        return loop, problem, search, None
    if new.k.size == loop.k.size and np.all(new.k == loop.k) and np.all(new.j == loop.j) \
            and np.allclose(new.alpha, loop.alpha, atol=1e-3):
        return loop, problem, search, None
    problem = dataclasses.replace(problem, **_pair_rows(new, weights))
    search = search.with_problem(problem)
    return new, problem, search, c_free


def _build_estimate(config, obs: Observations, pos_basis, psi_basis, heading_c, sol, loop, weights,
                    result, warnings, search, seconds, cov=None) -> Estimate:
    b = sol.sounding_b_m
    for name, value in (("sounding_b_m", b), ("position control points", sol.control_points_m),
                        ("heading control points", heading_c)):
        if not np.all(np.isfinite(value)):
            raise EstimatorError(f"the fit produced a non-finite {name}; the problem is ill-posed")
    sounding_b = np.column_stack([b, obs.pos_ned_m[:, 2]])
    psi = psi_basis.evaluate(heading_c, obs.t_s)
    x_b = search.problem.basis @ sol.control_points_m       # B(t_i) P: the problem's own basis
    veh_h = rotate(-psi, obs.vehicle_pos_ned_m[:, :2] - x_b)
    pairs = np.zeros((0, 3)) if loop is None else np.column_stack([loop.k, loop.j, loop.alpha])
    cond = inner.condition_estimate(sol)
    costs = {k: float(v) for k, v in sol.costs.items()}
    est = Estimate(
        config=config, t_s=obs.t_s, ping_index=obs.ping_index, sounding_b_m=sounding_b,
        position_knots_s=pos_basis.knots, position_degree=pos_basis.degree,
        position_control_m=sol.control_points_m, heading_knots_s=psi_basis.knots,
        heading_degree=psi_basis.degree, heading_control_rad=heading_c, costs=costs, pairs=pairs,
        vehicle_t_s=obs.t_s, vehicle_pos_b_m=np.column_stack([veh_h, obs.vehicle_pos_ned_m[:, 2]]),
        vehicle_yaw_b_rad=np.angle(np.exp(1j * (obs.vehicle_yaw_rad - psi))),
        diagnostics={},
        sounding_cov_b_m2=None if cov is None else cov.sounding_b_m2,
        sounding_shape_cov_b_m2=None if cov is None else cov.sounding_shape_b_m2,
        position_control_cov_m2=None if cov is None else cov.position_control_m2,
        heading_control_cov_rad2=None if cov is None else cov.heading_control_rad2,
    )
    gaps = est.loop_gaps_m()
    correlation = residual_correlation_s(sol, obs)
    est.diagnostics.update({
        "outer": config.search.method, "outer_iterations": result.iterations,
        "inner_solves": result.inner_solves,
        "converged": result.converged, "outer_message": result.message,
        "condition_estimate": cond, "warnings": list(warnings), "fit_seconds": seconds,
        "n_soundings": obs.n, "nav_distance_m": obs.distance_nav_m, "n_pairs": int(pairs.shape[0]),
        "loop_gap_rms_m": float(np.sqrt(np.mean(gaps**2))) if gaps.size else float("nan"),
        "loop_gap_max_m": float(gaps.max()) if gaps.size else float("nan"),
        "loop_rate_rad_s": None if loop is None else loop.rate_rad_s,
        "pair_source": None if loop is None else loop.source,
        "pair_record_index": (None if loop is None or loop.record_index is None
                              else loop.record_index.tolist()),
        "sigmas": weights.sigmas, "total_cost": est.total_cost, "screening": obs.screening,
        "residual_correlation_s": correlation,
        "dvl_correlation_s": correlation.get("dvl", obs.ping_interval_s),
        "dvl_correlation_inflation_s": weights.dvl_correlation_s,
    })
    if cov is not None:
        est.diagnostics["variance_factor"] = cov.variance_factor
        est.diagnostics["variance_factor_a_posteriori"] = cov.variance_factor_a_posteriori
        if cov.nees_quantiles is not None:     # the NEES spread of the sampled covariance's own draws
            est.diagnostics["nees_sampled"] = cov.nees_quantiles
    if not np.isfinite(est.total_cost):
        raise EstimatorError("the fit produced a non-finite cost")
    return est


def _fit_known_heading(survey: Survey, config: FitConfig, pairs, heading, start: float,
                       pair_source: PairSource | None = None, dvl_tau_s: float | None = None) -> Fitted:
    """The inner solution under a heading known at every ping (``fit(..., heading=...)``)."""
    try:
        t_h, psi_h, rate_h = (np.asarray(a, dtype=np.float64) for a in heading)
    except (TypeError, ValueError) as exc:
        raise EstimatorError("heading must be (t_s, heading_rad, rate_rad_s) arrays") from exc
    for name, value in (("heading t_s", t_h), ("heading_rad", psi_h), ("rate_rad_s", rate_h)):
        if value.ndim != 1 or value.size != t_h.size or value.size < 2:
            raise EstimatorError(f"{name} must be 1-D with one entry per heading sample (>= 2), "
                                 f"has shape {value.shape}")
        bad = ~np.isfinite(value)
        if bad.any():
            i = int(np.argmax(bad))
            raise EstimatorError(f"{name}[{i}] = {float(value[i])!r} is not finite")
    if (np.diff(t_h) <= 0).any():
        i = int(np.argmax(np.diff(t_h) <= 0)) + 1
        raise EstimatorError(f"heading t_s[{i}] = {t_h[i]!r} is not after t_s[{i - 1}] = {t_h[i - 1]!r}")
    prep = prepare(survey, config, pairs, pair_source, dvl_correlation_s=dvl_tau_s)
    obs, pos_basis, psi_basis, loop = prep.obs, prep.pos_basis, prep.psi_basis, prep.loop
    weights, problem, search, warnings = prep.weights, prep.problem, prep.search, list(prep.warnings)
    t = obs.t_ping_s
    if t[0] < t_h[0] or t[-1] > t_h[-1]:
        raise EstimatorError(f"heading samples span [{t_h[0]}, {t_h[-1]}] s, not the soundings' "
                             f"[{t[0]}, {t[-1]}] s")
    psi = np.interp(t, t_h, psi_h)
    rate = np.interp(t, t_h, rate_h)
    if loop is not None and loop.source.startswith("track"):       # pair on the track of this heading
        points = sounding_track(obs, psi, rate, search.integrator)
        try:
            new = several_loops.repair(obs, config, loop, points)
            loop = new
            problem = dataclasses.replace(problem, **_pair_rows(new, weights))
            search = search.with_problem(problem)
        except EstimatorError as exc:
            warnings.append(f"pairs on the known heading's track failed ({exc}); kept the first pairs")
    calib = None
    if calibration.enabled(config):
        search, calib = calibration.calibrate_known_heading(search, config, psi, rate, config.weights.scheme)
        obs = search.obs
    sol = search.evaluate_heading(psi, rate)
    # the Estimate's heading spline: least squares to the known heading at the pings (ψ(t_1) free)
    basis = psi_basis.values(t).toarray()
    heading_c = np.linalg.lstsq(basis, psi, rcond=None)[0]
    cov = None
    if config.uncertainty.covariance:
        try:
            cov = uncertainty.fit_covariance(sol, None, None, psi_basis.n_basis, config.weights.scheme)
        except uncertainty.NoDegreesOfFreedom as exc:
            warnings.append(str(exc))
    from estimator.outer import OuterResult

    result = OuterResult(c_free=heading_c[1:], iterations=0, inner_solves=1, converged=True,
                         message="heading given", seconds=0.0)
    est = _build_estimate(config, obs, pos_basis, psi_basis, heading_c, sol, loop, weights, result,
                          warnings, search, time.perf_counter() - start, cov)
    est.diagnostics["heading_source"] = "given"
    calibration.record(est.diagnostics, calib)
    return est, prep.pair_report
