"""How the estimator's cost grows with the number of soundings n.

    python -m benchmarks.fit_scaling [--sizes 500 2000 11400 50000] [--repeat 3]

Side by side, in one run, on analytic surveys of the paper's size (an elliptical iceberg of
≈ 3.4 km perimeter circled once in ≈ 38 min) with the DVL rate raised to give n soundings (every
ping a sounding):

- the inner solve (Eqs. 12–17: assembly + sparse factorisation + solve) at one heading;
- the whole fit (``fit(survey, "paper")``: observations, loop closure, variable projection);
- the paper's dense pseudoinverse (Eq. 17, ``numpy.linalg.pinv``) at n ≤ 1000.

Prints a Markdown table of times and ratios and the fitted time-scaling exponents (log–log slope).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def _median_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    times.sort()
    return times[len(times) // 2]


def run(sizes: list[int], repeat: int) -> list[dict]:
    import numpy as np

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from synthetic import make_survey

    from estimator import fit, method_preset
    from estimator import inner as inner_mod
    from estimator.fit import prepare

    loop_s, overlap = 2150.0, 0.06
    duration = loop_s * (1 + overlap)
    rows = []
    for n in sizes:
        rate_hz = n / duration
        syn = make_survey(a_m=600.0, b_m=350.0, standoff_m=30.0, loop_period_s=loop_s,
                          overlap_fraction=overlap, dvl_rate_hz=rate_hz, nav_error_m=5.0,
                          dvl_vel_noise_m_s=0.005, seed=1)
        config = method_preset("paper").replace(sounding_interval_s=0.5 / rate_hz)
        obs, _, _, _, _, problem, search, _ = prepare(syn.survey, config)
        c = np.r_[0.0, 2e-4 * (search.basis.greville_s()[1:] - obs.t_s[0])]
        psi_ping, rate_ping = search.basis_ping @ c, search.dbasis_ping @ c
        from estimator.observations import displacements

        d, _ = displacements(obs, psi_ping, rate_ping, "corrected")
        psi, rate = psi_ping[obs.sel], rate_ping[obs.sel]
        t_inner = _median_time(lambda: inner_mod.solve(problem, psi, rate, d), repeat)  # noqa: B023
        est = None

        def whole():
            nonlocal est
            est = fit(syn.survey, config)  # noqa: B023

        t_fit = _median_time(whole, max(1, repeat - 1))
        t_pinv = float("nan")
        if obs.n <= 1000:
            dense, y = inner_mod.dense_system(problem, psi, rate, d)
            t_pinv = _median_time(lambda: np.linalg.pinv(dense) @ y, 1)  # noqa: B023
        rows.append({"n": obs.n, "inner_s": t_inner, "fit_s": t_fit, "pinv_s": t_pinv,
                     "inner_solves": est.diagnostics["inner_solves"],
                     "outer_iterations": est.diagnostics["outer_iterations"]})
    return rows


def outer_comparison() -> str:
    """Variable projection vs the paper's gradient descent on the same survey and pairs."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from synthetic import make_survey

    from estimator import fit, method_preset

    syn = make_survey(a_m=600.0, b_m=350.0, standoff_m=30.0, loop_period_s=2150.0, overlap_fraction=0.06,
                      dvl_rate_hz=1.0, nav_error_m=5.0, vel_error_m_s=0.01, dvl_vel_noise_m_s=0.01, seed=2)
    config = method_preset("paper")
    pairs = fit(syn.survey, config).pairs
    out = {}
    for outer in ("varpro", "gradient"):
        start = time.perf_counter()
        est = fit(syn.survey, config.replace(outer=outer), pairs=pairs)
        out[outer] = (time.perf_counter() - start, est)
    (t_vp, vp), (t_gd, gd) = out["varpro"], out["gradient"]
    rel = abs(gd.total_cost - vp.total_cost) / vp.total_cost
    ratio = t_gd / t_vp
    return "\n".join([
        "| outer loop | fit (s) | iterations | inner solves | total cost |", "|---|---:|---:|---:|---:|",
        f"| varpro | {t_vp:.3f} | {vp.diagnostics['outer_iterations']} | {vp.diagnostics['inner_solves']} "
        f"| {vp.total_cost:.8g} |",
        f"| gradient | {t_gd:.3f} | {gd.diagnostics['outer_iterations']} | {gd.diagnostics['inner_solves']} "
        f"| {gd.total_cost:.8g} |", "",
        f"n = {vp.n}; relative cost difference {rel:.1e}; gradient / varpro time {ratio:.0f}x "
        f"({'meets' if ratio >= 10 and rel <= 1e-6 else 'MISSES'} the target: >= 10x, "
        "same cost within 1e-6)"])


def table(rows: list[dict]) -> str:
    import numpy as np

    lines = ["| n soundings | inner solve (s) | whole fit (s) | inner solves | dense pinv Eq. 17 (s) "
             "| pinv / inner |", "|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        pinv = "—" if not np.isfinite(r["pinv_s"]) else f"{r['pinv_s']:.3f}"
        ratio = "—" if not np.isfinite(r["pinv_s"]) else f"{r['pinv_s'] / r['inner_s']:.0f}×"
        lines.append(f"| {r['n']} | {r['inner_s']:.4f} | {r['fit_s']:.3f} | {r['inner_solves']} | {pinv} "
                     f"| {ratio} |")
    n = np.array([r["n"] for r in rows], dtype=float)
    if n.size >= 2:
        e_inner = np.polyfit(np.log(n), np.log([r["inner_s"] for r in rows]), 1)[0]
        e_fit = np.polyfit(np.log(n), np.log([r["fit_s"] for r in rows]), 1)[0]
        lines.append("")
        lines.append(f"time-scaling exponent (log-log slope): inner solve {e_inner:.2f}, "
                     f"whole fit {e_fit:.2f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.fit_scaling", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[500, 2000, 11400, 50000])
    parser.add_argument("--repeat", type=int, default=3, help="timings are medians of this many runs")
    args = parser.parse_args(argv)
    print(table(run(args.sizes, args.repeat)))
    print()
    print(outer_comparison())
    return 0


if __name__ == "__main__":
    sys.exit(main())
