"""The issue-7 study: full rate, the true-heading floor, consistency, and sensor faults.

Every run is one :func:`experiments.run.run_one` spec; the study crosses the cases below with the
seeds, runs them on a process pool and writes one JSON file per run (atomically, so a killed study
loses no finished run and ``--resume`` skips them), then a Markdown table of medians and ratios::

    python -m experiments.faults_study --seeds 20 --nees-seeds 50 --out reports/faults/runs

Cases (scenario ``paper`` unless named): ``paper`` and ``full`` on the same surveys; ``full`` with
the true heading given (the floor), also on ``paper-physical`` (the other DVL noise model); the
robust fit (``paper`` + Cauchy IRLS on A2/A4 + DVL screening) on clean data and with 5 % DVL outliers
at 10 σ, one 60 s dropout, sentinels + duplicated + jittered timestamps, and survey loop closures with
10 % false pairs; the same without robustness for comparison.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

ROBUST = {"robust_loss": "cauchy"}
PLAIN = {"dvl_screen": False}
OUTLIERS = {"faults.dvl_outlier_fraction": 0.05, "faults.dvl_outlier_sigma": 10.0}
DROPOUT = {"faults.dvl_dropout_count": 1, "faults.dvl_dropout_duration_s": 60.0}
DIRTY_TIME = {"faults.dvl_sentinel_fraction": 0.02, "faults.duplicate_fraction": 0.02,
              "faults.time_jitter_s": 0.01, "faults.dvl_dropout_count": 1,
              "faults.dvl_dropout_mode": "lock_loss"}
LOOPS = {"faults.loop_closures": True}
FALSE_LOOPS = {"faults.loop_closures": True, "faults.false_pair_fraction": 0.1}
DENSE = {"faults.loop_closure_spacing_s": 2.0}   # ≈ 65 detections over the overlap instead of ≈ 13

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
    "robust_loops_clean": {"method": "paper", "method_overrides": ROBUST | {"pair_source": "survey"},
                           "scenario_overrides": LOOPS},
    "robust_loops_false": {"method": "paper", "method_overrides": ROBUST | {"pair_source": "survey"},
                           "scenario_overrides": FALSE_LOOPS},
    "plain_loops_false": {"method": "paper", "method_overrides": {"pair_source": "survey"},
                          "scenario_overrides": FALSE_LOOPS},
    "robust_loops_clean_dense": {"method": "paper", "method_overrides": ROBUST | {"pair_source": "survey"},
                                 "scenario_overrides": LOOPS | DENSE},
    "robust_loops_false_dense": {"method": "paper", "method_overrides": ROBUST | {"pair_source": "survey"},
                                 "scenario_overrides": FALSE_LOOPS | DENSE},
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
]


def specs(seeds: int, nees_seeds: int, cases: list[str] | None = None) -> list[tuple[str, dict[str, Any]]]:
    out = []
    for name, case in CASES.items():
        if cases and name not in cases:
            continue
        n = max(seeds, nees_seeds) if name == NEES_CASE else seeds
        for seed in range(n):
            spec = {"scenario": "paper", **case, "seed": seed}
            out.append((name, spec))
    return out


def _run(item: tuple[str, dict[str, Any], str]) -> str:
    from experiments.run import json_safe, run_one

    name, spec, path = item
    row = json_safe(run_one(spec)) | {"case": name}
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as fh:
        json.dump(row, fh)
    os.replace(tmp, path)
    return path


def run_study(out: Path, seeds: int, nees_seeds: int, workers: int, resume: bool,
              cases: list[str] | None = None) -> list[dict]:
    out.mkdir(parents=True, exist_ok=True)
    todo = []
    for name, spec in specs(seeds, nees_seeds, cases):
        path = out / f"{name}-seed{spec['seed']:03d}.json"
        if resume and path.exists():
            continue
        todo.append((name, spec, str(path)))
    with ProcessPoolExecutor(max_workers=workers) as pool:
        list(pool.map(_run, todo))
    return [json.loads(p.read_text()) for p in sorted(out.glob("*.json"))]


def summary_markdown(rows: list[dict], seeds: int) -> str:
    """Medians over the first ``seeds`` seeds per case, the ratio table and the NEES figure."""
    by: dict[str, list[dict]] = {}
    for row in rows:
        by.setdefault(row["case"], []).append(row)

    def med(case: str, key: str = "rms_warp_m", limit: int | None = seeds) -> float:
        vals = [r[key] for r in by.get(case, []) if r["status"] == "ok" and r.get(key) is not None
                and (limit is None or r["seed"] < limit)]
        return float(np.median(vals)) if vals else float("nan")

    def mean(case: str, key: str) -> float:
        vals = [r[key] for r in by.get(case, []) if r["status"] == "ok" and r.get(key) is not None
                and r["seed"] < seeds]
        return float(np.mean(vals)) if vals else float("nan")

    lines = ["| case | runs ok | median rms_warp_m | median predicted_rms_m | NEES (dof 2): median, mean |",
             "|---|---|---|---|---|"]
    for case in CASES:
        group = [r for r in by.get(case, []) if r["seed"] < seeds]
        ok = sum(r["status"] == "ok" for r in group)
        lines.append(f"| {case} | {ok}/{len(group)} | {med(case):.3f} | {med(case, 'predicted_rms_m'):.3f} "
                     f"| {med(case, 'nees_mean'):.2f}, {mean(case, 'nees_mean'):.2f} |")
    lines += ["", "| comparison (medians) | ratio | requirement | holds |", "|---|---|---|---|"]
    for label, case, ref, bound in RATIOS:
        ratio = med(case) / med(ref)
        req = "reported" if bound is None else f"<= {bound}"
        holds = "" if bound is None else ("yes" if ratio <= bound else "NO")
        lines.append(f"| {label} | {ratio:.3f} | {req} | {holds} |")
    flagged = [(case, [r for r in by.get(case, []) if r["status"] == "ok" and r["seed"] < seeds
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
    nees = [r["nees_mean"] for r in by.get(NEES_CASE, []) if r["status"] == "ok"
            and r.get("nees_mean") is not None]
    if nees:
        mean = float(np.mean(nees))
        lines += ["", f"NEES of `{NEES_CASE}` over {len(nees)} seeds: mean of per-run average NEES "
                  f"= {mean:.2f} for dof 2, i.e. {mean / 2:.2f} x dof (requirement [0.7, 1.3] x dof: "
                  f"{'holds' if 0.7 <= mean / 2 <= 1.3 else 'NOT met'})."]
    errors = [f"{r['case']} seed {r['seed']}: {r['error']}" for r in rows if r["status"] != "ok"]
    if errors:
        lines += ["", "Failed runs:", *[f"- {e}" for e in errors]]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.faults_study", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--nees-seeds", type=int, default=50)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--out", type=Path, default=Path("faults-study"))
    parser.add_argument("--resume", action="store_true")
    parser.add_argument("--cases", nargs="+", choices=list(CASES), help="run only these cases")
    parser.add_argument("--summarize", action="store_true", help="only rebuild the table from --out")
    args = parser.parse_args(argv)
    if args.summarize:
        rows = [json.loads(p.read_text()) for p in sorted(args.out.glob("*.json"))]
    else:
        run_study(args.out, args.seeds, args.nees_seeds, args.workers, args.resume, args.cases)
        rows = [json.loads(p.read_text()) for p in sorted(args.out.glob("*.json"))]
    text = summary_markdown(rows, args.seeds)
    (args.out / "summary.md").write_text(text)
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
