"""The fast-rotation study (issue 18, point 5): map error against the iceberg's heading rate, with
and without sign reversals of the rate, each method beside its known-heading floor.

A point is a mean heading rate r (deg/h; the slow rate varies smoothly inside (r/2, 3r/2),
:func:`experiments.realism_axes.rate_range`) and a number of sign reversals n
(``motion.reversal_count_range = [n, n]``), applied to the base scenario (default ``paper``; every
other key at its value). Each (point, method, seed) is one run of
:func:`experiments.run.run_one`, and so is its floor, the same run with the true heading given
(the method's own inner solve; ``--floor``). At r = 0 a reversal flips a zero rate: that world is
the r = 0 world without reversals, run once. Runs, storage and resuming: :mod:`experiments.study_runs`.
Outputs::

    OUT/rotation.md    median [IQR] map RMS per point and method, its floor and the ratio; where
                       each method breaks and what the runs say about why
    OUT/rotation.csv   the same, one row per (series, rate, label), with the diagnostics' medians
    OUT/fig-rotation.png  median map RMS against the rate, a panel per series, floors dashed

    python -m experiments.rotation_study --methods paper,matched --seeds 0-19 --out reports/rotation
    python -m experiments.rotation_study --out /tmp/rot --seeds 0-1 --methods paper --rates 0,100 \\
        --reversals 0 --workers 0                                  # a tiny study, in this process
    python -m experiments.rotation_study --out reports/rotation --seeds 0-19 --methods paper --summarize

A method *breaks* at the first rate of a series where its median exceeds ``--break-ratio`` (default
2) × its floor's median, or where more than half of its runs fail (an infinite median). The why is
read from the runs (:mod:`experiments.rotation_why`): the failures' messages (no loop-closure
pairs), the heading error against the truth, the fit's residuals against the survey's stated noise
(χ² per degree of freedom of the DVL displacements, Eq. 10, and of the loop pairs: a heading
spline too stiff to follow the rotation leaves large DVL residuals), the heading spline's own
misfit to the true heading, and the loop pairs (how many, and the point-to-point gap to the true
partner against the pass-to-pass gap the fit sees: a wrong partner slips along the wall).
Truth is used only to evaluate (the map error, the heading error, the true-partner gap).
"""

from __future__ import annotations

import argparse
import csv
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
from experiments import rotation_why, study_runs
from experiments.realism_axes import rate_range
from experiments.study_options import add_run_options, check_workers
from icesim.scenario import ScenarioError

log = logging.getLogger(__name__)

RATES_DEG_H = (0.0, 25.0, 50.0, 100.0, 150.0, 200.0)
REVERSALS = (0, 2)
METHODS = ("paper", "matched")
BREAK_RATIO = 2.0
RATE_KEY = "motion.heading_rate_range_deg_h"
REVERSAL_KEY = "motion.reversal_count_range"
EXTRAS = ("heading_rmse_deg", "A3_chi2_per_dof", "A4_chi2_per_dof", "variance_factor", "n_pairs",
          "loop_gap_rms_m", "loop_gap_p2p_rms_m", "fit_seconds")
COLUMNS = ("series", "reversals", "rate_deg_h", "label", "method", "is_floor", "n", "n_ok", "n_failed",
           "n_missing", "n_no_survey", "median", "q25", "q75", "floor_median", "ratio_to_floor",
           *(f"median_{k}" for k in EXTRAS), "errors")


@dataclass(frozen=True)
class Point:
    """One (reversal count, mean rate) of the study: its scenario overrides."""

    reversals: int
    rate_deg_h: float

    @property
    def series(self) -> str:
        return "no reversals" if self.reversals == 0 else f"{self.reversals} reversals"

    def overrides(self) -> dict[str, Any]:
        """The scenario overrides: r = 0 is one world whatever the reversals (they flip a zero rate)."""
        n = 0 if self.rate_deg_h == 0 else self.reversals
        return {RATE_KEY: list(rate_range(self.rate_deg_h)), REVERSAL_KEY: [n, n]}


def points(rates: Sequence[float], reversals: Sequence[int]) -> list[Point]:
    return [Point(n, float(r)) for n in reversals for r in rates]


def method_spec(base: str, point: Point, method: str, seed: int, *,
                known_pairs: bool = False) -> dict[str, Any]:
    """One method run of a point (``known_pairs``: the survey's place-recognition pairs)."""
    scenario = point.overrides()
    fit: dict[str, Any] = {}
    if known_pairs:
        scenario["faults.loop_closures"] = True
        fit["pairs.source"] = "survey"
    return {"scenario": base, "scenario_overrides": scenario, "method": method,
            "method_overrides": fit, "seed": seed}


@dataclass(frozen=True)
class Plan:
    """What the study runs: every (point, label) → its specs over the seeds."""

    base: str
    points: tuple[Point, ...]
    methods: tuple[str, ...]
    floors: Mapping[str, str | None]      # method → the method whose floor is its reference
    seeds: tuple[int, ...]
    known_pairs: bool = False

    def labels(self) -> list[str]:
        """The methods, then each floor that some method refers to, once."""
        out = list(self.methods)
        for ref in self.floors.values():
            if ref is not None and study_runs.floor_label(ref) not in out:
                out.append(study_runs.floor_label(ref))
        return out

    def specs(self, point: Point, label: str) -> list[dict[str, Any]]:
        is_floor = label.endswith(study_runs.FLOOR)
        method = label[: -len(study_runs.FLOOR)] if is_floor else label
        out = [method_spec(self.base, point, method, seed, known_pairs=self.known_pairs)
               for seed in self.seeds]
        return [study_runs.floor_spec(s) for s in out] if is_floor else out

    def all_specs(self) -> list[dict[str, Any]]:
        """Every spec, ordered so that the runs of one (world, seed) follow each other (a worker's
        simulation cache then simulates it once)."""
        specs = [s for p in self.points for label in self.labels() for s in self.specs(p, label)]
        unique = {study_runs.identity(s): s for s in specs}
        return sorted(unique.values(),
                      key=lambda s: (repr(sorted(s["scenario_overrides"].items())), s["seed"]))


def summarise(plan: Plan, rows: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per (point, label), with the statistics of :func:`experiments.study_runs.cell_stats`
    and, for a method, its reference floor's median and the ratio."""
    out = []
    for point in plan.points:
        stats = {}
        for label in plan.labels():
            found, missing = study_runs.cell_rows(rows, plan.specs(point, label))
            stats[label] = study_runs.cell_stats(found, missing, extras=EXTRAS)
        for label in plan.labels():
            is_floor = label.endswith(study_runs.FLOOR)
            method = label[: -len(study_runs.FLOOR)] if is_floor else label
            ref = None if is_floor else plan.floors.get(method)
            floor = stats[study_runs.floor_label(ref)]["median"] if ref is not None else math.nan
            s = stats[label]
            out.append({"series": point.series, "reversals": point.reversals, "rate_deg_h": point.rate_deg_h,
                        "label": label, "method": method, "is_floor": is_floor, **s, "floor_median": floor,
                        "ratio_to_floor": study_runs.ratio(s["median"], floor)})
    return out


def write_csv(summary: Sequence[Mapping[str, Any]], path: Path) -> None:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")
        writer.writeheader()
        for row in summary:
            writer.writerow({k: (study_runs.errors_text(row[k], 400) if k == "errors" else row.get(k))
                             for k in COLUMNS})


def markdown(plan: Plan, summary: Sequence[Mapping[str, Any]], break_ratio: float) -> str:
    """The tables (one per series: rates down, labels across) and the break-points with their why."""
    lines = [f"# Fast rotation: median [IQR] map RMS (m) over seeds {format_seeds(plan.seeds)}", "",
             f"Base scenario `{plan.base}`; the mean heading rate r varies (the slow rate inside r/2–3r/2), "
             "with and without sign reversals; every other key at the base's value. Loop pairs "
             + ("known (the survey's record)." if plan.known_pairs
                else "from the data (each method's own source).")
             + " A floor is the method's fit with the true heading given. A failed run counts as an "
             "infinite error; `n` = ok/runs.", ""]
    labels = plan.labels()
    floored = [m for m in plan.methods if plan.floors.get(m)]
    for series in dict.fromkeys(r["series"] for r in summary):
        lines += [f"## {series}", "",
                  "| rate (deg/h) | " + " | ".join(f"`{lab}`" for lab in labels)
                  + "".join(f" | `{m}` / floor" for m in floored) + " |",
                  "|---:|" + "---|" * len(labels) + "---:|" * len(floored)]
        for rate in dict.fromkeys(r["rate_deg_h"] for r in summary if r["series"] == series):
            cells = {r["label"]: r for r in summary if r["series"] == series and r["rate_deg_h"] == rate}
            text = [study_runs.cell_text(cells[lab]) for lab in labels]
            ratios = [study_runs.fmt(cells[m]["ratio_to_floor"], 2) for m in floored]
            lines.append(f"| {rate:g} | " + " | ".join(text + ratios) + " |")
        lines += ["", f"Diagnostics ({series}; medians over the ok runs):", ""]
        lines += rotation_why.diagnostics_table(summary, plan.methods, plan.floors, series)
        lines.append("")
    lines += ["## Where each method breaks, and why", "",
              f"A method breaks at the first rate where its median exceeds {break_ratio:g} × its floor "
              "(or more than half of its runs fail). The why is read from the runs: failures, the heading "
              "error against the truth, the fit's residuals against the stated noise, the heading spline's "
              "misfit to the true heading, the loop pairs.", ""]
    lines += rotation_why.findings(summary, plan.methods, plan.floors, break_ratio)
    return "\n".join(lines) + "\n"


def write_figure(plan: Plan, summary: Sequence[Mapping[str, Any]], path: Path) -> None:
    """Median map RMS against the mean heading rate, one panel per series, IQR as error bars,
    one colour per method, the floor dashed; a failed (infinite) median is not drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.sweep_plots import method_colours

    series = list(dict.fromkeys(r["series"] for r in summary))
    colours = method_colours(list(plan.methods))
    fig, axes = plt.subplots(1, len(series), figsize=(5.5 * len(series), 4.2), sharey=True, squeeze=False)
    for ax, name in zip(axes[0], series, strict=True):
        for label in plan.labels():
            is_floor = label.endswith(study_runs.FLOOR)
            method = label[: -len(study_runs.FLOOR)] if is_floor else label
            rows = [r for r in summary if r["series"] == name and r["label"] == label
                    and math.isfinite(r["median"])]
            if not rows:
                continue
            x = [r["rate_deg_h"] for r in rows]
            y = [r["median"] for r in rows]
            err = [[max(r["median"] - r["q25"], 0.0) for r in rows],
                   [max(r["q75"] - r["median"], 0.0) if math.isfinite(r["q75"]) else 0.0 for r in rows]]
            ax.errorbar(x, y, yerr=err, color=colours.get(method, "grey"), marker="o", capsize=3,
                        linestyle="--" if is_floor else "-", label=label)
        ax.set_yscale("log")
        ax.set_xlabel("mean heading rate (deg/h)")
        ax.set_title(f"{plan.base}, {name}")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("map RMS after rigid alignment (m)")
    axes[0][-1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report(out: Path, plan: Plan, break_ratio: float) -> str:
    """Write rotation.md, rotation.csv and fig-rotation.png from the run files; return the Markdown."""
    summary = summarise(plan, study_runs.load(out))
    write_csv(summary, out / "rotation.csv")
    text = markdown(plan, summary, break_ratio)
    (out / "rotation.md").write_text(text, encoding="utf-8")
    write_figure(plan, summary, out / "fig-rotation.png")
    return text


def _numbers(text: str, option: str, kind: type) -> list:
    try:
        values = [kind(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise UsageError(f"{option} {text!r}: must be a comma-separated list of numbers") from None
    if not values or any(v < 0 for v in values):
        raise UsageError(f"{option} {text!r}: must list at least one number, none negative")
    return list(dict.fromkeys(values))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=program_name("experiments.rotation_study", "iceberg-rotation"), description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="seeds: 7, 0-19 (inclusive), 0,3,7 or 0-4,10\n"
        "exit codes: 0 done (failed runs are counted in the tables), 2 bad arguments")
    parser.add_argument("--out", type=Path, default=Path("reports/rotation"), metavar="DIR",
                        help="folder of the run files, tables and figure (default reports/rotation)")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), metavar="METHOD",
                        help="fit methods, comma- or space-separated (default paper,matched; one the "
                        "estimator does not have is left out, with a warning)")
    parser.add_argument("--seeds", default="0-4", metavar="SEEDS", help="seeds of every point (default 0-4)")
    parser.add_argument("--base", default="paper", metavar="SCENARIO",
                        help="the base scenario, a preset or a TOML file (default paper)")
    parser.add_argument("--rates", default=",".join(f"{r:g}" for r in RATES_DEG_H), metavar="R,R,...",
                        help="mean heading rates, deg/h (default 0,25,50,100,150,200)")
    parser.add_argument("--reversals", default=",".join(map(str, REVERSALS)), metavar="N,N,...",
                        help="numbers of sign reversals of the rate, one series each (default 0,2)")
    parser.add_argument("--floor", default="own", metavar="own|none|METHOD",
                        help="each method's reference floor: its own known-heading fit (own, default), "
                        "none, or one method's for all")
    parser.add_argument("--break-ratio", type=float, default=BREAK_RATIO, metavar="X",
                        help="a method breaks where its median exceeds X × its floor (default 2)")
    parser.add_argument("--known-pairs", action="store_true",
                        help="fit on the survey's place-recognition pairs (faults.loop_closures, "
                        "pairs.source = survey) instead of each method's pairs from the data")
    add_run_options(parser, "run nothing: rebuild the tables and the figure from the run files")
    add_standard_options(parser, progress=True)
    return parser


def plan_from_args(args: argparse.Namespace) -> Plan:
    """Check the arguments (before any run) and build the plan."""
    from experiments.run import validate_spec

    methods, missing = study_runs.check_methods(study_runs.split_methods(args.methods))
    for name in missing:
        log.warning("--methods: %r is not a method of the estimator; left out", name)
    if not methods:
        raise UsageError(f"--methods {' '.join(args.methods)}: none of them is a method of the estimator")
    if args.floor not in ("own", "none") and args.floor not in study_runs.check_methods([args.floor])[0]:
        raise UsageError(f"--floor {args.floor!r}: must be own, none or a method of the estimator")
    if not args.break_ratio > 1:
        raise UsageError(f"--break-ratio {args.break_ratio}: must be > 1")
    rates = _numbers(args.rates, "--rates", float)
    reversals = _numbers(args.reversals, "--reversals", int)
    plan = Plan(args.base, tuple(points(rates, reversals)), tuple(methods),
                study_runs.floor_methods(methods, args.floor), tuple(parse_seeds(args.seeds, "--seeds")),
                args.known_pairs)
    for spec in plan.all_specs():
        if spec["seed"] == plan.seeds[0]:
            try:
                validate_spec(spec)
            except ValueError as exc:
                raise UsageError(f"{spec['scenario_overrides']}, method {spec['method']}: {exc}") from None
    return plan


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args)
    out = check_output_dir(args.out)
    check_workers(args.workers)
    plan = plan_from_args(args)
    if args.summarize:
        if not out.is_dir():
            raise UsageError(f"--out {str(out)!r}: no such folder to summarize")
    else:
        arguments = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
        with progress_bar(enabled=args.progress, desc="rotation study") as bar:

            def on_start(total: int, skipped: int) -> None:
                bar.reset(total=total)
                bar.update(skipped)
                log.info("%d runs in %s: %d finished, %d to run", total, out, skipped, total - skipped)

            study_runs.execute(out, plan.all_specs(), tool="python -m experiments.rotation_study",
                               arguments=arguments, workers=args.workers, scheduler=args.scheduler,
                               resume=args.resume, on_start=on_start, progress=lambda: bar.update(1))
    sys.stdout.write(report(out, plan, args.break_ratio))
    return 0


def entry(argv: Sequence[str] | None = None) -> int:
    """:func:`main`, with bad input reported as ``error: ...`` and exit status 2."""
    return run(main, argv, errors=(ScenarioError, EstimatorError))


if __name__ == "__main__":
    sys.exit(entry())
