"""The fault and consistency study: full rate, the true-heading floor, consistency, sensor faults.

Every run is one :func:`experiments.run.run_one` spec; the study crosses the cases below with the
seeds, runs them through the sweep's executor (:func:`experiments.sweep_exec.run_all`: a Dask
LocalCluster, ``--scheduler ADDRESS``, or this process with ``--workers 0``) and writes one JSON
file per run, ``OUT/<case>-seed<NNN>.json``, atomically as it finishes (so a killed study loses no
finished run and ``--resume`` skips them), then a Markdown table of medians and ratios::

    python -m experiments.faults_study --seeds 0-19 --nees-seeds 0-49 --out reports/faults/runs
    python -m experiments.faults_study --summarize --out reports/faults/runs    # tables only

Cases (scenario ``paper`` unless named): ``paper`` and ``full`` on the same surveys; ``full`` with
the true heading given (the floor), also on ``paper-physical`` (the other DVL noise model); the
robust fit (``paper`` + Cauchy IRLS on A2/A4 + DVL screening) on clean data and with 5 % DVL outliers
at 10 σ, one 60 s dropout, sentinels + duplicated + jittered timestamps, and survey loop closures with
10 % false pairs; the same without robustness for comparison. Faults as real missions have them
(``paper``): false pairs 3–20 m from the true partner, 5 % DVL outliers at 3 σ and 5 σ, GPS fixes
of σ 5 m and one gross fix, a DVL clock offset and drift, an INS jump, an abort before the loop
closes, multibeam water-column and second-side returns (with ICP pairs, through which the multibeam
enters the fit).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from estimator.commandline import (
    UsageError,
    add_standard_options,
    check_output_dir,
    configure_logging,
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

ROBUST = {"robust.loss": "cauchy"}
PLAIN = {"screening.dvl": False}
OUTLIERS = {"faults.dvl_outlier_fraction": 0.05, "faults.dvl_outlier_sigma": 10.0}
DROPOUT = {"faults.dvl_dropout_count": 1, "faults.dvl_dropout_duration_s": 60.0}
DIRTY_TIME = {"faults.dvl_sentinel_fraction": 0.02, "faults.duplicate_fraction": 0.02,
              "faults.time_jitter_s": 0.01, "faults.dvl_dropout_count": 1,
              "faults.dvl_dropout_mode": "lock_loss"}
LOOPS = {"faults.loop_closures": True}
FALSE_LOOPS = {"faults.loop_closures": True, "faults.false_pair_fraction": 0.1}
DENSE = {"faults.loop_closure_spacing_s": 2.0}   # ≈ 65 detections over the overlap instead of ≈ 13
# faults as real missions have them (docs/simulation.md, "Faults as real missions have them")
NEAR_FALSE_LOOPS = FALSE_LOOPS | {"faults.false_pair_min_offset_m": 3.0,
                                  "faults.false_pair_max_offset_m": 20.0}
GPS_SIGMA = {"faults.gps_fix_sigma_m": 5.0}
GPS_GROSS = {"faults.gps_gross_fix_m": 50.0, "faults.gps_gross_fix": "end"}
CLOCK = {"faults.dvl_clock_offset_s": 0.5}
CLOCK_DRIFT = {"faults.dvl_clock_offset_s": 0.1, "faults.dvl_clock_drift_ppm": 100.0}
INS_JUMP = {"faults.ins_jump_m": 10.0, "faults.ins_jump_at_fraction": 0.5}
ABORT = {"faults.abort_fraction": 0.85}   # before the loop closes: no overlap
WATER_COLUMN = {"faults.multibeam_water_column_fraction": 0.02}
SECOND_SIDE = {"faults.multibeam_second_side_fraction": 0.02}
ICP = {"pairs.source": "icp"}
OUTLIERS_3 = {"faults.dvl_outlier_fraction": 0.05, "faults.dvl_outlier_sigma": 3.0}
OUTLIERS_5 = {"faults.dvl_outlier_fraction": 0.05, "faults.dvl_outlier_sigma": 5.0}

CASES: dict[str, dict[str, Any]] = {
    "paper": {"method": "paper"},
    "full": {"method": "full"},
    "full_floor": {"method": "full", "known_heading": True},
    # what the DVL alone permits: the INS made perfect, the true heading given
    "full_floor_nav_off": {"method": "full", "known_heading": True,
                           "scenario_overrides": {"nav.noise_enabled": False}},
    "matched": {"method": "matched"},
    # the consistency check where the noise model is complete: the DVL's stated noise only
    "full_nav_off": {"method": "full", "scenario_overrides": {"nav.noise_enabled": False}},
    "full_physical": {"method": "full", "scenario": "paper-physical"},
    "full_physical_floor": {"method": "full", "scenario": "paper-physical", "known_heading": True},
    "robust_clean": {"method": "paper", "method_overrides": ROBUST},
    "robust_outliers": {"method": "paper", "method_overrides": ROBUST, "scenario_overrides": OUTLIERS},
    "plain_clean": {"method": "paper", "method_overrides": PLAIN},
    "plain_outliers": {"method": "paper", "method_overrides": PLAIN, "scenario_overrides": OUTLIERS},
    "robust_dropout": {"method": "paper", "method_overrides": ROBUST, "scenario_overrides": DROPOUT},
    "plain_dropout": {"method": "paper", "method_overrides": PLAIN, "scenario_overrides": DROPOUT},
    "robust_sentinels_dups": {"method": "paper", "method_overrides": ROBUST,
                              "scenario_overrides": DIRTY_TIME},
    "robust_loops_clean": {"method": "paper", "method_overrides": ROBUST | {"pairs.source": "survey"},
                           "scenario_overrides": LOOPS},
    "robust_loops_false": {"method": "paper", "method_overrides": ROBUST | {"pairs.source": "survey"},
                           "scenario_overrides": FALSE_LOOPS},
    "plain_loops_false": {"method": "paper", "method_overrides": {"pairs.source": "survey"},
                          "scenario_overrides": FALSE_LOOPS},
    "robust_loops_clean_dense": {"method": "paper", "method_overrides": ROBUST | {"pairs.source": "survey"},
                                 "scenario_overrides": LOOPS | DENSE},
    "robust_loops_false_dense": {"method": "paper", "method_overrides": ROBUST | {"pairs.source": "survey"},
                                 "scenario_overrides": FALSE_LOOPS | DENSE},
    "robust_loops_false_near": {"method": "paper", "method_overrides": ROBUST | {"pairs.source": "survey"},
                                "scenario_overrides": NEAR_FALSE_LOOPS},
    "paper_outliers_3sigma": {"method": "paper", "scenario_overrides": OUTLIERS_3},
    "paper_outliers_5sigma": {"method": "paper", "scenario_overrides": OUTLIERS_5},
    "paper_gps_sigma5": {"method": "paper", "scenario_overrides": GPS_SIGMA},
    "paper_gps_gross": {"method": "paper", "scenario_overrides": GPS_GROSS},
    "paper_clock_offset": {"method": "paper", "scenario_overrides": CLOCK},
    "paper_clock_drift": {"method": "paper", "scenario_overrides": CLOCK_DRIFT},
    "paper_ins_jump": {"method": "paper", "scenario_overrides": INS_JUMP},
    "paper_abort": {"method": "paper", "scenario_overrides": ABORT},
    # the same faults under the `robust` preset (the ping screen, INS jumps removed, Cauchy on A2, A4)
    "rpreset_clean": {"method": "robust"},
    "rpreset_outliers_3sigma": {"method": "robust", "scenario_overrides": OUTLIERS_3},
    "rpreset_outliers_5sigma": {"method": "robust", "scenario_overrides": OUTLIERS_5},
    "rpreset_outliers_10sigma": {"method": "robust", "scenario_overrides": OUTLIERS},
    "rpreset_gps_sigma5": {"method": "robust", "scenario_overrides": GPS_SIGMA},
    "rpreset_clock_given": {"method": "robust", "scenario_overrides": CLOCK,
                            "method_overrides": {"robust.dvl_clock_offset_s": 0.5}},   # as CLOCK
    "rpreset_ins_jump": {"method": "robust", "scenario_overrides": INS_JUMP},
    "rpreset_abort": {"method": "robust", "scenario_overrides": ABORT},
    # the multibeam reaches the fit through ICP pairs (a DVL-track fit simulates no multibeam)
    "icp_clean": {"method": "paper", "method_overrides": ICP},
    "icp_mb_water_column": {"method": "paper", "method_overrides": ICP, "scenario_overrides": WATER_COLUMN},
    "icp_mb_second_side": {"method": "paper", "method_overrides": ICP, "scenario_overrides": SECOND_SIDE},
}
NEES_CASE = "full"

# (label, case, reference case, requirement as a ratio bound or None)
RATIOS = [
    ("full / paper (same surveys)", "full", "paper", 0.6),
    ("full / true-heading floor, paper DVL noise", "full", "full_floor", 1.5),
    ("true-heading floor with a perfect INS (DVL noise only) / paper", "full_floor_nav_off", "paper", None),
    ("matched (2 s) / paper", "matched", "paper", None),
    ("full / true-heading floor, physical DVL noise", "full_physical", "full_physical_floor", 1.5),
    ("5 % outliers at 10 sigma, robust / clean", "robust_outliers", "robust_clean", 1.10),
    ("5 % outliers at 10 sigma, non-robust / clean", "plain_outliers", "plain_clean", None),
    ("one 60 s dropout, robust / clean", "robust_dropout", "robust_clean", 1.10),
    ("one 60 s dropout, without screening or bridging / clean", "plain_dropout", "plain_clean", None),
    ("10 % false loop pairs, robust / clean pairs", "robust_loops_false", "robust_loops_clean", 1.20),
    ("10 % false loop pairs, non-robust / clean pairs", "plain_loops_false", "robust_loops_clean", None),
    ("10 % false loop pairs, 2 s detection spacing, robust / clean pairs", "robust_loops_false_dense",
     "robust_loops_clean_dense", 1.20),
    ("sentinels + duplicated + jittered times + lock loss / clean", "robust_sentinels_dups",
     "robust_clean", None),
    ("10 % false loop pairs 3-20 m from the true partner, robust / clean pairs", "robust_loops_false_near",
     "robust_loops_clean", 1.20),
    ("5 % outliers at 3 sigma / clean", "paper_outliers_3sigma", "paper", 1.15),
    ("5 % outliers at 5 sigma / clean", "paper_outliers_5sigma", "paper", 1.15),
    ("GPS fixes with sigma 5 m / exact fixes", "paper_gps_sigma5", "paper", 1.20),
    ("DVL clock 0.5 s late / clean", "paper_clock_offset", "paper", 1.10),
    ("DVL clock 0.1 s + 100 ppm / clean", "paper_clock_drift", "paper", None),
    ("one gross GPS fix (50 m) / clean (flag or refuse; else <= 2)", "paper_gps_gross", "paper", None),
    ("INS jump of 10 m / clean (flag or refuse; else <= 2)", "paper_ins_jump", "paper", None),
    ("aborted at 85 %, no overlap / clean (flag or refuse)", "paper_abort", "paper", None),
    ("5 % outliers at 3 sigma, robust preset / clean", "rpreset_outliers_3sigma", "rpreset_clean", 1.15),
    ("5 % outliers at 5 sigma, robust preset / clean", "rpreset_outliers_5sigma", "rpreset_clean", 1.15),
    ("5 % outliers at 10 sigma, robust preset / clean", "rpreset_outliers_10sigma", "rpreset_clean", 1.15),
    ("GPS fixes with sigma 5 m, robust preset / exact fixes", "rpreset_gps_sigma5", "rpreset_clean", 1.20),
    ("DVL clock 0.5 s late, offset given, robust preset / clean", "rpreset_clock_given", "rpreset_clean",
     1.10),
    ("INS jump of 10 m, robust preset (removed) / clean", "rpreset_ins_jump", "rpreset_clean", None),
    ("aborted at 85 %, no overlap, robust preset / clean (flag or refuse)", "rpreset_abort", "rpreset_clean",
     None),
    ("2 % multibeam water-column returns, ICP pairs / clean", "icp_mb_water_column", "icp_clean", None),
    ("2 % multibeam beams tried for a second side, ICP pairs / clean", "icp_mb_second_side", "icp_clean",
     None),
]


def specs(seeds: Sequence[int], nees_seeds: Sequence[int] = (), cases: Sequence[str] | None = None,
          scenario_set: Mapping[str, Any] | None = None) -> list[tuple[str, dict[str, Any]]]:
    """``(case, run_one spec)`` for every case × seed; the NEES case also runs ``nees_seeds``.
    ``scenario_set``: scenario keys set in every case (a scenario of one's own making around
    ``paper``); a case's own fault keys win."""
    out = []
    for name, case in CASES.items():
        if cases and name not in cases:
            continue
        case_seeds = dict.fromkeys([*seeds, *nees_seeds]) if name == NEES_CASE else seeds
        for seed in case_seeds:
            spec = {"scenario": "paper", **case, "seed": seed}
            if scenario_set:
                spec["scenario_overrides"] = {**scenario_set, **case.get("scenario_overrides", {})}
            out.append((name, spec))
    return out


def run_path(out: Path, case: str, seed: int) -> Path:
    """The run file of (case, seed): one JSON object, run_one's row and ``"case"``."""
    return out / f"{case}-seed{seed:03d}.json"


def load_rows(out: Path) -> list[dict[str, Any]]:
    """Every run file in ``out``, sorted by name."""
    return [json.loads(p.read_text(encoding="utf-8")) for p in sorted(out.glob("*-seed*.json"))]


def run_study(out: Path, seeds: Sequence[int], nees_seeds: Sequence[int] = (), *,
              workers: int | None = None, scheduler: str | None = None, resume: bool = False,
              cases: Sequence[str] | None = None, on_start: Callable[[int, int], None] | None = None,
              progress: Callable[[], None] | None = None,
              scenario_set: Mapping[str, Any] | None = None) -> list[dict[str, Any]]:
    """Run what is not finished (with ``resume``, runs whose file exists are skipped) through
    :func:`experiments.sweep_exec.run_all`, write each run's file atomically as it finishes, and
    return every run file's row in ``out``. ``workers``: Dask LocalCluster processes (None: one per
    core; 0: this process); ``scheduler``: a running Dask scheduler's address instead."""
    from experiments import sweep_exec
    from experiments.run import SharedSurveys, json_safe, run_one
    from experiments.sweep_store import write_json_atomic

    out.mkdir(parents=True, exist_ok=True)
    planned = specs(seeds, nees_seeds, cases, scenario_set)
    todo = {}
    for name, spec in planned:
        path = run_path(out, name, spec["seed"])
        if not (resume and path.exists()):
            todo[path.stem] = (name, spec, path)
    if on_start is not None:
        on_start(len(planned), len(planned) - len(todo))

    def on_done(key: str, row: dict[str, Any], wall_seconds: float | None) -> None:
        name, spec, path = todo[key]
        row = json_safe(row)
        row.setdefault("seed", spec["seed"])  # a run whose worker died has only the error
        write_json_atomic(path, row | {"case": name}, sort_keys=False)
        if progress is not None:
            progress()

    sweep_exec.run_all([(key, spec) for key, (_, spec, _) in todo.items()], on_done, run_fn=run_one,
                       workers=workers, scheduler=scheduler, surveys=SharedSurveys)
    return load_rows(out)


# the fit's warnings that flag a fault (estimator.fault_checks): the map must not be trusted
FLAG_WARNINGS = ("do not trust this map", "INS position jump")


def _flag_table(by: dict[str, list[dict]], seeds: set[int]) -> list[str]:
    """Per case of the ratio table: runs refused with an error, mapped and flagged by the fit's
    warnings (:data:`FLAG_WARNINGS`), mapped unflagged, and the worst unflagged map over the same
    seed's reference map (the issue's bound for faults the fit must flag: 2)."""
    lines = ["", "| case | refused | mapped, flagged | mapped, unflagged | worst unflagged / same seed's "
             "reference |", "|---|---|---|---|---|"]
    for _, case, ref, _ in RATIOS:
        group = [r for r in by.get(case, []) if r["seed"] in seeds]
        if not group or ref not in by:
            continue
        ok = [r for r in group if r["status"] == "ok"]
        flagged = [r for r in ok if any(w in (r.get("warnings") or "") for w in FLAG_WARNINGS)]
        reference = {r["seed"]: r["rms_warp_m"] for r in by[ref] if r["status"] == "ok"}
        ratios = [r["rms_warp_m"] / reference[r["seed"]] for r in ok
                  if r not in flagged and r["seed"] in reference]
        worst = f"{max(ratios):.2f}" if ratios else "—"
        lines.append(f"| {case} | {len(group) - len(ok)} | {len(flagged)} | {len(ok) - len(flagged)} "
                     f"| {worst} |")
    return lines


def summary_markdown(rows: list[dict], seeds: Sequence[int], nees_seeds: Sequence[int] | None = None
                     ) -> str:
    """Medians over ``seeds`` per case, the ratio table, and the NEES figure of the NEES case over
    ``seeds`` and ``nees_seeds`` (None: over every row of that case)."""
    by: dict[str, list[dict]] = {}
    for row in rows:
        by.setdefault(row["case"], []).append(row)
    seeds = set(seeds)

    def med(case: str, key: str = "rms_warp_m") -> float:
        vals = [r[key] for r in by.get(case, []) if r["status"] == "ok" and r.get(key) is not None
                and r["seed"] in seeds]
        return float(np.median(vals)) if vals else float("nan")

    def mean(case: str, key: str) -> float:
        vals = [r[key] for r in by.get(case, []) if r["status"] == "ok" and r.get(key) is not None
                and r["seed"] in seeds]
        return float(np.mean(vals)) if vals else float("nan")

    lines = ["| case | runs ok | median rms_warp_m | median predicted_rms_m | NEES (dof 2): median, mean |",
             "|---|---|---|---|---|"]
    for case in CASES:
        group = [r for r in by.get(case, []) if r["seed"] in seeds]
        if not group:       # a case this study did not run (--cases)
            continue
        ok = sum(r["status"] == "ok" for r in group)
        lines.append(f"| {case} | {ok}/{len(group)} | {med(case):.3f} | {med(case, 'predicted_rms_m'):.3f} "
                     f"| {med(case, 'nees_mean'):.2f}, {mean(case, 'nees_mean'):.2f} |")
    lines += ["", "| comparison (medians) | ratio | requirement | holds |", "|---|---|---|---|"]
    for label, case, ref, bound in RATIOS:
        if case not in by or ref not in by:
            continue
        ratio = med(case) / med(ref)
        req = "reported" if bound is None else f"<= {bound}"
        holds = "" if bound is None else ("yes" if ratio <= bound else "NO")
        lines.append(f"| {label} | {ratio:.3f} | {req} | {holds} |")
    lines += _flag_table(by, seeds)
    flagged = [(case, [r for r in by.get(case, []) if r["status"] == "ok" and r["seed"] in seeds
                       and r.get("n_false_pairs") is not None]) for case in CASES]
    flagged = [(case, group) for case, group in flagged if group]
    if flagged:
        lines += ["", "| case (survey loop closures) | pairs in the fits | false | false rejected | "
                  "true rejected |", "|---|---|---|---|---|"]
        for case, group in flagged:
            total = {key: sum(int(r.get(key) or 0) for r in group) for key in (
                "n_pairs", "n_false_pairs", "n_false_pairs_rejected", "n_true_pairs_rejected")}
            lines.append(f"| {case} | {total['n_pairs']} | {total['n_false_pairs']} | "
                         f"{total['n_false_pairs_rejected']} | {total['n_true_pairs_rejected']} |")
    nees_over = None if nees_seeds is None else seeds | set(nees_seeds)
    nees = [r["nees_mean"] for r in by.get(NEES_CASE, []) if r["status"] == "ok"
            and r.get("nees_mean") is not None and (nees_over is None or r["seed"] in nees_over)]
    if nees:
        mean = float(np.mean(nees))
        lines += ["", f"NEES of `{NEES_CASE}` over {len(nees)} seeds: mean of per-run average NEES "
                  f"= {mean:.2f} for dof 2, i.e. {mean / 2:.2f} x dof (requirement [0.7, 1.3] x dof: "
                  f"{'holds' if 0.7 <= mean / 2 <= 1.3 else 'NOT met'})."]
    errors = [f"{r['case']} seed {r['seed']}: {r['error']}" for r in rows if r["status"] != "ok"]
    if errors:
        lines += ["", "Failed runs:", *[f"- {e}" for e in errors]]
    return "\n".join(lines) + "\n"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=program_name("experiments.faults_study", "iceberg-faults"), description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="seeds: 7, 0-19 (inclusive), 0,3,7 or 0-4,10\n"
        "exit codes: 0 done (failed runs are listed in the summary), 2 bad arguments")
    parser.add_argument("--seeds", default="0-19", metavar="SEEDS",
                        help="seeds of every case, e.g. 0-19 or 0,3,7 (default 0-19)")
    parser.add_argument("--nees-seeds", default="0-49", metavar="SEEDS",
                        help=f"more seeds for the NEES case `{NEES_CASE}` (default 0-49)")
    parser.add_argument("--out", type=Path, default=Path("faults-study"), metavar="DIR",
                        help="folder of the run files and summary.md (default faults-study/)")
    parser.add_argument("--cases", nargs="+", choices=list(CASES), help="run only these cases")
    parser.add_argument("--set", dest="scenario_set", action="append", default=[], metavar="KEY=VALUE",
                        help="set a scenario key in every case, value as TOML (repeatable): a scenario "
                        "of your own making around paper")
    add_run_options(parser, "run nothing: rebuild the summary from the run files in --out")
    add_standard_options(parser, progress=True)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args)
    out = check_output_dir(args.out)
    seeds = parse_seeds(args.seeds, "--seeds")
    nees_seeds = parse_seeds(args.nees_seeds, "--nees-seeds")
    check_workers(args.workers)
    if args.summarize:
        if not out.is_dir():
            raise UsageError(f"--out {str(out)!r}: no such folder to summarize")
        rows = load_rows(out)
    else:
        from experiments.run import validate_spec

        scenario_set = parse_assignments(args.scenario_set, "--set")
        for name, spec in specs(seeds[:1], (), args.cases, scenario_set):  # one spec per case: the values
            try:
                validate_spec(spec)
            except ValueError as exc:
                raise UsageError(f"case {name}: {exc}") from None
        with progress_bar(enabled=args.progress, desc="faults study") as bar:

            def on_start(total: int, skipped: int) -> None:
                bar.reset(total=total)
                bar.update(skipped)
                log.info("%d runs in %s: %d finished, %d to run", total, out, skipped, total - skipped)

            rows = run_study(out, seeds, nees_seeds, workers=args.workers, scheduler=args.scheduler,
                             resume=args.resume, cases=args.cases, on_start=on_start,
                             progress=lambda: bar.update(1), scenario_set=scenario_set)
    text = summary_markdown(rows, seeds, nees_seeds)
    (out / "summary.md").write_text(text, encoding="utf-8")
    sys.stdout.write(text)
    return 0


def entry(argv: Sequence[str] | None = None) -> int:
    """:func:`main`, with bad input reported as ``error: ...`` and exit status 2."""
    return run(main, argv, errors=(ScenarioError, EstimatorError))


if __name__ == "__main__":
    sys.exit(entry())
