"""The consistency study: is the map's stated uncertainty honest? NEES over many surveys.

Each run simulates one survey, fits it and compares the map's errors with its covariance: the
per-run NEES is the mean over soundings of eᵢᵀ Σᵢ⁻¹ eᵢ (e the rigidly aligned error, Σᵢ the shape
covariance: :func:`experiments.metrics.consistency`), whose expectation is dof = 2 for an honest
covariance. A map's errors are correlated (a few spline and heading modes carry most of them), so
one run's NEES is spread like a χ² of few degrees of freedom over their number: its median lies
below dof even when the covariance is right, and the mean over seeds is the figure to hold to the
band (issue 18: [0.7, 1.3] × dof over 50 seeds). The study gives both, the mean's 90 % bootstrap
interval, the fraction of runs in the band, and, for a sampled covariance
(``uncertainty.samples > 0``), the check that accounts for the correlation: where each run's NEES
falls within the spread its own draws give (``estimate.diagnostics["nees_sampled"]``): an honest
covariance puts 10 % of the runs outside its 5–95 % interval and half above its median.

Every run is one :func:`experiments.run.run_one` spec, run through the sweep's executor
(:func:`experiments.sweep_exec.run_all`), one JSON file per run, ``OUT/<scenario>-<method>-seed<NNN>.json``,
written atomically as it finishes (``--resume`` skips finished runs)::

    python -m experiments.consistency --scenarios paper,typical --methods full --seeds 0-49 --out DIR
    python -m experiments.consistency --scenarios typical --methods full --seeds 0-19 --out DIR \\
        --set faults.loop_closures=true --fit pairs.source=survey      # pairs known
    python -m experiments.consistency --summarize --out DIR             # the tables only
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from estimator.commandline import (
    UsageError,
    add_standard_options,
    check_output_dir,
    configure_logging,
    format_seeds,
    parse_assignments,
    parse_seeds,
    program_name,
    progress_bar,
    run,
)
from estimator.errors import EstimatorError
from experiments.study_options import add_run_options, check_workers
from icesim.scenario import ScenarioError

log = logging.getLogger(__name__)

BAND = (0.7, 1.3)
"""The band of issue 18 for the mean NEES over seeds, as multiples of dof."""


def specs(scenarios: Sequence[str], methods: Sequence[str], seeds: Sequence[int],
          scenario_overrides: dict[str, Any] | None = None, method_overrides: dict[str, Any] | None = None
          ) -> list[tuple[str, dict[str, Any]]]:
    """``(run key, run_one spec)`` for every scenario × method × seed."""
    out = []
    for scenario in scenarios:
        for method in methods:
            for seed in seeds:
                spec = {"scenario": scenario, "method": method, "seed": seed,
                        "scenario_overrides": dict(scenario_overrides or {}),
                        "method_overrides": dict(method_overrides or {})}
                out.append((f"{Path(scenario).stem}-{method}-seed{seed:03d}", spec))
    return out


def load_rows(out: Path) -> list[dict[str, Any]]:
    """Every run file in ``out``, sorted by name."""
    return [json.loads(p.read_text(encoding="utf-8")) for p in sorted(out.glob("*-seed*.json"))]


def run_study(out: Path, planned: list[tuple[str, dict[str, Any]]], *, workers: int | None = None,
              scheduler: str | None = None, resume: bool = False,
              on_start: Callable[[int, int], None] | None = None,
              progress: Callable[[], None] | None = None) -> list[dict[str, Any]]:
    """Run the ``planned`` specs that are not finished (with ``resume``, a run whose file exists is
    skipped), write each run's file atomically as it finishes, return every run file's row in
    ``out``. ``workers``: Dask LocalCluster processes (None: one per core; 0: this process)."""
    from experiments import sweep_exec
    from experiments.run import SharedSurveys, json_safe, run_one
    from experiments.sweep_store import write_json_atomic

    out.mkdir(parents=True, exist_ok=True)
    todo = {key: spec for key, spec in planned if not (resume and (out / f"{key}.json").exists())}
    if on_start is not None:
        on_start(len(planned), len(planned) - len(todo))

    def on_done(key: str, row: dict[str, Any], wall_seconds: float | None) -> None:
        spec = todo[key]
        row = json_safe(row)
        for name in ("scenario", "method", "seed"):   # a run whose worker died has only the error
            row.setdefault(name, spec[name])
        write_json_atomic(out / f"{key}.json", row, sort_keys=False)
        if progress is not None:
            progress()

    sweep_exec.run_all(list(todo.items()), on_done, run_fn=run_one, workers=workers, scheduler=scheduler,
                       surveys=SharedSurveys)
    return load_rows(out)


def nees_summary(rows: list[dict[str, Any]], band: tuple[float, float] = BAND, resamples: int = 2000
                 ) -> dict[str, Any]:
    """The NEES figures of a group of runs (rows with ``status`` "ok" and a ``nees_mean``): count,
    median and mean of NEES / dof, the mean's 90 % bootstrap interval (``resamples`` resamples of the
    runs, seeded: the same rows give the same interval), the fraction of runs whose NEES / dof lies
    in ``band``, whether the mean does, and, where the runs carry their own draws' spread
    (``nees_sampled_p05`` … ``_p95``), the fraction of runs below their p05, above their p95 and
    above their p50 (an honest covariance: 5 %, 5 % and 50 %)."""
    ok = [r for r in rows if r.get("status") == "ok" and r.get("nees_mean") is not None]
    if not ok:
        return {"runs": 0}
    dof = float(ok[0].get("nees_dof", 2))
    x = np.array([r["nees_mean"] for r in ok], dtype=float) / dof
    rng = np.random.default_rng(0)
    boot = x[rng.integers(0, x.size, (resamples, x.size))].mean(axis=1)
    out: dict[str, Any] = {
        "runs": int(x.size), "dof": dof, "median": float(np.median(x)), "mean": float(x.mean()),
        "mean_lo": float(np.quantile(boot, 0.05)), "mean_hi": float(np.quantile(boot, 0.95)),
        "in_band": float(np.mean((x >= band[0]) & (x <= band[1]))),
        "mean_in_band": bool(band[0] <= x.mean() <= band[1]),
        "rms_m": float(np.median([r["rms_warp_m"] for r in ok])),
        "predicted_m": float(np.median([r["predicted_rms_m"] for r in ok])),
    }
    own = [r for r in ok if r.get("nees_sampled_p05") is not None]
    if own:
        nees = np.array([r["nees_mean"] for r in own])
        out["own_runs"] = len(own)
        out["own_below_p05"] = float(np.mean(nees < np.array([r["nees_sampled_p05"] for r in own])))
        out["own_above_p95"] = float(np.mean(nees > np.array([r["nees_sampled_p95"] for r in own])))
        out["own_above_p50"] = float(np.mean(nees > np.array([r["nees_sampled_p50"] for r in own])))
    return out


def summary_markdown(rows: list[dict[str, Any]], band: tuple[float, float] = BAND) -> str:
    """One line per (scenario, method): the figures of :func:`nees_summary`, the seeds, the failed
    runs listed below the table."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((str(r.get("scenario")), str(r.get("method"))), []).append(r)
    lines = [f"NEES / dof (dof 2); the band is [{band[0]}, {band[1]}] x dof. 'own': where each run's "
             "NEES falls in the spread of its own sampled covariance's draws (honest: 5 %, 5 %, 50 %).",
             "",
             "| scenario | method | runs ok | seeds | median rms_warp_m | median predicted_rms_m | NEES/dof "
             "median | mean [90 % CI] | runs in band | mean in band | own: < p05, > p95, > p50 |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    failed = []
    for (scenario, method), group in sorted(groups.items()):
        s = nees_summary(group, band)
        seeds = format_seeds(sorted(int(r["seed"]) for r in group))
        failed += [r for r in group if r.get("status") != "ok"]
        if not s["runs"]:
            lines.append(f"| {scenario} | {method} | 0/{len(group)} | {seeds} | | | | | | | |")
            continue
        own = (f"{s['own_below_p05']:.0%}, {s['own_above_p95']:.0%}, {s['own_above_p50']:.0%}"
               if "own_runs" in s else "")
        lines.append(f"| {scenario} | {method} | {s['runs']}/{len(group)} | {seeds} | {s['rms_m']:.3f} | "
                     f"{s['predicted_m']:.3f} | {s['median']:.2f} | {s['mean']:.2f} "
                     f"[{s['mean_lo']:.2f}, {s['mean_hi']:.2f}] | {s['in_band']:.0%} | "
                     f"{'yes' if s['mean_in_band'] else 'NO'} | {own} |")
    if failed:
        lines += ["", "Failed runs:"]
        lines += [f"- {r.get('scenario')} {r.get('method')} seed {r.get('seed')}: {r.get('error')}"
                  for r in failed]
    return "\n".join(lines) + "\n"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=program_name("experiments.consistency", "iceberg-consistency"), description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="seeds: 7, 0-19 (inclusive), 0,3,7 or 0-4,10\n"
        "exit codes: 0 done (failed runs are listed in the summary), 2 bad arguments")
    parser.add_argument("--scenarios", default="paper", metavar="NAMES",
                        help="comma-separated scenario presets or TOML paths (default paper)")
    parser.add_argument("--methods", default="full", metavar="NAMES",
                        help="comma-separated method presets (default full)")
    parser.add_argument("--seeds", default="0-49", metavar="SEEDS", help="seeds (default 0-49)")
    parser.add_argument("--set", dest="scenario_set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scenario key of every run, value as TOML (repeatable)")
    parser.add_argument("--fit", dest="fit_set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a FitConfig field of every run, value as TOML (repeatable)")
    parser.add_argument("--out", type=Path, default=Path("consistency"), metavar="DIR",
                        help="folder of the run files and summary.md (default consistency/)")
    add_run_options(parser, "run nothing: rebuild the summary from the run files in --out")
    add_standard_options(parser, progress=True)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args)
    out = check_output_dir(args.out)
    check_workers(args.workers)
    if args.summarize:
        if not out.is_dir():
            raise UsageError(f"--out {str(out)!r}: no such folder to summarize")
        rows = load_rows(out)
    else:
        scenarios = [s for s in args.scenarios.split(",") if s]
        methods = [m for m in args.methods.split(",") if m]
        if not scenarios or not methods:
            raise UsageError("--scenarios and --methods need at least one name each")
        planned = specs(scenarios, methods, parse_seeds(args.seeds, "--seeds"),
                        parse_assignments(args.scenario_set, "--set"),
                        parse_assignments(args.fit_set, "--fit"))
        from experiments.run import validate_spec

        checked = set()
        for _, spec in planned:            # one spec per scenario × method: the values
            if (spec["scenario"], spec["method"]) not in checked:
                checked.add((spec["scenario"], spec["method"]))
                try:
                    validate_spec(spec)
                except ValueError as exc:
                    raise UsageError(f"{spec['scenario']} / {spec['method']}: {exc}") from None
        with progress_bar(enabled=args.progress, desc="consistency") as bar:

            def on_start(total: int, skipped: int) -> None:
                bar.reset(total=total)
                bar.update(skipped)
                log.info("%d runs in %s: %d finished, %d to run", total, out, skipped, total - skipped)

            rows = run_study(out, planned, workers=args.workers, scheduler=args.scheduler,
                             resume=args.resume, on_start=on_start, progress=lambda: bar.update(1))
    text = summary_markdown(rows)
    (out / "summary.md").write_text(text, encoding="utf-8")
    sys.stdout.write(text)
    return 0


def entry(argv: Sequence[str] | None = None) -> int:
    """:func:`main`, with bad input reported as ``error: ...`` and exit status 2."""
    return run(main, argv, errors=(ScenarioError, EstimatorError))


if __name__ == "__main__":
    sys.exit(entry())
