"""Command line: fit one survey and write the estimate and the map.

    python -m estimator survey.nc --method paper --out DIR [--set field=value ...]
"""

from __future__ import annotations

import argparse
import ast
import sys

EPILOG = """\
methods (--method):
  paper     Kimball & Rock's extended method: 4-element cubic position and heading splines,
            mu2..mu5 = 5e6, 1e5, 1e4, 1e-2, objectives A1-A5
  baseline  ref. [1]: constant translation velocity and yaw rate, loop closure only (A1, A4, A5)
  matched   the paper's splines, weights 1/sigma^2 from the survey's stated sensor noise

--set overrides any FitConfig field by name (repeatable; values are Python literals):
  --set sounding_interval_s=5         select a sounding every 5 s (<= the ping interval: every ping)
  --set heading_elements=8            a more flexible heading spline
  --set outer=gradient                the paper's gradient descent instead of variable projection
  --set objectives='("A1","A2","A3","A4","A5")'
  --set eq10=literal                  the paper's printed Eq. 10 (bare words are taken as strings)

writes DIR/estimate.nc (NetCDF-4; read back with estimator.read_estimate), DIR/soundings.ply (the
b-frame soundings), DIR/iceberg_in_ned.tum and DIR/vehicle_in_b.tum (TUM: t tx ty tz qx qy qz qw).

example:
  python -m icesim --scenario small --seed 0 --out survey.nc   # or your own survey in that layout
  python -m estimator survey.nc --method paper --out fit/
exit status: 0 on success, 2 on bad input (the message names the field, index and value).
"""


def _parse_set(items: list[str]) -> dict:
    out = {}
    for item in items:
        if "=" not in item:
            raise SystemExit(f"--set {item!r}: expected field=value")
        key, text = item.split("=", 1)
        try:
            value = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            value = text
        if isinstance(value, list):
            value = tuple(value)
        out[key.strip()] = value
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m estimator",
        description="Estimate iceberg motion from one AUV survey (Kimball & Rock) and map the "
                    "DVL soundings in the iceberg frame.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("survey", help="survey NetCDF-4 file (groups nav, dvl[, multibeam])")
    parser.add_argument("--method", default="paper", help="method preset: paper, baseline, matched "
                        "(default: paper)")
    parser.add_argument("--out", required=True, help="output directory (created if missing)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE",
                        help="override a FitConfig field (repeatable)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    overrides = _parse_set(args.overrides)
    from pathlib import Path

    from estimator import EstimatorError, fit, method_preset, read_survey

    try:
        config = method_preset(args.method).replace(**overrides)
        survey = read_survey(args.survey)
        est = fit(survey, config)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        est.write_netcdf(out / "estimate.nc")
        est.write_ply(out / "soundings.ply")
        est.write_tum(out)
    except EstimatorError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    d = est.diagnostics
    print(f"method {args.method}: {est.n} soundings, {d['n_pairs']} loop pairs")
    print("cost " + ", ".join(f"{k} {v:.4g}" for k, v in est.costs.items()) + f"; total {est.total_cost:.4g}")
    print(f"outer ({d['outer']}): {d['outer_iterations']} iterations, {d['inner_solves']} inner solves, "
          f"converged {d['converged']}")
    print(f"loop gap rms {d['loop_gap_rms_m']:.3f} m, max {d['loop_gap_max_m']:.3f} m; "
          f"fit {d['fit_seconds']:.2f} s")
    for w in d["warnings"]:
        print(f"warning: {w}")
    print(f"wrote {out / 'estimate.nc'}, {out / 'soundings.ply'}, TUM trajectories in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
