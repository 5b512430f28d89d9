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
  The start carries ``start_factor`` × N particles (down to N after ``lost_window_s``) and a
  roughening that decays over ``start_rough_tau_s``: the global search needs the density, the
  tracking does not.
- **Modes** (every ``mode_every`` steps and at each resampling): the particles clustered in
  (x_b, s cos ψ, s sin ψ), s = ``heading_scale_m`` (m per rad), by greedy ball clustering of a
  uniform subsample (scipy.spatial.KDTree), every particle joining its nearest centre; a mode's
  mass is its particles' weight. The heaviest mode's weighted moments are the step's estimate.
- **Resample** systematically when the effective sample size falls below N/2, mode by mode: a mode
  keeps at least ``mode_min_share`` of the particles while its weight is within ``mode_keep_ratio``
  of the heaviest's, and its particles carry its weight (a nearly symmetric iceberg's second pose
  survives until the data refute it, instead of dying of sampling noise).
- **Lost**: when under ``lost_share`` of the weight has fitted the ranges over ``lost_window_s``
  (the particles are where the map says no wall is), the filter says so and starts again from the
  current range, its prior radius grown by ``restart_growth_m_s`` per second of the mission.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import KDTree

from estimator.errors import EstimatorError
from estimator.localize.map_field import MapField
from estimator.localize.steps import ReturnSteps


@dataclass(frozen=True)
class LocalizeConfig:
    """The filter's settings (frozen). Units: m, s, rad, rad/s."""

    n_particles: int = 20000
    start_factor: int = 5                      # the first steps carry start_factor × n_particles
    start_rough_pos_m: float = 0.5             # extra roughening at the start, decaying over
    start_rough_heading_rad: float = np.deg2rad(0.3)
    start_rough_tau_s: float = 60.0            # ... this time constant, s
    mode_every: int = 5                        # cluster the particles every this many steps
    lost_share: float = 0.5                    # lost: under this share of the weight fits the range
    lost_window_s: float = 30.0                # ... averaged over this window, s
    restart_growth_m_s: float = 0.3            # a restart's prior radius grows by this × the time elapsed
    mode_keep_ratio: float = 1e-6              # modes this light against the heaviest keep their particles
    mode_min_share: float = 0.03               # ... at least this share of them at each resampling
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
        for name in ("n_particles", "mode_subsample", "start_factor", "mode_every"):
            value = getattr(self, name)
            least = 10 if name in ("n_particles", "mode_subsample") else 1
            if not (isinstance(value, int | np.integer) and value >= least):
                raise EstimatorError(f"LocalizeConfig.{name} = {value!r} must be an integer >= {least}")
        for name in ("prior_radius_m", "rate_sigma_rad_s", "rate_walk_rad_s2", "rough_pos_m",
                     "rough_heading_rad", "likelihood_exponent", "outlier_share", "inside_penalty",
                     "mode_radius_m", "heading_scale_m", "mode_min_mass", "converged_mass",
                     "converged_sigma_m", "converged_heading_rad", "start_rough_pos_m",
                     "start_rough_heading_rad", "start_rough_tau_s", "lost_share", "lost_window_s",
                     "restart_growth_m_s", "mode_keep_ratio", "mode_min_share"):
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
    fit_share: np.ndarray          # (K,) share of the weight whose range fits the map (window mean)
    lost: np.ndarray               # (K,) bool: fit_share < lost_share (the filter has lost the map)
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
        self.inside_u8 = field.inside.view(np.uint8)
        # a range "fits" where its Gaussian part outweighs the outlier floor (log-likelihood per step)
        c = config
        self.ll_outlier = c.likelihood_exponent * np.log(c.outlier_share / field.band_m)

    def _proposal(self, k: int, n: int) -> tuple:
        """n particles whose range at step k ends on a wall point (any heading), weighted by the prior
        (its radius grown by ``restart_growth_m_s`` per second since the first step)."""
        cfg, st = self.cfg, self.steps
        radius = cfg.prior_radius_m + cfg.restart_growth_m_s * float(st.t_s[k] - st.t_s[0])
        psi = self.rng.uniform(-np.pi, np.pi, n)
        wall = self.field.wall_b_m[self.rng.integers(0, self.field.wall_b_m.shape[0], n)]
        jitter = np.sqrt(self.sigma2_floor + self.field.map_sigma_m ** 2)
        x = wall + self.rng.normal(0.0, jitter, (n, 2)) - _rot_t(psi, st.range_ned_m[k])
        rate = self.rng.normal(cfg.rate_prior_rad_s, cfg.rate_sigma_rad_s, n)
        origin = st.pos_ned_m[k, :2] - _rot(psi, x)
        out = np.maximum(np.linalg.norm(origin - self.prior, axis=1) - radius, 0.0)
        return x, psi, rate, -0.5 * (out / (0.1 * radius + 1e-9)) ** 2

    def _step(self, k: int, predict: bool) -> np.ndarray:
        """Propagate (unless the first step) and weigh in place; the per-particle log-likelihoods."""
        from estimator.localize.kernels import predict_weigh

        cfg, st, f = self.cfg, self.steps, self.field
        n = self.x.shape[0]
        dt = float(st.t_s[k] - st.t_s[k - 1]) if k else 0.0
        decay = np.exp(-(st.t_s[k] - self.t_start) / max(cfg.start_rough_tau_s, 1e-9))
        sig_pos = np.sqrt(st.disp_sigma_m[k] ** 2 + cfg.rough_pos_m ** 2
                          + (cfg.start_rough_pos_m * decay) ** 2)
        rough_psi = np.hypot(cfg.rough_heading_rad, cfg.start_rough_heading_rad * decay)
        noise = self.rng.standard_normal((4, n))
        before = self.logw.copy()
        predict_weigh(self.x, self.psi, self.rate, self.logw, noise, st.disp_ned_m[k],
                      st.lever_ned_m_s[k], sig_pos, dt, rough_psi, cfg.rate_walk_rad_s2 * np.sqrt(dt),
                      st.range_ned_m[k], f.distance_m, f.sigma_m, self.inside_u8, f.origin_m, f.cell_m,
                      self.sigma2_floor, cfg.outlier_share, f.band_m, cfg.likelihood_exponent,
                      np.log(cfg.inside_penalty), predict)
        return self.logw - before

    def _normalised(self) -> np.ndarray:
        w = np.exp(self.logw - self.logw.max())
        return w / w.sum()

    def _features(self, idx=slice(None)) -> np.ndarray:
        h = self.cfg.heading_scale_m
        return np.column_stack([self.x[idx], h * np.cos(self.psi[idx]), h * np.sin(self.psi[idx])])

    def _modes(self, w: np.ndarray) -> tuple[list[dict], np.ndarray]:
        """The modes, heaviest first, and each particle's label (its mode; len(modes): none).

        Centres by greedy ball clustering of a uniform subsample of the particles (where they are,
        whatever their weight, so a light mode is still seen); every particle joins the nearest
        centre within 2 ``mode_radius_m``; a mode's mass is its particles' weight."""
        cfg, n = self.cfg, self.x.shape[0]
        idx = self.rng.choice(n, min(n, cfg.mode_subsample), replace=False)
        feat = self._features(idx)
        tree = KDTree(feat)
        free = np.ones(idx.size, dtype=bool)
        counts = tree.query_ball_point(feat, cfg.mode_radius_m, return_length=True)
        centres = []
        while free.mean() > cfg.mode_min_share and len(centres) < 8:
            seed = int(np.argmax(np.where(free, counts, -1)))
            members = np.array(tree.query_ball_point(feat[seed], 2 * cfg.mode_radius_m), dtype=int)
            members = members[free[members]]
            free[members] = False
            centres.append(feat[members].mean(axis=0))
        _, label = KDTree(np.array(centres)).query(self._features(),
                                                   distance_upper_bound=2 * cfg.mode_radius_m)
        mass = np.bincount(label, weights=w, minlength=len(centres) + 1)
        order = np.argsort(-mass[:-1])
        relabel = np.full(len(centres) + 1, len(centres))
        relabel[order] = np.arange(len(centres))
        modes = [{"centre": centres[i], "mass": float(mass[i])} for i in order]
        return modes, relabel[label]

    def _resample(self, w: np.ndarray, n: int, label: np.ndarray | None = None, n_groups: int = 0) -> None:
        """Systematic resampling to n particles, mode by mode when ``label`` is given: a mode keeps
        at least ``mode_min_share`` of the particles while its weight is within ``mode_keep_ratio``
        of the heaviest's, each particle then weighted by its mode's weight over its count (so the
        weights still say what the data say, and a nearly symmetric iceberg's second pose is not
        lost to sampling noise)."""
        if label is None:
            idx = systematic_resample(w, n, self.rng)
            logw = np.zeros(n)
        else:
            mass = np.bincount(label, weights=w, minlength=n_groups)
            keep = mass >= self.cfg.mode_keep_ratio * mass.max()
            share = np.where(keep, np.maximum(mass, self.cfg.mode_min_share), 0.0)
            counts = np.floor(share / share.sum() * n).astype(int)
            counts[int(np.argmax(mass))] += n - counts.sum()
            parts, logs = [], []
            for g in np.flatnonzero(counts):
                members = np.flatnonzero(label == g)
                wg = w[members] / mass[g]
                parts.append(members[systematic_resample(wg, counts[g], self.rng)])
                logs.append(np.full(counts[g], np.log(mass[g] / counts[g])))
            idx, logw = np.concatenate(parts), np.concatenate(logs)
        self.x, self.psi, self.rate = self.x[idx], self.psi[idx], self.rate[idx]
        self.logw = logw

    def _restart(self, k: int) -> None:
        """The filter has lost the map: start again from the range at step k."""
        n = self.cfg.n_particles * self.cfg.start_factor
        self.x, self.psi, self.rate, self.logw = self._proposal(k, n)
        self.t_start = float(self.steps.t_s[k])

    def run(self) -> FilterTrace:
        from estimator.localize.kernels import heading_spread, mode_moments

        cfg, st = self.cfg, self.steps
        k_n = st.n
        out = {name: np.zeros(k_n) for name in ("psi", "psi_s", "rate", "rate_s", "mass", "nm", "ess",
                                                "fit")}
        pos, pos_cov = np.zeros((k_n, 2)), np.zeros((k_n, 2, 2))
        org, org_cov = np.zeros((k_n, 2)), np.zeros((k_n, 2, 2))
        lost = np.zeros(k_n, dtype=bool)
        modes: list = []
        window = max(1, round(cfg.lost_window_s / max(float(np.median(np.diff(st.t_s))), 1e-9)))
        fits: list = []
        self._restart(0)
        k_start = 0
        label = None
        for k in range(k_n):
            w_before = self._normalised()
            ll = self._step(k, predict=k > 0)
            fits.append(float(w_before @ (ll > self.ll_outlier + cfg.likelihood_exponent * np.log(2.0))))
            out["fit"][k] = np.mean(fits[-window:])
            lost[k] = k - k_start >= window and out["fit"][k] < cfg.lost_share
            w = self._normalised()
            ess = 1.0 / np.sum(w * w)
            if k % cfg.mode_every == 0 or k == k_n - 1 or not modes:
                modes, label = self._modes(w)
            m = mode_moments(self.x, self.psi, self.rate, w, modes[0]["centre"], 2 * cfg.mode_radius_m,
                             cfg.heading_scale_m, st.pos_ned_m[k, :2])
            pos[k] = m[1:3]
            pos_cov[k] = [[m[3] - m[1] ** 2, m[4] - m[1] * m[2]], [m[4] - m[1] * m[2], m[5] - m[2] ** 2]]
            out["psi"][k] = np.arctan2(m[6], m[7])
            out["psi_s"][k] = np.sqrt(heading_spread(self.psi, w, modes[0]["centre"], 2 * cfg.mode_radius_m,
                                                     cfg.heading_scale_m, self.x, out["psi"][k]))
            out["rate"][k], out["rate_s"][k] = m[8], np.sqrt(max(m[9] - m[8] ** 2, 0.0))
            org[k] = m[10:12]
            org_cov[k] = [[m[12] - m[10] ** 2, m[13] - m[10] * m[11]],
                          [m[13] - m[10] * m[11], m[14] - m[11] ** 2]]
            out["mass"][k] = modes[0]["mass"]
            out["nm"][k] = sum(mode["mass"] >= cfg.mode_min_mass for mode in modes)
            out["ess"][k] = ess / self.x.shape[0]
            if lost[k]:
                self._restart(k)
                k_start, fits, modes = k, [], []
            elif ess < 0.5 * self.x.shape[0] or (self.x.shape[0] > cfg.n_particles and k - k_start >= window):
                modes, label = self._modes(w)
                self._resample(w, cfg.n_particles, label, len(modes) + 1)
        final = [{"centre_b_m": mode["centre"][:2].tolist(),
                  "heading_rad": float(np.arctan2(mode["centre"][3], mode["centre"][2])),
                  "mass": float(mode["mass"])} for mode in modes]
        return FilterTrace(t_s=st.t_s, pos_b_m=pos, pos_b_cov_m2=pos_cov, heading_rad=np.unwrap(out["psi"]),
                           heading_sigma_rad=out["psi_s"], rate_rad_s=out["rate"],
                           rate_sigma_rad_s=out["rate_s"], origin_ned_m=org, origin_cov_m2=org_cov,
                           mode_mass=out["mass"], n_modes=out["nm"].astype(int), ess=out["ess"],
                           fit_share=out["fit"], lost=lost, final_modes=final)
