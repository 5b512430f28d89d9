"""INS dead reckoning with GPS fixes at the start and end and linear back-smoothing (frame I, NED).

Two error models (``nav.model``, :class:`icesim.sections.Nav`):

``"legacy"`` (today's invented model, kept bit for bit when a scenario sets a legacy key). Horizontal
INS velocity error v_err(t) = b + S(t) + w(t): a constant bias b of random direction, a Schuler
oscillation S (84.4 min; amplitude ``schuler_ratio`` × |b|, random phase) and an Ornstein–Uhlenbeck
part w (correlation time ``error_correlation_s``, σ per axis ``random_error_ratio`` × |b|). The raw
position error e(t) = ∫₀ᵗ v_err (trapezoidal at the nav clock) and v_err are scaled so that
|e(T)| = drift_fraction × distance travelled exactly.

``"grade"`` (:func:`draw_grade_error`): a DVL-aided INS whose figures come from a named grade
(:mod:`icesim.ins_grades`). Per horizontal axis a velocity-aided error loop with the states
velocity error δv, tilt φ and horizontal gyro-bias estimate error β::

    δv̇ = −g φ + b_a − K₁ ν,   φ̇ = δv / R + β + w_φ − K₂ ν,   β̇ = −K₃ ν,   ν = δv − e_a,

g = 9.80665 m/s², R = 6.371e6 m (Schuler coupling g/R, ω_s = 2π / 84.4 min), b_a the accelerometer
bias, w_φ the gyro's angle random walk, e_a the error of the aiding velocity. The gains place the
three closed-loop poles at −1/τ (critically damped):
K₁ = 3/τ, K₂ = 1/R − 3/(g τ²), K₃ = −1/(g τ³) (τ derived from the grade's ARW and
water-track noise: :attr:`icesim.ins_grades.InsGrade.aiding_tau_s`). At the dive the INS is
levelled (φ₀ = b_a / g, so the accelerometer bias is held by the tilt, the classic aided-INS
result) and the horizontal gyro bias is not yet estimated (β₀ = ε, drawn): it decays through the
loop, with the Schuler coupling, in a few τ. Discretised exactly (zero-order hold,
``scipy.signal.cont2discrete``) on the nav clock.
The aiding velocity is the DVL's water track rotated to I with the INS's heading:
e_a = s v + δψ J v + c(t) + n(t), v the vehicle's horizontal velocity (through the water ≈ in I,
the current being ≪ the vehicle's speed), s the DVL scale-factor error (one per survey), J the
+90° rotation (north → east), n white water-track noise and c(t) the water's velocity over the
Earth that the INS cannot see: its mission mean is, like any constant velocity error, removed
exactly by the back-smoothing, so c is its Gauss–Markov variation (:func:`gauss_markov`; σ
``nav.current_sigma_m_s``, ``nav.current_correlation_s``, order ``nav.current_model``). The heading
error is δψ(t) = δψ₀ + ε_z t + ARW walk (δψ₀ ~ N(0, heading σ × sec latitude), ε_z ~ N(0, gyro bias)); it
rotates the aided velocity (above) and the RECORDED attitude: yaw + δψ, roll and pitch + the tilt
φ resolved on the vehicle's axes. ``nav.attitude_error`` false: an INS with a perfect attitude, no
heading error (δψ = 0, so neither the aided velocity nor the yaw is rotated) and the true roll and
pitch recorded; the same draws are taken. (Rotating the velocity but not the recorded yaw would be
inconsistent: the estimator would see the DVL and the INS disagree by δψ v.)

Both models: GPS fixes at t = 0 and t = T are exact (a burst of ``nav.gps_fixes_per_surfacing``
fixes at each: :func:`burst_fix_index`; their errors: :mod:`icesim.nav_faults`); back-smoothing
e_s(t) = e(t) − (t/T) e(T), zero at both fixes; the recorded velocity error is v_err − e(T)/T, the
derivative of e_s.

What the survey states (:class:`StatedNav`): only nominal numbers that a datasheet (or the scenario)
gives, identical for every seed, never the realised draw. Legacy: ``drift_fraction``, the Schuler
amplitude ``schuler_ratio × drift_fraction × speed`` and the Gauss–Markov σ ``random_error_ratio ×
drift_fraction × speed`` (the expected sizes, speed = ``vehicle.speed_m_s``: the unit bias speed of
the legacy model is drift_fraction × distance / ~duration ≈ drift_fraction × speed) and its
correlation time. Grade: the grade's name, heading σ and gyro bias, no Schuler oscillation (the
aided loop damps it), the current's Gauss–Markov σ, integral time scale (τ, or 2τ for the
second-order current) and order as the velocity error's Gauss–Markov part, the aiding DVL's
scale-factor σ (``velocity_scale_sigma``), and the drift fraction √2 σ / v,
σ = √(σ_c² + (σ_s v)²/2 + (σ_ψ v)²/2), that :mod:`estimator.weights` reads as ≈ the velocity
error over the speed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from estimator.frames import wrap_rad
from estimator.io import NavRecord
from icesim.ins_grades import G_M_S2, InsGrade, grade
from icesim.lti import cont2discrete, lfilter  # scipy.signal's, bit for bit, without importing it
from icesim.section_checks import ScenarioError
from icesim.sections import Nav


@dataclass(frozen=True)
class NavError:
    """Raw INS error at the nav times: velocity error (n, 3) m/s and position error (n, 3) m."""

    vel_err_ned_m_s: np.ndarray
    pos_err_ned_m: np.ndarray
    # the drawn model's absolute sizes (m/s, per axis): the Schuler amplitude and the σ of the
    # Gauss–Markov part after the scaling to drift × distance, and that part's correlation time
    schuler_velocity_m_s: float = 0.0
    random_velocity_m_s: float = 0.0
    correlation_s: float = 600.0
    # grade model only (None for legacy): heading error δψ (n,) rad, tilt (n, 2) rad about the
    # north and east axes (φ of the north and east velocity loops)
    heading_err_rad: np.ndarray | None = None
    tilt_err_rad: np.ndarray | None = None

    @property
    def end_error_ned_m(self) -> np.ndarray:
        return self.pos_err_ned_m[-1]


def path_length_m(t_s: np.ndarray, vel_ned_m_s: np.ndarray) -> float:
    """∫|ẋ_v| dt, trapezoidal."""
    speed = np.linalg.norm(vel_ned_m_s, axis=-1)
    return float(np.sum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t_s)))


SCHULER_PERIOD_S = 2 * math.pi * math.sqrt(6.371e6 / 9.81)  # 84.4 min


def draw_nav_error(t_s: np.ndarray, distance_m: float, drift_fraction: float,
                   rng: np.random.Generator, enabled: bool = True, *,
                   schuler_ratio: float = 1.0, random_error_ratio: float = 0.1,
                   correlation_s: float = 600.0) -> NavError:
    """Draw the INS error at ``t_s`` (uniform clock starting at 0). Disabled → zeros.

    Horizontal velocity error (per unit bias speed, before the final scaling):
    ``v_err = b̂ + schuler_ratio · S(t) + random_error_ratio · w(t)`` with b̂ a unit bias of random
    direction, S a Schuler oscillation (period 84.4 min, random phase per axis, unit amplitude) and
    w a unit-σ Ornstein–Uhlenbeck process of correlation time ``correlation_s``.
    """
    n = t_s.size
    vel = np.zeros((n, 3))
    # Draw unconditionally so the stream's use does not depend on the switches.
    bias_dir = rng.uniform(0.0, 2.0 * math.pi)
    xi = rng.standard_normal((n, 2))
    schuler_phase = rng.uniform(0.0, 2.0 * math.pi, size=2)
    if enabled and drift_fraction > 0:
        # Exact OU discretisation on the uniform clock: w_k = a w_{k-1} + sqrt(1 - a²) ξ_k.
        a = math.exp(-float(t_s[1] - t_s[0]) / correlation_s)
        drive = math.sqrt(1.0 - a * a) * xi
        drive[0] = xi[0]  # start in the stationary distribution (unit σ per axis)
        w = lfilter([1.0], [1.0, -a], drive, axis=0)
        schuler = np.sin(2 * math.pi * t_s[:, None] / SCHULER_PERIOD_S + schuler_phase)
        vel[:, :2] = (np.array([math.cos(bias_dir), math.sin(bias_dir)]) + schuler_ratio * schuler
                      + random_error_ratio * w)
    pos = np.zeros((n, 3))
    pos[1:] = np.cumsum(0.5 * (vel[1:] + vel[:-1]) * np.diff(t_s)[:, None], axis=0)
    end = float(np.linalg.norm(pos[-1]))
    if enabled and drift_fraction > 0 and end > 0:
        scale = drift_fraction * distance_m / end
        vel *= scale
        pos *= scale
        return NavError(vel, pos, schuler_velocity_m_s=schuler_ratio * scale,
                        random_velocity_m_s=random_error_ratio * scale, correlation_s=correlation_s)
    return NavError(vel, pos, correlation_s=correlation_s)


EARTH_RADIUS_M = 6.371e6
CURRENT_ORDERS = {"gm1": 1, "gm2": 2}
"""``nav.current_model`` → the order of the current's Gauss–Markov process (:func:`gauss_markov`)."""


@dataclass(frozen=True)
class StatedNav:
    """What the survey states about its INS (nominal figures, identical for every seed)."""

    drift_fraction: float | None = None
    schuler_velocity_m_s: float | None = None
    velocity_error_m_s: float | None = None
    velocity_error_tau_s: float | None = None
    ins_grade: str | None = None
    heading_sigma_rad: float | None = None
    heading_drift_rad_s: float | None = None
    velocity_error_order: int | None = None
    velocity_scale_sigma: float | None = None


def legacy_stated(drift_fraction: float, schuler_ratio: float, random_error_ratio: float,
                  correlation_s: float, speed_m_s: float) -> StatedNav:
    """The legacy model's nominal statement: expected sizes from drift_fraction × speed (m/s)."""
    unit = drift_fraction * speed_m_s
    return StatedNav(drift_fraction=float(drift_fraction), schuler_velocity_m_s=float(schuler_ratio * unit),
                     velocity_error_m_s=float(random_error_ratio * unit),
                     velocity_error_tau_s=float(correlation_s), velocity_error_order=1)


def grade_stated(grade: InsGrade, speed_m_s: float, latitude_deg: float, current_sigma_m_s: float,
                 current_correlation_s: float, current_order: int = 1) -> StatedNav:
    """The grade model's nominal statement (see the module docstring); ``speed_m_s`` nominal.

    Each part of the aided velocity error e_a is stated as what it is: the current's Gauss–Markov
    process (σ, its integral time scale τ (order 1) or 2τ (order 2), and its order: a second-order
    process is smooth, and a first-order one of the same σ and time scale has far more power at the
    periods a spline cannot follow), the aiding DVL's scale factor (one error × the vehicle's
    velocity: a position error × its path) and the heading σ. The drift fraction is the nominal
    √2 σ_all / v of them all, σ_all = √(σ_c² + (σ_s v)²/2 + (σ_ψ v)²/2)."""
    heading = grade.heading_sigma_rad(latitude_deg)
    sigma = math.sqrt(current_sigma_m_s**2 + 0.5 * (grade.water_track_scale * speed_m_s) ** 2
                      + 0.5 * (heading * speed_m_s) ** 2)
    return StatedNav(drift_fraction=float(min(math.sqrt(2.0) * sigma / speed_m_s, 0.999)),
                     schuler_velocity_m_s=0.0, velocity_error_m_s=float(current_sigma_m_s),
                     velocity_error_tau_s=float(current_order * current_correlation_s), ins_grade=grade.name,
                     heading_sigma_rad=float(heading), heading_drift_rad_s=float(grade.gyro_bias_rad_s),
                     velocity_error_order=int(current_order),
                     velocity_scale_sigma=float(grade.water_track_scale))


def aided_loop(tau_s: float, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The discrete (zero-order hold, step ``dt_s``) per-axis aided-INS error loop: (Φ (3, 3),
    Γ (3, 3)) for the state (δv m/s, φ rad, β rad/s) and the input (e_a m/s, b_a m/s², w_φ rad/s)."""
    a = 1.0 / tau_s
    k1, k2, k3 = 3.0 * a, 1.0 / EARTH_RADIUS_M - 3.0 * a * a / G_M_S2, -a**3 / G_M_S2
    big_a = np.array([[-k1, -G_M_S2, 0.0], [1.0 / EARTH_RADIUS_M - k2, 0.0, 1.0], [-k3, 0.0, 0.0]])
    big_b = np.array([[k1, 1.0, 0.0], [k2, 0.0, 1.0], [k3, 0.0, 0.0]])
    phi, gamma, *_ = cont2discrete((big_a, big_b, np.eye(3), np.zeros((3, 3))), dt_s, method="zoh")
    return phi, gamma


def draw_grade_error(t_s: np.ndarray, vel_ned_m_s: np.ndarray, grade: InsGrade, rng: np.random.Generator,
                     enabled: bool = True, *, latitude_deg: float = 70.0, current_sigma_m_s: float = 0.0,
                     current_correlation_s: float = 1800.0, current_order: int = 1,
                     heading_error: bool = True) -> NavError:
    """Draw the grade model's raw INS error at ``t_s`` (uniform clock from 0), given the vehicle's
    true velocity in I (n, 3) m/s (module docstring). Disabled → zeros, no attitude error.
    ``heading_error`` False: a perfect heading (δψ = 0; the same draws are taken)."""
    n = t_s.size
    dt = float(t_s[1] - t_s[0])
    # every draw unconditionally, in a fixed order, so the stream's use does not depend on switches
    heading0, eps_z = rng.standard_normal(2)
    eps_h = rng.standard_normal(2)
    acc = rng.standard_normal(2)
    scale = rng.standard_normal()
    arw = rng.standard_normal((n, 3))
    white = rng.standard_normal((n, 2))
    cur = rng.standard_normal((n, 2))
    cur0 = rng.standard_normal(2)
    if not enabled:
        return NavError(np.zeros((n, 3)), np.zeros((n, 3)))
    t = t_s - t_s[0]
    walk = np.zeros(n)
    walk[1:] = np.cumsum(arw[1:, 2]) * grade.arw_rad_rt_s * math.sqrt(dt)
    dpsi = (grade.heading_sigma_rad(latitude_deg) * heading0 + grade.gyro_bias_rad_s * eps_z * t + walk)
    if not heading_error:
        dpsi = np.zeros(n)
    v = vel_ned_m_s[:, :2]
    jv = np.stack([-v[:, 1], v[:, 0]], axis=-1)
    aid = (grade.water_track_scale * scale) * v + dpsi[:, None] * jv
    aid = aid + grade.water_track_noise_m_s / math.sqrt(dt) * white
    if current_sigma_m_s > 0:
        aid = aid + current_sigma_m_s * gauss_markov(cur, cur0, dt, current_correlation_s, current_order)
    phi, gamma = aided_loop(grade.aiding_tau_s, dt)
    sys_d = (phi, gamma, np.eye(3), np.zeros((3, 3)), dt)
    vel = np.zeros((n, 3))
    tilt = np.zeros((n, 2))
    b_a = grade.accel_bias_m_s2 * acc
    for axis in range(2):
        u = np.column_stack([aid[:, axis], np.full(n, b_a[axis]),
                             grade.arw_rad_rt_s / math.sqrt(dt) * arw[:, axis]])
        x0 = np.array([0.0, b_a[axis] / G_M_S2, grade.gyro_bias_rad_s * eps_h[axis]])
        x = lti_states(sys_d, u, x0)
        vel[:, axis], tilt[:, axis] = x[:, 0], x[:, 1]
    pos = np.zeros((n, 3))
    pos[1:] = np.cumsum(0.5 * (vel[1:] + vel[:-1]) * np.diff(t_s)[:, None], axis=0)
    return NavError(vel, pos, heading_err_rad=dpsi, tilt_err_rad=tilt)


def lti_states(sys_d: tuple, u: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """The states (n, 3) of ``scipy.signal.dlsim(sys_d, u, x0=x0)`` (``sys_d`` = (A, B, C, D, dt)),
    bit for bit: x_{k+1} = A x_k + B u_k with the same ``np.dot`` products, the inputs' B u_k all at
    once (a stacked ``matmul`` makes the same BLAS call per row as ``np.dot``) and one product and
    one sum per step into preallocated rows (dlsim also computes the outputs: four products per
    step; 12 500 steps: ~4 × faster)."""
    a = sys_d[0]
    bu = np.matmul(sys_d[1], np.asarray(u, dtype=float)[:, :, None])[:, :, 0]
    x = np.empty((bu.shape[0], a.shape[0]))
    x[0] = x0
    ax = np.empty(a.shape[0])
    for i in range(bu.shape[0] - 1):
        np.dot(a, x[i], out=ax)
        np.add(ax, bu[i], out=x[i + 1])
    return x


def gauss_markov(xi: np.ndarray, xi0: np.ndarray, dt_s: float, tau_s: float, order: int) -> np.ndarray:
    """A stationary, unit-σ Gauss–Markov process on a uniform clock (step ``dt_s``) from the unit
    normal draws ``xi`` (n, k) and ``xi0`` (k,), exactly discretised. ``order`` 1: the
    Ornstein–Uhlenbeck process y_k = a y_{k−1} + √(1 − a²) ξ_k, a = exp(−dt/τ) (rough: its
    spectrum falls as ω⁻²). ``order`` 2: that process smoothed once more by the same pole,
    z_k = a z_{k−1} + (1 − a) y_k, scaled by (1 + a)/√(1 + a²) to unit σ (stationary variance of z:
    (1 + a²)/(1 + a)²); z₀ is drawn from its stationary law given y₀ (mean y₀/(1 + a), σ a/(1 + a)).
    A smooth process (spectrum ∝ ω⁻⁴), like tidal and inertial currents."""
    a = math.exp(-dt_s / tau_s)
    drive = math.sqrt(1.0 - a * a) * xi
    drive[0] = xi[0]  # start in the stationary distribution
    y = lfilter([1.0], [1.0, -a], drive, axis=0)
    if order == 1:
        return y
    z0 = y[0] / (1.0 + a) + a / (1.0 + a) * xi0
    z_before = (z0 - (1.0 - a) * y[0]) / a  # z_{−1}: the filter's state before the first sample
    z, _ = lfilter([1.0 - a], [1.0, -a], y, axis=0, zi=(a * z_before)[None, :])
    return z * (1.0 + a) / math.sqrt(1.0 + a * a)


def recorded_attitude(rpy_rad: np.ndarray, error: NavError) -> np.ndarray:
    """The INS's recorded (roll, pitch, yaw) (n, 3) rad: the true one plus the heading error on yaw
    (wrapped to [−π, π)) and the tilt (about north, east) resolved on the vehicle's level axes."""
    if error.heading_err_rad is None or error.tilt_err_rad is None:
        return rpy_rad
    out = np.array(rpy_rad, dtype=float, copy=True)
    yaw = out[:, 2]
    cy, sy = np.cos(yaw), np.sin(yaw)
    tn, te = error.tilt_err_rad[:, 0], error.tilt_err_rad[:, 1]
    out[:, 0] += cy * tn + sy * te
    out[:, 1] += -sy * tn + cy * te
    out[:, 2] = wrap_rad(yaw + error.heading_err_rad)
    return out


def nav_error(nav: Nav, t_s: np.ndarray, vel_ned_m_s: np.ndarray, rpy_rad: np.ndarray,
              rng: np.random.Generator, noise: bool, distance_m: float, *, speed_m_s: float,
              latitude_deg: float = 70.0) -> tuple[NavError, StatedNav, np.ndarray]:
    """The scenario's INS error (``nav.resolved_model``), what the survey states about it, and the
    recorded attitude (n, 3) rad. ``noise`` False (noise-free run) or ``nav.noise_enabled`` False →
    no error, true attitude; the statement stays (it describes the INS, not the draw).
    ``speed_m_s``: the vehicle's nominal speed (stated sizes); ``latitude_deg``: the heading σ's."""
    enabled = noise and nav.noise_enabled
    if nav.resolved_model == "legacy":
        err = draw_nav_error(t_s, distance_m, nav.legacy_drift_fraction, rng, enabled=enabled,
                             schuler_ratio=nav.legacy_schuler_ratio,
                             random_error_ratio=nav.legacy_random_error_ratio,
                             correlation_s=nav.legacy_error_correlation_s)
        stated = legacy_stated(nav.legacy_drift_fraction, nav.legacy_schuler_ratio,
                               nav.legacy_random_error_ratio, nav.legacy_error_correlation_s, speed_m_s)
        return err, stated, rpy_rad
    g = grade(nav.grade)
    order = CURRENT_ORDERS[nav.current_model]
    err = draw_grade_error(t_s, vel_ned_m_s, g, rng, enabled, latitude_deg=latitude_deg,
                           current_sigma_m_s=nav.current_sigma_m_s,
                           current_correlation_s=nav.current_correlation_s, current_order=order,
                           heading_error=nav.attitude_error)
    stated = grade_stated(g, speed_m_s, latitude_deg, nav.current_sigma_m_s, nav.current_correlation_s,
                          order)
    rpy = recorded_attitude(rpy_rad, err) if nav.attitude_error else rpy_rad
    return err, stated, rpy


def make_nav_record(t_s: np.ndarray, true_pos_ned_m: np.ndarray, true_vel_ned_m_s: np.ndarray,
                    rpy_rad: np.ndarray, error: NavError, drift_fraction: float | None,
                    stated: StatedNav | None = None, surface_fix_t_s: np.ndarray | None = None,
                    burst: tuple[int, float] = (1, 1.0)) -> NavRecord:
    """The recorded navigation: back-smoothed position and velocity, raw position, exact fixes,
    the recorded attitude ``rpy_rad`` as given (see :func:`recorded_attitude`). The record states
    ``stated`` (nominal figures); without it only ``drift_fraction``. ``surface_fix_t_s``: more
    exact GPS fixes between the start and the end (surfacings, on the nav clock; none: as always).
    ``burst`` = (k, interval s): k exact fixes at the deployment and at the recovery
    (:func:`burst_fix_index`); the back-smoothing's anchors stay the first and the last sample
    (the burst's fix errors enter through :mod:`icesim.nav_faults`). k = 1: one fix each, as always."""
    stated = StatedNav(drift_fraction=drift_fraction) if stated is None else stated
    if burst[0] > 1:
        plain = make_nav_record(t_s, true_pos_ned_m, true_vel_ned_m_s, rpy_rad, error, drift_fraction,
                                stated, surface_fix_t_s)
        first, last = burst_fix_index(t_s, *burst, plain.gps_t_s[1:-1])
        rows = np.concatenate([first, np.searchsorted(t_s, plain.gps_t_s[1:-1]), last])
        return dataclasses.replace(plain, gps_t_s=t_s[rows].copy(), gps_pos_ned_m=true_pos_ned_m[rows].copy())
    if surface_fix_t_s is not None and len(surface_fix_t_s):
        return _piecewise_record(t_s, true_pos_ned_m, true_vel_ned_m_s, rpy_rad, error, stated,
                                 np.asarray(surface_fix_t_s, dtype=float))
    big_t = t_s[-1] - t_s[0]
    end = error.end_error_ned_m
    frac = ((t_s - t_s[0]) / big_t)[:, None]
    pos_s = true_pos_ned_m + error.pos_err_ned_m - frac * end
    pos_s[0], pos_s[-1] = true_pos_ned_m[0], true_pos_ned_m[-1]
    vel = true_vel_ned_m_s + error.vel_err_ned_m_s - end / big_t
    return NavRecord(
        t_s=t_s, pos_ned_m=pos_s, vel_ned_m_s=vel, rpy_rad=rpy_rad,
        pos_raw_ned_m=true_pos_ned_m + error.pos_err_ned_m,
        gps_t_s=np.array([t_s[0], t_s[-1]]),
        gps_pos_ned_m=np.stack([true_pos_ned_m[0], true_pos_ned_m[-1]]),
        **dataclasses.asdict(stated),  # the stated figures, one NavRecord field each
    )


def burst_fix_index(t_s: np.ndarray, k: int, interval_s: float, mid_fix_t_s: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The nav samples (indices into the uniform clock ``t_s``) of a burst of ``k`` fixes
    ``interval_s`` apart (each rounded to the nav clock) at the deployment (from the first sample on)
    and at the recovery (up to the last). Raises ScenarioError naming ``nav.gps_fixes_per_surfacing``
    if the bursts overlap each other or a mid-mission fix (``mid_fix_t_s``)."""
    dt = float(t_s[1] - t_s[0])
    offset = np.round(np.arange(k) * interval_s / dt).astype(np.int64)
    first, last = offset, t_s.size - 1 - offset[::-1]
    inner = np.searchsorted(t_s, np.zeros(0) if mid_fix_t_s is None else mid_fix_t_s - 1e-9)
    bounds = np.concatenate([[first[-1]], inner, [last[0]]])
    if np.any(np.diff(bounds) <= 0):
        raise ScenarioError(
            f"scenario key 'nav.gps_fixes_per_surfacing' = {k!r}: bursts of {k} fixes {interval_s:g} s "
            f"apart (nav.gps_fix_interval_s) do not fit between the surfacings of a "
            f"{t_s[-1] - t_s[0]:.6g} s mission")
    return first, last


def _piecewise_record(t_s, true_pos_ned_m, true_vel_ned_m_s, rpy_rad, error: NavError, stated: StatedNav,
                      fix_t_s: np.ndarray) -> NavRecord:
    """:func:`make_nav_record` with GPS fixes at t_0, every ``fix_t_s`` and t_n: the back-smoothing
    e_s(t) = e(t) − ℓ(t), ℓ the natural cubic spline through the raw error e at the fixes (zero at
    every fix; through the two end fixes only it would be the line (t/T) e(T) of before). A
    smoother's correction is smooth: a piecewise-linear ℓ would step the recorded velocity at every
    fix (measured on `paper` × 3 loops, seed 0: map 1.35 m against 0.73 m with the end fixes only)."""
    idx = np.unique(np.concatenate([[0], np.searchsorted(t_s, fix_t_s - 1e-9), [t_s.size - 1]]))
    knot_t, knot_e = t_s[idx], error.pos_err_ned_m[idx]
    corr = CubicSpline(knot_t, knot_e, bc_type="natural", axis=0)
    pos_s = true_pos_ned_m + error.pos_err_ned_m - corr(t_s)
    pos_s[idx] = true_pos_ned_m[idx]
    return NavRecord(
        t_s=t_s, pos_ned_m=pos_s, vel_ned_m_s=true_vel_ned_m_s + error.vel_err_ned_m_s - corr(t_s, 1),
        rpy_rad=rpy_rad, pos_raw_ned_m=true_pos_ned_m + error.pos_err_ned_m,
        gps_t_s=knot_t.copy(), gps_pos_ned_m=true_pos_ned_m[idx].copy(), **dataclasses.asdict(stated))
