"""Row weights of the multi-objective cost (Eq. 1), from μ's or from σ's.

With ``weights.scheme="mu"`` (the paper): A1 rows weigh 1, A2..A5 rows weigh μ2..μ5.
With ``weights.scheme="sigma"``: every row weighs 1/σ², so that μ_k = σ_1²/σ_k² (Eq. 1 read as a
weighted least-squares problem). A σ left ``None`` in the config is derived here from the survey's
stated sensor noise (``survey.nav.drift_fraction``, ``survey.dvl.stated_sigmas()``):

- **A1, σ_position_m** (Eq. 6/12). The soundings' inertial positions inherit the INS error. After the
  GPS fixes at both ends and linear back-smoothing, that error is a bridge: zero at the fixes, largest
  mid-mission, smooth, of the order of ``drift_fraction × L`` where L is the vehicle's distance
  travelled (INS). We take σ_1 = drift_fraction × L / 4 (≈ 30 m for the paper's survey: 3.5 % of
  ≈ 3.4 km / 4). It is smooth, not white, so part of it is absorbed by the position spline; the σ
  only sets the relative trust. Range noise (cm) is negligible beside it.
- **A2, σ_velocity_m_s** (Eq. 8/13). The INS velocity error is what makes the position drift:
  ≈ drift_fraction × the vehicle's speed (0.035 × 1.5 ≈ 0.05 m/s). The DVL velocity noise adds to it:
  for the ``paper`` noise model a velocity error of displacement_noise_fraction × the speed over the
  ice, for the ``physical`` model the white per-ping noise velocity_noise_m_s and the scale factor
  error × speed. σ_2 is the root sum of squares.
- **A3, per-interval σ** (Eq. 10/14): σ_i = fraction × (ice-relative distance travelled in interval
  i), with fraction = displacement_noise_fraction (paper model) or scale_factor_sigma (physical
  model), plus, for the physical model, the integrated white velocity noise
  velocity_noise_m_s × √(Δt_i × ping interval). Range noise is not in it: a sounding's range error
  moves b_i itself, and it enters A1 (Eq. 6) and both of b_i's A3 rows (Eq. 10's lever arms) exactly
  as that move does, so those rows stay consistent and the map point carries the error (the loop
  pairs of A4, which compare two soundings' ice, keep √2 × range_noise_m).
  A floor of 1 mm keeps every weight finite. With ``weights.correlated_noise`` (the ``full`` preset) a row
  of interval Δt shorter than the DVL noise's correlation time τ gets its DVL part × √(τ/Δt) (rows
  sharing one draw carry it once). The survey states no τ (no datasheet does; the simulator's
  ``noise_block_s`` is an internal it no longer writes, and a stated one is ignored): τ is measured
  on the fit's own A2 residuals (``dvl_correlation_s``, from
  :func:`estimator.uncertainty.dvl_noise_correlation_s`, passed in by ``estimator.fit``), for any
  noise model (white noise shows τ ≈ the ping interval, so nothing is inflated). An interval that
  bridges a DVL dropout adds the bridge's measured error (``obs.bridge_sigma_m``,
  :mod:`estimator.dvl_screen`) in quadrature; with μ weights μ3 is scaled by σ3² / (σ3² + σ_bridge²)
  instead.
- **A4, σ_loop_m** (Eq. 15), across the wall: the range noise of both soundings (√2 ×
  range_noise_m) and the chord error of the interpolation between early soundings, at least 5 cm.
  Along the wall (``weights.sigma_loop_along_m``): pairs found on the DVL-only track inherit their
  along-track placement from the DVL dead reckoning that A3 already holds, so that component gets
  no weight (σ = ∞); given or multibeam-aligned pairs are isotropic. Pairs found on the
  DVL-only dead-reckoned track (``pairs.source="track"``) are placed with that track's error, which
  accumulates over the loop: the root sum of squares of every interval's A3 σ (≈ 0.15 m × √228 ≈
  2.3 m for the paper's survey) is added in quadrature. Given or ICP pairs keep the floor.
- **A5, σ_center_m** (Eq. 16) is a gauge, not a noise: Σ b_i = 0 only picks the frame origin. We set
  σ_5 = 10 σ_1 √n, i.e. the paper's μ5 = 1e-2 relative to the A1 weight, per unit of the mean.

:func:`stated_noise_model` builds the noise the sampled covariance propagates from the same
statements, and :func:`residual_correlation_s` the correlation times the fit measures on its own
residuals (A1, A2, and the DVL noise's). Nothing here reads a realised draw or a simulator internal:
a survey's ``dvl.noise_block_s``, if stated, is ignored.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimator import gps_check, uncertainty
from estimator.config import FitConfig
from estimator.errors import EstimatorError
from estimator.io import Survey
from estimator.observations import Observations

_DEFAULT_DRIFT = 0.035
_DEFAULT_DISPLACEMENT_FRACTION = 0.01


@dataclass(frozen=True, eq=False)
class RowWeights:
    """Per-row weights (1/σ²) of each objective; ``w1``/``w2`` per sounding, ``w3`` per interval."""

    w1: np.ndarray
    w2: np.ndarray
    w3: np.ndarray
    w4: float
    w5: float
    sigmas: dict[str, float]
    warnings: tuple[str, ...] = ()
    w4_along: float | None = None  # weight along the early track; None → isotropic w4
    dvl_correlation_s: float | None = None  # the τ the DVL rows were inflated by (None: not inflated)

    def pair_whitening(self, tangent_b: np.ndarray) -> np.ndarray | None:
        """(p, 2, 2) square-root weights √w4 n nᵀ + √w4_along t tᵀ for pairs whose early track
        has unit tangents ``tangent_b`` (p, 2) in b; None when the loop weight is isotropic."""
        if self.w4_along is None:
            return None
        t = tangent_b / np.linalg.norm(tangent_b, axis=1, keepdims=True)
        nrm = np.stack([-t[:, 1], t[:, 0]], axis=1)
        return (np.sqrt(self.w4) * np.einsum("pi,pj->pij", nrm, nrm)
                + np.sqrt(self.w4_along) * np.einsum("pi,pj->pij", t, t))


def row_weights(config: FitConfig, survey: Survey, obs: Observations,
                pairs_from_track: bool = False, dvl_correlation_s: float | None = None) -> RowWeights:
    """Weights of every row of A1..A5 for ``config`` (see the module docstring).

    ``dvl_correlation_s``: the DVL noise's correlation time (s), measured on an earlier fit's A2
    residuals; used only with ``weights.correlated_noise`` (None there: no inflation)."""
    n = obs.n
    if config.weights.scheme == "mu":
        # pairs from the DVL-only track: only their across-wall component (see A4 below)
        # an interval bridging a DVL dropout: μ3 scaled by σ3² / (σ3² + σ_bridge²), σ3 the row's
        # stated DVL σ (fraction × distance), so the bridge loses weight by its measured error
        w3 = np.full(n - 1, config.weights.mu3)
        if obs.bridge_sigma_m is not None and np.any(obs.bridge_sigma_m > 0):
            frac = survey.dvl.displacement_noise_fraction or survey.dvl.scale_factor_sigma or \
                _DEFAULT_DISPLACEMENT_FRACTION
            s3 = np.maximum(frac * obs.distance_ice_m, 1e-3)
            w3 = w3 * s3**2 / (s3**2 + obs.bridge_sigma_m**2)
        return RowWeights(w1=np.ones(n), w2=np.full(n, config.weights.mu2), w3=w3,
                          w4=float(config.weights.mu4), w5=float(config.weights.mu5), sigmas={},
                          w4_along=0.0 if pairs_from_track and "A3" in config.objectives else None)
    warnings: list[str] = []
    stated = survey.dvl.stated_sigmas()
    drift = survey.nav.drift_fraction
    if drift is None or not drift > 0:
        warnings.append(f"nav.drift_fraction = {drift!r} not stated; assumed {_DEFAULT_DRIFT}")
        drift = _DEFAULT_DRIFT
    model = stated["noise_model"]
    frac_d = stated["displacement_noise_fraction"] or 0.0
    vel_noise = stated["velocity_noise_m_s"] or 0.0
    range_noise = stated["range_noise_m"] or 0.0
    scale = stated["scale_factor_sigma"] or 0.0
    if model == "physical":
        fraction = scale
    else:
        fraction = frac_d
        if model not in ("paper",) and frac_d == 0.0:
            warnings.append(f"dvl noise_model = {model!r} with no displacement_noise_fraction; "
                            f"assumed {_DEFAULT_DISPLACEMENT_FRACTION}")
            fraction = _DEFAULT_DISPLACEMENT_FRACTION
    speed_nav = obs.distance_nav_m / max(float(obs.t_s[-1] - obs.t_s[0]), 1e-9)
    s1 = config.weights.sigma_position_m or max(drift * obs.distance_nav_m / 4.0, 0.01)
    dt = np.diff(obs.t_s)
    # Correlated DVL noise (config.weights.correlated_noise). Noise correlated over τ (e.g. one
    # velocity error held per block of τ): rows whose interval is shorter than τ share that draw. A
    # row of interval Δt < τ then gets σ × √(τ/Δt), so that the τ/Δt rows of one block carry the
    # block's information once (the variance of their sum matches the block's). τ is measured
    # (dvl_correlation_s), never read from the survey; white noise gives τ ≈ Δt: nothing changes.
    tau_dvl = float(dvl_correlation_s or 0.0) if config.weights.correlated_noise else 0.0
    if tau_dvl > 0:
        inflate3 = np.sqrt(np.maximum(1.0, tau_dvl / np.maximum(dt, 1e-9)))
        inflate2 = float(np.sqrt(max(1.0, tau_dvl / max(float(np.median(dt)), 1e-9))))
    else:
        inflate3, inflate2 = np.ones_like(dt), 1.0
    dvl_vel = np.hypot(inflate2 * fraction * obs.mean_speed_m_s, vel_noise)
    s2 = config.weights.sigma_velocity_m_s or max(float(np.hypot(drift * speed_nav, dvl_vel)), 1e-4)
    if config.weights.sigma_displacement_fraction is not None:
        s3 = config.weights.sigma_displacement_fraction * obs.distance_ice_m
    else:
        s3 = np.sqrt((inflate3 * fraction * obs.distance_ice_m) ** 2
                     + vel_noise**2 * dt * obs.ping_interval_s)
    if obs.bridge_sigma_m is not None:       # intervals bridging a DVL dropout (estimator.dvl_screen)
        s3 = np.hypot(s3, obs.bridge_sigma_m)
    s3 = np.maximum(s3, 1e-3)
    # A4 (Eq. 15) is anisotropic. Across the wall a pair is the same ice up to the range noise of
    # both soundings and the chord error of interpolating between early soundings (spacing² κ / 8,
    # with κ ≤ 1/(2 × 20 m) for a wall-following vehicle). Along the wall, a pair found on the
    # DVL-only track ("track") was placed by that track's dead reckoning, i.e. by the very DVL
    # displacements that A3 already holds: its along-track component carries no new information,
    # and weighting it would count the DVL twice. Such pairs constrain only the normal component.
    spacing = float(np.median(obs.distance_ice_m))
    s4 = config.weights.sigma_loop_m or max(0.05, float(np.hypot(np.sqrt(2.0) * range_noise,
                                                         spacing**2 / (8 * 40.0))))
    s4_along = s4
    if pairs_from_track and "A3" in config.objectives:  # without A3 the along-wall part is news
        s4_along = config.weights.sigma_loop_along_m or float("inf")
    s5 = config.weights.sigma_center_m or 10.0 * s1 * np.sqrt(n)
    for name, value in (("sigma_position_m", s1), ("sigma_velocity_m_s", s2), ("sigma_loop_m", s4),
                        ("sigma_loop_along_m", s4_along), ("sigma_center_m", s5)):
        if not (value > 0) or np.isnan(value) or (np.isinf(value) and name != "sigma_loop_along_m"):
            raise EstimatorError(f"derived {name} = {value!r} must be finite and > 0")
    return RowWeights(w1=np.full(n, 1 / s1**2), w2=np.full(n, 1 / s2**2), w3=1 / s3**2,
                      w4=float(1 / s4**2), w5=float(1 / s5**2),
                      sigmas={"sigma_position_m": float(s1), "sigma_velocity_m_s": float(s2),
                              "sigma_displacement_median_m": float(np.median(s3)),
                              "sigma_loop_m": float(s4), "sigma_loop_along_m": float(s4_along),
                              "sigma_center_m": float(s5)},
                      warnings=tuple(warnings),
                      w4_along=None if s4_along == s4 else float(1 / s4_along**2),  # 1/∞ = 0
                      dvl_correlation_s=tau_dvl if tau_dvl > 0 else None)


def stated_noise_model(survey: Survey, obs: Observations, sol, weights: RowWeights
                       ) -> uncertainty.NoiseModel:
    """The noise the sampled covariance propagates: the DVL's as the survey states it; the INS rows'
    as the fit's σ's (σ_2 less the DVL part it holds) with their residuals' correlation times; and
    the INS velocity error the survey states (nav attributes; none stated: not propagated): its
    Schuler amplitude, its Gauss–Markov part of the stated order (``velocity_error_order``; the
    stated time of a second-order process is its integral time scale, twice the pole's), and the
    aiding velocity's scale factor ``velocity_scale_sigma`` times the vehicle's recorded velocity.
    The stated heading σ is not propagated: a heading error rotates the INS velocity and the DVL's
    alike, a near-rigid rotation of the map (reports/faults/consistency.md)."""
    dvl, nav = survey.dvl, survey.nav
    interval = float(np.median(np.diff(obs.t_s)))
    tau = residual_correlation_s(sol, obs)
    # the "paper" model's noise is held over blocks; the survey states no block length (a simulator
    # internal), so the blocks are as long as the noise correlation the A2 residuals show
    block = tau.get("dvl", obs.ping_interval_s)
    frac = dvl.displacement_noise_fraction or 0.0
    s1 = float(np.sqrt(1.0 / np.mean(weights.w1)))
    s2 = float(np.sqrt(1.0 / np.mean(weights.w2)))
    order = nav.velocity_error_order or 1
    vehicle_vel = None
    if nav.velocity_scale_sigma:           # the aiding scale factor's error is s × this velocity
        vehicle_vel = np.stack([np.interp(obs.t_s, nav.t_s, nav.vel_ned_m_s[:, a]) for a in range(2)], axis=1)
    dvl_part = frac * obs.mean_speed_m_s if dvl.noise_model == "paper" else float(
        np.hypot(dvl.velocity_noise_m_s or 0.0, (dvl.scale_factor_sigma or 0.0) * obs.mean_speed_m_s))
    return uncertainty.NoiseModel(
        dvl_model="physical" if dvl.noise_model == "physical" else "paper", dvl_fraction=frac,
        dvl_block_s=max(block, obs.ping_interval_s), dvl_scale_sigma=dvl.scale_factor_sigma or 0.0,
        dvl_white_m_s=dvl.velocity_noise_m_s or 0.0, ins_position_m=s1,
        ins_position_tau_s=tau.get("A1", interval),
        ins_velocity_m_s=float(np.sqrt(max(s2**2 - dvl_part**2, (0.1 * s2) ** 2))),
        ins_velocity_tau_s=tau.get("A2", interval), range_m=dvl.range_noise_m or 0.0,
        ins_schuler_velocity_m_s=nav.schuler_velocity_m_s or 0.0,
        ins_gm_velocity_m_s=nav.velocity_error_m_s or 0.0,
        # a second-order process's stated time is its integral time scale, twice its pole's
        ins_gm_tau_s=(nav.velocity_error_tau_s or 600.0) / order, ins_gm_order=order,
        ins_scale_sigma=nav.velocity_scale_sigma or 0.0, vehicle_vel_ned_m_s=vehicle_vel,
        gps_t_s=tuple(float(t) for t in gps_check.anchor_times(nav.gps_t_s)))   # a burst: one anchor


def residual_correlation_s(sol, obs: Observations) -> dict[str, float]:
    """Integrated autocorrelation time (s) of the A1 and A2 residuals along the soundings, and
    (``"dvl"``) that of the DVL noise in the A2 residuals
    (:func:`estimator.uncertainty.dvl_noise_correlation_s`)."""
    interval = float(np.median(np.diff(obs.t_s)))
    out = {name: uncertainty.integrated_correlation_s(sol.residual[sol.rows[name]].reshape(-1, 2), interval)
           for name in ("A1", "A2") if name in sol.rows}
    if "A2" in sol.rows:
        out["dvl"] = uncertainty.dvl_noise_correlation_s(sol.residual[sol.rows["A2"]].reshape(-1, 2), obs.t_s)
    return out
