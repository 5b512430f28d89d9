"""Command line: fit one survey and write the estimate and the map.

    python -m estimator survey.nc --method paper --out DIR [--set KEY=VALUE ...]
    iceberg-fit survey.nc ...                      (the same, as an installed script)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import sys
import textwrap
from collections.abc import Sequence

from estimator.commandline import (
    add_standard_options,
    check_output_dir,
    configure_logging,
    parse_assignments,
    program_name,
    progress_steps,
    run,
)

log = logging.getLogger("estimator.cli")

EPILOG = """\
methods (--method):
{methods}

--set overrides a FitConfig field by name (repeatable; values are TOML, bare words are strings):
  --set sounding_interval_s=5         select a sounding every 5 s (0: every DVL ping)
  --set heading_elements=8            a more flexible heading spline
  --set search.method=gradient        the paper's gradient descent instead of variable projection
  --set pairs.cap_m=30                the loop-closure search's cap (dotted names reach every part)
  --set 'objectives=["A1", "A4", "A5"]'
  --set eq10=literal                  the paper's printed Eq. 10

writes DIR/estimate.nc (NetCDF-4; read back with estimator.read_estimate), DIR/soundings.ply (the
b-frame soundings), DIR/iceberg_in_ned.tum and DIR/vehicle_in_b.tum (TUM: t tx ty tz qx qy qz qw),
and DIR/diagnostics.json: the truth-free diagnostics, which need no truth (loop-closure gaps, each
objective's chi-square per degree of freedom against the survey's stated noise, the soundings'
sigmas; see estimator.diagnostics), also in estimate.nc (its diagnostics and per-pair loop_gap_m).
With multibeam in the survey, also the 3-D map in the iceberg frame b: DIR/map_points.ply (x y z
time_s ping beam sigma_m sigma_shape_m), DIR/map_mesh.ply, .obj and .glb, and DIR/map.html (an
interactive 3-D view that opens offline in a browser).

example:
  python -m icesim --scenario small --seed 0 --out survey.nc   # or your own survey in that layout
  python -m estimator survey.nc --method paper --out fit/
exit status: 0 on success, 2 on bad input (the message names the file, field or value).
"""


def methods_help() -> str:
    """Every method preset with its one-line description, from :func:`estimator.config.list_methods`."""
    from estimator.config import list_methods

    lines = []
    methods = list_methods()
    pad = max(10, *(len(name) + 2 for name in methods))   # the names' column
    for name, doc in methods.items():
        lines += textwrap.wrap(doc, width=96, initial_indent=f"  {name:<{pad}s}",
                               subsequent_indent=" " * (2 + pad))
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=program_name("estimator", "iceberg-fit"),
        description="Estimate iceberg motion from one AUV survey (Kimball & Rock) and map the "
                    "DVL soundings in the iceberg frame.",
        epilog=EPILOG.format(methods=methods_help()),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("survey", help="the survey: a NetCDF-4 file (groups nav, dvl[, multibeam]), a "
                        "table folder with survey.toml, or a ROS 2 bag (see docs/importing.md)")
    parser.add_argument("--method", default="paper",
                        help="method preset, listed below (default: paper)")
    parser.add_argument("--out", required=True,
                        help="output folder (created, with its parents, if missing)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a FitConfig field, value as TOML (repeatable)")
    add_standard_options(parser, progress=True)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from estimator.errors import EstimatorError

    return run(_main, argv, errors=(EstimatorError,))


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args)
    from estimator.config import method_preset

    # Every input is checked before any work: the configuration, then the output folder.
    config = method_preset(args.method).replace(**parse_assignments(args.overrides, "--set"))
    out = check_output_dir(args.out)

    from estimator import fit
    from estimator.diagnostics import truth_free, write_estimate
    from estimator.heap import keep_freed_heap

    # Keep freed heap for reuse (glibc's M_TOP_PAD): the fit's temporaries then reuse touched
    # pages instead of faulting fresh ones in, ~10 000 fewer page faults per fit.
    keep_freed_heap()
    with progress_steps(["read survey", "fit", "diagnostics", "write", "map"], enabled=args.progress,
                        desc=f"{args.method}") as step:
        step("read survey")
        survey = _open(args.survey)
        step("fit")
        est = fit(survey, config)
        step("diagnostics")
        checks = truth_free(est, survey)
        est = dataclasses.replace(est, diagnostics={**est.diagnostics, "truth_free": checks})
        step("write")
        out.mkdir(parents=True, exist_ok=True)
        write_estimate(est, out / "estimate.nc")
        (out / "diagnostics.json").write_text(json.dumps(_json_ready(checks), indent=1, allow_nan=False)
                                              + "\n", encoding="utf-8")
        est.write_ply(out / "soundings.ply")
        est.write_tum(out)
        step("map")
        map_files = {}
        if survey.multibeam is not None:
            from estimator.map_export import write_map

            map_files = write_map(est, survey, out)
    d = est.diagnostics
    for warning in d["warnings"]:
        log.warning("%s", warning)
    print(f"method {args.method}: {est.n} soundings, {d['n_pairs']} loop pairs")
    print("cost " + ", ".join(f"{k} {v:.4g}" for k, v in est.costs.items()) + f"; total {est.total_cost:.4g}")
    print(f"outer ({d['outer']}): {d['outer_iterations']} iterations, {d['inner_solves']} inner solves, "
          f"converged {d['converged']}")
    print(f"loop gap rms {d['loop_gap_rms_m']:.3f} m, max {d['loop_gap_max_m']:.3f} m; "
          f"fit {d['fit_seconds']:.2f} s")
    print(f"wrote {out / 'estimate.nc'}, {out / 'soundings.ply'}, TUM trajectories in {out}")
    if map_files:
        print(f"multibeam map: {', '.join(p.name for p in map_files.values())} in {out}; "
              f"open {map_files['html']} in a browser")
    print("\n".join(summary_lines(checks, out / "diagnostics.json")))
    return 0


def _open(path: str):
    """The command line's one place that opens a survey: a NetCDF-4 survey file, a table folder
    with its survey.toml, or a ROS 2 bag (:func:`estimator.importers.open_survey`)."""
    from estimator.importers import open_survey

    return open_survey(path)


def summary_lines(checks: dict, path) -> list[str]:
    """The truth-free diagnostics (:func:`estimator.diagnostics.truth_free`) as a short block."""
    lines = [f"truth-free diagnostics (no truth needed; all of them in {path}):"]
    if checks["n_pairs"]:
        lines.append(f"  loop gaps over {checks['n_pairs']} pairs: rms {checks['loop_gap_rms_m']:.3f} m, "
                     f"max {checks['loop_gap_max_m']:.3f} m")
    else:
        lines.append("  loop gaps: none (no loop-closure pairs)")
    cells = []
    for name in ("A1", "A2", "A3", "A4", "A5"):
        if f"{name}_chi2" not in checks:
            continue
        value, dof = checks[f"{name}_chi2_per_dof"], checks[f"{name}_dof"]
        cells.append(f"{name} {value:.3g} (dof {dof:.4g})" if math.isfinite(value)
                     else f"{name} n/a (dof {max(dof, 0.0):.2g} < 1)")
    lines.append("  chi2/dof against the survey's stated noise: " + ", ".join(cells))
    if checks["stated_noise_warnings"]:
        lines.append(f"    (stated noise: {checks['stated_noise_warnings']})")
    if math.isfinite(checks["sounding_sigma_median_m"]):
        lines.append(f"  sounding sigma (sqrt trace of the covariance): median "
                     f"{checks['sounding_sigma_median_m']:.3g} m, 95th percentile "
                     f"{checks['sounding_sigma_p95_m']:.3g} m; map shape (rigid gauge removed): median "
                     f"{checks['sounding_shape_sigma_median_m']:.3g} m, 95th percentile "
                     f"{checks['sounding_shape_sigma_p95_m']:.3g} m")
    else:
        lines.append("  sounding sigma: not available, the fit computed no covariance "
                     "(--set uncertainty.covariance=true computes it)")
    return lines


def _json_ready(checks: dict) -> dict:
    """NaN and infinities as null (strict JSON), numpy scalars as Python numbers."""
    out = {}
    for key, value in checks.items():
        value = value.item() if hasattr(value, "item") else value
        out[key] = None if isinstance(value, float) and not math.isfinite(value) else value
    return out


if __name__ == "__main__":
    sys.exit(main())
