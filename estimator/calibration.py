"""Sensor calibration inside the fit: the DVL scale factor, the DVL yaw misalignment and the INS
heading bias as estimated parameters beside the heading spline (``FitConfig.calibration``).

Frames as in :mod:`estimator.observations`: ``I`` NED (m), ``v`` vehicle FRD, ``b`` the iceberg's.
The parameters κ, each switched by its own ``calibration.*`` flag:

- ``dvl_scale`` k (dimensionless): the DVL reports (1 + k) × the true velocity (ranges unscaled),
  so the fit uses ``u_v = u_reported / (1 + k)``;
- ``dvl_yaw`` δ (rad): the DVL frame is yawed by δ about the vehicle's down axis from its stated
  mount, and reports in it: ``u_v = Rz(δ) u_reported``, ``r_v = Rz(δ) r_reported``;
- ``ins_heading_bias`` β (rad): the INS's recorded yaw is the true one + β:
  ``R_Iv = Rz(−β) R_Iv,recorded`` wherever the DVL's vectors are rotated into ``I`` (Eqs. 6, 8, 10).
  The INS's own position and velocity are used as recorded.

Under κ the ping-level vectors are rotated and scaled anew (:func:`calibrated_observations`) and Eqs.
6, 8 and 10 follow exactly. The fit (:func:`calibrate`) is a Gauss–Newton iteration on the joint
projected residual r(c, κ) of Eq. 18 (c: the free heading control points): its Jacobian is the
heading search's own variable-projection Jacobian ``[∂r/∂c]`` beside forward differences
``∂r/∂κ`` (each one inner solve at fixed c, with θ* re-solved, so also projected). Each step is
followed by a warm-started heading search. The white covariance of κ is σ₀² [(JᵀJ)⁻¹]_κκ with
J = [J_c, J_κ]: it carries the correlation of κ with the heading (σ₀² = 1 under σ weighting, else
the a-posteriori variance factor). The reported one is a Newey–West sandwich for residuals
correlated in time (:func:`correlated_covariance`), never smaller than the white one.

Observability (see docs/method.md, "Sensor calibration in the fit"): loop closure (A3 with A4) is
blind to all three: a scale or a rotation of every DVL step about the down axis scales or rotates a
closed track into a closed track. They are seen only through the INS and GPS (A1, A2), against the
position spline's freedom: in one loop, a scaled map with the iceberg translating by −k R(ψ) p(t)
(p the vehicle's path in b) fits A1 and A2 exactly but for the lever arm, so INS errors of that
shape alias into k. With a level vehicle δ and β rotate the same vectors by the same angle, so only
δ − β is observable (the fit warns when their correlation exceeds 0.99).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.integrate import cumulative_simpson, cumulative_trapezoid
from scipy.spatial.transform import Rotation

from estimator.errors import EstimatorError
from estimator.observations import Observations
from estimator.outer import HeadingSearch, OuterResult, outer_search
from estimator.uncertainty import integrated_correlation_s

NAMES = ("dvl_scale", "dvl_yaw", "ins_heading_bias")
UNITS = {"dvl_scale": "1", "dvl_yaw": "rad", "ins_heading_bias": "rad"}
# forward-difference steps of ∂r/∂κ: r is affine in the data, which are affine in 1/(1 + k), cos δ
# and sin δ, so the truncation error is O(h) relative: 1e-4 of the Gauss–Newton step
STEPS = {"dvl_scale": 1e-4, "dvl_yaw": 1e-4, "ins_heading_bias": 1e-4}
# a Gauss–Newton step below this fraction of every parameter's σ ends the iteration
STEP_TOLERANCE_SIGMA = 0.01
# |correlation| of two parameters above which the fit warns that only a combination is observable
CORRELATION_WARNING = 0.99


def enabled(config) -> tuple[str, ...]:
    """The calibration parameters ``config.calibration`` switches on, in :data:`NAMES` order."""
    return tuple(name for name in NAMES if getattr(config.calibration, name))


def _rz(angle_rad: float) -> Rotation:
    return Rotation.from_euler("z", angle_rad)


def calibrated_observations(obs: Observations, values: Mapping[str, float]) -> Observations:
    """``obs`` with Eqs. 6, 8 and the ping series of Eq. 10 recomputed under the calibration
    ``values`` (a mapping of :data:`NAMES` to k, δ rad, β rad; missing names are 0). Needs the
    ping-level inputs :func:`estimator.observations.build_observations` keeps."""
    for name, value in values.items():
        if name not in NAMES:
            raise EstimatorError(f"calibration parameter {name!r} is unknown; expected one of {NAMES}")
        if not np.isfinite(value):
            raise EstimatorError(f"calibration parameter {name} = {value!r} is not finite")
    if obs.vel_v_ping is None or obs.range_v_ping is None or obs.rot_iv_ping is None:
        raise EstimatorError("calibration needs the observations' ping-level DVL vectors and attitude")
    k = float(values.get("dvl_scale", 0.0))
    delta = float(values.get("dvl_yaw", 0.0))
    beta = float(values.get("ins_heading_bias", 0.0))
    if not 1.0 + k > 0:
        raise EstimatorError(f"calibration dvl_scale = {k!r} must be > -1")
    mount = _rz(delta)
    u_v = mount.apply(obs.vel_v_ping) / (1.0 + k)
    r_v = mount.apply(obs.range_v_ping)
    rot_iv = _rz(-beta) * obs.rot_iv_ping
    u_ned = rot_iv.apply(u_v)
    r_ned = rot_iv.apply(r_v)
    sel = obs.sel
    dv_cum = cumulative_simpson(-u_v, x=obs.t_ping_s, axis=0, initial=0.0)
    d_v = dv_cum[sel[1:]] - dv_cum[sel[:-1]]
    s_cum = cumulative_trapezoid(np.linalg.norm(u_v[:, :2], axis=1), x=obs.t_ping_s, initial=0.0)
    duration = float(obs.t_ping_s[-1] - obs.t_ping_s[0])
    return dataclasses.replace(
        obs,
        pos_ned_m=obs.vehicle_pos_ned_m + r_ned[sel],                       # Eq. 6
        vel_ned_m_s=obs.vehicle_vel_ned_m_s + u_ned[sel],                   # Eq. 8
        vehicle_yaw_rad=np.angle(np.exp(1j * (obs.vehicle_yaw_rad - beta))),
        neg_u_ned_ping=-u_ned[:, :2], range_ned_ping=r_ned[:, :2],
        literal_h=rot_iv[sel[:-1]].apply(d_v - r_v[sel[:-1]])[:, :2],
        distance_ice_m=np.diff(s_cum[sel]),
        mean_speed_m_s=float(s_cum[-1] / duration) if duration > 0 else 0.0,
    )


@dataclass(frozen=True)
class CalibrationResult:
    """The estimated calibration: ``values`` (p,) and their covariance ``cov`` (p, p), in the units
    of :data:`UNITS`, for ``names``; the Gauss–Newton iterations taken; the total cost (Eq. 1)
    before and after; warnings."""

    names: tuple[str, ...]
    values: np.ndarray
    cov: np.ndarray            # the larger of the sandwich and the white covariance, per parameter
    cov_white: np.ndarray      # σ₀² [(JᵀJ)⁻¹]_κκ: rows white at their weights
    bandwidth_s: float         # the sandwich's bandwidth (s)
    iterations: int
    cost_before: float
    cost_after: float
    converged: bool
    warnings: tuple[str, ...] = ()

    def value(self, name: str) -> float:
        return float(self.values[self.names.index(name)]) if name in self.names else 0.0

    def as_dict(self) -> dict[str, float]:
        return {name: float(v) for name, v in zip(self.names, self.values, strict=True)}

    def diagnostics(self) -> dict:
        """``{name: {"value", "sigma", "unit"}, ...}`` and the fit's record (correlation, costs)."""
        sigma = np.sqrt(np.maximum(np.diag(self.cov), 0.0))
        white = np.sqrt(np.maximum(np.diag(self.cov_white), 0.0))
        out: dict = {name: {"value": float(v), "sigma": float(s), "sigma_white": float(w),
                            "unit": UNITS[name]}
                     for name, v, s, w in zip(self.names, self.values, sigma, white, strict=True)}
        out["bandwidth_s"] = self.bandwidth_s
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = self.cov / np.outer(sigma, sigma)
        out["correlation"] = np.where(np.isfinite(corr), corr, 0.0).tolist()
        out["iterations"] = self.iterations
        out["converged"] = self.converged
        out["cost_before"] = self.cost_before
        out["cost_after"] = self.cost_after
        return out


def _variance_factor(search: HeadingSearch, r: np.ndarray, n_params: int, scheme: str) -> float:
    """σ₀²: 1 under σ weighting (the a-priori covariance), else r̂ᵀr̂ / (rows − unknowns)."""
    if scheme == "sigma":
        return 1.0
    dof = r.size - search.problem.n_unknowns - n_params
    return float(r @ r / dof) if dof > 0 else float("nan")


class _Calibrator:
    """The residual of Eq. 18 as a function of (c, κ) over one base search."""

    def __init__(self, search: HeadingSearch, names: tuple[str, ...]) -> None:
        self.base, self.names = search, names
        self.steps = np.array([STEPS[name] for name in names])
        self.solves = 0

    def search(self, kappa: np.ndarray) -> HeadingSearch:
        obs = calibrated_observations(self.base.obs, dict(zip(self.names, kappa, strict=True)))
        problem = dataclasses.replace(self.base.problem, pos_ned_m=obs.pos_ned_m[:, :2],
                                      vel_ned_m_s=obs.vel_ned_m_s[:, :2])
        other = self.base.with_problem(problem)
        other.obs = obs           # the heading basis, the integrator and Eq. 10's pattern are shared
        return other

    def residual(self, kappa: np.ndarray, c_free: np.ndarray | None, heading=None) -> np.ndarray:
        s = self.search(kappa)
        self.solves += 1
        if heading is not None:
            return s.evaluate_heading(*heading).residual
        return s.residual(c_free)

    def jacobian(self, kappa: np.ndarray, r: np.ndarray, c_free: np.ndarray | None, heading=None
                 ) -> np.ndarray:
        """∂r/∂κ (rows, p) by forward differences at a fixed heading from ``r``, the residual at κ."""
        cols = []
        for m, h in enumerate(self.steps):
            up = kappa.copy()
            up[m] += h
            cols.append((self.residual(up, c_free, heading) - r) / h)
        return np.column_stack(cols)


def _solve(jac: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Gauss–Newton step −(JᵀJ)⁺ Jᵀr and (JᵀJ)⁺, with the columns scaled to unit norm first (a
    pseudo-inverse: a direction the data do not see gets no step and an infinite σ is not faked)."""
    scale = np.linalg.norm(jac, axis=0)
    scale[scale == 0] = 1.0
    js = jac / scale
    inv = np.linalg.pinv(js.T @ js, rcond=1e-12, hermitian=True)
    step = -(inv @ (js.T @ r)) / scale
    return step, inv / np.outer(scale, scale)


def _warnings(names, cov) -> list[str]:
    out = []
    sigma = np.sqrt(np.maximum(np.diag(cov), 0.0))
    for a in range(len(names)):
        for b in range(a + 1, len(names)):
            if sigma[a] > 0 and sigma[b] > 0 and abs(cov[a, b] / (sigma[a] * sigma[b])) > CORRELATION_WARNING:
                out.append(f"calibration: {names[a]} and {names[b]} are correlated "
                           f"{cov[a, b] / (sigma[a] * sigma[b]):+.3f}: only a combination is observable")
    return out


def _row_soundings(rows: Mapping[str, slice], problem, n_rows: int) -> np.ndarray:
    """The sounding each whitened row belongs to (A1, A2: its sounding; A3: the interval's later
    sounding; A4: the pair's late sounding), −1 for the A5 gauge rows."""
    owner = np.full(n_rows, -1, dtype=np.int64)
    for name, sl in rows.items():
        count = (sl.stop - sl.start) // 2
        if name in ("A1", "A2"):
            index = np.arange(count)
        elif name == "A3":
            index = np.arange(1, count + 1)
        elif name == "A4":
            index = np.asarray(problem.pair_k, dtype=np.int64)[:count]
        else:
            continue
        owner[sl] = np.repeat(index, 2)
    return owner


def correlated_covariance(jac: np.ndarray, r: np.ndarray, owner: np.ndarray, t_s: np.ndarray,
                          n_params: int) -> tuple[np.ndarray, float]:
    """The sandwich (Newey–West) covariance of the last ``n_params`` parameters of the least-squares
    problem (J, r), for residuals correlated in time, and the bandwidth (s) it used.

    The fit's own covariance σ₀² (JᵀJ)⁻¹ assumes white rows at their weights. But κ is seen only
    through A1 and A2, whose residuals hold the INS error after back-smoothing: smooth, correlated
    over minutes. With the heading's columns projected out (J̃_κ = (I − J_c J_c⁺) J_κ), each
    sounding's score g_i = Σ_rows J̃_κᵀ r (its rows of A1–A4) is summed into a series along the
    soundings; its long-run covariance B = Σ_h w_h Σ_i g_i g_{i+h}ᵀ (Bartlett weights
    w_h = 1 − h/(L+1)) replaces σ₀² J̃ᵀJ̃ in (J̃ᵀJ̃)⁻¹ B (J̃ᵀJ̃)⁻¹. The bandwidth L is twice the
    largest integrated autocorrelation time of the score series
    (:func:`estimator.uncertainty.integrated_correlation_s`), at most half the soundings. White
    residuals give back the fit's own covariance, to sampling error."""
    jc, jk = jac[:, :-n_params], jac[:, -n_params:]
    if jc.shape[1]:
        jk = jk - jc @ np.linalg.lstsq(jc, jk, rcond=None)[0]
    n = t_s.size
    scores = np.zeros((n, n_params))
    keep = owner >= 0
    np.add.at(scores, owner[keep], jk[keep] * r[keep, None])
    interval = float(np.median(np.diff(t_s)))
    tau = max(integrated_correlation_s(scores[:, m], interval) for m in range(n_params))
    lags = int(min(np.ceil(2.0 * tau / interval), n // 2))
    b = scores.T @ scores
    for h in range(1, lags + 1):
        gamma = scores[h:].T @ scores[:-h]
        b += (1.0 - h / (lags + 1.0)) * (gamma + gamma.T)
    _, inv = _solve(jk, np.zeros(jk.shape[0]))
    return inv @ b @ inv, lags * interval


def calibrate(search: HeadingSearch, config, result: OuterResult, scheme: str
              ) -> tuple[HeadingSearch, OuterResult, CalibrationResult]:
    """Estimate the enabled calibration jointly with the heading, from the fitted ``result`` on
    ``search`` (κ = 0). Returns the search under the estimated κ (its observations calibrated), the
    heading search's result there (inner solves summed) and the :class:`CalibrationResult`."""
    names = enabled(config)
    cal = _Calibrator(search, names)
    kappa = np.zeros(len(names))
    c = np.asarray(result.c_free, dtype=np.float64)
    current, res = search, result
    cost0 = cost = current.cost(c)
    solves, converged, iterations = 0, False, 0

    def linearised(search_k, kappa_k, c_k):
        r_k = search_k.residual(c_k)
        return r_k, np.hstack([search_k.jacobian(c_k), cal.jacobian(kappa_k, r_k, c_k)])

    r, jac = linearised(current, kappa, c)
    p = len(names)
    for iterations in range(1, config.calibration.iterations + 1):  # noqa: B007 - reported
        step, inv = _solve(jac, r)
        sigma = np.sqrt(np.maximum(_variance_factor(current, r, p, scheme) * np.diag(inv)[-p:], 0.0))
        dk, dc = step[-p:], step[:-p]
        if np.all(np.abs(dk) <= STEP_TOLERANCE_SIGMA * np.maximum(sigma, 1e-300)):
            converged = True
            break
        accepted = False
        for fraction in (1.0, 0.5, 0.25):
            trial_kappa = kappa + fraction * dk
            trial = cal.search(trial_kappa)
            trial_res = outer_search(trial, config, c + fraction * dc)
            solves += trial_res.inner_solves
            trial_cost = trial.cost(trial_res.c_free)
            if trial_cost < cost:
                kappa, current, res, c, cost, accepted = trial_kappa, trial, trial_res, trial_res.c_free, \
                    trial_cost, True
                break
        if not accepted:
            converged = True          # no step lowers the cost: at the minimum to rounding
            break
        r, jac = linearised(current, kappa, c)
    # the covariance at the final point: J = [J_c, J_κ] (heading correlation included)
    sol = current.evaluate(c)[0]
    res = dataclasses.replace(res, inner_solves=solves + cal.solves)
    out = _result(names, kappa, current, sol, jac, scheme, iterations, cost0, cost, converged)
    return current, res, out


def _result(names, kappa, search, sol, jac, scheme, iterations, cost0, cost, converged
            ) -> CalibrationResult:
    """The :class:`CalibrationResult` at the final point: the white covariance σ₀² [(JᵀJ)⁻¹]_κκ and
    the sandwich one of :func:`correlated_covariance`."""
    p, r = len(names), sol.residual
    _, inv = _solve(jac, r)
    white = _variance_factor(search, r, p, scheme) * inv[-p:, -p:]
    owner = _row_soundings(sol.rows, search.problem, r.size)
    correlated, bandwidth = correlated_covariance(jac, r, owner, search.obs.t_s, p)
    with np.errstate(invalid="ignore", divide="ignore"):
        lift = np.sqrt(np.maximum(1.0, np.diag(white) / np.diag(correlated)))
    lift = np.where(np.isfinite(lift), lift, 1.0)
    return CalibrationResult(names=names, values=kappa, cov=lift[:, None] * correlated * lift[None, :],
                             cov_white=white,
                             bandwidth_s=bandwidth, iterations=iterations, cost_before=float(cost0),
                             cost_after=float(cost), converged=converged,
                             warnings=tuple(_warnings(names, white)))


def calibrate_known_heading(search: HeadingSearch, config, psi_ping_rad: np.ndarray,
                            rate_ping_rad_s: np.ndarray, scheme: str
                            ) -> tuple[HeadingSearch, CalibrationResult]:
    """The enabled calibration under a heading given at every ping (no heading search): Gauss–Newton
    on κ alone. Returns the search under the estimated κ and the :class:`CalibrationResult`."""
    names = enabled(config)
    cal = _Calibrator(search, names)
    heading = (psi_ping_rad, rate_ping_rad_s)
    kappa = np.zeros(len(names))
    r = cal.residual(kappa, None, heading)
    cost0 = cost = float(r @ r)
    converged, iterations = False, 0
    jac = cal.jacobian(kappa, r, None, heading)
    for iterations in range(1, config.calibration.iterations + 1):  # noqa: B007 - reported
        step, inv = _solve(jac, r)
        sigma = np.sqrt(np.maximum(_variance_factor(search, r, len(names), scheme) * np.diag(inv), 0.0))
        if np.all(np.abs(step) <= STEP_TOLERANCE_SIGMA * np.maximum(sigma, 1e-300)):
            converged = True
            break
        trial = kappa + step
        r_new = cal.residual(trial, None, heading)
        if float(r_new @ r_new) >= cost:
            converged = True
            break
        kappa, r, cost = trial, r_new, float(r_new @ r_new)
        jac = cal.jacobian(kappa, r, None, heading)
    final = cal.search(kappa)
    sol = final.evaluate_heading(psi_ping_rad, rate_ping_rad_s)
    out = _result(names, kappa, final, sol, jac, scheme, iterations, cost0, cost, converged)
    return final, out


def record(diagnostics: dict, result: CalibrationResult | None) -> None:
    """Put ``result`` into an Estimate's ``diagnostics["calibration"]`` and its warnings into
    ``diagnostics["warnings"]``; nothing when calibration was off (``result`` None)."""
    if result is None:
        return
    diagnostics["calibration"] = result.diagnostics()
    diagnostics.setdefault("warnings", []).extend(result.warnings)
