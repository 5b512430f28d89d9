"""Sweep execution: run specs on Dask distributed (or in this process) and hand back each result
as it completes. Nothing here writes files or prints; the caller's ``on_done`` and ``on_lost`` do.

The function shipped to the workers is :func:`execute`, a module-level function of this small
module, with the caller's ``run_fn`` (e.g. ``experiments.run.run_one``, pickled by reference): a
worker imports the run function's module when the first task arrives. This module imports nothing
of the project but the sweep's store (the code version), so the study modules it serves may
import it without a cycle (the run's survey functions come in through ``surveys``).

Two kinds of failure are told apart:

- a run that fails for its own reason (the simulator or the estimator raised) returns a row with
  ``status = "error"``: it is a result, handed to ``on_done`` and saved by the caller;
- a run that fails for an infrastructure reason (its worker died, the connection to the scheduler
  was lost, the scheduler went away, the task could not be shipped) is not a result. It is
  submitted again, up to ``resubmits`` times; after that it is handed to ``on_lost``, never to
  ``on_done``, so nothing is saved and a resumed sweep computes it (a caller that passes no
  ``on_lost`` gets it in ``on_done`` as an error row).

Dask itself already re-runs the tasks of a worker that dies (up to the scheduler's
``distributed.scheduler.allowed-failures``, default 3); a task that outlives that fails with
``KilledWorker`` and is resubmitted here.

Simulate once (``surveys``, e.g. :class:`experiments.run.SharedSurveys`): the runs of one survey
(the methods and fit settings of one (scenario, overrides, seed), ``surveys.key(spec)``) share
one simulation. On Dask the survey is one task (:func:`simulate_task`: ``surveys.simulate``) on
which its runs depend: Dask runs them where the survey is, or moves the survey (a few MB) to a
free worker, and each run puts it into its worker's simulation cache (``surveys.keep``) first. The surveys are
prioritised in order of their first run, so a worker finishes the runs of one survey before it
simulates a later one (few surveys in memory at once), and each is released after its last run.
In this process, the runs are taken survey by survey.

Every worker must run the client's code: a run's numbers, and its run file's key, belong to one
code version (:func:`experiments.sweep_store.code_version`). Before any run, the version of every
worker the scheduler knows is checked (``client.run``), and every task carries the client's version
and checks it against its worker's before it runs (so a worker that joins later is checked too).
A difference raises :class:`CodeVersionMismatch` and stops the sweep.
"""

from __future__ import annotations

import collections
import functools
import logging
import time
from collections.abc import Callable, Hashable, Mapping, Sequence
from contextlib import ExitStack, contextmanager
from typing import Any

RunFn = Callable[[Mapping[str, Any]], Mapping[str, Any]]
OnDone = Callable[[str, Mapping[str, Any], float | None], None]
OnLost = Callable[[str, str], None]

DEFAULT_RESUBMITS = 2  # submissions of a lost run after its first: 3 attempts in all

log = logging.getLogger(__name__)


class ClusterError(RuntimeError):
    """The cluster cannot run this sweep: the scheduler is unreachable, or a worker has other code."""


class CodeVersionMismatch(ClusterError):
    """A worker's code version differs from the client's: its runs would not be this code's."""

    def __init__(self, worker: str, worker_version: str, client_version: str) -> None:
        # Exception pickles its args: keep them the constructor's, so Dask can ship it back.
        super().__init__(worker, worker_version, client_version)
        self.worker, self.worker_version, self.client_version = worker, worker_version, client_version

    def __str__(self) -> str:
        return (f"worker {self.worker} has code version {self.worker_version}, this sweep has "
                f"{self.client_version}: install the same code on every worker (the version hashes "
                "the sources of icesim/, estimator/ and the run's modules of experiments/); the "
                "runs finished so far are saved, rerun with --resume")


def error_row(exc: BaseException) -> dict[str, Any]:
    return {"status": "error", "error": f"{type(exc).__name__}: {exc}"}


@functools.cache
def worker_code_version() -> str:
    """This process's code version, computed once: at its first run, when it has loaded that code."""
    from experiments.sweep_store import code_version

    return code_version()


def _worker_address() -> str:
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        import os

        return f"process {os.getpid()}"


def execute(run_fn: RunFn, spec: Mapping[str, Any], version: str | None = None) -> dict[str, Any]:
    """Run one spec. A run that raises becomes a row with ``status = "error"``.

    With ``version`` (the client's code version), first check this process's against it: raises
    :class:`CodeVersionMismatch` (the one exception that leaves this function) if they differ."""
    if version is not None and worker_code_version() != version:
        raise CodeVersionMismatch(_worker_address(), worker_code_version(), version)
    start = time.perf_counter()
    try:
        row = run_fn(spec)
        if not isinstance(row, Mapping):
            raise TypeError(f"run function returned {type(row).__name__}, not a mapping")
        row = dict(row)
        row.setdefault("status", "ok")
    except Exception as exc:
        row = error_row(exc)
    return {"row": row, "wall_seconds": time.perf_counter() - start}


def simulate_task(surveys: Any, survey: Hashable, version: str | None = None) -> Any:
    """The task of one shared survey: ``surveys.simulate(survey)`` (``(Survey, Truth)``, or None
    if the simulation raised: each run then simulates it again and fails as its own result).
    Checks the worker's code version first, as :func:`execute` does."""
    if version is not None and worker_code_version() != version:
        raise CodeVersionMismatch(_worker_address(), worker_code_version(), version)
    return surveys.simulate(survey)


def execute_with_survey(run_fn: RunFn, spec: Mapping[str, Any], version: str | None, surveys: Any,
                        survey: Hashable, simulated: Any) -> dict[str, Any]:
    """:func:`execute`, after putting the shared survey ``simulated`` (the result of
    :func:`simulate_task`) into this worker's simulation cache (``surveys.keep``)."""
    if simulated is not None:
        surveys.keep(survey, simulated)
    return execute(run_fn, spec, version)


def survey_groups(tasks: Sequence[tuple[str, Mapping[str, Any]]], surveys: Any) -> dict[str, Hashable]:
    """``run key -> survey key`` (``surveys.key(spec)``) of the tasks that simulate a survey, in
    the order of the tasks (None: no grouping)."""
    if surveys is None:
        return {}
    out = {}
    for key, spec in tasks:
        survey = surveys.key(spec)
        if survey is not None:
            out[key] = survey
    return out


def by_survey(tasks: Sequence[tuple[str, Mapping[str, Any]]], groups: Mapping[str, Hashable]
              ) -> list[tuple[str, Mapping[str, Any]]]:
    """The tasks survey by survey (surveys in the order of their first task, the runs of each in
    their order; a task without a survey stays where its own group would be, alone)."""
    order: dict[Any, list[tuple[str, Mapping[str, Any]]]] = {}
    for key, spec in tasks:
        order.setdefault(groups.get(key, ("", key)), []).append((key, spec))
    return [task for group in order.values() for task in group]


def run_all(tasks: Sequence[tuple[str, Mapping[str, Any]]], on_done: OnDone, *, run_fn: RunFn,
            workers: int | None = None, scheduler: str | None = None, version: str | None = None,
            on_lost: OnLost | None = None, resubmits: int = DEFAULT_RESUBMITS,
            surveys: Any = None) -> dict[str, Any]:
    """Run every ``(key, spec)`` task and call ``on_done(key, row, wall_seconds)`` as each finishes.

    ``scheduler``: address of a running Dask scheduler to attach to. Otherwise a ``LocalCluster``
    of ``workers`` single-threaded worker processes (default: one per core); ``workers = 0`` runs
    in this process, without Dask. ``version``: the client's code version, checked on every worker
    (:class:`CodeVersionMismatch`). A task lost to the infrastructure is submitted again up to
    ``resubmits`` times, then reported by ``on_lost(key, reason)`` (without ``on_lost``: by
    ``on_done`` with an error row). ``surveys``: how ``run_fn`` simulates (``key``, ``simulate``,
    ``keep``; :class:`experiments.run.SharedSurveys` for ``run_one``): then each survey is
    simulated once for its runs (see the module's docstring). Returns a description of where the
    runs ran (for the manifest).
    """
    groups = survey_groups(tasks, surveys)
    if scheduler is None and workers == 0:
        for key, spec in by_survey(tasks, groups):
            result = execute(run_fn, spec)
            on_done(key, result["row"], result["wall_seconds"])
        return {"executor": "in-process", "workers": 0}
    if not tasks:
        return {"executor": "none", "workers": 0}
    from dask.distributed import Client, LocalCluster

    with ExitStack() as stack:
        stack.enter_context(_quiet_dask_logs())
        if scheduler is not None:
            try:
                client = stack.enter_context(Client(scheduler))
            except OSError as exc:  # also TimeoutError: nothing answers at that address
                raise ClusterError(f"cannot connect to the Dask scheduler at {scheduler}: {exc}") from exc
            where: dict[str, Any] = {"executor": "dask", "scheduler": scheduler}
        else:
            n = workers if workers is not None else default_workers()
            cluster = stack.enter_context(LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                silence_logs=logging.ERROR))
            client = stack.enter_context(Client(cluster))
            where = {"executor": "dask LocalCluster", "workers": n, "threads_per_worker": 1}
        link = dashboard_link(client)
        if link:
            where["dashboard"] = link
            log.info("Dask dashboard: %s", link)
        seen = check_workers(client, version) if version is not None else None
        where["n_workers_seen"] = len(client.scheduler_info(n_workers=-1).get("workers", {}))
        if seen == 0:
            log.info("the scheduler has no workers yet: the runs wait for workers to join (each "
                     "worker's code version is checked at its first run)")
        _submit_and_collect(client, tasks, on_done, on_lost, run_fn, version, resubmits, surveys, groups)
    return where


def _submit_and_collect(client, tasks: Sequence[tuple[str, Mapping[str, Any]]], on_done: OnDone,
                        on_lost: OnLost | None, run_fn: RunFn, version: str | None,
                        resubmits: int, surveys: Any = None, groups: Mapping[str, Hashable] | None = None
                        ) -> None:
    import hashlib

    from dask.distributed import as_completed

    groups = groups or {}
    specs = {key: dict(spec) for key, spec in by_survey(tasks, groups)}
    attempts: dict[str, int] = {}
    futures: dict[Any, str] = {}
    pending = as_completed()
    warned: set[str] = set()  # kinds of infrastructure failure already logged in full
    # shared surveys: a priority per survey (earlier first), the survey's future, its runs left
    priority = {survey: -i for i, survey in enumerate(dict.fromkeys(groups.values()))}
    left = collections.Counter(groups[key] for key in specs if key in groups)
    simulations: dict[Hashable, Any] = {}
    survey_attempts: collections.Counter = collections.Counter()

    def survey_future(survey: Hashable):
        future = simulations.get(survey)
        if future is None or future.status in ("error", "cancelled", "lost"):   # (again) after a loss
            survey_attempts[survey] += 1
            name = hashlib.sha256(repr(survey).encode()).hexdigest()[:16]
            future = simulations[survey] = client.submit(
                simulate_task, surveys, survey, version, key=f"sweep-survey-{name}-{survey_attempts[survey]}",
                pure=False, priority=priority[survey])
        return future

    def submit(key: str) -> None:
        attempts[key] = attempts.get(key, 0) + 1
        name = f"sweep-run-{key}-{attempts[key]}"
        survey = groups.get(key)
        if survey is None:
            future = client.submit(execute, run_fn, specs[key], version, key=name, pure=False)
        else:
            future = client.submit(execute_with_survey, run_fn, specs[key], version, surveys, survey,
                                   survey_future(survey), key=name, pure=False, priority=priority[survey])
        futures[future] = key
        pending.add(future)

    def finished(key: str) -> None:   # a run done or lost for good: release its survey after its last run
        survey = groups.get(key)
        if survey is not None:
            left[survey] -= 1
            if left[survey] == 0 and survey in simulations:
                simulations.pop(survey).release()

    def lose(key: str, reason: str) -> None:
        finished(key)
        if on_lost is not None:
            on_lost(key, reason)
        else:  # a caller without on_lost gets an error row, as before on_lost existed
            on_done(key, {"status": "error", "error": reason}, None)

    for key in specs:
        submit(key)
    log.info("sent %d runs to the scheduler at %s", len(specs), client.scheduler.address)
    resubmitted = 0
    try:
        for future in pending:
            key = futures.pop(future)
            try:
                result = future.result()
            except CodeVersionMismatch:
                raise
            except Exception as exc:  # the worker died (KilledWorker), the connection was lost, ...
                reason = " ".join(f"{type(exc).__name__}: {exc}".split())
                if client.status not in ("running", "connecting"):  # the scheduler is gone for good
                    lost = [key, *futures.values()]
                    log.error("lost the scheduler (%s): %d runs not finished, none of them saved", reason,
                              len(lost))
                    for other in lost:
                        lose(other, reason)
                    futures.clear()
                    break
                if attempts[key] <= resubmits:
                    kind = type(exc).__name__
                    (log.debug if kind in warned else log.warning)(
                        "run %s lost (%s); submitting it again (attempt %d of %d)", key, reason,
                        attempts[key] + 1, resubmits + 1)
                    warned.add(kind)
                    resubmitted += 1
                    submit(key)
                else:
                    log.error("run %s lost after %d attempts (%s); not saved", key, attempts[key], reason)
                    lose(key, reason)
                continue
            finally:
                future.release()
            finished(key)
            on_done(key, result["row"], result["wall_seconds"])
    finally:
        if futures:
            try:
                client.cancel(list(futures), force=True)
            except Exception:  # the client may already be closed
                log.debug("could not cancel the remaining runs", exc_info=True)
        for future in simulations.values():
            future.release()
    if resubmitted:
        log.warning("%d runs were submitted again after a worker or connection was lost", resubmitted)


def check_workers(client, version: str) -> int:
    """Compare every current worker's code version with ``version``; return how many workers.

    Raises :class:`CodeVersionMismatch` for the first worker that differs (or cannot say)."""
    from experiments.sweep_store import code_version

    versions = client.run(code_version, on_error="return")
    for address, theirs in sorted(versions.items()):
        if isinstance(theirs, BaseException):
            theirs = f"unknown ({type(theirs).__name__}: {theirs})"
        if theirs != version:
            raise CodeVersionMismatch(address, str(theirs), version)
    if versions:
        log.info("%d workers, all at code version %s", len(versions), version)
    return len(versions)


def dashboard_link(client) -> str | None:
    """The address of the scheduler's dashboard, or None if it runs none."""
    try:
        if "dashboard" not in client.scheduler_info(n_workers=0).get("services", {}):
            return None
        return client.dashboard_link or None
    except Exception:  # no dashboard, or the scheduler cannot say: nothing to show
        return None


@contextmanager
def _quiet_dask_logs(level: int = logging.ERROR):
    """Dask's own log records (cluster start and stop, worker retirement) at ``level`` and above
    only, in this process too (``silence_logs`` does it in the workers); with debug logging on
    (``-vv``) they all pass. The ``distributed`` logger's level is restored afterwards."""
    logger = logging.getLogger("distributed")
    if logging.getLogger().getEffectiveLevel() <= logging.DEBUG:
        yield
        return
    before = logger.level
    logger.setLevel(level)
    try:
        yield
    finally:
        logger.setLevel(before)


def default_workers() -> int:
    import os

    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)
