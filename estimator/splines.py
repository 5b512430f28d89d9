"""B-spline bases over :class:`scipy.interpolate.BSpline` (Eqs. 2–5).

A :class:`SplineBasis` is an open-uniform (clamped) knot vector over exactly ``[t_first_s, t_last_s]``
with ``elements`` equal spans and degree ``degree``. It has ``elements + degree`` basis functions.
Evaluating it outside its span raises :class:`EstimatorError`: B-splines are never extrapolated.

Times are seconds since the mission start; the values carry whatever unit their control points
have (metres for the iceberg position, radians for its heading).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.interpolate import BSpline

from estimator.errors import EstimatorError


def clamped_knots(t_first_s: float, t_last_s: float, degree: int, elements: int) -> np.ndarray:
    """Open-uniform knots: ``degree + 1`` copies of each end, ``elements - 1`` uniform interior knots."""
    if not (np.isfinite(t_first_s) and np.isfinite(t_last_s) and t_last_s > t_first_s):
        raise EstimatorError(f"spline span [{t_first_s!r}, {t_last_s!r}] s must be finite and increasing")
    if degree < 1 or elements < 1:
        raise EstimatorError(f"spline degree = {degree!r} and elements = {elements!r} must both be >= 1")
    inner = np.linspace(t_first_s, t_last_s, elements + 1)
    return np.concatenate([np.full(degree, t_first_s), inner, np.full(degree, t_last_s)])


@dataclass(frozen=True, eq=False)
class SplineBasis:
    """Clamped B-spline basis over ``[t_first_s, t_last_s]`` (Eqs. 2–3: ``x(t) = B(t) P``)."""

    t_first_s: float
    t_last_s: float
    degree: int
    elements: int
    name: str = "spline"
    knots: np.ndarray = field(init=False, repr=False)
    _deriv: tuple = field(init=False, repr=False)

    def __post_init__(self) -> None:
        knots = clamped_knots(float(self.t_first_s), float(self.t_last_s), int(self.degree),
                              int(self.elements))
        object.__setattr__(self, "knots", knots)
        n = self.n_basis
        eye = np.eye(n)
        spline = BSpline(knots, eye, self.degree, extrapolate=False)
        # Eq. 4–5: the derivative basis, one BSpline per order, cached.
        object.__setattr__(self, "_deriv", (spline, spline.derivative(1),
                                            spline.derivative(2) if self.degree >= 2 else None))

    @property
    def n_basis(self) -> int:
        return self.elements + self.degree

    @property
    def span_edges_s(self) -> np.ndarray:
        """The ``elements + 1`` distinct knots (span boundaries), seconds."""
        return self.knots[self.degree:self.degree + self.elements + 1]

    def greville_s(self) -> np.ndarray:
        """Greville abscissae: coefficients that reproduce the linear function ``t`` exactly."""
        k = self.degree
        return np.array([self.knots[j + 1:j + k + 1].mean() for j in range(self.n_basis)])

    def _check(self, t_s: np.ndarray) -> np.ndarray:
        t_s = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
        bad = ~(np.isfinite(t_s) & (t_s >= self.t_first_s) & (t_s <= self.t_last_s))
        if bad.any():
            i = int(np.argmax(bad))
            raise EstimatorError(
                f"{self.name}: t_s[{i}] = {t_s[i]!r} s is outside the spline span "
                f"[{self.t_first_s!r}, {self.t_last_s!r}] s (B-splines are never extrapolated)"
            )
        return t_s

    def values(self, t_s: np.ndarray) -> sp.csr_array:
        """Sparse value basis ``B(t)``, shape (len(t), n_basis) (Eq. 2)."""
        t_s = self._check(t_s)
        return sp.csr_array(BSpline.design_matrix(t_s, self.knots, self.degree, extrapolate=False))

    def derivative(self, t_s: np.ndarray, order: int = 1) -> np.ndarray:
        """Dense derivative basis ``d^order B / dt^order``, shape (len(t), n_basis), per s^order (Eq. 4)."""
        t_s = self._check(t_s)
        if order == 0:
            return self.values(t_s).toarray()
        if order > self.degree:
            return np.zeros((t_s.size, self.n_basis))
        spline = self._deriv[order] if order <= 2 else self._deriv[0].derivative(order)
        out = spline(t_s)
        # The right end of the span: scipy returns the limit from the left; NaN cannot occur inside.
        return np.nan_to_num(out, nan=0.0)

    def evaluate(self, coefficients: np.ndarray, t_s: np.ndarray, order: int = 0) -> np.ndarray:
        """``d^order/dt^order B(t) c`` for coefficients of shape (n_basis,) or (n_basis, m)."""
        c = np.asarray(coefficients, dtype=np.float64)
        if c.shape[0] != self.n_basis:
            raise EstimatorError(f"{self.name}: {c.shape[0]} coefficients for {self.n_basis} basis "
                                 "functions")
        basis = self.values(t_s) if order == 0 else self.derivative(t_s, order)
        return basis @ c

    def check_coverage(self, t_s: np.ndarray) -> None:
        """Raise :class:`EstimatorError` if a knot span holds no sample time (unsupported span)."""
        edges = self.span_edges_s
        t_s = np.asarray(t_s, dtype=np.float64)
        counts = np.histogram(t_s, bins=edges)[0]
        empty = np.flatnonzero(counts == 0)
        if empty.size:
            j = int(empty[0])
            raise EstimatorError(
                f"{self.name}: knot span {j} [{edges[j]:.6g}, {edges[j + 1]:.6g}] s contains no "
                f"soundings; use fewer elements or a shorter sounding interval"
            )

