"""Wall time of ``icesim.simulate("paper", 0)`` per stage, as a Markdown table.

    python -m benchmarks.bench_simulate [--scenario paper] [--seed 0] [--repeat 1]

Target: <= 30 s in total on a 2-core machine (DVL 5 Hz, multibeam 2 Hz x 256 beams).
"""

from __future__ import annotations

import argparse

STAGES = ("shape", "mission", "nav", "dvl", "multibeam", "faults")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_simulate",
                                     description="Time icesim.simulate per stage (Markdown table).")
    parser.add_argument("--scenario", default="paper", help="preset name or TOML path (default: paper)")
    parser.add_argument("--seed", type=int, default=0, help="seed (default: 0)")
    parser.add_argument("--repeat", type=int, default=1, help="runs; the best time per stage is shown")
    args = parser.parse_args(argv)

    import time

    import numpy as np

    from icesim.simulate import simulate_timed

    best: dict[str, float] = {}
    totals = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        survey, _truth, timings = simulate_timed(args.scenario, args.seed)
        totals.append(time.perf_counter() - t0)
        for k, v in timings.items():
            best[k] = min(best.get(k, np.inf), v)
    mb = survey.multibeam
    print(f"### icesim.simulate({args.scenario!r}, {args.seed})\n")
    print(f"nav {survey.nav.t_s.size} samples, DVL {survey.dvl.t_s.size} pings, multibeam "
          + (f"{mb.t_s.size} pings x {mb.beam_angle_rad.size} beams "
             f"({int(np.isfinite(mb.range_m).sum())} valid)" if mb is not None else "off") + "\n")
    print("| stage | wall time (s) |\n|---|---:|")
    for stage in STAGES:
        print(f"| {stage} | {best.get(stage, 0.0):.2f} |")
    print(f"| other (records, truth) | {max(min(totals) - sum(best.values()), 0.0):.2f} |")
    print(f"| **total** | **{min(totals):.2f}** |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
