"""``python -m benchmarks.localize_speed``: the localisation filter against real time (issue 22).

A 30-minute return mission (``paper``, a partial circuit of ``--length-m`` = 2700 m at 1.5 m/s,
3 h after the mapping survey) localised on the map of its mapping survey (the ``paper`` method's
fit, multibeam off), from a sighting 150 m off with a 200 m prior radius. For each seed it prints
the mission's duration, the filter's CPU time (``time.process_time``: one core, whatever else runs
on the machine; the wall time beside it) and their ratio, the real-time factor (target ≥ 10).
The map's field is built once per map and timed apart (it is shared by every return to that map).
"""

from __future__ import annotations

import argparse
import sys
import time


def measure(seed: int, length_m: float, particles: int) -> dict:
    import numpy as np

    from estimator import fit, method_preset
    from estimator.localize import LocalizeConfig, MapField, localize
    from icesim.return_mission import simulate_return
    from icesim.scenario import load
    from icesim.simulate import simulate

    sc = load("paper").with_overrides({"multibeam.enabled": False})
    survey, _ = simulate(sc, seed)
    est = fit(survey, method_preset("paper"))
    ret, rtruth = simulate_return(sc, seed, {"hours_after": 3.0, "length_m": length_m})
    c0 = time.process_time()
    field = MapField.from_estimate(est)
    field_cpu = time.process_time() - c0
    prior = rtruth.motion_pos_ned_m[0, :2] + np.array([150.0, 0.0])
    localize(field, ret, prior, LocalizeConfig(n_particles=1000, seed=seed))  # compile/load the kernels
    c0, w0 = time.process_time(), time.perf_counter()
    res = localize(field, ret, prior, LocalizeConfig(n_particles=particles, seed=seed))
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    mission = float(res.t_s[-1] - res.t_s[0])
    return {"seed": seed, "mission_s": mission, "filter_cpu_s": cpu, "filter_wall_s": wall,
            "realtime_factor_cpu": mission / cpu, "realtime_factor_wall": mission / wall,
            "field_cpu_s": field_cpu, "status": res.status, "particles": particles}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.localize_speed",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--length-m", type=float, default=2700.0)
    p.add_argument("--particles", type=int, default=20000)
    args = p.parse_args(argv)
    from estimator.blas_threads import single_blas_thread

    print("| seed | mission s | filter CPU s | filter wall s | real-time × (CPU) | real-time × (wall) | "
          "map field CPU s | status |")
    print("|---|---|---|---|---|---|---|---|")
    with single_blas_thread():
        for seed in args.seeds:
            r = measure(seed, args.length_m, args.particles)
            print(f"| {seed} | {r['mission_s']:.0f} | {r['filter_cpu_s']:.1f} | {r['filter_wall_s']:.1f} | "
                  f"{r['realtime_factor_cpu']:.1f} | {r['realtime_factor_wall']:.1f} | "
                  f"{r['field_cpu_s']:.1f} | "
                  f"{r['status']} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
