"""The particle filter: the vehicle's pose in the map's iceberg frame b and the iceberg's heading.

State of each particle (N of them, numpy-vectorised): the vehicle's position x_b in b (m, 2-D,
horizontal; its depth is the INS's), the iceberg's heading ψ in NED in the map's gauge (rad; the
vehicle's yaw in b is then yaw_I − ψ) and its rate ψ̇ (rad/s).

- **Start** (from the first range and the coarse prior): ψ uniform on the circle (any heading); x_b
  placed so that the first range vector ends on a wall point drawn uniformly from the map, jittered
  by the range's and the map's σ; weighted by the prior on the iceberg's NED position
  o = p_I − R(ψ) x_b (uniform inside ``prior_radius_m`` of the ship's sighting, a Gaussian
  fall-off of ``prior_radius_m`` / 10 outside it); ψ̇ drawn from N(``rate_prior``, ``rate_sigma``).
- **Propagate** (each step, :mod:`estimator.localize.steps`): Δx_b = R(ψ)ᵀ (disp + ψ̇ lever) plus the
  stated displacement noise and a small roughening; ψ += ψ̇ Δt; ψ̇ a random walk.
- **Weight** by the range: the wall point x_b + R(ψ)ᵀ r_I lies at distance d from the map's wall
  (:class:`~estimator.localize.map_field.MapField`); the likelihood is a Gaussian in d of variance
  σ_r² + σ_map² + (cell/2)², mixed with a uniform outlier share ``outlier_share``, raised to
  ``likelihood_exponent`` (< 1: the map's error is correlated along the wall, so consecutive
  ranges are not independent), times ``inside_penalty`` where the vehicle would be inside the ice.
- **Resample** systematically when the effective sample size falls below N/2, then roughen.
- **Modes** (every step, on a weighted subsample): particles clustered in (x_b, s cos ψ, s sin ψ)
  with s = ``heading_scale_m`` (m per rad) by greedy ball clustering (scipy.spatial.KDTree); the
  heaviest mode is reported, its mass and the number of modes above ``mode_min_mass``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import KDTree

from estimator.errors import EstimatorError
from estimator.frames import wrap_rad
from estimator.localize.map_field import MapField
from estimator.localize.steps import ReturnSteps


@dataclass(frozen=True)
class LocalizeConfig:
    """The filter's settings (frozen). Units: m, s, rad, rad/s."""

    n_particles: int = 20000
    prior_radius_m: float = 200.0              # the iceberg within this of the ship's sighting
    rate_prior_rad_s: float = 0.0              # mean of the heading-rate prior
    rate_sigma_rad_s: float = np.deg2rad(10.0) / 3600.0
    rate_walk_rad_s2: float = 2e-7             # ψ̇ random walk, rad/s per √s
    rough_pos_m: float = 0.05                  # roughening per step, m per axis
    rough_heading_rad: float = np.deg2rad(0.01)
    likelihood_exponent: float = 0.2
    outlier_share: float = 0.02
    inside_penalty: float = 1e-3
    mode_subsample: int = 1000
    mode_radius_m: float = 15.0
    heading_scale_m: float = 100.0
    mode_min_mass: float = 0.05
    converged_mass: float = 0.9
    converged_sigma_m: float = 3.0
    converged_heading_rad: float = np.deg2rad(1.0)
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("n_particles", "mode_subsample"):
            value = getattr(self, name)
            if not (isinstance(value, int | np.integer) and value >= 10):
                raise EstimatorError(f"LocalizeConfig.{name} = {value!r} must be an integer >= 10")
        for name in ("prior_radius_m", "rate_sigma_rad_s", "rate_walk_rad_s2", "rough_pos_m",
                     "rough_heading_rad", "likelihood_exponent", "outlier_share", "inside_penalty",
                     "mode_radius_m", "heading_scale_m", "mode_min_mass", "converged_mass",
                     "converged_sigma_m", "converged_heading_rad"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise EstimatorError(f"LocalizeConfig.{name} = {value!r} must be a finite number >= 0")
        if not 0 < self.likelihood_exponent <= 1:
            raise EstimatorError(f"LocalizeConfig.likelihood_exponent = {self.likelihood_exponent!r} "
                                 "must be in (0, 1]")


@dataclass(frozen=True, eq=False)
class FilterTrace:
    """Per step (K rows): the heaviest mode's weighted statistics, before the reporting floors."""

    t_s: np.ndarray                # (K,) s
    pos_b_m: np.ndarray            # (K, 2) vehicle in b, m
    pos_b_cov_m2: np.ndarray       # (K, 2, 2)
    heading_rad: np.ndarray        # (K,) ψ, the iceberg's heading in NED (map gauge), rad
    heading_sigma_rad: np.ndarray  # (K,)
    rate_rad_s: np.ndarray         # (K,) ψ̇
    rate_sigma_rad_s: np.ndarray   # (K,)
    origin_ned_m: np.ndarray       # (K, 2) b's origin in NED, m
    origin_cov_m2: np.ndarray      # (K, 2, 2)
    mode_mass: np.ndarray          # (K,) weight share of the heaviest mode
    n_modes: np.ndarray            # (K,) modes of mass ≥ mode_min_mass
    ess: np.ndarray                # (K,) effective sample size / N
    final_modes: list              # at the last step: dicts of centre (x, y, ψ) and mass


def _rot_t(psi: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R(ψ)ᵀ v for rows: v (N, 2) or (2,)."""
    c, s = np.cos(psi), np.sin(psi)
    v = np.broadcast_to(v, (psi.size, 2))
    return np.column_stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1]])


def _rot(psi: np.ndarray, v: np.ndarray) -> np.ndarray:
    c, s = np.cos(psi), np.sin(psi)
    return np.column_stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]])


def systematic_resample(weights: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``n`` draws by systematic resampling of normalised ``weights``."""
    cum = np.cumsum(weights)
    cum[-1] = 1.0
    return np.searchsorted(cum, (rng.random() + np.arange(n)) / n)


class ParticleFilter:
    """The filter over one return survey's steps against one map (see the module docstring)."""

    def __init__(self, field: MapField, steps: ReturnSteps, prior_origin_ned_m, config: LocalizeConfig):
        prior = np.asarray(prior_origin_ned_m, dtype=np.float64).reshape(-1)
        if prior.size != 2 or not np.isfinite(prior).all():
            raise EstimatorError(f"prior_origin_ned_m = {prior.tolist()} must be 2 finite NED metres")
        self.field, self.steps, self.cfg, self.prior = field, steps, config, prior
        self.rng = np.random.default_rng(np.random.SeedSequence(config.seed))
        self.sigma2_floor = steps.range_sigma_m ** 2 + (field.cell_m / 2) ** 2

    def _log_likelihood(self, k: int) -> np.ndarray:
        cfg, r = self.cfg, self.steps.range_ned_m[k]
        pt = self.x + _rot_t(self.psi, r)
        d = self.field.distance(pt)
        s2 = self.sigma2_floor + self.field.sigma(pt) ** 2
        gauss = np.exp(-0.5 * d * d / s2) / np.sqrt(2 * np.pi * s2)
        ll = np.log((1 - cfg.outlier_share) * gauss + cfg.outlier_share / self.field.band_m)
        ll *= cfg.likelihood_exponent
        ll[self.field.is_inside(self.x)] += np.log(cfg.inside_penalty)
        return ll

    def _start(self) -> None:
        cfg, st, n = self.cfg, self.steps, self.cfg.n_particles
        self.psi = self.rng.uniform(-np.pi, np.pi, n)
        wall = self.field.wall_b_m[self.rng.integers(0, self.field.wall_b_m.shape[0], n)]
        jitter = np.sqrt(self.sigma2_floor + self.field.map_sigma_m ** 2)
        self.x = wall + self.rng.normal(0.0, jitter, (n, 2)) - _rot_t(self.psi, st.range_ned_m[0])
        self.rate = self.rng.normal(cfg.rate_prior_rad_s, cfg.rate_sigma_rad_s, n)
        origin = st.pos_ned_m[0, :2] - _rot(self.psi, self.x)
        out = np.maximum(np.linalg.norm(origin - self.prior, axis=1) - cfg.prior_radius_m, 0.0)
        self.logw = -0.5 * (out / (0.1 * cfg.prior_radius_m + 1e-9)) ** 2

    def _predict(self, k: int) -> None:
        cfg, st, n = self.cfg, self.steps, self.cfg.n_particles
        dt = st.t_s[k] - st.t_s[k - 1]
        move = st.disp_ned_m[k] + self.rate[:, None] * st.lever_ned_m_s[k]
        sig = np.hypot(st.disp_sigma_m[k], cfg.rough_pos_m)
        self.x = self.x + _rot_t(self.psi, move) + self.rng.normal(0.0, sig, (n, 2))
        self.psi = self.psi + self.rate * dt + self.rng.normal(0.0, cfg.rough_heading_rad, n)
        self.rate = self.rate + self.rng.normal(0.0, cfg.rate_walk_rad_s2 * np.sqrt(dt), n)

    def _normalised(self) -> np.ndarray:
        w = np.exp(self.logw - self.logw.max())
        return w / w.sum()

    def _resample(self, w: np.ndarray) -> None:
        idx = systematic_resample(w, self.cfg.n_particles, self.rng)
        self.x, self.psi, self.rate = self.x[idx], self.psi[idx], self.rate[idx]
        self.logw = np.zeros(self.cfg.n_particles)

    def _modes(self, w: np.ndarray) -> list[dict]:
        cfg = self.cfg
        idx = systematic_resample(w, cfg.mode_subsample, self.rng)
        feat = np.column_stack([self.x[idx], cfg.heading_scale_m * np.cos(self.psi[idx]),
                                cfg.heading_scale_m * np.sin(self.psi[idx])])
        tree = KDTree(feat)
        free = np.ones(idx.size, dtype=bool)
        modes = []
        counts = tree.query_ball_point(feat, cfg.mode_radius_m, return_length=True)
        while free.any() and len(modes) < 8:
            seed = int(np.argmax(np.where(free, counts, -1)))
            members = np.array(tree.query_ball_point(feat[seed], 2 * cfg.mode_radius_m), dtype=int)
            members = members[free[members]]
            free[members] = False
            modes.append({"centre": feat[members].mean(axis=0), "mass": members.size / idx.size})
            if free.mean() < cfg.mode_min_mass:
                break
        return modes

    def _mode_stats(self, w: np.ndarray, centre: np.ndarray) -> tuple:
        cfg = self.cfg
        feat = np.column_stack([self.x, cfg.heading_scale_m * np.cos(self.psi),
                                cfg.heading_scale_m * np.sin(self.psi)])
        inm = np.linalg.norm(feat - centre, axis=1) <= 2 * cfg.mode_radius_m
        wm = w * inm
        mass = wm.sum()
        if mass <= 0:
            wm, mass = w, 1.0
        wm = wm / mass
        return wm, float(mass)

    def run(self) -> FilterTrace:
        cfg, st = self.cfg, self.steps
        k_n = st.n
        out = {name: np.zeros(k_n) for name in ("psi", "psi_s", "rate", "rate_s", "mass", "nm", "ess")}
        pos, pos_cov = np.zeros((k_n, 2)), np.zeros((k_n, 2, 2))
        org, org_cov = np.zeros((k_n, 2)), np.zeros((k_n, 2, 2))
        modes: list = []
        for k in range(k_n):
            if k == 0:
                self._start()
            else:
                self._predict(k)
            self.logw = self.logw + self._log_likelihood(k)
            w = self._normalised()
            ess = 1.0 / np.sum(w * w)
            modes = self._modes(w)
            wm, _ = self._mode_stats(w, modes[0]["centre"])
            mean = wm @ self.x
            dx = self.x - mean
            pos[k], pos_cov[k] = mean, (wm[:, None] * dx).T @ dx
            psi_m = np.arctan2(wm @ np.sin(self.psi), wm @ np.cos(self.psi))
            dpsi = wrap_rad(self.psi - psi_m)
            out["psi"][k], out["psi_s"][k] = psi_m, np.sqrt(wm @ dpsi ** 2)
            out["rate"][k] = wm @ self.rate
            out["rate_s"][k] = np.sqrt(wm @ (self.rate - out["rate"][k]) ** 2)
            o = st.pos_ned_m[k, :2] - _rot(self.psi, self.x)
            org[k] = wm @ o
            do = o - org[k]
            org_cov[k] = (wm[:, None] * do).T @ do
            out["mass"][k] = modes[0]["mass"]
            out["nm"][k] = sum(m["mass"] >= cfg.mode_min_mass for m in modes)
            out["ess"][k] = ess / cfg.n_particles
            if ess < 0.5 * cfg.n_particles:
                self._resample(w)
        final = [{"centre_b_m": m["centre"][:2].tolist(),
                  "heading_rad": float(np.arctan2(m["centre"][3], m["centre"][2])),
                  "mass": float(m["mass"])} for m in modes]
        return FilterTrace(t_s=st.t_s, pos_b_m=pos, pos_b_cov_m2=pos_cov, heading_rad=np.unwrap(out["psi"]),
                           heading_sigma_rad=out["psi_s"], rate_rad_s=out["rate"],
                           rate_sigma_rad_s=out["rate_s"], origin_ned_m=org, origin_cov_m2=org_cov,
                           mode_mass=out["mass"], n_modes=out["nm"].astype(int), ess=out["ess"],
                           final_modes=final)
