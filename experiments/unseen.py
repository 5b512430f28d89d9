"""The unseen-scenario study: methods on scenario families of our own making, each beside its
known-heading floor and the paper method, with an acceptance table (issue 18's acceptance).

The families are the studies of a sweep grid (default ``experiments/grids/unseen.toml``: six
families of different sizes, shapes, heading rates and reversals, drift speeds, stand-offs, depths
and DVLs, each documented there): one ``[[study]]`` per family, its ``[scenario_overrides]`` the
family's world. The grid's own methods and seeds are replaced by ``--methods`` and ``--seeds``; the
reference method (``--reference``, default ``paper``) is always run. Each (family, method, seed)
is one run of :func:`experiments.run.run_one`, and so is its floor (the same run with the true
heading given; ``--floor``). Runs, storage and resuming: :mod:`experiments.study_runs`. Outputs::

    OUT/acceptance.md   the families, then per family and method: median map RMS, the floor,
                        method / floor and method / reference, PASS or FAIL
    OUT/acceptance.csv  the same, one row per (family, label), with the IQR and failure counts

    python -m experiments.unseen --methods paper,matched --seeds 0-19 --out unseen-out
    python -m experiments.unseen --methods auto --seeds 0-19 --out unseen-out --resume
    python -m experiments.unseen --out unseen-out --methods auto --seeds 0-19 --summarize

A method passes a family when its median (a failed run counts as an infinite error) is at most
``--max-floor-ratio`` (default 1.2) × its floor's median and at most ``--max-reference-ratio``
(default 1.05) × the reference method's median; a ratio that cannot be computed (no floor, too
many failures) is a FAIL unless that check is switched off (``--floor none``). The reference
method itself is checked against its floor only.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import logging
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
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
from experiments import study_runs
from experiments.study_options import add_run_options, check_workers
from experiments.sweep_grid import Grid, GridError, Study, load_grid
from icesim.scenario import ScenarioError

log = logging.getLogger(__name__)

DEFAULT_GRID = Path(__file__).resolve().parent / "grids" / "unseen.toml"
METHODS = ("paper", "matched")
REFERENCE = "paper"
MAX_FLOOR_RATIO = 1.2
MAX_REFERENCE_RATIO = 1.05
EXTRAS = ("heading_rmse_deg", "n_pairs", "loop_gap_p2p_rms_m", "fit_seconds")
COLUMNS = ("family", "label", "method", "is_floor", "n", "n_ok", "n_failed", "n_missing", "n_no_survey",
           "median", "q25", "q75", "floor_median", "reference_median", "ratio_to_floor", "ratio_to_reference",
           "verdict", *(f"median_{k}" for k in EXTRAS), "errors")


@dataclass(frozen=True)
class Thresholds:
    """The acceptance thresholds: method / floor and method / reference, medians."""

    max_floor_ratio: float = MAX_FLOOR_RATIO
    max_reference_ratio: float = MAX_REFERENCE_RATIO


@dataclass(frozen=True)
class Plan:
    """The families (grid studies, with the study's methods and seeds), the reference and floors."""

    families: tuple[Study, ...]
    methods: tuple[str, ...]              # the reference first
    reference: str
    floors: Mapping[str, str | None]
    seeds: tuple[int, ...]
    grid: Grid | None = None              # where the families came from (resolves scenario files)
    known_pairs: bool = False

    def labels(self) -> list[str]:
        out = list(self.methods)
        for ref in self.floors.values():
            if ref is not None and study_runs.floor_label(ref) not in out:
                out.append(study_runs.floor_label(ref))
        return out

    def specs(self, family: Study, label: str) -> list[dict[str, Any]]:
        """The runs of one family × label, over the seeds (the grid's own expansion of the study:
        :meth:`experiments.sweep_grid.Study.runs`, so the specs are the sweep's)."""
        is_floor = label.endswith(study_runs.FLOOR)
        method = label[: -len(study_runs.FLOOR)] if is_floor else label
        study = dataclasses.replace(family, methods=(method,), seeds=self.seeds)
        if self.known_pairs:
            study = dataclasses.replace(
                study, scenario_overrides=(*study.scenario_overrides, ("faults.loop_closures", True)),
                method_overrides=(*study.method_overrides, ("pairs.source", "survey")))
        specs = [dict(r.spec) for r in study.runs(self.grid.resolve_scenario if self.grid else str)]
        return [study_runs.floor_spec(s) for s in specs] if is_floor else specs

    def all_specs(self) -> list[dict[str, Any]]:
        """Every spec, the runs of one (family, seed) next to each other (one simulation per worker)."""
        order = []
        for index, family in enumerate(self.families):
            for label in self.labels():
                order += [(index, s["seed"], s) for s in self.specs(family, label)]
        unique = {study_runs.identity(s): (i, seed, s) for i, seed, s in order}
        return [s for _, _, s in sorted(unique.values(), key=lambda t: (t[0], t[1]))]


def verdict(row: Mapping[str, Any], plan: Plan, thresholds: Thresholds) -> str:
    """PASS or FAIL of one method row (the floors have none)."""
    if row["is_floor"]:
        return ""
    checks = []
    if plan.floors.get(row["method"]) is not None:
        checks.append(row["ratio_to_floor"] <= thresholds.max_floor_ratio)      # NaN compares False
    if row["method"] != plan.reference:
        checks.append(row["ratio_to_reference"] <= thresholds.max_reference_ratio)
    if not checks:
        return "–"
    return "PASS" if all(checks) and math.isfinite(row["median"]) else "FAIL"


def summarise(plan: Plan, rows: Mapping[str, Mapping[str, Any]],
              thresholds: Thresholds) -> list[dict[str, Any]]:
    """One row per (family, label): the statistics, the floor's and the reference's medians, the
    ratios and the verdict."""
    out = []
    for family in plan.families:
        stats = {}
        for label in plan.labels():
            found, missing = study_runs.cell_rows(rows, plan.specs(family, label))
            stats[label] = study_runs.cell_stats(found, missing, extras=EXTRAS)
        reference = stats[plan.reference]["median"]
        for label in plan.labels():
            is_floor = label.endswith(study_runs.FLOOR)
            method = label[: -len(study_runs.FLOOR)] if is_floor else label
            ref = None if is_floor else plan.floors.get(method)
            floor = stats[study_runs.floor_label(ref)]["median"] if ref is not None else math.nan
            s = stats[label]
            row = {"family": family.name, "label": label, "method": method, "is_floor": is_floor, **s,
                   "floor_median": floor, "reference_median": math.nan if is_floor else reference,
                   "ratio_to_floor": study_runs.ratio(s["median"], floor),
                   "ratio_to_reference": math.nan if is_floor else study_runs.ratio(s["median"], reference)}
            row["verdict"] = verdict(row, plan, thresholds)
            out.append(row)
    return out


def write_csv(summary: Sequence[Mapping[str, Any]], path: Path) -> None:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")
        writer.writeheader()
        for row in summary:
            writer.writerow({k: (study_runs.errors_text(row[k], 400) if k == "errors" else row.get(k))
                             for k in COLUMNS})


def markdown(plan: Plan, summary: Sequence[Mapping[str, Any]], thresholds: Thresholds) -> str:
    """The families, the acceptance table and a per-method tally."""
    fmt = study_runs.fmt
    lines = [f"# Unseen scenarios: acceptance over seeds {format_seeds(plan.seeds)}", "",
             f"Families: the studies of `{Path(plan.grid.source).name if plan.grid else '?'}`. Loop pairs "
             + ("known (the survey's record)." if plan.known_pairs
                else "from the data (each method's own source).")
             + f" Map RMS after rigid alignment (m), medians; a failed run counts as an infinite error. "
             f"PASS: median ≤ {thresholds.max_floor_ratio:g} × the method's floor and ≤ "
             f"{thresholds.max_reference_ratio:g} × `{plan.reference}`.", "",
             "| family | what it is |", "|---|---|"]
    lines += [f"| `{f.name}` | {f.description} |" for f in plan.families]
    lines += ["", "| family | method | n ok | median [IQR] | floor | / floor | / "
              f"`{plan.reference}` | verdict |", "|---|---|---:|---|---:|---:|---:|---|"]
    for row in summary:
        if row["is_floor"]:
            continue
        cells = [f"`{row['family']}`", f"`{row['label']}`", f"{row['n_ok']}/{row['n'] + row['n_missing']}",
                 study_runs.cell_text(row).rsplit(" n=", 1)[0], fmt(row["floor_median"]),
                 fmt(row["ratio_to_floor"], 2), fmt(row["ratio_to_reference"], 2), row["verdict"]]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "## Per method", ""]
    for method in plan.methods:
        mine = [r for r in summary if r["label"] == method]
        passed = [r["family"] for r in mine if r["verdict"] == "PASS"]
        failed = [r["family"] for r in mine if r["verdict"] == "FAIL"]
        lines.append(f"- `{method}`: {len(passed)}/{len(mine)} families pass"
                     + (f"; fails on {', '.join(f'`{f}`' for f in failed)}" if failed else "") + ".")
    errors = [(r["family"], r["label"], r["errors"]) for r in summary if r["errors"]]
    if errors:
        lines += ["", "## Failed runs (each an infinite error)", ""]
        lines += [f"- `{f}`, `{lab}`: {study_runs.errors_text(e, 300)}" for f, lab, e in errors]
    no_survey = {(r["family"], study_runs.errors_text(r["no_survey_errors"], 300)) for r in summary
                 if r["no_survey_errors"]}
    if no_survey:
        lines += ["", "## Seeds without a survey (the simulation failed; left out of every method)", ""]
        lines += [f"- `{f}`: {text}" for f, text in sorted(no_survey)]
    missing = sum(r["n_missing"] for r in summary)
    if missing:
        lines += ["", f"{missing} runs have not run yet (resume the study to compute them)."]
    return "\n".join(lines) + "\n"


def report(out: Path, plan: Plan, thresholds: Thresholds) -> tuple[str, list[dict[str, Any]]]:
    """Write acceptance.md and acceptance.csv from the run files; return the Markdown and the rows."""
    summary = summarise(plan, study_runs.load(out), thresholds)
    write_csv(summary, out / "acceptance.csv")
    text = markdown(plan, summary, thresholds)
    (out / "acceptance.md").write_text(text, encoding="utf-8")
    return text, summary


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=program_name("experiments.unseen", "iceberg-unseen"), description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="seeds: 7, 0-19 (inclusive), 0,3,7 or 0-4,10\n"
        "exit codes: 0 done, 1 with --strict when a method fails a family, 2 bad arguments")
    parser.add_argument("--out", type=Path, default=Path("unseen-out"), metavar="DIR",
                        help="folder of the run files and the acceptance table (default unseen-out)")
    parser.add_argument("--grid", type=Path, default=DEFAULT_GRID, metavar="GRID.toml",
                        help="the families: a sweep grid, one [[study]] per family "
                        "(default experiments/grids/unseen.toml)")
    parser.add_argument("--families", nargs="+", default=None, metavar="NAME",
                        help="only these families (comma- or space-separated; default all)")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), metavar="METHOD",
                        help="fit methods, comma- or space-separated (default paper,matched)")
    parser.add_argument("--reference", default=REFERENCE, metavar="METHOD",
                        help="the method every other is compared with (default paper; always run)")
    parser.add_argument("--seeds", default="0-19", metavar="SEEDS",
                        help="seeds of every family (default 0-19)")
    parser.add_argument("--floor", default="own", metavar="own|none|METHOD",
                        help="each method's floor: its own known-heading fit (own, default), none, or one "
                        "method's for all")
    parser.add_argument("--max-floor-ratio", type=float, default=MAX_FLOOR_RATIO, metavar="X",
                        help="PASS needs median <= X × the floor (default 1.2)")
    parser.add_argument("--max-reference-ratio", type=float, default=MAX_REFERENCE_RATIO, metavar="X",
                        help="PASS needs median <= X × the reference method's (default 1.05)")
    parser.add_argument("--known-pairs", action="store_true",
                        help="fit on the survey's place-recognition pairs (faults.loop_closures, "
                        "pairs.source = survey) instead of each method's pairs from the data")
    parser.add_argument("--strict", action="store_true", help="exit 1 when some method fails some family")
    add_run_options(parser, "run nothing: rebuild the acceptance table from the run files")
    add_standard_options(parser, progress=True)
    return parser


def plan_from_args(args: argparse.Namespace) -> Plan:
    """Check the arguments and the grid (before any run) and build the plan."""
    from experiments.run import validate_spec

    try:
        grid = load_grid(args.grid)
    except GridError as exc:
        raise UsageError(f"--grid: {exc}") from None
    families = list(grid.studies)
    if args.families:
        wanted = study_runs.split_methods(args.families)
        unknown = [f for f in wanted if f not in {s.name for s in families}]
        if unknown:
            raise UsageError(f"--families {' '.join(unknown)}: not in {args.grid}; families are "
                             f"{[s.name for s in families]}")
        families = [s for s in families if s.name in wanted]
    names = study_runs.split_methods([args.reference, *args.methods])
    methods, missing = study_runs.check_methods(names)
    if args.reference in missing:
        raise UsageError(f"--reference {args.reference!r}: not a method of the estimator")
    for name in missing:
        log.warning("--methods: %r is not a method of the estimator; left out", name)
    if args.floor not in ("own", "none") and args.floor not in study_runs.check_methods([args.floor])[0]:
        raise UsageError(f"--floor {args.floor!r}: must be own, none or a method of the estimator")
    for option in ("max_floor_ratio", "max_reference_ratio"):
        if not getattr(args, option) > 0:
            raise UsageError(f"--{option.replace('_', '-')} {getattr(args, option)}: must be > 0")
    floors = study_runs.floor_methods(methods, args.floor)
    plan = Plan(tuple(families), tuple(methods), args.reference, floors,
                tuple(parse_seeds(args.seeds, "--seeds")), grid, args.known_pairs)
    for spec in plan.all_specs():
        if spec["seed"] == plan.seeds[0]:
            try:
                validate_spec(spec)
            except ValueError as exc:
                raise UsageError(f"{args.grid}: run {spec}: {exc}") from None
    return plan


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args)
    out = check_output_dir(args.out)
    check_workers(args.workers)
    plan = plan_from_args(args)
    thresholds = Thresholds(args.max_floor_ratio, args.max_reference_ratio)
    if args.summarize:
        if not out.is_dir():
            raise UsageError(f"--out {str(out)!r}: no such folder to summarize")
    else:
        arguments = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
        with progress_bar(enabled=args.progress, desc="unseen scenarios") as bar:

            def on_start(total: int, skipped: int) -> None:
                bar.reset(total=total)
                bar.update(skipped)
                log.info("%d runs in %s: %d finished, %d to run", total, out, skipped, total - skipped)

            study_runs.execute(out, plan.all_specs(), tool="python -m experiments.unseen",
                               arguments=arguments, workers=args.workers, scheduler=args.scheduler,
                               resume=args.resume, on_start=on_start, progress=lambda: bar.update(1))
    text, summary = report(out, plan, thresholds)
    sys.stdout.write(text)
    return 1 if args.strict and any(r["verdict"] == "FAIL" for r in summary) else 0


def entry(argv: Sequence[str] | None = None) -> int:
    """:func:`main`, with bad input reported as ``error: ...`` and exit status 2."""
    return run(main, argv, errors=(ScenarioError, EstimatorError))


if __name__ == "__main__":
    sys.exit(entry())
