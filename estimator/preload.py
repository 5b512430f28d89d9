"""What the first fit of a process would otherwise pay for inside it, paid at ``import estimator.fit``.

A fit in a fresh process cost three times a warm one (0.32 s against 0.105 s for ``paper`` at
n ≈ 1 250). numba builds its compiler's type registries on the first call of any compiled kernel
(≈ 0.15 s idle, whatever the kernel) and then reads each kernel from its on-disk cache (a few ms
each); the Savitzky–Golay smoother of :func:`estimator.uncertainty.dvl_noise_correlation_s`
(:mod:`estimator.savgol`, which spares the process ``scipy.signal`` and the ``scipy.stats`` it
loads: ≈ 0.3 s) is imported on first use; and the BLAS thread controller scans the loaded
libraries once. :func:`preload` does all of it where the
estimator's solvers are imported anyway, so the first fit runs as the second does, while an
``import estimator`` that fits nothing (``--help``, reading a survey) still loads no numba.

The kernels are reached through the calls the fit makes, on tiny arrays of the layouts it passes
(a banded factor in LAPACK's Fortran order, C-ordered right-hand sides and tracks), so numba reads
the very specialisations the fit uses from its cache and builds no other.
"""

from __future__ import annotations

import numpy as np

from estimator import banded, blas_threads, eq10_compiled, structured_compiled
from estimator.pairs import nearest

_F1 = np.ones(2)                          # float64 vector
_F2C = np.ones((2, 2))                    # float64 matrix, C order
_F2F = np.asfortranarray(_F2C)            # a banded factor, LAPACK's Fortran order
_F3C = np.ones((2, 2, 2))
_F1R = np.ones(2)
_F1R.flags.writeable = False              # weights a variance pass hands on read-only
_I32, _I64 = np.ones(2, dtype=np.int32), np.ones(2, dtype=np.int64)   # CSR indices; gather indices
# The heading search's kernels (estimator.structured_compiled), by the argument types the search
# passes them (int and bool scalars: numba's int64 and boolean): read from numba's cache by
# Dispatcher.compile, nothing runs.
_SEARCH_KERNELS = (
    ("eq10_pings", (_F1, _F1, _F2C, _F2C, _F1, _F2C, _F2C, _F1)),
    ("sparse_product", (_I32, _I32, _F1, _I64, _F1, _F2C, _F2C)),
    ("coupling_forward", (_F2F, _F2C, _F2C, _F1, _F1, _F1, 1.0, 1, True, _F2C)),
    ("coupling_forward_s", (_F2F, _F2C, _F2C, _F1, _F1, _F1, 1.0, 1, True, _F2C)),
    ("normal_terms", (_F1, _F1, _F2C, _F1, _F1, _F1, _F2C, _F2C, True, True, _F2C, _F2C, _F1, _F3C,
                     True, _F3C, _F1, _F3C, _F3C)),
    ("normal_terms", (_F1, _F1, _F2C, _F1R, _F1R, _F1, _F2C, _F2C, True, True, _F2C, _F2C, _F1R, _F3C,
                      True, _F3C, _F1, _F3C, _F3C)),   # the same kernel, read-only weights
)


def preload() -> None:
    """Load the fit's compiled kernels from numba's cache, :mod:`estimator.savgol` and the BLAS controller."""
    import estimator.savgol  # noqa: F401 - savgol_filter, imported by the first fit otherwise

    lower = np.asfortranarray(np.ones((2, 3)))     # (u + 1, m) as cholesky_banded returns it
    for solve in (banded.forward, banded.backward):
        solve(lower, np.ones(3))
        solve(lower, np.ones((3, 2)))
    ones = np.ones(2)
    eq10_compiled.trapezoid_tracks(ones, np.ones(1), ones, ones, ones, ones, np.ones(1),
                                   np.empty((2, 1, 2)))
    nearest.preload()
    import numba

    for name, examples in _SEARCH_KERNELS:
        getattr(structured_compiled, name).compile(tuple(numba.typeof(x) for x in examples))
    blas_threads.controller()
