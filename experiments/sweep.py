"""``python -m experiments.sweep``: run a grid of (scenario, method, settings) × seeds on Dask.

Every run is :func:`experiments.run.run_one` of one spec: pure and seeded by its spec, so the
results do not depend on the number of workers or the order in which runs finish.

Usage::

    python -m experiments.sweep                               # the quick grid (grids/quick.toml)
    python -m experiments.sweep --grid experiments/grids/paper-study.toml --out study/ --report
    python -m experiments.sweep --grid G.toml --out study/ --resume   # after a crash: finish it
    python -m experiments.sweep --grid G.toml --out study/ --retry-failed  # recompute the failures
    python -m experiments.sweep --scheduler tcp://10.0.0.5:8786 ...   # on an existing cluster
    python -m experiments.sweep --summarize study/                     # tables from the run files
    python -m experiments.sweep --grid G.toml --dry-run                # check and count, run nothing
    python -m experiments.sweep --grid G.toml --workers 0              # in this process, no Dask

Output folder (``--out``, default ``sweep-out/``)::

    runs/<key>.json  one file per finished run, written atomically as it completes; <key> hashes
                     the spec (a scenario file by its content, not its path) and the code version
                     (the source of icesim/, estimator/, experiments/run.py, metrics.py,
                     map_metrics.py). --resume skips runs whose file exists, so a resumed sweep
                     recomputes only what was not finished; --retry-failed also recomputes the
                     runs saved as failed.
    runs.parquet     one row per run, in grid order: run_id, code_version, scenario, method, seed,
                     scenario.<key> and fit.<key> for every swept or fixed key (the preset's value
                     where a run did not override it), then what run_one returned: the metrics
                     (rms_warp_m, loop_gap_max_m, ...), fit_seconds, simulate_seconds, status, error
    summary.csv      long format: study, metric, cell coordinates, median, q25, q75, iqr, counts
    summary.md       the same as Markdown tables, and the failed runs' messages (also printed
                     to stdout at the end)
    manifest.json    grid, seeds, code version, package versions, Python, git commit, times, counts
    *.png            with --report: heat maps of the median RMS warp over elements × degree, and
                     box plots of the RMS warp across seeds, per method

Grid format (TOML; every key optional)::

    name = "quick"                  # grid name (default: the file name)
    description = "..."
    scenario = "paper"              # preset name or path to a scenario TOML (relative to this
                                    # file), or a list of them: a swept axis named "scenario"
    methods = ["paper", "baseline", "matched"]     # estimator presets: the "method" axis
    seeds = 4                       # number of seeds per configuration ...
    seed_start = 0                  # ... seeds seed_start .. seed_start + seeds - 1

    [scenario_overrides]            # fixed scenario keys for every run (dotted or nested)
    "dvl.rate_hz" = 5
    [scenario_axes]                 # swept scenario keys: key = non-empty list of values
    "motion.heading_rate_range_deg_h" = [[2.4, 4.8], [24, 48]]

    [method_overrides]              # fixed FitConfig fields (same names as [axes])
    sounding_interval_s = 10.0
    "pairs.cap_m" = 30              # a component's field, dotted (or nested: pairs = {cap_m = 30})
    [axes]                          # swept FitConfig fields: field = non-empty list of values
    elements = [2, 4]               # sets position_elements and heading_elements together
    degree = [3]                    # sets position_degree and heading_degree together
    # or separately: position_elements, heading_elements, position_degree, heading_degree;
    # sounding_interval_s, eq10, objectives; "weights.mu2" .. "weights.mu5", "weights.sigma_*",
    # "weights.scheme", "search.method", "pairs.source", "robust.loss", ... (any FitConfig.names())
    "weights.mu3" = [1e4, 1e5]      # the same axis as: weights = {mu3 = [1e4, 1e5]}

    [table]                         # layout of the summary tables (defaults shown)
    rows = [...]                    # default: every swept axis except those in columns
    columns = ["method"]            # with methods as columns, a "baseline/paper" ratio follows

    [[study]]                       # optional: several studies in one grid. Each takes the keys
    name = "structure"              # above (name required); tables ([axes], ...) merge key by
    [study.axes]                    # key over the top-level ones, other keys replace them. The
    elements = [1, 2, 4, 8]         # union of the studies' runs is run once each.

Axes are crossed (Cartesian product) with each other and with the seeds, except where an axis
does not apply to a method (see ``experiments.grid_methods.METHOD_TRAITS``): the baseline has fixed
1-element degree-1 splines and no A2/A3 objectives, so elements, degrees, μ2, μ3 and their σ do
not multiply its runs; μ weights act only under ``weights.scheme = "mu"`` (paper, baseline), σ
only under ``"sigma"`` (matched). In the tables such a run fills every row of its column.

The flat fit names of the previous release (``mu3``, ``pair_source``, ``loop_cap_m``, ...; the table
is ``estimator.config.ALIASES``) still work as deprecated aliases, each logged as a warning, for one
release. Both names of one field in one study are an error.

Before any run starts, every expanded spec goes through ``experiments.run.validate_spec``; an
unknown key, an empty axis or a bad value stops the sweep with a message naming it (exit code 2).
A run that fails for its own reason (the simulator or the estimator raised) is saved with
``status = "error"`` and its message; the sweep goes on and the summary counts the failures.

On a cluster (``--scheduler``, or the default LocalCluster)::

    - a scenario file is read once, here, and its TOML text travels with each run: the workers
      never open it, so they need no shared filesystem (preset names travel as names);
    - every worker's code version must be this process's: it is checked on every worker before
      any run, and by each run on its worker (workers that join later are checked too). A
      difference stops the sweep with an error naming the worker and both versions (exit code 2);
    - a run lost to the infrastructure (its worker died, the connection or the scheduler was lost)
      is submitted again (Dask also re-runs a dead worker's tasks by itself); it is never saved as
      a result, so if it stays lost it is missing from the tables and --resume computes it;
    - the address of the Dask dashboard, when the scheduler runs one, is logged at the start.

Exit codes: 0 every run of the grid finished ok; 1 some run failed or was lost (the last line on
stderr says how many; ``--allow-failures`` makes failed runs exit 0, but lost runs still exit 1:
the sweep is incomplete); 2 bad grid or arguments, a scheduler that does not answer, or a worker
with other code; 130 interrupted.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from experiments.sweep_exec import ClusterError
from experiments.sweep_grid import Grid, GridError, Run, load_grid, parse_grid, validate_grid

GRIDS_DIR = Path(__file__).resolve().parent / "grids"
DEFAULT_GRID = GRIDS_DIR / "quick.toml"
DEFAULT_OUT = Path("sweep-out")

Progress = Callable[[Mapping[str, Any]], None]

log = logging.getLogger("experiments.sweep")


@dataclass(frozen=True)
class SweepOptions:
    """Where and how to run a sweep."""

    out: Path = DEFAULT_OUT
    workers: int | None = None  # None: one per core; 0: in this process, no Dask
    scheduler: str | None = None  # address of an existing Dask scheduler
    resume: bool = False
    retry_failed: bool = False  # with resume: recompute the runs saved as failed instead of skipping them
    report: bool = False


@dataclass(frozen=True)
class SweepResult:
    """What a sweep did and where its outputs are."""

    out: Path
    total: int
    skipped: int
    computed: int
    counts: Mapping[str, int]
    markdown: str
    files: tuple[Path, ...] = field(default=())
    lost: tuple[str, ...] = field(default=())  # keys of the runs lost to the infrastructure, not saved

    @property
    def failed(self) -> int:
        """Runs of the grid without an ok result: saved failures and runs not finished (lost)."""
        return self.counts["error"] + self.counts["missing"]


def run_in_worker(spec: Mapping[str, Any]) -> Mapping[str, Any]:
    """The sweep's default run function, on a worker: :func:`experiments.run.run_one`.

    It first keeps freed heap for reuse in the worker process (glibc's ``M_TOP_PAD``, once per
    process): each fit's temporaries then reuse touched pages instead of faulting fresh ones in,
    ~10 000 fewer page faults per fit."""
    from estimator.heap import keep_freed_heap
    from experiments.run import run_one

    keep_freed_heap()
    return run_one(spec)


def plan(grid: Grid, out: Path, *, resume: bool, version: str, retry_failed: bool = False,
         texts: dict[str, str] | None = None) -> tuple[list[tuple[str, Run]], list[str]]:
    """``(key, run)`` of every distinct run, and the keys already finished (skipped if resuming;
    with ``retry_failed`` the runs saved as failed are not skipped). ``texts`` caches the scenario
    files read (:func:`experiments.sweep_store.with_scenario_text`)."""
    from experiments.sweep_store import failed_keys, finished_keys, run_key, with_scenario_text

    texts = {} if texts is None else texts
    keyed = [(run_key(with_scenario_text(run.spec, texts), version), run) for run in grid.runs()]
    done = finished_keys(out) - (failed_keys(out) if retry_failed else set()) if resume else set()
    return keyed, [key for key, _ in keyed if key in done]


def run_sweep(grid: Grid, options: SweepOptions = SweepOptions(), *,
              run_fn: Callable[[Mapping[str, Any]], Mapping[str, Any]] | None = None,
              validate_spec: Callable[[Mapping[str, Any]], None] | None = None,
              on_start: Callable[[int, int], None] | None = None,
              progress: Progress | None = None) -> SweepResult:
    """Validate the grid, run what is not finished, write every output, and return a summary.

    ``run_fn`` (default :func:`run_in_worker`: ``experiments.run.run_one``) must be importable by
    the workers.
    ``on_start(total, skipped)`` is called once before the first run, ``progress(row)`` after each.
    A scenario file is read once, here, and travels as TOML text with each run's spec.
    Raises :class:`GridError` (before any work) if the grid is bad, :class:`ClusterError` if the
    scheduler does not answer or a worker runs other code
    (:class:`experiments.sweep_exec.CodeVersionMismatch`).
    """
    from experiments import sweep_exec, sweep_store
    from experiments.run import SharedSurveys

    if validate_spec is None:
        from experiments.run import validate_spec
    texts: dict[str, str] = {}
    check = validate_spec
    validate_grid(grid, lambda spec: check(sweep_store.with_scenario_text(spec, texts)))
    out = Path(options.out)
    version = sweep_store.code_version()
    keyed, skipped = plan(grid, out, resume=options.resume, version=version,
                          retry_failed=options.retry_failed, texts=texts)
    skip = set(skipped)
    todo = [(key, run.spec) for key, run in keyed if key not in skip]
    shipped = [(key, sweep_store.with_scenario_text(spec, texts)) for key, spec in todo]
    out.mkdir(parents=True, exist_ok=True)
    manifest = {
        "tool": "python -m experiments.sweep",
        "grid_source": grid.source,
        # relative to the output folder, so that a committed manifest names no machine's path
        "grid_base_dir": os.path.relpath(Path(grid.base_dir).resolve(), out.resolve()),
        "grid_name": grid.name,
        "grid": dict(grid.raw),
        "studies": {s.name: {"seeds": list(s.seeds), "rows": list(s.rows), "columns": list(s.columns)}
                    for s in grid.studies},
        "code_version": version,
        **sweep_store.environment(),
        "started_at": sweep_store.now(),
        "finished_at": None,
        "resume": options.resume,
        "retry_failed": options.retry_failed,
        "total_runs": len(keyed),
        "skipped": len(skipped),
        "computed": 0,
    }
    sweep_store.write_manifest(out, manifest)
    if on_start is not None:
        on_start(len(keyed), len(skipped))
    spec_of = dict(todo)  # saved as the grid has it: the scenario's path (its label), no text
    computed = 0
    lost: list[str] = []

    def on_done(key: str, row: Mapping[str, Any], wall_seconds: float | None) -> None:
        nonlocal computed
        sweep_store.write_run(out, key, version, spec_of[key], row, wall_seconds)
        computed += 1
        if progress is not None:
            progress(row)

    def on_lost(key: str, reason: str) -> None:
        lost.append(key)
        if progress is not None:
            progress({"status": "lost", "error": reason})

    try:
        where = sweep_exec.run_all(shipped, on_done, run_fn=run_fn or run_in_worker,
                                   workers=options.workers, scheduler=options.scheduler,
                                   version=version, on_lost=on_lost,
                                   surveys=SharedSurveys if run_fn is None else None)
    except ClusterError as exc:  # a worker with other code, or no scheduler: nothing more will run
        manifest.update({"computed": computed, "stopped": str(exc)})
        sweep_store.write_manifest(out, manifest)
        raise
    result = summarize(out, grid=grid, version=version, report=options.report)
    manifest.update({"finished_at": sweep_store.now(), "computed": computed, "execution": where,
                     "counts": dict(result.counts), "lost": lost})
    sweep_store.write_manifest(out, manifest)
    return SweepResult(out, len(keyed), len(skipped), computed, result.counts, result.markdown,
                       result.files, tuple(lost))


def grid_from_manifest(manifest: Mapping[str, Any], out: Path | None = None) -> Grid:
    """The grid a manifest ran; its scenario files resolve against ``grid_base_dir``, which is
    relative to the output folder ``out`` (older manifests hold an absolute path)."""
    base_dir = Path(manifest.get("grid_base_dir", "."))
    if out is not None and not base_dir.is_absolute():
        base_dir = Path(out) / base_dir
    return parse_grid(manifest["grid"], source=manifest.get("grid_source", "<manifest>"),
                      base_dir=str(base_dir))


def summarize(out: Path, *, grid: Grid | None = None, version: str | None = None,
              report: bool = False) -> SweepResult:
    """(Re)build ``runs.parquet``, ``summary.csv`` and ``summary.md`` (and with ``report`` the
    figures) from the run files in ``out``; the grid defaults to the one in the manifest."""
    from experiments import sweep_store, sweep_tables

    out = Path(out)
    if grid is None:
        try:
            manifest = sweep_store.read_manifest(out)
        except (OSError, ValueError) as exc:
            why = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
            raise GridError(f"{out}: no readable manifest.json ({why}); is this a sweep folder?") from exc
        grid = grid_from_manifest(manifest, out)
    version = version or sweep_store.code_version()
    pairs = sweep_tables.pick_records(grid, sweep_store.load_runs(out), version)
    frame = sweep_tables.runs_frame(pairs)
    frame.to_parquet(out / "runs.parquet", index=False)
    summary = sweep_tables.summary_frame(grid, pairs)
    summary.to_csv(out / "summary.csv", index=False, float_format="%.6g")
    counts = sweep_tables.status_counts(pairs)
    text = sweep_tables.markdown(grid, summary, counts, sweep_tables.failure_messages(pairs))
    (out / "summary.md").write_text(text, encoding="utf-8")
    files = [out / "runs.parquet", out / "summary.csv", out / "summary.md"]
    if report:
        from experiments import sweep_plots

        files += sweep_plots.write_figures(grid, pairs, out)
    done = counts["ok"] + counts["error"]
    return SweepResult(out, counts["total"], 0, done, counts, text, tuple(files))


# ---- command line ------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    from estimator.commandline import add_standard_options, program_name

    parser = argparse.ArgumentParser(
        prog=program_name("experiments.sweep", "iceberg-sweep"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Run a grid of (scenario, method, fit settings) x seeds on Dask, one run_one per spec.\n"
            "Each finished run is saved at once (OUT/runs/*.json), so an interrupted sweep loses\n"
            "nothing: rerun it with --resume. At the end the RMS-warp tables (median [IQR] over\n"
            "seeds, baseline/paper ratio) are written to OUT and printed as Markdown.\n"
            "On a cluster the workers need no shared filesystem (a scenario file travels as its\n"
            "TOML text), must have this code (checked: a worker with other code stops the sweep),\n"
            "and may die: a lost run is submitted again and never saved as a result."),
        epilog=(
            "examples:\n"
            "  python -m experiments.sweep                    quick grid, ~1 min on 2 cores\n"
            "  python -m experiments.sweep --grid experiments/grids/paper-study.toml --out study --report\n"
            "  python -m experiments.sweep --grid G.toml --out study --resume\n"
            "  python -m experiments.sweep --grid G.toml --out study --retry-failed\n"
            "  python -m experiments.sweep --scheduler tcp://HOST:8786 --grid G.toml --out study\n"
            "  python -m experiments.sweep --summarize study\n\n"
            "grid format: see experiments/grids/quick.toml (commented) or\n"
            "  python -c 'import experiments.sweep as s; print(s.__doc__)'\n"
            "exit codes: 0 every run finished ok; 1 some run failed or was lost (the last line\n"
            "says how many; --allow-failures: failed runs exit 0, lost runs still exit 1); 2 bad grid\n"
            "or arguments (checked before any work; the message names the file, key or value), a\n"
            "scheduler that does not answer, or a worker whose code version differs (the message\n"
            "names it and both versions)"),
    )
    parser.add_argument("--grid", type=Path, default=None, metavar="FILE.toml",
                        help=f"grid to run (default: {DEFAULT_GRID.relative_to(GRIDS_DIR.parent.parent)})")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, metavar="DIR",
                        help="output folder, created (with its parents) if missing; checked before "
                        "any work (default: sweep-out/)")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="LocalCluster worker processes, one thread each (default: one per core; "
                        "0 = run in this process without Dask)")
    parser.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                        help="attach to a running Dask scheduler instead of starting a LocalCluster "
                        "(its workers must have this project installed, the same code: checked); "
                        "scenario files need not be on the workers")
    parser.add_argument("--resume", action="store_true",
                        help="skip runs whose file already exists in OUT/runs (same spec, same code)")
    parser.add_argument("--retry-failed", action="store_true",
                        help="recompute the runs saved as failed (status error) instead of skipping "
                        "them; implies --resume")
    parser.add_argument("--allow-failures", action="store_true",
                        help="exit 0 even if some runs failed (runs lost to the cluster still exit 1)")
    parser.add_argument("--report", action="store_true",
                        help="also write figures (heat maps, box plots) into OUT")
    parser.add_argument("--summarize", type=Path, default=None, metavar="DIR",
                        help="run nothing: rebuild runs.parquet and the tables of a sweep folder from "
                        "its run files and manifest")
    parser.add_argument("--dry-run", action="store_true",
                        help="check the grid and print how many runs it holds; run nothing")
    add_standard_options(parser, progress=True)
    return parser


def main(argv: list[str] | None = None) -> int:
    from estimator.commandline import run

    return run(_main, argv, errors=(GridError, ClusterError))


def _main(argv: list[str] | None) -> int:
    from estimator.commandline import UsageError, check_output_dir, configure_logging

    args = build_parser().parse_args(argv)
    configure_logging(args)
    args.resume = args.resume or args.retry_failed
    if args.workers is not None and args.workers < 0:
        raise UsageError(f"--workers {args.workers}: must be >= 0 (0: run in this process)")
    if args.summarize is not None:
        result = summarize(check_output_dir(args.summarize, "--summarize"), report=args.report)
        print(result.markdown, end="")
        return 0
    if not args.dry_run:
        check_output_dir(args.out, "--out")
    grid = load_grid(args.grid or DEFAULT_GRID)
    if args.dry_run:
        return _dry_run(grid, args.out, args.resume, args.retry_failed)
    return _run(grid, args)  # run_sweep validates the whole grid before it starts any work


def _dry_run(grid: Grid, out: Path, resume: bool, retry_failed: bool) -> int:
    from experiments.sweep_store import code_version

    runs = validate_grid(grid)
    keyed, skipped = plan(grid, out, resume=resume, version=code_version(), retry_failed=retry_failed)
    per_study = grid.study_runs()
    print(f"grid '{grid.name}' ({grid.source}) is valid: {len(runs)} distinct runs")
    for study in grid.studies:
        print(f"  study '{study.name}': {len(per_study[study.name])} runs, {len(study.seeds)} seeds, "
              f"rows {list(study.rows)}, columns {list(study.columns)}")
    if resume:
        print(f"  {len(skipped)} already finished in {out}, {len(keyed) - len(skipped)} to run")
    return 0


def _run(grid: Grid, args: argparse.Namespace) -> int:
    import time

    from estimator.commandline import progress_bar

    bar: list[Any] = []
    failures = 0
    started = time.perf_counter()

    def on_start(total: int, skipped: int) -> None:
        if args.resume:
            log.info("skipped %d finished runs; %d to run", skipped, total - skipped)
        bar.append(progress_bar(total=total, enabled=args.progress, desc="sweep", unit="run",
                                initial=skipped, dynamic_ncols=True, smoothing=0.1, leave=True))

    def progress(row: Mapping[str, Any]) -> None:
        nonlocal failures
        if row.get("status") != "ok":
            failures += 1
            bar[0].set_postfix(failed=failures, refresh=False)
        bar[0].update(1)  # a lost run counts as done here: it will not be finished in this sweep

    options = SweepOptions(out=args.out, workers=args.workers, scheduler=args.scheduler,
                           resume=args.resume, retry_failed=args.retry_failed, report=args.report)
    if not args.resume:
        from experiments.sweep_store import finished_keys

        existing = len(finished_keys(args.out))
        if existing:
            log.warning("%s already holds %d run files; computing every run again (use --resume to "
                        "skip finished ones)", args.out, existing)
    try:
        result = run_sweep(grid, options, on_start=on_start, progress=progress)
    except KeyboardInterrupt:
        if bar:
            bar[0].close()
        log.warning("interrupted: finished runs are saved in %s/runs; rerun with --resume to "
                    "complete the sweep", args.out)
        return 130
    finally:
        if bar:
            bar[0].close()
    print(result.markdown, end="")
    return _final_line(grid, result, time.perf_counter() - started, args.allow_failures)


def _final_line(grid: Grid, result: SweepResult, seconds: float, allow_failures: bool) -> int:
    """Log the sweep's last line (how many runs failed) and return the exit code."""
    counts = result.counts
    failed = f"{result.failed} failed"
    if result.failed:
        failed += (f" ({counts['error']} with an error saved, {counts['missing']} not finished"
                   + (", rerun with --resume" if counts["missing"] else "") + ")")
    line = (f"sweep '{grid.name}': {result.computed} runs computed, {result.skipped} skipped, "
            f"{counts['ok']} ok, {failed}, in {seconds:.1f} s; outputs in {result.out}/")
    code = 1 if counts["missing"] or (counts["error"] and not allow_failures) else 0
    (log.warning if code else log.info)("%s", line)
    return code


if __name__ == "__main__":
    sys.exit(main())
