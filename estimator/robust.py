"""Robust losses for iteratively reweighted least squares (IRLS) on whitened residuals.

The residuals are whitened, ``z = r / σ`` (dimensionless). Each loss has a tuning constant ``c``
(in the units of z, i.e. in σ) and three functions, vectorised over numpy arrays:

- ``rho(z)``: the loss, with ``rho(z) = z²/2 + O(z⁴)`` near 0 (the least-squares half-square);
- ``psi(z) = rho'(z)``: the influence function;
- ``weight(z) = psi(z) / z``: the IRLS weight, with its limit ``weight(0) = 1`` taken exactly.

IRLS solves a weighted least-squares problem with each row of the whitened system scaled by
``sqrt(weight(z))`` at the current residuals, and repeats; its fixed points are the stationary
points of ``Σ rho(z_i)`` (Holland & Welsch 1977, Eq. 3).

Losses (``u = z / c``):

================  ==================================  =====================  ===================
name              rho(z)                              weight(z)              default c (95 %)
================  ==================================  =====================  ===================
``"linear"``      z²/2                                1                      (none; c unused)
``"huber"``       z²/2 if |z| ≤ c, c|z| − c²/2        min(1, c/|z|)          1.345
``"cauchy"``      (c²/2) ln(1 + u²)                   1 / (1 + u²)           2.3849
``"soft_l1"``     c² (√(1 + u²) − 1)                  1 / √(1 + u²)          1.2871
``"tukey"``       (c²/6)(1 − (1 − u²)³) if |u| ≤ 1,   (1 − u²)² if |u| ≤ 1,  4.6851
                  c²/6 otherwise                      0 otherwise
================  ==================================  =====================  ===================

The default constants give 95 % asymptotic efficiency at the normal distribution,
``(E[psi'(Z)])² / E[psi(Z)²] = 0.95`` for Z ~ N(0, 1): Huber 1.345 (Huber 1981, *Robust
Statistics*, §4.6; Holland & Welsch 1977, Table 1), Cauchy 2.3849 and Tukey's biweight 4.6851
(Holland & Welsch 1977, Table 1). The soft-L1 (pseudo-Huber) constant 1.2871 was computed here by
the same formula; :func:`asymptotic_efficiency` evaluates it and the tests check all four.

**Relation to** ``scipy.optimize.least_squares(loss=..., f_scale=C)``: SciPy's losses act on the
squared scaled residual, ``ρ_s(s)`` with ``s = (f / C)²`` and ``ρ_s(s) = s`` near 0, and its cost is
``½ C² Σ ρ_s((f/C)²)``. Ours act on z itself; for ``"huber"``, ``"cauchy"`` and ``"soft_l1"``

    rho(z; c) = (c² / 2) · ρ_s((z / c)²),        i.e. f = z and f_scale = c,

so ``Σ rho(z_i)`` equals SciPy's ``cost`` for the same loss name with ``f_scale = c`` (the tests
check this). SciPy has no Tukey loss; its ``"linear"`` is ours with any ``c``.

**Rejection.** A residual is *rejected* when its weight falls below ``min_weight`` (default 0.25,
:data:`DEFAULT_MIN_WEIGHT`): ``|z| > rejection_z(loss)``, in closed form below. With the default
constants the rejection points are 5.38 (Huber), 4.13 (Cauchy), 4.99 (soft-L1) and 3.31 (Tukey) σ;
``"linear"`` rejects nothing. The flags are reported, not used to delete rows: the loss itself
already down-weights them.

**2-D residuals** (an A3 displacement, an A4 pair): :func:`row_weights` gives one weight per row
from the row's Euclidean norm, ``w(‖z‖)`` on both components. This is the IRLS weight of
``rho(‖z‖)``, whose gradient is ``psi(‖z‖) z / ‖z‖ = w(‖z‖) z``. The 95 % constants above are
for 1-D residuals; under a 2-D normal ‖z‖ is Rayleigh, and a row is down-weighted somewhat more
often than a scalar with the same c.

Validation: an unknown name, a non-finite or non-positive c raise
:class:`~estimator.errors.EstimatorError` naming the field and value; non-finite residuals raise
naming the first bad index and its value.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from estimator.errors import EstimatorError

#: ``scipy.special.ndtri(0.75)``, the normal's quartile: the scale of ``scipy.stats.median_abs_deviation
#: (scale="normal")``, by which :func:`mad_scale` divides (as SciPy does, bit for bit); written out so that
#: the fit does not import scipy.stats (≈ 0.3 s of a process's start-up)
NORMAL_MAD_SCALE = 0.6744897501960817

#: the weight below which :func:`rejected` flags a residual
DEFAULT_MIN_WEIGHT = 0.25

#: default tuning constants (σ units): 95 % asymptotic efficiency at the normal (module doc)
DEFAULT_C: dict[str, float] = {"linear": 1.0, "huber": 1.345, "cauchy": 2.3849, "soft_l1": 1.2871,
                               "tukey": 4.6851}

#: ``|u|`` above which u² would overflow; beyond it the forms in log / reciprocal space are used
_BIG = 1e150


# ---- the loss functions, in u = z / c --------------------------------------------------------------
# Each returns (rho, psi, weight) for z and c; all are exact at z = 0 and free of overflow for
# finite z (u² is never formed for |u| > _BIG).
def _linear(z: np.ndarray, c: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return 0.5 * z * z, z.copy(), np.ones_like(z)


def _huber(z: np.ndarray, c: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    a = np.abs(z)
    inner = a <= c
    rho = np.where(inner, 0.5 * np.minimum(a, c) ** 2, c * (a - 0.5 * c))
    psi = np.clip(z, -c, c)
    weight = c / np.maximum(a, c)                        # min(1, c/|z|); no division by 0
    return rho, psi, weight


def _inv_hypot1(u: np.ndarray) -> np.ndarray:
    """1 / √(1 + u²) without overflow (np.hypot scales internally)."""
    return 1.0 / np.hypot(1.0, u)


def _cauchy(z: np.ndarray, c: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    u = z / c
    a = np.abs(u)
    small = a < _BIG
    us = np.where(small, u, 0.0)
    # ln(1 + u²): log1p for accuracy near 0; 2 ln|u| where u² would overflow (exact there)
    log_term = np.where(small, np.log1p(us * us), 2.0 * np.log(np.where(small, 1.0, a)))
    weight = _inv_hypot1(u) ** 2                         # 1 / (1 + u²); underflows to 0 only for |u| ≳ 1e154
    return 0.5 * c * c * log_term, z * weight, weight


def _soft_l1(z: np.ndarray, c: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    u = z / c
    h = np.hypot(1.0, u)
    # √(1 + u²) − 1 = u² / (√(1 + u²) + 1): no cancellation near 0, no overflow for large u
    a = np.abs(u)
    ratio = np.where(np.isinf(a), 1.0, a / (h + 1.0))   # |u|/(√(1+u²)+1) → 1 as |u| → ∞
    rho = c * c * a * ratio
    weight = 1.0 / h
    return rho, z * weight, weight


def _tukey(z: np.ndarray, c: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    u = z / c
    inner = np.abs(u) <= 1.0
    s = np.where(inner, u, 0.0) ** 2
    t = np.where(inner, 1.0 - s, 0.0)                    # 1 − u² inside, 0 outside
    # 1 − (1 − s)³ = s (3 − 3s + s²): no cancellation for small s
    rho = np.where(inner, (c * c / 6.0) * s * (3.0 - 3.0 * s + s * s), c * c / 6.0)
    weight = t * t
    return rho, z * weight, weight


_FUNCTIONS: dict[str, Callable[[np.ndarray, float], tuple[np.ndarray, np.ndarray, np.ndarray]]] = {
    "linear": _linear, "huber": _huber, "cauchy": _cauchy, "soft_l1": _soft_l1, "tukey": _tukey}


def _rejection_u(name: str, m: float) -> float:
    """The |u| = |z|/c above which weight < m (closed-form inverse of the weight, 0 < m ≤ 1)."""
    if name == "linear":
        return np.inf
    if name == "huber":
        return 1.0 / m                                   # c/|z| < m
    if name == "cauchy":
        return float(np.sqrt(1.0 / m - 1.0))            # 1/(1 + u²) < m
    if name == "soft_l1":
        return float(np.sqrt(1.0 / (m * m) - 1.0))      # 1/√(1 + u²) < m
    return float(np.sqrt(1.0 - np.sqrt(m)))              # tukey: (1 − u²)² < m


# ---- the loss object ----------------------------------------------------------------------------
@dataclass(frozen=True)
class RobustLoss:
    """A named loss with tuning constant ``c`` (σ units; ``None`` → :data:`DEFAULT_C`)."""

    name: str = "linear"
    c: float | None = None

    def __post_init__(self) -> None:
        if self.name not in _FUNCTIONS:
            raise EstimatorError(f"RobustLoss.name = {self.name!r}: unknown loss; choose one of "
                                 f"{sorted(_FUNCTIONS)}")
        if self.c is None:
            object.__setattr__(self, "c", DEFAULT_C[self.name])
        c = self.c
        if isinstance(c, bool) or not isinstance(c, int | float | np.floating | np.integer):
            raise EstimatorError(f"RobustLoss.c = {c!r}: must be a finite number > 0")
        if not (np.isfinite(c) and c > 0):
            raise EstimatorError(f"RobustLoss.c = {c!r}: must be a finite number > 0")
        object.__setattr__(self, "c", float(c))

    def _eval(self, z) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        z = _residuals(z)
        with np.errstate(over="ignore", invalid="ignore"):   # only z/c beyond ~1e308 (tiny c)
            return _FUNCTIONS[self.name](z, self.c)

    def rho(self, z) -> np.ndarray:
        """The loss of each whitened residual (rho(z) ≈ z²/2 near 0)."""
        return self._eval(z)[0]

    def psi(self, z) -> np.ndarray:
        """The influence ``rho'(z)``."""
        return self._eval(z)[1]

    def weight(self, z) -> np.ndarray:
        """The IRLS weight ``psi(z)/z`` in [0, 1], 1 at z = 0."""
        return self._eval(z)[2]

    def rejection_z(self, min_weight: float = DEFAULT_MIN_WEIGHT) -> float:
        """The |z| beyond which the weight is below ``min_weight`` (``inf`` for ``"linear"``)."""
        m = _check_min_weight(min_weight)
        return float(self.c * _rejection_u(self.name, m))


def get_loss(loss: str | RobustLoss, c: float | None = None) -> RobustLoss:
    """A :class:`RobustLoss` from a name (with optional ``c``) or a loss (``c`` must then be None)."""
    if isinstance(loss, RobustLoss):
        if c is not None:
            raise EstimatorError(f"c = {c!r}: give the tuning constant in the RobustLoss, not twice")
        return loss
    if not isinstance(loss, str):
        raise EstimatorError(f"loss = {loss!r}: must be a loss name (str) or a RobustLoss")
    return RobustLoss(loss, c)


def list_losses() -> list[str]:
    """The loss names."""
    return sorted(_FUNCTIONS)


# ---- validation ---------------------------------------------------------------------------------
def _residuals(z, name: str = "z") -> np.ndarray:
    """``z`` as a float64 array; raises naming the first non-finite entry."""
    arr = np.asarray(z, dtype=np.float64)
    finite = np.isfinite(arr)
    if not finite.all():
        index = tuple(int(i) for i in np.argwhere(~finite)[0])
        where = f"[{', '.join(map(str, index))}]" if index else ""
        raise EstimatorError(f"{name}{where} = {arr[index].item()!r}: whitened residuals must be finite")
    return arr


def _check_min_weight(min_weight: float) -> float:
    if not (np.isfinite(min_weight) and 0 < min_weight <= 1):
        raise EstimatorError(f"min_weight = {min_weight!r}: must be in (0, 1]")
    return float(min_weight)


def _rows(z) -> np.ndarray:
    arr = _residuals(z)
    if arr.ndim != 2:
        raise EstimatorError(f"z has shape {arr.shape}: row residuals must be (m, d), e.g. (m, 2)")
    return arr


# ---- functional interface -----------------------------------------------------------------------
def rho(z, loss: str | RobustLoss = "linear", c: float | None = None) -> np.ndarray:
    """``rho(z)`` for the named loss (module doc)."""
    return get_loss(loss, c).rho(z)


def psi(z, loss: str | RobustLoss = "linear", c: float | None = None) -> np.ndarray:
    """``psi(z) = rho'(z)`` for the named loss."""
    return get_loss(loss, c).psi(z)


def weight(z, loss: str | RobustLoss = "linear", c: float | None = None) -> np.ndarray:
    """The IRLS weight ``psi(z)/z`` (1 at z = 0) for the named loss."""
    return get_loss(loss, c).weight(z)


def row_norms(z) -> np.ndarray:
    """Euclidean norm of each row of the whitened (m, d) residuals."""
    arr = _rows(z)
    return np.hypot.reduce(arr, axis=1) if arr.shape[1] else np.zeros(arr.shape[0])


def row_weights(z, loss: str | RobustLoss = "linear", c: float | None = None) -> np.ndarray:
    """One IRLS weight per row of (m, d) whitened residuals, ``w(‖z_i‖)`` (module doc); shape (m,).
    Scale both components of row i by ``sqrt(w_i)``."""
    return get_loss(loss, c).weight(row_norms(z))


def rejected(z, loss: str | RobustLoss = "linear", c: float | None = None, *,
             min_weight: float = DEFAULT_MIN_WEIGHT) -> np.ndarray:
    """Bool flags, same shape as ``z``: ``|z| > rejection_z`` (the weight is below ``min_weight``)."""
    lo = get_loss(loss, c)
    return np.abs(_residuals(z)) > lo.rejection_z(min_weight)


def rejected_rows(z, loss: str | RobustLoss = "linear", c: float | None = None, *,
                  min_weight: float = DEFAULT_MIN_WEIGHT) -> np.ndarray:
    """Bool flag per row of (m, d) residuals, from the row norm (as :func:`row_weights`)."""
    lo = get_loss(loss, c)
    return row_norms(z) > lo.rejection_z(min_weight)


def mad_scale(z, *, floor: float = 1e-12) -> float:
    """Robust scale of residuals: ``1.4826 · median(|z − median(z)|)`` (the normal-consistent MAD,
    ``scipy.stats.median_abs_deviation(scale="normal")``), never below ``floor``. Use it to
    rescale whitened residuals when the σ's are only relative (μ weighting): ``z / mad_scale(z)``.
    All entries of ``z`` (any shape) are pooled."""
    arr = _residuals(z).ravel()
    if arr.size == 0:
        raise EstimatorError("z is empty: no scale can be estimated")
    if not (np.isfinite(floor) and floor > 0):
        raise EstimatorError(f"floor = {floor!r}: must be a finite number > 0")
    mad = np.median(np.abs(arr - np.median(arr))) / NORMAL_MAD_SCALE   # median_abs_deviation(scale="normal")
    return max(float(mad), float(floor))


def asymptotic_efficiency(loss: str | RobustLoss, c: float | None = None) -> float:
    """Asymptotic efficiency at the normal, ``(E[psi'(Z)])² / E[psi(Z)²]``, Z ~ N(0, 1), with
    ``E[psi'(Z)] = E[Z psi(Z)]`` (Stein's identity; psi is absolutely continuous). By quadrature."""
    from scipy.integrate import quad  # here, not at import: the fit never calls this
    from scipy.stats import norm

    lo = get_loss(loss, c)

    def f(z: float) -> float:
        return float(lo.psi(np.array([z]))[0])

    def e(g: Callable[[float], float]) -> float:
        return quad(lambda z: g(z) * norm.pdf(z), -np.inf, np.inf, limit=200)[0]

    return e(lambda z: z * f(z)) ** 2 / e(lambda z: f(z) ** 2)
