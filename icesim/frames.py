"""Small planar-rotation helpers shared by the simulator (frames I and b, radians)."""

from __future__ import annotations

import numpy as np


def rot_z(angle_rad: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """Rz(angle) applied to vectors (..., 3) (or (..., 2)); angle broadcasts over the leading axes."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    out = np.array(vec, dtype=float, copy=True)
    out[..., 0] = c * vec[..., 0] - s * vec[..., 1]
    out[..., 1] = s * vec[..., 0] + c * vec[..., 1]
    return out


def j_times(vec: np.ndarray) -> np.ndarray:
    """J x with J = [[0, −1], [1, 0]] on the horizontal part; the z component becomes 0."""
    out = np.zeros_like(np.asarray(vec, dtype=float))
    out[..., 0] = -vec[..., 1]
    out[..., 1] = vec[..., 0]
    return out


def wrap_rad(angle_rad: np.ndarray) -> np.ndarray:
    """Wrap to [−π, π)."""
    return (np.asarray(angle_rad) + np.pi) % (2.0 * np.pi) - np.pi
