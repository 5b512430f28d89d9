"""Does the survey's INS statement match the INS error it describes? A check without any fit.

The map sees the INS's back-smoothed position error only where the position spline cannot follow
it: the part left after a least-squares cubic spline of the fit's elements (the paper's 4). This
compares that part of the simulator's realised error (truth: recorded minus true vehicle position)
with the same part of the draws the sampled covariance makes from the survey's statement
(:func:`estimator.noise_draws.smoothed_ins_error`), seed by seed, and, for comparison, with the draws
of a first-order statement of the same total σ at the same time scale without the scale factor
(the statement before wave 4). Evaluation only (reads truth)::

    python -m experiments.ins_check --scenario paper --seeds 0-7
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence

import numpy as np

from estimator.commandline import (
    UsageError,
    add_standard_options,
    configure_logging,
    parse_seeds,
    program_name,
    run,
)
from estimator.errors import EstimatorError
from icesim.scenario import ScenarioError


def unfollowed_m(t_s: np.ndarray, e_m: np.ndarray, elements: int) -> np.ndarray:
    """``e_m`` (n, …) less its least-squares cubic spline of ``elements`` uniform elements over t_s."""
    from scipy.interpolate import make_lsq_spline

    inner = np.linspace(t_s[0], t_s[-1], elements + 1)[1:-1]
    knots = np.r_[[t_s[0]] * 4, inner, [t_s[-1]] * 4]
    flat = e_m.reshape(e_m.shape[0], -1)
    return (flat - make_lsq_spline(t_s, flat, knots, k=3)(t_s)).reshape(e_m.shape)


def check(scenario: str = "paper", seeds: Sequence[int] = range(8), elements: int = 4, draws: int = 200,
          step: int = 50) -> list[dict[str, float]]:
    """One row per seed: the RMS (m) of the realised INS position error and of its unfollowed part,
    and the RMS of the unfollowed part of ``draws`` draws of the survey's statement (``stated``) and
    of the pre-wave-4 statement (``old``). The nav record is thinned by ``step``; DVL noise off."""
    from estimator import gps_check, noise_draws
    from estimator.uncertainty import NoiseModel
    from icesim import simulate
    from icesim.scenario import load

    sc = load(scenario).with_overrides({"multibeam.enabled": False, "dvl.noise_enabled": False})
    rows = []
    for seed in seeds:
        survey, truth = simulate(sc, seed)
        nav = survey.nav
        t = nav.t_s[::step]
        err = (nav.pos_ned_m - truth.vehicle_pos_ned_m)[::step, :2]
        order = nav.velocity_error_order or 1
        stated = NoiseModel("paper", 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0,
                            ins_schuler_velocity_m_s=nav.schuler_velocity_m_s or 0.0,
                            ins_gm_velocity_m_s=nav.velocity_error_m_s or 0.0,
                            ins_gm_tau_s=(nav.velocity_error_tau_s or 600.0) / order, ins_gm_order=order,
                            ins_scale_sigma=nav.velocity_scale_sigma or 0.0,
                            vehicle_vel_ned_m_s=nav.vel_ned_m_s[::step, :2],
                            gps_t_s=tuple(gps_check.anchor_times(nav.gps_t_s)))
        v = float(sc.vehicle.speed_m_s)
        total = float(np.sqrt(stated.ins_gm_velocity_m_s**2 + 0.5 * (stated.ins_scale_sigma * v) ** 2
                              + 0.5 * ((nav.heading_sigma_rad or 0.0) * v) ** 2))
        old = dataclasses.replace(stated, ins_gm_order=1, ins_gm_tau_s=nav.velocity_error_tau_s or 600.0,
                                  ins_gm_velocity_m_s=total, ins_scale_sigma=0.0)
        row = {"seed": seed, "actual_m": float(np.sqrt(np.mean(err**2))),
               "actual_unfollowed_m": float(np.sqrt(np.mean(unfollowed_m(t, err, elements) ** 2)))}
        for name, model in (("stated", stated), ("old", old)):
            pos, _ = noise_draws.smoothed_ins_error(np.random.default_rng(seed), t, model, draws)
            row[f"{name}_m"] = float(np.sqrt(np.mean(pos**2)))
            row[f"{name}_unfollowed_m"] = float(np.sqrt(np.mean(unfollowed_m(t, pos, elements) ** 2)))
        rows.append(row)
    return rows


def markdown(rows: list[dict[str, float]]) -> str:
    """The rows as a table, with the RMS over seeds."""
    lines = ["| seed | realised RMS m | realised unfollowed m | stated draws unfollowed m | "
             "old statement unfollowed m |", "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['seed']} | {r['actual_m']:.2f} | {r['actual_unfollowed_m']:.3f} | "
                     f"{r['stated_unfollowed_m']:.3f} | {r['old_unfollowed_m']:.3f} |")
    rms = {k: float(np.sqrt(np.mean([r[k] ** 2 for r in rows]))) for k in rows[0] if k != "seed"}
    lines.append(f"| RMS | {rms['actual_m']:.2f} | {rms['actual_unfollowed_m']:.3f} | "
                 f"{rms['stated_unfollowed_m']:.3f} | {rms['old_unfollowed_m']:.3f} |")
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=program_name("experiments.ins_check", "iceberg-ins-check"),
                                     description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="paper", help="scenario preset or TOML path (default paper)")
    parser.add_argument("--seeds", default="0-7", metavar="SEEDS", help="seeds (default 0-7)")
    parser.add_argument("--elements", type=int, default=4, help="spline elements (default 4, the paper's)")
    add_standard_options(parser)
    args = parser.parse_args(argv)
    configure_logging(args)
    if args.elements < 1:
        raise UsageError(f"--elements {args.elements}: must be >= 1")
    sys.stdout.write(markdown(check(args.scenario, parse_seeds(args.seeds, "--seeds"), args.elements)))
    return 0


def entry(argv: Sequence[str] | None = None) -> int:
    """:func:`main`, with bad input reported as ``error: ...`` and exit status 2."""
    return run(main, argv, errors=(ScenarioError, EstimatorError))


if __name__ == "__main__":
    sys.exit(entry())
