"""The built map as a likelihood field: the iceberg's wall at the vehicle's depth, in the map's b frame.

The map is what ``python -m estimator`` writes into its output folder: ``estimate.nc`` holds the
DVL soundings in b (``sounding_b_m``, m; b is the estimate's iceberg frame, north-like, east-like,
down, with its own gauges: ψ(t_1) = 0 and the A5 centring) and, when the fit computed its
covariance, each sounding's shape covariance (``sounding_shape_cov_b_m2``, m², the rigid gauge
removed: the map's own σ's). The soundings trace the wall at the mapping vehicle's depth; the
wall is their polyline, densified between neighbours closer than ``max_gap_m`` (a longer gap is a
hole in the map, not ice).

:class:`MapField` precomputes on a square grid (``cell_m``) each cell's distance to the nearest
wall point and that point's σ: exactly (a ``scipy.spatial.KDTree`` of the densified wall) for the
cells within ``band_m`` of the wall, found on a coarse grid's ``scipy.ndimage.distance_transform_edt``,
and ``band_m`` beyond (a range that ends that far from the map is an outlier either way). A point's
distance is read by bilinear interpolation (``scipy.ndimage.map_coordinates``, or the same rule in
the compiled kernel), so one lookup for every particle costs a few array operations. It also holds
which cells lie inside the iceberg (the polygon the soundings enclose, on the coarse grid), where a
vehicle cannot be.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage
from scipy.spatial import KDTree

from estimator.errors import EstimatorError


@dataclass(frozen=True, eq=False)
class MapField:
    """Distance and σ fields of the map's wall on a grid in b (m). Row = first axis of b."""

    origin_m: np.ndarray          # (2,) b coordinates of cell (0, 0)'s centre, m
    cell_m: float                 # grid spacing, m
    distance_m: np.ndarray        # (nx, ny) float32: distance to the nearest wall point, m
    sigma_m: np.ndarray           # (nx, ny) float32: the nearest sounding's 1-σ per axis, m
    inside: np.ndarray            # (nx, ny) bool: inside the iceberg's outline
    wall_b_m: np.ndarray          # (m, 2) the densified wall points, b, m
    depth_m: float                # median depth of the soundings (b's z, down), m
    map_sigma_m: float            # median per-axis σ of the map's shape, m
    band_m: float                 # distances are exact up to this, capped at it beyond, m

    @classmethod
    def from_soundings(cls, xy_b_m: np.ndarray, sigma_m: np.ndarray | float, depth_m: float = 0.0, *,
                       cell_m: float = 0.5, margin_m: float = 300.0, max_gap_m: float = 10.0,
                       band_m: float = 25.0, coarse_m: float = 4.0) -> MapField:
        """Build the fields from soundings (n, 2) in b (m, in the order flown) and their per-axis
        σ (n,) or one σ for all (m)."""
        xy = np.asarray(xy_b_m, dtype=np.float64)
        if xy.ndim != 2 or xy.shape[1] != 2 or xy.shape[0] < 3:
            raise EstimatorError(f"map soundings have shape {xy.shape}; (n >= 3, 2) are needed")
        bad = ~np.isfinite(xy).all(axis=1)
        if bad.any():
            i = int(np.argmax(bad))
            raise EstimatorError(f"map sounding_b_m[{i}] = {xy[i].tolist()} is not finite")
        sig = np.broadcast_to(np.asarray(sigma_m, dtype=np.float64), (xy.shape[0],))
        if not (cell_m > 0 and np.isfinite(cell_m)):
            raise EstimatorError(f"cell_m = {cell_m!r} must be a positive number of metres")
        # densify the polyline: points every cell_m / 2 between soundings closer than max_gap_m
        step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
        pts, sgs = [xy], [sig]
        for k in np.flatnonzero((step > cell_m / 2) & (step <= max_gap_m)):
            f = np.arange(1, int(np.ceil(step[k] / (cell_m / 2))))[:, None] / np.ceil(step[k] / (cell_m / 2))
            pts.append(xy[k] + f * (xy[k + 1] - xy[k]))
            sgs.append(np.full(f.shape[0], max(sig[k], sig[k + 1])))
        wall, wall_sig = np.concatenate(pts), np.concatenate(sgs)
        lo = wall.min(axis=0) - margin_m
        shape = np.ceil((wall.max(axis=0) + margin_m - lo) / cell_m).astype(int) + 1
        # the distance is exact (a KDTree of the wall points) within band_m of the wall and capped
        # at band_m beyond: the cells near the wall found on a coarse grid (its distance transform)
        k = max(1, round(coarse_m / cell_m))
        coarse_shape = -(-shape // k)
        cij = np.floor((wall - lo) / (cell_m * k) + 0.5 / k).astype(int)
        free = np.ones(coarse_shape, dtype=bool)
        free[cij[:, 0], cij[:, 1]] = False
        near = ndimage.distance_transform_edt(free) * cell_m * k <= band_m + 2.0 * cell_m * k
        ci, cj = np.nonzero(near)
        sub = np.arange(k)
        fi = (ci[:, None, None] * k + sub[:, None]).repeat(k, axis=2).ravel()
        fj = (cj[:, None, None] * k + sub[None, :]).repeat(k, axis=1).ravel()
        keep = (fi < shape[0]) & (fj < shape[1])
        fi, fj = fi[keep], fj[keep]
        dist = np.full(tuple(shape), band_m, dtype=np.float32)
        sig_grid = np.full(tuple(shape), float(np.median(sig)), dtype=np.float32)
        d, nearest = KDTree(wall).query(np.column_stack([fi, fj]) * cell_m + lo,
                                        distance_upper_bound=band_m)
        hit = np.isfinite(d)
        dist[fi[hit], fj[hit]] = d[hit]
        sig_grid[fi[hit], fj[hit]] = wall_sig[nearest[hit]]
        inside = np.repeat(np.repeat(_inside(xy, lo, cell_m * k, coarse_shape), k, 0), k, 1)
        return cls(origin_m=lo, cell_m=float(cell_m), distance_m=dist, sigma_m=sig_grid,
                   inside=inside[:shape[0], :shape[1]], wall_b_m=wall, depth_m=float(depth_m),
                   map_sigma_m=float(np.median(sig)), band_m=float(band_m))

    @classmethod
    def from_map_dir(cls, map_dir: str | Path, **kwargs) -> MapField:
        """The map of a ``python -m estimator`` output folder (its ``estimate.nc``)."""
        from estimator.estimate import read_estimate

        path = Path(map_dir) / "estimate.nc"
        if not path.is_file():
            raise EstimatorError(f"map folder {str(map_dir)!r} has no estimate.nc (write one with "
                                 "python -m estimator SURVEY --out MAP_DIR)")
        return cls.from_estimate(read_estimate(path), **kwargs)

    @classmethod
    def from_estimate(cls, estimate, *, default_sigma_m: float = 1.0, **kwargs) -> MapField:
        """The map of an :class:`estimator.Estimate`: its soundings in b and, if it has them, the
        per-axis σ of their shape covariance (else ``default_sigma_m`` for all)."""
        cov = estimate.sounding_shape_cov_b_m2
        sigma = (np.sqrt(np.trace(cov, axis1=1, axis2=2) / 2.0) if cov is not None
                 else np.full(estimate.n, float(default_sigma_m)))
        return cls.from_soundings(estimate.sounding_b_m[:, :2], sigma,
                                  float(np.median(estimate.sounding_b_m[:, 2])), **kwargs)

    def _coords(self, xy_b_m: np.ndarray) -> np.ndarray:
        return ((np.asarray(xy_b_m) - self.origin_m) / self.cell_m).T

    def distance(self, xy_b_m: np.ndarray) -> np.ndarray:
        """Distance (m) of points (k, 2) in b to the wall, exact (to the grid's bilinear
        interpolation) up to ``band_m`` and ``band_m`` beyond it and off the grid."""
        return ndimage.map_coordinates(self.distance_m, self._coords(xy_b_m), order=1, mode="nearest")

    def sigma(self, xy_b_m: np.ndarray) -> np.ndarray:
        """The per-axis σ (m) of the sounding nearest to each point (k, 2) in b."""
        return ndimage.map_coordinates(self.sigma_m, self._coords(xy_b_m), order=0, mode="nearest")

    def is_inside(self, xy_b_m: np.ndarray) -> np.ndarray:
        """Whether each point (k, 2) in b lies inside the iceberg's outline."""
        c = np.rint(self._coords(xy_b_m)).astype(np.int64)
        off = self._off_grid(c)
        i = np.clip(c[0], 0, self.inside.shape[0] - 1)
        j = np.clip(c[1], 0, self.inside.shape[1] - 1)
        return self.inside[i, j] & ~off

    def _off_grid(self, c: np.ndarray) -> np.ndarray:
        return ((c[0] < 0) | (c[1] < 0) | (c[0] > self.distance_m.shape[0] - 1)
                | (c[1] > self.distance_m.shape[1] - 1))


def _inside(xy: np.ndarray, lo: np.ndarray, cell_m: float, shape: np.ndarray) -> np.ndarray:
    """Cells inside the polygon the soundings enclose (the largest part of its valid form)."""
    import shapely

    poly = shapely.make_valid(shapely.Polygon(xy))
    parts = [g for g in getattr(poly, "geoms", [poly]) if g.geom_type == "Polygon"]
    if not parts:
        return np.zeros(tuple(shape), dtype=bool)
    poly = max(parts, key=lambda g: g.area)
    gx = lo[0] + cell_m * np.arange(shape[0])
    gy = lo[1] + cell_m * np.arange(shape[1])
    xx, yy = np.meshgrid(gx, gy, indexing="ij")
    return shapely.contains_xy(poly, xx, yy)
