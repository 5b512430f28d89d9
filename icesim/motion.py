"""True iceberg motion in the inertial frame I (NED, metres, seconds, radians).

The iceberg translates horizontally along a constant direction with a slowly varying speed, and
yaws with a slowly varying rate. Both vary as

    value(t) = lo + (hi − lo) · (0.5 + 0.5 g(t)),   g(t) = ½ [sin(ω₁t + φ₁) + sin(ω₂t + φ₂)],

so |g| ≤ 1 keeps them inside the configured ranges (lo == hi gives an exactly constant value).
Positions and heading are the closed-form integrals, so velocity and rate are exact derivatives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from icesim.scenario import Motion


@dataclass(frozen=True)
class Variation:
    """value(t) = lo + (hi − lo)(0.5 + 0.5 g(t)) with g a mean of two sinusoids; SI units."""

    lo: float
    hi: float
    omega_rad_s: tuple[float, float]
    phase_rad: tuple[float, float]

    @classmethod
    def draw(cls, lo: float, hi: float, period_range_s: tuple[float, float],
             rng: np.random.Generator) -> Variation:
        periods = rng.uniform(period_range_s[0], period_range_s[1], 2)
        phases = rng.uniform(0.0, 2.0 * math.pi, 2)
        return cls(float(lo), float(hi), tuple(2.0 * math.pi / periods), tuple(phases))

    def value(self, t_s: np.ndarray) -> np.ndarray:
        t = np.asarray(t_s, dtype=float)
        g = 0.5 * sum(np.sin(w * t + p) for w, p in zip(self.omega_rad_s, self.phase_rad, strict=True))
        return self.lo + (self.hi - self.lo) * (0.5 + 0.5 * g)

    def integral(self, t_s: np.ndarray) -> np.ndarray:
        """∫₀ᵗ value(τ) dτ, in closed form."""
        t = np.asarray(t_s, dtype=float)
        ig = 0.5 * sum((np.cos(p) - np.cos(w * t + p)) / w
                       for w, p in zip(self.omega_rad_s, self.phase_rad, strict=True))
        return self.lo * t + (self.hi - self.lo) * (0.5 * t + 0.5 * ig)


@dataclass(frozen=True)
class IcebergMotion:
    """Planar rigid motion of b in I: position p(t) of the b origin (NED, z = 0) and heading ψ(t)
    (yaw of b in I, positive north → east), so that x_I = p(t) + Rz(ψ(t)) x_b."""

    pos0_ned_m: tuple[float, float, float]
    heading0_rad: float
    drift_direction_rad: float
    speed: Variation
    rate: Variation

    @classmethod
    def draw(cls, motion: Motion, rng: np.random.Generator) -> IcebergMotion:
        """Random periods and phases, and ψ(0) ~ U[0, 2π), from ``rng`` (position at the origin;
        see :meth:`anchored`)."""
        heading0 = float(rng.uniform(0.0, 2.0 * math.pi))
        speed = Variation.draw(*motion.speed_range_m_s, motion.variation_period_range_s, rng)
        rate = Variation.draw(*motion.heading_rate_range_rad_s, motion.variation_period_range_s, rng)
        return cls((0.0, 0.0, 0.0), heading0, motion.drift_direction_rad, speed, rate)

    def anchored(self, start_b_m: np.ndarray) -> IcebergMotion:
        """The same motion, translated so that the b-frame point ``start_b_m`` is at the NED
        origin horizontally at t = 0 (the vehicle's start = the first GPS fix)."""
        q = np.asarray(start_b_m, dtype=float)
        c, s = math.cos(self.heading0_rad), math.sin(self.heading0_rad)
        p0 = (-(c * q[0] - s * q[1]), -(s * q[0] + c * q[1]), 0.0)
        return IcebergMotion(p0, self.heading0_rad, self.drift_direction_rad, self.speed, self.rate)

    def _direction(self) -> np.ndarray:
        return np.array([math.cos(self.drift_direction_rad), math.sin(self.drift_direction_rad), 0.0])

    def position_ned_m(self, t_s: np.ndarray) -> np.ndarray:
        """p(t), shape (..., 3)."""
        dist = self.speed.integral(t_s)
        return np.asarray(self.pos0_ned_m) + np.multiply.outer(dist, self._direction())

    def velocity_ned_m_s(self, t_s: np.ndarray) -> np.ndarray:
        """ṗ(t), shape (..., 3)."""
        return np.multiply.outer(self.speed.value(t_s), self._direction())

    def heading_rad(self, t_s: np.ndarray) -> np.ndarray:
        """ψ(t) (unwrapped)."""
        return self.heading0_rad + self.rate.integral(t_s)

    def rate_rad_s(self, t_s: np.ndarray) -> np.ndarray:
        """ψ̇(t)."""
        return self.rate.value(t_s)
