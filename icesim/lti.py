"""The two linear-system tools the nav error models use, without importing ``scipy.signal``.

``scipy.signal`` loads ``scipy.stats`` (its peak finding) and parses hundreds of docstrings when
imported: ≈ 0.3 s of every simulation's start-up on this project's machine, for two small calls.
This module gives the same results bit for bit (``tests/test_startup_lti_savgol.py`` checks both
against SciPy on drawn inputs):

- :func:`cont2discrete` with ``method="zoh"``: a continuous state space (A, B, C, D) held over a
  step ``dt`` (s), through one matrix exponential of the block matrix ``[[A, B], [0, 0]] dt``
  (``scipy.linalg.expm``, as SciPy does);
- :func:`lfilter` for a first-order recursive filter ``b = [b0]``, ``a = [1, a1]`` along an axis,
  ``y_k = b0 x_k + z_{k−1}``, ``z_k = −a1 y_k``, the operations of SciPy's direct form II
  transposed in the same order (its padded ``b1 = 0`` term adds an exact zero).

Anything else (another method, a longer filter) raises ``ValueError``, never an approximation.
Units are the caller's (the nav clock's seconds; the filtered signals' own units).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm


def cont2discrete(system: tuple, dt: float, method: str = "zoh") -> tuple:
    """``scipy.signal.cont2discrete((A, B, C, D), dt, method="zoh")``: ``(Ad, Bd, C, D, dt)`` with
    ``[[Ad, Bd], [0, I]] = expm([[A, B], [0, 0]] dt)``."""
    if method != "zoh":
        raise ValueError(f"method = {method!r}: only 'zoh' is implemented here")
    if len(system) != 4:
        raise ValueError(f"system has {len(system)} parts: expected the state space (A, B, C, D)")
    a, b, c, d = system
    em = np.vstack((np.hstack((a, b)),
                    np.hstack((np.zeros((b.shape[1], a.shape[0])), np.zeros((b.shape[1], b.shape[1]))))))
    ms = expm(dt * em)[:a.shape[0], :]
    return ms[:, 0:a.shape[1]], ms[:, a.shape[1]:], c, d, dt


def lfilter(b, a, x, axis: int = -1, zi=None):
    """``scipy.signal.lfilter(b, a, x, axis, zi)`` for ``len(b) == 1`` and ``len(a) == 2``: y, or
    ``(y, zf)`` when ``zi`` is given (shape of ``x`` with ``axis`` of length 1, as SciPy's)."""
    b = np.asarray(b, dtype=float).ravel()
    a = np.asarray(a, dtype=float).ravel()
    if b.size != 1 or a.size != 2:
        raise ValueError(f"b has {b.size} and a has {a.size} coefficients: only b = [b0], a = [1, a1] "
                         "is implemented here")
    if a[0] == 0:
        raise ValueError("a[0] = 0: the filter is not normalisable")
    b0, a1 = float(b[0] / a[0]), float(a[1] / a[0])   # SciPy normalises by a[0] first
    xm = np.moveaxis(np.asarray(x, dtype=float), axis, 0)
    rows = xm.reshape(xm.shape[0], -1)
    if zi is None:
        state = np.zeros(rows.shape[1])
    else:
        state = np.moveaxis(np.asarray(zi, dtype=float), axis, 0).reshape(-1).copy()
        if state.size != rows.shape[1]:
            raise ValueError(f"zi has {state.size} values: expected {rows.shape[1]} (one per series)")
    out = np.empty_like(rows)
    for j in range(rows.shape[1]):     # per series, in Python floats: the same IEEE operations
        z = float(state[j])
        ys: list[float] = []
        keep = ys.append
        for v in rows[:, j].tolist():
            y = z + b0 * v
            keep(y)
            z = v * 0.0 - y * a1
        out[:, j] = ys
        state[j] = z
    y = np.moveaxis(out.reshape(xm.shape), 0, axis)
    if zi is None:
        return y
    zf_shape = list(xm.shape)
    zf_shape[0] = 1
    return y, np.moveaxis(state.reshape(zf_shape), 0, axis)
