"""Iceberg planforms (shapely) and keel meshes (trimesh), in the iceberg frame b.

Frame b: x, y horizontal, z down, metres; the origin is the centroid of the waterline outline.
Outlines are smooth random star-shaped polygons from a polar log-radius Fourier series,

    r(θ) = R · exp(α · Σ_{k=2..n} a_k cos(kθ + φ_k)),   a_k ~ N(0, 1) · k^-2,

sampled at ``N_VERTICES`` bearings θ (θ = atan2(y, x), so increasing θ runs north → east). α fixes
the isoperimetric quotient 4πA/P², R fixes the area.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
import trimesh
from scipy.optimize import brentq, linprog

from icesim.scenario import Iceberg, ScenarioError

N_VERTICES = 2048
N_RINGS = 16


def _area_perimeter(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Shoelace area (positive for increasing bearing) and perimeter of a closed ring."""
    area = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    perim = float(np.sum(np.hypot(np.roll(x, -1) - x, np.roll(y, -1) - y)))
    return area, perim


def _log_radius(iceberg: Iceberg) -> tuple[np.ndarray, np.ndarray]:
    """Bearings θ (rad) and the unscaled log-radius series f(θ), drawn from ``shape_seed``."""
    rng = np.random.default_rng(iceberg.shape_seed)
    k = np.arange(2, iceberg.n_harmonics + 1, dtype=float)
    amp = rng.standard_normal(k.size) * k**-2.0
    phase = rng.uniform(0.0, 2.0 * math.pi, k.size)
    theta = 2.0 * math.pi * np.arange(N_VERTICES) / N_VERTICES
    f = np.cos(np.outer(theta, k) + phase) @ amp
    return theta, f / max(float(np.max(np.abs(f))), 1e-12)


def _quotient(alpha: float, theta: np.ndarray, f: np.ndarray) -> float:
    r = np.exp(alpha * f)
    area, perim = _area_perimeter(r * np.cos(theta), r * np.sin(theta))
    return 4.0 * math.pi * area / perim**2


def make_outline(iceberg: Iceberg) -> shapely.Polygon:
    """The waterline outline in b (metres), centroid at the origin, with ``iceberg.area_m2`` and
    ``iceberg.perimeter_m`` matched to well within 0.5 %.

    Vertex order: increasing bearing atan2(y, x) about the series' centre, i.e. clockwise seen
    from above (north → east); equivalently the shoelace area in (x, y) is positive. The ring
    is not explicitly closed in the coordinate list given to shapely (shapely closes it).

    Raises ScenarioError if the quotient 4πA/P² cannot be reached by this shape family.
    """
    theta, f = _log_radius(iceberg)
    target = 4.0 * math.pi * iceberg.area_m2 / iceberg.perimeter_m**2
    q0 = _quotient(0.0, theta, f)
    alpha = 0.0
    if target < q0:
        lo = 0.0
        hi = 0.05
        # The unit-normalised series keeps r within exp(±α); α ≤ 6 still resolves at N_VERTICES.
        while hi <= 6.0:
            q_hi = _quotient(hi, theta, f)
            if q_hi < target:
                break
            lo = hi
            hi *= 1.25
        else:
            raise ScenarioError(
                f"scenario keys 'iceberg.area_m2' = {iceberg.area_m2!r} and 'iceberg.perimeter_m' = "
                f"{iceberg.perimeter_m!r}: isoperimetric quotient 4*pi*A/P^2 = {target:.4g} is below "
                f"what a smooth star-shaped outline with shape_seed {iceberg.shape_seed} reaches"
            )
        alpha = brentq(lambda a: _quotient(a, theta, f) - target, lo, hi, xtol=1e-12, rtol=1e-12)
    r = np.exp(alpha * f)
    x, y = r * np.cos(theta), r * np.sin(theta)
    area, _ = _area_perimeter(x, y)
    scale = math.sqrt(iceberg.area_m2 / area)
    x, y = x * scale, y * scale
    # Polygon centroid (shoelace formula), moved to the origin.
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    a6 = 3.0 * float(np.sum(cross))
    cx = float(np.sum((x + np.roll(x, -1)) * cross)) / a6
    cy = float(np.sum((y + np.roll(y, -1)) * cross)) / a6
    return shapely.Polygon(np.column_stack([x - cx, y - cy]))


def outline_xy(outline: shapely.Polygon) -> np.ndarray:
    """Exterior vertices (K, 2) without the closing repeat, oriented with positive shoelace area."""
    xy = np.asarray(outline.exterior.coords)[:-1]
    area, _ = _area_perimeter(xy[:, 0], xy[:, 1])
    return xy if area > 0 else xy[::-1].copy()


def kernel_point(xy: np.ndarray) -> np.ndarray:
    """A point from which the positively oriented ring ``xy`` is star-shaped (deepest in the
    kernel, by linear programming). Raises ValueError if the ring is not star-shaped."""
    a = xy
    e = np.roll(xy, -1, axis=0) - xy
    # cross(e_i, p - a_i) >= t  <=>  -(-e_y p_x + e_x p_y) + t <= -(e_x a_y - e_y a_x)
    a_ub = np.column_stack([e[:, 1], -e[:, 0], np.hypot(e[:, 0], e[:, 1])])
    b_ub = e[:, 1] * a[:, 0] - e[:, 0] * a[:, 1]
    centroid = xy.mean(axis=0)
    res = linprog([0.0, 0.0, -1.0], A_ub=a_ub, b_ub=b_ub,
                  bounds=[(None, None), (None, None), (None, float(np.ptp(xy)))], method="highs")
    if not res.success or res.x[2] <= 0:
        raise ValueError("outline is not star-shaped; cannot fan-triangulate its caps")
    p = res.x[:2]
    # Prefer the centroid when it is itself in the kernel (nicer fans).
    if np.all(e[:, 0] * (centroid[1] - a[:, 1]) - e[:, 1] * (centroid[0] - a[:, 0]) > 0):
        return centroid
    return p


def ring_scale(iceberg: Iceberg, z_m: np.ndarray) -> np.ndarray:
    """Horizontal scale of the keel's cross-section at depth ``z_m`` (about the centroid):
    1 at the waterline, 1 − taper_fraction at the draft, smooth (zero slope at the surface)."""
    zeta = np.asarray(z_m, dtype=float) / iceberg.draft_m
    return 1.0 - iceberg.taper_fraction * zeta**2


def make_keel(iceberg: Iceberg, outline: shapely.Polygon) -> trimesh.Trimesh:
    """Watertight keel mesh in b (metres, z down) from the waterline z = 0 to z = draft_m.

    ``N_RINGS`` copies of the outline at evenly spaced depths, each scaled about the centroid by
    :func:`ring_scale`; side quads split into two triangles; top and bottom caps are fans from a
    kernel point of the (star-shaped) outline. Faces are wound with outward normals, so the
    volume is positive.
    """
    xy = outline_xy(outline)
    k = xy.shape[0]
    z = np.linspace(0.0, iceberg.draft_m, N_RINGS)
    s = ring_scale(iceberg, z)
    rings = s[:, None, None] * xy[None, :, :]
    verts = np.concatenate([rings.reshape(-1, 2), np.repeat(z, k)[:, None]], axis=1)
    centre = kernel_point(xy)
    top_c = np.array([[centre[0], centre[1], 0.0]])
    bot_c = np.array([[s[-1] * centre[0], s[-1] * centre[1], iceberg.draft_m]])
    verts = np.concatenate([verts, top_c, bot_c])
    i = np.arange(k)
    j = np.arange(N_RINGS - 1)
    a = (j[:, None] * k + i[None, :]).ravel()
    b = (j[:, None] * k + ((i + 1) % k)[None, :]).ravel()
    c = a + k
    d = b + k
    side = np.concatenate([np.column_stack([a, b, c]), np.column_stack([b, d, c])])
    top_idx = N_RINGS * k
    bot_idx = top_idx + 1
    # Top cap normal points up (−z): wind against the ring; bottom cap (+z): with the ring.
    top = np.column_stack([np.full(k, top_idx), (i + 1) % k, i])
    last = (N_RINGS - 1) * k
    bottom = np.column_stack([np.full(k, bot_idx), last + i, last + (i + 1) % k])
    faces = np.concatenate([side, top, bottom]).astype(np.int64)
    return trimesh.Trimesh(vertices=verts, faces=faces, process=False, validate=False)
