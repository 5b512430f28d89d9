"""``python -m experiments.localize_study``: the localisation study of issue 22 (reports/localize/).

Each run (:func:`experiments.localize_runs.run_localize`) maps a scenario, returns to it ``--hours``
later on a partial circuit of ``--length-m``, localises on the map from a sighting within
``--prior-m`` (any heading) and scores the result against the truth. The runs are the cross product
of ``--scenarios``, ``--methods`` (the map's quality), ``--prior-m``, ``--hours`` and ``--seeds``;
each is one JSON file in ``OUT/runs/`` (``--resume`` skips those that exist; ``--summarize`` runs
nothing). The summary (``OUT/summary.md``, ``OUT/summary.csv``) has one row per cell: medians of
the errors after convergence, the convergence distance, the counts of each status and of
confident-wrong runs; ``OUT/acceptance.md`` checks issue 22's acceptance on each cell with a
200 m prior.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from estimator.commandline import add_standard_options, configure_logging, parse_seeds, run


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m experiments.localize_study",
                                description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--scenarios", nargs="+", default=["paper"])
    p.add_argument("--methods", nargs="+", default=["paper"], help="the map's fit methods")
    p.add_argument("--seeds", default="0-19")
    p.add_argument("--prior-m", nargs="+", type=float, default=[200.0])
    p.add_argument("--hours", nargs="+", type=float, default=[3.0])
    p.add_argument("--length-m", type=float, default=1500.0, help="the return's wall length, m")
    p.add_argument("--workers", type=int, default=2, help="processes (0: this one)")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--summarize", action="store_true")
    add_standard_options(p)
    return p


def run_name(spec: dict) -> str:
    return (f"{spec['scenario']}_{spec['method']}_p{spec['prior_m']:g}_h{spec['hours']:g}_"
            f"l{spec['length_m']:g}_s{spec['seed']}.json")


def main(argv: Sequence[str] | None = None) -> int:
    from estimator.errors import EstimatorError

    return run(_main, argv, errors=(EstimatorError,))


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args)
    out = Path(args.out)
    runs = out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    specs = [{"scenario": sc, "method": m, "prior_m": p, "hours": h, "length_m": args.length_m, "seed": s}
             for sc in args.scenarios for m in args.methods for p in args.prior_m for h in args.hours
             for s in parse_seeds(args.seeds)]
    if not args.summarize:
        todo = [s for s in specs if not (args.resume and (runs / run_name(s)).exists())]
        _execute(todo, runs, args.workers)
    from experiments.localize_report import write_report

    rows = [json.loads((runs / run_name(s)).read_text()) for s in specs if (runs / run_name(s)).exists()]
    write_report(rows, out, " ".join(["python -m experiments.localize_study", *(argv or sys.argv[1:])]))
    print(f"{len(rows)} runs summarised in {out}/summary.md, {out}/acceptance.md")
    return 0


def _execute(specs: list[dict], runs: Path, workers: int) -> None:
    from experiments.localize_runs import run_localize
    from experiments.sweep_store import write_json_atomic

    if workers == 0:
        for spec in specs:
            write_json_atomic(runs / run_name(spec), run_localize(spec))
        return
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(workers) as pool:
        futures = {pool.submit(run_localize, spec): spec for spec in specs}
        for fut in as_completed(futures):
            write_json_atomic(runs / run_name(futures[fut]), fut.result())


if __name__ == "__main__":
    sys.exit(main())
