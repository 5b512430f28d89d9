"""One BLAS thread while the estimator runs.

The fit's dense products are tall and skinny (n × ≤ 16 against ≤ 16 × 16, n up to 10⁵): they are
memory-bound, and OpenBLAS's threads only add synchronisation. On this project's 2-core machines a
threaded call became twice as slow (6.5 → 13 ms for one 7-column normal solve at n = 11 400) once
another process shared the cores, which sweeps always do. :func:`single_blas_thread` limits BLAS to
one thread for the duration of a ``with`` block through ``threadpoolctl`` (the controller, which
scans the loaded libraries once, is built on first use and reused; each limit costs ≈ 10 µs).
"""

from __future__ import annotations

from contextlib import AbstractContextManager

_CONTROLLER = None


def controller():
    """The process's ``threadpoolctl.ThreadpoolController``, built on first use."""
    global _CONTROLLER
    if _CONTROLLER is None:
        import scipy.linalg  # noqa: F401 - load SciPy's BLAS too, so the controller sees it
        from threadpoolctl import ThreadpoolController

        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER


def single_blas_thread() -> AbstractContextManager:
    """Context manager: BLAS restricted to one thread inside, restored on exit."""
    return controller().limit(limits=1, user_api="blas")
