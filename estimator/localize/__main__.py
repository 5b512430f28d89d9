"""Command line: localise a returning vehicle on the map it built.

    python -m estimator.localize MAP_DIR RETURN_SURVEY.nc --out DIR [--prior NORTH EAST] [...]
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence

from estimator.commandline import add_standard_options, check_output_dir, configure_logging, program_name, run

log = logging.getLogger("estimator.localize.cli")

EPILOG = """\
MAP_DIR is what `python -m estimator SURVEY --out MAP_DIR` wrote (its estimate.nc: the soundings in
the iceberg frame b and their sigmas). RETURN_SURVEY is any survey in the documented layout (NetCDF,
a table set or a ROS 2 bag) of a vehicle back at the iceberg: its INS/DVL navigation and DVL ranges.

The prior (--prior NORTH EAST, m in the survey's NED frame) is where the ship saw the iceberg: the
position of the map's b origin (the middle of the mapped wall), trusted to --prior-radius; any
heading. Without --prior, the map's last position carried on at its last velocity to the survey's
start (both files need their epoch).

writes DIR/localization.nc (the trajectories with their covariances, the modes, the status),
DIR/vehicle_in_b.tum and DIR/iceberg_in_ned.tum (TUM: t tx ty tz qx qy qz qw), DIR/summary.json
and DIR/localization.png (the track on the map, the heading and the filter's confidence).

example:
  python -m icesim.return_mission --scenario paper --seed 0 --out ret/ --mapping --set return.length_m=1500
  python -m estimator ret/survey.nc --out map/
  python -m estimator.localize map/ ret/return_survey.nc --out loc/
exit status: 0 on success, 2 on bad input (the message names the file, field or value).
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=program_name("estimator.localize", "iceberg-localize"),
        description="Localise a returning AUV on the map of the iceberg it built (particle filter): "
                    "the vehicle's pose in the iceberg frame, the iceberg's pose and rates in NED.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("map_dir", help="the map folder (python -m estimator's --out)")
    parser.add_argument("survey", help="the return survey (NetCDF-4, table folder or ROS 2 bag)")
    parser.add_argument("--out", required=True, help="output folder (created if missing)")
    parser.add_argument("--prior", nargs=2, type=float, metavar=("NORTH", "EAST"),
                        help="the sighting of the map's b origin, m NED (default: from the map)")
    parser.add_argument("--prior-radius", type=float, default=200.0, metavar="M",
                        help="the sighting's radius, m (default 200)")
    parser.add_argument("--particles", type=int, default=20000, help="particles (default 20000)")
    parser.add_argument("--seed", type=int, default=0, help="the filter's random seed (default 0)")
    parser.add_argument("--no-plot", action="store_true", help="skip the picture")
    add_standard_options(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from estimator.errors import EstimatorError

    return run(_main, argv, errors=(EstimatorError,))


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args)
    from estimator.localize.particles import LocalizeConfig

    config = LocalizeConfig(n_particles=args.particles, prior_radius_m=args.prior_radius, seed=args.seed)
    out = check_output_dir(args.out)

    from estimator.estimate import read_estimate
    from estimator.importers import open_survey
    from estimator.localize.map_field import MapField
    from estimator.localize.run import localize, prior_from_map

    survey = open_survey(args.survey)
    estimate = read_estimate(_estimate_path(args.map_dir))
    prior = tuple(args.prior) if args.prior else prior_from_map(estimate, survey)
    field = MapField.from_estimate(estimate)
    result = localize(field, survey, prior, config)
    out.mkdir(parents=True, exist_ok=True)
    result.write_netcdf(out / "localization.nc")
    result.write_tum(out)
    summary = {"prior_origin_ned_m": list(prior), **result.summary()}
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
    if not args.no_plot:
        draw(result, field, out / "localization.png")
    print(f"status: {result.status}" + (f", converged at t = {result.converged_t_s:.0f} s"
                                        if result.converged_t_s is not None else ""))
    if result.status == "multimodal":
        print("the pose is ambiguous: " + "; ".join(
            f"mode at b ({m['centre_b_m'][0]:.0f}, {m['centre_b_m'][1]:.0f}) m, heading "
            f"{_deg(m['heading_rad']):.1f} deg, mass {m['mass']:.2f}" for m in result.modes))
    print(f"final vehicle in b: ({result.pos_b_m[-1, 0]:.2f}, {result.pos_b_m[-1, 1]:.2f}) m "
          f"± {result.pos_sigma_m[-1]:.2f} m; iceberg heading {_deg(result.heading_rad[-1]):.3f} "
          f"± {result.heading_sigma_rad[-1] * 57.29578:.3f} deg")
    if result.rate_fit_rad_s is not None:
        deg_h = 180.0 / 3.141592653589793 * 3600.0
        print(f"iceberg rate {result.rate_fit_rad_s * deg_h:.2f} ± {result.rate_fit_sigma_rad_s * deg_h:.2f}"
              f" deg/h; velocity ({result.velocity_ned_m_s[0]:.4f}, {result.velocity_ned_m_s[1]:.4f}) m/s")
    print(f"wrote localization.nc, vehicle_in_b.tum, iceberg_in_ned.tum, summary.json"
          f"{'' if args.no_plot else ', localization.png'} in {out}")
    return 0


def _deg(angle_rad: float) -> float:
    """An angle in degrees in [-180, 180)."""
    return (angle_rad * 57.29577951308232 + 180.0) % 360.0 - 180.0


def _estimate_path(map_dir: str):
    from pathlib import Path

    from estimator.errors import EstimatorError

    path = Path(map_dir) / "estimate.nc"
    if not path.is_file():
        raise EstimatorError(f"MAP_DIR {map_dir!r} has no estimate.nc (python -m estimator SURVEY --out "
                             "MAP_DIR writes it)")
    return path


def draw(result, field, path) -> None:
    """The picture: the track on the map in b, the heading with its 3σ band, the filter's confidence."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig = plt.figure(figsize=(12, 6), layout="constrained")
    ax = fig.add_subplot(1, 2, 1)
    wall = field.wall_b_m
    ax.plot(wall[:, 1], wall[:, 0], ",", color="0.5", label="map wall (b)")
    ok = result.converged
    ax.plot(result.pos_b_m[~ok, 1], result.pos_b_m[~ok, 0], ".", ms=2, color="tab:orange",
            label="vehicle, not converged")
    ax.plot(result.pos_b_m[ok, 1], result.pos_b_m[ok, 0], ".", ms=2, color="tab:blue",
            label="vehicle, converged")
    ax.set_aspect("equal")
    ax.set_xlabel("b y (east-like), m")
    ax.set_ylabel("b x (north-like), m")
    ax.set_title(f"return track on the map: {result.status}")
    ax.legend(loc="best", fontsize=8)
    t = result.t_s
    ax2 = fig.add_subplot(2, 2, 2)
    deg = np.rad2deg(result.heading_rad)
    band = 3 * np.rad2deg(result.heading_sigma_rad)
    ax2.plot(t, deg, color="tab:blue", label="iceberg heading ψ (map gauge)")
    ax2.fill_between(t, deg - band, deg + band, color="tab:blue", alpha=0.2, label="±3σ")
    ax2.set_ylabel("deg")
    ax2.legend(fontsize=8)
    ax3 = fig.add_subplot(2, 2, 4, sharex=ax2)
    ax3.plot(t, result.mode_mass, label="heaviest mode's mass")
    ax3.plot(t, result.fit_share, label="share fitting the ranges")
    ax3.set_ylabel("share")
    ax3.set_xlabel("t, s since the return's start")
    ax3.legend(fontsize=8, loc="center right")
    ax4 = ax3.twinx()
    ax4.semilogy(t, result.pos_sigma_m, color="tab:green", label="position σ, m")
    ax4.set_ylabel("position σ (green), m")
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
