"""The realism study: how the map error of each method responds to a world that is not kind.

One thing is varied at a time, every other key at the base scenario's value (the axes:
:data:`experiments.realism_axes.AXES`): each error source's size (INS grade and drift, recorded
attitude, DVL misalignment and scale factor, Janus beam dropouts, multibeam sound-speed error and
ray bending), the heading rate 0–200 deg/h with and without sign reversals, tidal and inertial
motion, the iceberg's family and keel, and the mission (side, stand-off, its variation, overlap).
Every (point, method, seed) is one :func:`experiments.run.run_one` spec, run through the sweep's
executor (:func:`experiments.sweep_exec.run_all`: a Dask LocalCluster, ``--scheduler ADDRESS``, or
this process with ``--workers 0``) and written as one JSON file, ``OUT/runs/<case>-<method>-seed<NNN>.json``,
atomically as it finishes (``--resume`` skips the files that exist). A point that builds the base
world is the one case ``base`` (run once, shared by every axis). Then::

    OUT/realism.csv, OUT/realism.md   median [IQR] map RMS per axis point and method
    OUT/fig-<axis>.png                 one figure per axis; OUT/sensitivity.png the overview
    OUT/findings.md                    statements computed from the runs

    python -m experiments.realism --out reports/realism --seeds 0-4
    python -m experiments.realism --out /tmp/r --quick --workers 0     # 1 seed, 2 points per axis
    python -m experiments.realism --out reports/realism --summarize    # tables and figures only

``--floor`` adds, for every method, its known-heading floor as a column ``"<method> floor"`` (the same
run with the true heading given, :mod:`experiments.study_runs`), and the findings a section of each
method's median against its floor at every point (``--floor-ratio``, default 1.2: issue 18's
acceptance on every family of the study)::

    python -m experiments.realism --out reports/realism --base paper --seeds 0-2 --methods paper auto \
        --floor --no-maps --workers 1

Base scenario: ``typical`` when the code has that preset, else ``paper``; ``--quick`` uses ``small``.
The multibeam axes (sound speed, ray bending, beam timing) change only the multibeam record: their
runs compute the 3-D map metrics and are read on the map's point-to-keel RMS (``map_rms_m``); with
``--no-maps`` they run only for methods whose fit uses the multibeam (ICP pairs), on ``rms_warp_m``.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from estimator.commandline import (
    UsageError,
    add_standard_options,
    check_output_dir,
    configure_logging,
    format_seeds,
    parse_seeds,
    program_name,
    progress_bar,
    run,
)
from estimator.errors import EstimatorError
from experiments.realism_axes import AXES, Axis, PlannedPoint, plan
from experiments.study_options import add_run_options, check_workers
from icesim.scenario import ScenarioError

log = logging.getLogger(__name__)

METHODS = ("paper", "matched", "full", "baseline", "baseline-icp")
QUICK_BASE = "small"


def default_base() -> str:
    """``typical`` when the scenario presets have it, else ``paper``."""
    from icesim.scenario import list_presets

    return "typical" if "typical" in list_presets() else "paper"


def available_methods(methods: Sequence[str]) -> tuple[list[str], list[str]]:
    """(the methods the estimator has, the ones it has not) in the given order."""
    from estimator import list_methods

    known = list_methods()
    return [m for m in methods if m in known], [m for m in methods if m not in known]


def uses_multibeam(method: str) -> bool:
    """Whether the method's fit reads the multibeam (its loop pairs come from ICP); a floor's
    label (``"paper floor"``) is its method's."""
    from estimator import method_preset

    return method_preset(label_method(method)[0]).pairs.source == "icp"


def label_method(label: str) -> tuple[str, bool]:
    """(the method, whether it is its known-heading floor) of a column label."""
    from experiments.study_runs import FLOOR

    return (label[: -len(FLOOR)], True) if label.endswith(FLOOR) else (label, False)


def with_floors(methods: Sequence[str]) -> list[str]:
    """The methods, then each one's floor label."""
    from experiments.study_runs import floor_label

    return [*methods, *(floor_label(m) for m in methods)]


def skipped_methods(axes: Sequence[Axis], methods: Sequence[str], maps: bool = True) -> dict[str, list[str]]:
    """Per axis, the methods not run on it: without map metrics, on a multibeam axis, those whose
    fit ignores the multibeam (the axis cannot change their row)."""
    if maps:
        return {}
    return {a.name: [m for m in methods if not uses_multibeam(m)] for a in axes if a.uses_multibeam}


def run_path(out: Path, case: str, method: str, seed: int) -> Path:
    """The run file of (case, method, seed): run_one's row plus ``case`` and ``spec``."""
    return out / "runs" / f"{case}-{method.replace(' ', '-')}-seed{seed:03d}.json"


def specs(points: Sequence[PlannedPoint], methods: Sequence[str], seeds: Sequence[int], base: str,
          skipped: dict[str, list[str]]) -> dict[tuple[str, str, int], dict[str, Any]]:
    """``(case, method, seed) → run_one spec`` for every available point (each case once)."""
    from experiments.sweep_store import with_scenario_text

    out: dict[tuple[str, str, int], dict[str, Any]] = {}
    texts: dict[str, str] = {}
    for point in points:
        if point.case is None:
            continue
        for label in methods:
            if label in skipped.get(point.axis, ()):
                continue
            method, floor = label_method(label)
            for seed in seeds:
                spec = {"scenario": base, "scenario_overrides": dict(point.overrides), "method": method,
                        "seed": seed, "maps": point.maps} | ({"known_heading": True} if floor else {})
                out.setdefault((point.case, label, seed), with_scenario_text(spec, texts))  # a base
                # file's text rides along
    return out


def load_rows(out: Path) -> list[dict[str, Any]]:
    """Every run file under ``out/runs``, sorted by name."""
    return [json.loads(p.read_text(encoding="utf-8")) for p in sorted((out / "runs").glob("*-seed*.json"))]


def run_study(out: Path, todo_specs: dict[tuple[str, str, int], dict[str, Any]], *,
              workers: int | None = None, scheduler: str | None = None, resume: bool = False,
              on_start: Callable[[int, int], None] | None = None,
              progress: Callable[[], None] | None = None) -> None:
    """Run every spec whose file is missing (all of them without ``resume``) through
    :func:`experiments.sweep_exec.run_all`; each run's file is written atomically as it finishes."""
    from experiments import sweep_exec
    from experiments.run import SharedSurveys, json_safe, run_one
    from experiments.sweep_store import write_json_atomic

    (out / "runs").mkdir(parents=True, exist_ok=True)
    todo = {}
    for (case, method, seed), spec in todo_specs.items():
        path = run_path(out, case, method, seed)
        if not (resume and path.exists()):
            todo[path.stem] = (case, method, spec, path)
    if on_start is not None:
        on_start(len(todo_specs), len(todo_specs) - len(todo))

    def on_done(key: str, row: dict[str, Any], wall_seconds: float | None) -> None:
        case, label, spec, path = todo[key]
        row = json_safe(row)
        row.setdefault("seed", spec["seed"])      # a run whose worker died has only the error
        row.setdefault("method", spec["method"])
        write_json_atomic(path, row | {"case": case, "label": label, "spec": spec}, sort_keys=False)
        if progress is not None:
            progress()

    sweep_exec.run_all([(key, spec) for key, (_, _, spec, _) in todo.items()], on_done, run_fn=run_one,
                       workers=workers, scheduler=scheduler, surveys=SharedSurveys)


def report(out: Path, points: Sequence[PlannedPoint], axes: Sequence[Axis], methods: Sequence[str],
           seeds: Sequence[int], base: str, missing: Sequence[str],
           skipped: dict[str, list[str]], floor_ratio: float | None = None) -> str:
    """Write the tables, figures and findings from the run files in ``out``; return the findings.
    ``methods`` are column labels (a floor's: ``"paper floor"``, a run file's ``label``); with
    ``floor_ratio`` the findings compare each method with its floor."""
    from experiments import realism_report as rr

    wanted = set(seeds)
    rows_by: dict[tuple[str, str], list[dict[str, Any]]] = {}
    rows = [r for r in load_rows(out)
            if r.get("seed") in wanted and r.get("label", r.get("method")) in methods]
    for row in rows:
        rows_by.setdefault((row["case"], row.get("label", row["method"])), []).append(row)
    summary = rr.summarise(points, axes, methods, rows_by, skipped)
    header = (f"# Realism study: median [IQR] map RMS (m) over seeds {format_seeds(seeds)}\n\n"
              f"Base scenario `{base}`; one axis at a time, every other key at the base's value.")
    rr.write_csv(summary, out / "realism.csv")
    (out / "realism.md").write_text(rr.markdown(summary, axes, methods, header), encoding="utf-8")
    rr.write_figures(summary, axes, methods, out)
    context = {"base": base, "seeds": format_seeds(seeds), "n_runs": len(rows),
               "n_ok": sum(r.get("status") == "ok" for r in rows), "missing_methods": list(missing)}
    text = rr.findings(summary, axes, methods, context)
    if floor_ratio is not None:
        text += "\n" + rr.floor_findings(summary, axes, [m for m in methods if not label_method(m)[1]],
                                         floor_ratio)
    (out / "findings.md").write_text(text, encoding="utf-8")
    return text


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=program_name("experiments.realism", "iceberg-realism"), description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="axes: " + ", ".join(a.name for a in AXES) + "\n"
        "seeds: 7, 0-19 (inclusive), 0,3,7 or 0-4,10\n"
        "exit codes: 0 done (failed runs are listed in the findings), 2 bad arguments")
    parser.add_argument("--out", type=Path, default=Path("reports/realism"), metavar="DIR",
                        help="folder of the run files, tables, figures and findings "
                        "(default reports/realism)")
    parser.add_argument("--seeds", default=None, metavar="SEEDS",
                        help="seeds of every point (default 0-4; --quick: 0)")
    parser.add_argument("--quick", action="store_true",
                        help=f"a tiny study for tests: base {QUICK_BASE!r}, seed 0, the first and last point "
                        "of each axis, --no-maps")
    parser.add_argument("--base", default=None, metavar="SCENARIO",
                        help="the base scenario, a preset or a TOML file (default: typical if it exists, "
                        f"else paper; --quick: {QUICK_BASE})")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), metavar="METHOD",
                        help="the fit methods (default: " + " ".join(METHODS) + "; one the estimator "
                        "does not have is left out and named in the findings)")
    parser.add_argument("--axes", nargs="+", choices=[a.name for a in AXES], metavar="AXIS",
                        help="run only these axes (default: all)")
    parser.add_argument("--no-maps", action="store_true",
                        help="no 3-D map metrics: the multibeam axes (sound speed, ray bending, beam timing) "
                        "run only for methods that fit on ICP pairs, read on rms_warp_m (much faster)")
    parser.add_argument("--floor", action="store_true",
                        help="also run each method's known-heading floor (a column '<method> floor') and "
                        "compare each method with it in the findings")
    parser.add_argument("--floor-ratio", type=float, default=1.2, metavar="X",
                        help="with --floor: name the points where a method's median exceeds X × its floor "
                        "(default 1.2)")
    add_run_options(parser, "run nothing: rebuild tables, figures and findings from the run files")
    add_standard_options(parser, progress=True)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args)
    out = check_output_dir(args.out)
    seeds = parse_seeds(args.seeds or ("0" if args.quick else "0-4"), "--seeds")
    check_workers(args.workers)
    from icesim.scenario import load

    base = args.base or (QUICK_BASE if args.quick else default_base())
    base_scenario = load(base)
    axes = [a for a in AXES if not args.axes or a.name in args.axes]
    methods, missing = available_methods(args.methods)
    if not methods:
        raise UsageError(f"--methods {' '.join(args.methods)}: none of them is a method of the estimator")
    maps = not (args.no_maps or args.quick)     # --quick: the multibeam only where a fit uses it
    points = plan(axes, base_scenario, quick=args.quick, maps=maps)
    if args.floor:
        if not args.floor_ratio > 1:
            raise UsageError(f"--floor-ratio {args.floor_ratio}: must be > 1")
        methods = with_floors(methods)
    skipped = skipped_methods(axes, methods, maps=maps)
    todo = specs(points, methods, seeds, base, skipped)
    if args.summarize:
        if not out.is_dir():
            raise UsageError(f"--out {str(out)!r}: no such folder to summarize")
    else:
        from experiments.run import validate_spec

        for key, spec in todo.items():
            if key[2] == seeds[0]:
                try:
                    validate_spec(spec)
                except ValueError as exc:
                    raise UsageError(f"case {key[0]}, method {key[1]}: {exc}") from None
        with progress_bar(enabled=args.progress, desc="realism study") as bar:

            def on_start(total: int, skipped_runs: int) -> None:
                bar.reset(total=total)
                bar.update(skipped_runs)
                log.info("%d runs in %s: %d finished, %d to run", total, out, skipped_runs,
                         total - skipped_runs)

            run_study(out, todo, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                      on_start=on_start, progress=lambda: bar.update(1))
    text = report(out, points, axes, methods, seeds, base, missing, skipped,
                  args.floor_ratio if args.floor else None)
    sys.stdout.write(text)
    return 0


def entry(argv: Sequence[str] | None = None) -> int:
    """:func:`main`, with bad input reported as ``error: ...`` and exit status 2."""
    return run(main, argv, errors=(ScenarioError, EstimatorError))


if __name__ == "__main__":
    sys.exit(entry())
