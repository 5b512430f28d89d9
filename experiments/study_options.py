"""The command-line options every study shares: how its runs are executed and resumed.

``--workers`` (Dask LocalCluster processes; 0 runs in this process), ``--scheduler`` (a running
Dask scheduler instead), ``--resume`` (skip the runs whose file exists) and ``--summarize`` (run
nothing, rebuild the outputs from the run files). Each study keeps its own ``--out``.
"""

from __future__ import annotations

import argparse

from estimator.commandline import UsageError


def add_run_options(parser: argparse.ArgumentParser, summarize_help: str) -> None:
    """Add ``--workers``, ``--scheduler``, ``--resume`` and ``--summarize`` (with ``summarize_help``)."""
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="Dask LocalCluster worker processes (default: one per core; 0 = in this "
                        "process)")
    parser.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                        help="run on a running Dask scheduler instead of a LocalCluster")
    parser.add_argument("--resume", action="store_true", help="skip the runs whose file exists in --out")
    parser.add_argument("--summarize", action="store_true", help=summarize_help)


def check_workers(workers: int | None) -> None:
    """Refuse a negative ``--workers`` with the option and its value."""
    if workers is not None and workers < 0:
        raise UsageError(f"--workers {workers}: must be >= 0 (0 = run in this process)")
