"""The Savitzky–Golay smoother of :func:`estimator.uncertainty.dvl_noise_correlation_s`, without
importing ``scipy.signal``.

``scipy.signal`` loads ``scipy.stats`` and parses hundreds of docstrings when imported (≈ 0.3 s of a
process's start-up on this project's machine) for this one call. :func:`savgol_filter` is
``scipy.signal.savgol_filter(x, window_length, polyorder, axis=axis)`` (``deriv = 0``,
``delta = 1``, ``mode = "interp"``), bit for bit: the same steps on the same SciPy and NumPy calls
(``tests/test_startup_lti_savgol.py`` checks it against SciPy on drawn inputs):

1. the convolution coefficients: the least-squares solution (``scipy.linalg.lstsq``, cutoff
   ``eps · max(A.shape)``) of ``A c = e₀``, ``A`` the Vandermonde matrix of the powers
   ``0 … polyorder`` of the window's sample offsets, reversed for a convolution;
2. ``scipy.ndimage.convolve1d`` of the samples with them, zero padded (``mode="constant"``);
3. at each end, the ``window_length // 2`` samples nearest to it replaced by the values of a
   degree-``polyorder`` polynomial fitted (least squares on column-scaled powers, as
   ``numpy.polyfit``) to the ``window_length`` samples at that end.

Units: those of ``x``; the samples are taken as equally spaced (the filter has no clock).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lstsq
from scipy.ndimage import convolve1d


def savgol_coeffs(window_length: int, polyorder: int) -> np.ndarray:
    """``scipy.signal.savgol_coeffs(window_length, polyorder)``: the smoothing filter's
    coefficients (``use="conv"``, centred)."""
    if polyorder >= window_length:
        raise ValueError(f"polyorder = {polyorder} must be less than window_length = {window_length}")
    halflen, rem = divmod(window_length, 2)
    pos = halflen if rem else halflen - 0.5
    x = np.flip(np.arange(-pos, window_length - pos, dtype=np.float64))
    order = np.reshape(np.arange(polyorder + 1, dtype=np.float64), (-1, 1))
    a = x ** order
    y = np.zeros(polyorder + 1, dtype=np.float64)
    y[0] = 1.0
    return lstsq(a, y, cond=np.finfo(np.float64).eps * max(a.shape))[0]


def _polyfit(x: np.ndarray, y: np.ndarray, deg: int) -> np.ndarray:
    """``numpy.polyfit(x, y, deg)`` as ``scipy.signal``'s own copy computes it (highest power first)."""
    powers = np.flip(np.arange(deg + 1, dtype=x.dtype))
    lhs = x[:, None] ** powers[None, :]
    scale = np.sqrt(np.sum(lhs * lhs, axis=0))
    lhs /= scale
    c = lstsq(lhs, y, cond=x.shape[0] * np.finfo(x.dtype).eps)[0]
    return (c.T / scale).T


def _fit_edge(x: np.ndarray, window_start: int, window_stop: int, interp_start: int, interp_stop: int,
              polyorder: int, y: np.ndarray) -> None:
    """Replace ``y[interp_start:interp_stop]`` (axis 0) by the polynomial fitted to
    ``x[window_start:window_stop]``."""
    edge = x[window_start:window_stop]
    edge = np.reshape(edge, (edge.shape[0], -1))
    coeffs = _polyfit(np.arange(0, window_stop - window_start, dtype=x.dtype), edge, polyorder)
    i = np.reshape(np.arange(interp_start - window_start, interp_stop - window_start, dtype=coeffs.dtype),
                   (-1, 1))
    values = np.zeros_like(i)
    for j in range(coeffs.shape[0]):      # numpy.polyval (Horner), as scipy.signal's copy
        values = values * i + coeffs[j, ...]
    y[interp_start:interp_stop] = np.reshape(values / 1.0, (interp_stop - interp_start, *y.shape[1:]))


def savgol_filter(x, window_length: int, polyorder: int, axis: int = -1) -> np.ndarray:
    """``scipy.signal.savgol_filter(x, window_length, polyorder, axis=axis)`` (``mode="interp"``)."""
    x = np.asarray(x)
    if x.dtype != np.float64 and x.dtype != np.float32:
        x = x.astype(np.float64)
    coeffs = savgol_coeffs(window_length, polyorder)
    if window_length > x.shape[axis]:
        raise ValueError(f"window_length = {window_length} is more than the {x.shape[axis]} samples "
                         f"along axis {axis}")
    y = convolve1d(x, coeffs, axis=axis, mode="constant")
    xs, ys = np.swapaxes(x, axis, 0), np.swapaxes(y, axis, 0)   # views (as SciPy's): the edges go into y
    n, half = xs.shape[0], window_length // 2
    _fit_edge(xs, 0, window_length, 0, half, polyorder, ys)
    _fit_edge(xs, n - window_length, n, n - half, n, polyorder, ys)
    return y
