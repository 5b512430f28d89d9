"""The fault and consistency study: full rate, the true-heading floor, consistency, sensor faults.

Every run is one :func:`experiments.run.run_one` spec; the study crosses the cases below with the
seeds, runs them through the sweep's executor (:func:`experiments.sweep_exec.run_all`: a Dask
LocalCluster, ``--scheduler ADDRESS``, or this process with ``--workers 0``) and writes one JSON
file per run, ``OUT/<case>-seed<NNN>.json``, atomically as it finishes (so a killed study loses no
finished run and ``--resume`` skips them), then a Markdown table of medians and ratios::

    python -m experiments.faults_study --seeds 0-19 --nees-seeds 0-49 --out reports/faults/runs
    python -m experiments.faults_study --summarize --out reports/faults/runs    # tables only

The cases (:mod:`experiments.faults_cases`; ``--cases`` takes case names and the groups of
:data:`CASE_GROUPS`, ``--exclude`` leaves cases or groups out): ``summary``, the older study of
``reports/faults/summary.md`` (``paper`` and ``full`` on the same surveys, the true-heading floor,
the robust fit against 10 σ outliers, dropouts, dirty timestamps and false loop pairs); ``hard``, the
faults of issue 21 at every size it lists, under the ``paper`` method, the ``robust`` preset and
``auto`` (``reports/faults/hard/``); ``multibeam``, the multibeam's water-column and second-side
returns through ICP pairs; ``burst``, a burst of GPS fixes per surfacing with and without one gross
fix. A run's warnings that say the map must not be trusted (:data:`FLAG_WARNINGS`) count as a flag::

    python -m experiments.faults_study --cases hard multibeam --exclude burst --seeds 0-19 --out DIR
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
from experiments.faults_cases import (
    ACCEPTANCE,
    CASE_GROUPS,
    CASES,
    FIT_WORDS,
    METHOD_COMPARISONS,
    NEES_CASE,
    RATIOS,
    acceptance_case,
)
from experiments.study_options import add_run_options, check_workers
from icesim.scenario import ScenarioError

log = logging.getLogger(__name__)

__all__ = ["CASES", "CASE_GROUPS", "FLAG_WARNINGS", "NEES_CASE", "RATIOS", "expand_cases", "load_rows",
           "run_study", "specs", "summary_markdown"]


def expand_cases(names: Sequence[str] | None, exclude: Sequence[str] = ()) -> list[str] | None:
    """The case names of ``names`` (case names or :data:`CASE_GROUPS` names, in order, once each;
    None: every case) without those of ``exclude`` (names or groups); None if nothing is chosen
    or left out (every case)."""
    def expand(items: Sequence[str]) -> list[str]:
        out: list[str] = []
        for item in items:
            out += CASE_GROUPS.get(item, (item,))
        return list(dict.fromkeys(out))

    if not names and not exclude:
        return None
    dropped = set(expand(exclude))
    return [name for name in expand(names or list(CASES)) if name not in dropped]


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
FLAG_WARNINGS = ("do not trust this map", "INS position jump", "GPS fix rejected")
UNFLAGGED_BOUND = 2.0   # issue 21: no fault gives an unflagged map worse than 2 × its reference


def _flag_table(by: dict[str, list[dict]], seeds: set[int]) -> list[str]:
    """Per fault case of the ratio table (not :data:`METHOD_COMPARISONS`): runs refused with an
    error, mapped and flagged by the fit's warnings (:data:`FLAG_WARNINGS`), mapped unflagged, and
    the worst unflagged map over the same seed's reference map, with its seed, against the issue's
    bound :data:`UNFLAGGED_BOUND`; then the worst over every case."""
    lines = ["", "| case | refused | mapped, flagged | mapped, unflagged | worst unflagged / same seed's "
             f"reference (seed) | <= {UNFLAGGED_BOUND:g} |", "|---|---|---|---|---|---|"]
    worst_of_all: tuple[float, str, int] | None = None
    for _, case, ref, _ in RATIOS:
        group = [r for r in by.get(case, []) if r["seed"] in seeds]
        if not group or ref not in by or case in METHOD_COMPARISONS:
            continue
        ok = [r for r in group if r["status"] == "ok"]
        flagged = [r for r in ok if any(w in (r.get("warnings") or "") for w in FLAG_WARNINGS)]
        reference = {r["seed"]: r["rms_warp_m"] for r in by[ref] if r["status"] == "ok"}
        ratios = [(r["rms_warp_m"] / reference[r["seed"]], r["seed"]) for r in ok
                  if r not in flagged and r["seed"] in reference]
        worst, holds = "—", ""
        if ratios:
            ratio, seed = max(ratios)
            worst, holds = f"{ratio:.2f} ({seed})", "yes" if ratio <= UNFLAGGED_BOUND else "NO"
            if worst_of_all is None or ratio > worst_of_all[0]:
                worst_of_all = (ratio, case, seed)
        lines.append(f"| {case} | {len(group) - len(ok)} | {len(flagged)} | {len(ok) - len(flagged)} "
                     f"| {worst} | {holds} |")
    if len(lines) == 3:      # no fault case with its reference
        return []
    if worst_of_all is not None:
        ratio, case, seed = worst_of_all
        lines += ["", f"Worst unflagged map over every case: {ratio:.2f} x its reference ({case}, "
                  f"seed {seed})."]
    return lines


def paired_seeds(by: dict[str, list[dict]], case: str, ref: str, seeds: set[int]) -> set[int]:
    """The seeds of ``seeds`` that both ``case`` and ``ref`` ran (refused or not): a ratio of
    medians compares the same surveys, also when one case ran on fewer seeds."""
    return ({r["seed"] for r in by.get(case, [])} & {r["seed"] for r in by.get(ref, [])}) & seeds


def _acceptance_table(by: dict[str, list[dict]], seeds: set[int]) -> list[str]:
    """Issue 21's acceptance (:data:`experiments.faults_cases.ACCEPTANCE`), one column per fit: the
    ratio of medians against the same fit's reference with its bound, or for a fault the fit must
    flag, the runs flagged or refused of those run and the worst unflagged ratio (seed)."""
    references = {case: ref for _, case, ref, _ in RATIOS}
    lines = ["", "| acceptance (issue 21) | bound | " + " | ".join(FIT_WORDS.values()) + " |",
             "|---|---|" + "---|" * len(FIT_WORDS)]
    for label, bound, fault in ACCEPTANCE:
        cells = []
        for fit in FIT_WORDS:
            case = acceptance_case(fit, fault)
            ref = references.get(case)
            both = paired_seeds(by, case, ref, seeds) if case and ref else set()
            group = [r for r in by.get(case, []) if r["seed"] in both]
            if not group:
                cells.append("—")
                continue
            ok = [r for r in group if r["status"] == "ok"]
            vals = [r["rms_warp_m"] for r in ok if r.get("rms_warp_m") is not None]
            base = [r["rms_warp_m"] for r in by[ref] if r["status"] == "ok" and r["seed"] in both
                    and r.get("rms_warp_m") is not None]
            if bound is not None:
                ratio = float(np.median(vals)) / float(np.median(base)) if vals and base else float("nan")
                cells.append(f"{ratio:.3f} ({'yes' if ratio <= bound else 'NO'}, {len(ok)}/{len(group)} ok)")
                continue
            flagged = [r for r in ok if any(w in (r.get("warnings") or "") for w in FLAG_WARNINGS)]
            reference = {r["seed"]: r["rms_warp_m"] for r in by[ref] if r["status"] == "ok"}
            ratios = [r["rms_warp_m"] / reference[r["seed"]] for r in ok
                      if r not in flagged and r["seed"] in reference]
            worst = f", worst unflagged {max(ratios):.2f}" if ratios else ""
            cells.append(f"{len(group) - len(ok) + len(flagged)}/{len(group)} flagged or refused{worst}")
        if any(cell != "—" for cell in cells):
            lines.append(f"| {label} | {'flag or refuse' if bound is None else f'<= {bound}'} | "
                         + " | ".join(cells) + " |")
    return lines if len(lines) > 3 else []


def summary_markdown(rows: list[dict], seeds: Sequence[int], nees_seeds: Sequence[int] | None = None
                     ) -> str:
    """Medians over ``seeds`` per case, the ratio table, and the NEES figure of the NEES case over
    ``seeds`` and ``nees_seeds`` (None: over every row of that case)."""
    by: dict[str, list[dict]] = {}
    for row in rows:
        by.setdefault(row["case"], []).append(row)
    seeds = set(seeds)

    def med(case: str, key: str = "rms_warp_m", over: set[int] | None = None) -> float:
        vals = [r[key] for r in by.get(case, []) if r["status"] == "ok" and r.get(key) is not None
                and r["seed"] in (seeds if over is None else over)]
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
        both = paired_seeds(by, case, ref, seeds)   # a case run on fewer seeds: the same seeds of ref
        ratio = med(case, over=both) / med(ref, over=both)
        req = "reported" if bound is None else f"<= {bound}"
        holds = "" if bound is None else ("yes" if ratio <= bound else "NO")
        shown = f"{ratio:.3f}" if np.isfinite(ratio) else "— (no map: every run refused)"
        lines.append(f"| {label} | {shown} | {req} | {holds} |")
    lines += _acceptance_table(by, seeds)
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
    parser.add_argument("--cases", nargs="+", choices=[*CASES, *CASE_GROUPS], metavar="CASE",
                        help="run only these cases, or the cases of a group: "
                        + ", ".join(f"{g} ({len(c)})" for g, c in CASE_GROUPS.items()))
    parser.add_argument("--exclude", nargs="+", default=[], choices=[*CASES, *CASE_GROUPS], metavar="CASE",
                        help="leave out these cases or groups (e.g. burst, until the GPS-burst keys exist)")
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
    cases = expand_cases(args.cases, args.exclude)
    if cases == []:
        raise UsageError(f"--cases {args.cases} --exclude {args.exclude}: leaves no case to run")
    if args.summarize:
        if not out.is_dir():
            raise UsageError(f"--out {str(out)!r}: no such folder to summarize")
        rows = load_rows(out)
    else:
        from experiments.run import validate_spec

        scenario_set = parse_assignments(args.scenario_set, "--set")
        for name, spec in specs(seeds[:1], (), cases, scenario_set):  # one spec per case: the values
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
                             resume=args.resume, cases=cases, on_start=on_start,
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
