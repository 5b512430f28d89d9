"""One run: simulate a scenario, fit it, evaluate against the truth. The unit of every sweep.

``run_one(spec)`` is pure: the same spec gives the same row (apart from the timing columns).
It never raises for a failed run; the row then has ``status = "error"`` and the message.
A spec that names a survey file (``{"survey": path, "method": ...}``) fits that file instead: no
truth, so its row holds the truth-free diagnostics (:func:`estimator.diagnostics.truth_free`).

Command line (prints one JSON object on stdout)::

    python -m experiments.run --scenario paper --seed 3 --method paper --json
    python -m experiments.run --scenario my.toml --set dvl.rate_hz=10 --fit position_elements=8
"""

from __future__ import annotations

import argparse
import functools
import gc
import hashlib
import json
import math
import time
from collections import OrderedDict
from collections.abc import Mapping
from pathlib import Path
from typing import Any

SPEC_KEYS = ("scenario", "scenario_overrides", "method", "method_overrides", "seed", "maps", "known_heading",
             "scenario_toml")
# "scenario_toml": the scenario file's TOML text, carried by the spec (a sweep's workers need no
# shared filesystem); "scenario" is then only the run's label, the file is not opened.
# "known_heading": true fits with the true heading given (fit(..., heading=...)): the accuracy floor
# of the method's inner solve, the same pairs procedure on the track of that heading.
# A run simulates the multibeam only when it is used: by the fit (pairs.source "icp") or for the 3-D
# map metrics ("maps": true). Otherwise the survey is DVL-only, which records exactly the same DVL
# and nav data (each sensor has its own random stream), and pairs.source "auto" means "track".
SURVEY_SPEC_KEYS = ("survey", "survey_sha256", "method", "method_overrides")
# A survey spec fits a survey file (path; simulated or recorded) with no truth. "survey_sha256",
# the SHA-256 of its content (survey_digest; a sweep sets it, so that it enters the run key), is
# checked where the run executes: a worker that sees another file there fails the run, saying so.


def normalise_spec(spec: Mapping[str, Any]) -> dict[str, Any]:
    """Fill defaults and check the spec's own keys (not their values)."""
    unknown = sorted(set(spec) - set(SPEC_KEYS))
    if unknown:
        raise ValueError(f"run spec has unknown key(s) {unknown}; allowed: {list(SPEC_KEYS)}")
    out = {
        "scenario": str(spec.get("scenario", "paper")),
        "scenario_overrides": dict(spec.get("scenario_overrides") or {}),
        "method": str(spec.get("method", "paper")),
        "method_overrides": dict(spec.get("method_overrides") or {}),
        "seed": spec.get("seed", 0),
        "maps": spec.get("maps", False),
        "known_heading": spec.get("known_heading", False),
        "scenario_toml": spec.get("scenario_toml"),
    }
    if out["scenario_toml"] is not None and not isinstance(out["scenario_toml"], str):
        raise ValueError(f"run spec key 'scenario_toml' = {out['scenario_toml']!r}: must be TOML text")
    for key in ("maps", "known_heading"):
        if not isinstance(out[key], bool):
            raise ValueError(f"run spec key {key!r} = {out[key]!r}: must be true or false")
    if not isinstance(out["seed"], int) or isinstance(out["seed"], bool) or out["seed"] < 0:
        raise ValueError(f"run spec key 'seed' = {out['seed']!r}: must be an integer >= 0")
    return out


def _build(spec: dict[str, Any]):
    from estimator import method_preset
    from icesim.scenario import from_toml, load

    text = spec["scenario_toml"]
    scenario = (load(spec["scenario"]) if text is None else from_toml(text)).with_overrides(
        spec["scenario_overrides"])
    config = method_preset(spec["method"]).replace(**spec["method_overrides"])
    return scenario, config


def validate_spec(spec: Mapping[str, Any]) -> None:
    """Raise (ValueError or a subclass: ScenarioError, EstimatorError) naming the bad key and
    value. Cheap: builds the configurations, simulates nothing."""
    if "survey" in spec:
        _survey_config(normalise_survey_spec(spec))
        return
    _build(normalise_spec(spec))


SurveyKey = tuple[str, int]   # (the scenario's TOML, as simulated, the seed): one simulated survey

SURVEY_CACHE_SIZE = 8
_surveys: OrderedDict[SurveyKey, tuple[Any, Any]] = OrderedDict()   # this process's, least recent first


def simulated(key: SurveyKey) -> tuple[Any, Any]:
    """``(Survey, Truth)`` of ``key``, simulated once per process: the runs of one survey (the
    methods and fit settings of a sweep, a study or a report) share it. Keeps the last
    :data:`SURVEY_CACHE_SIZE` surveys."""
    if key in _surveys:
        _surveys.move_to_end(key)
        return _surveys[key]
    from icesim import simulate
    from icesim.scenario import from_toml

    value = simulate(from_toml(key[0]), key[1])
    keep_survey(key, value)
    return value


def keep_survey(key: SurveyKey, value: tuple[Any, Any]) -> None:
    """Put ``(Survey, Truth)``, simulated elsewhere (e.g. by :func:`simulate_survey` on another
    worker), into this process's cache, so that the runs of ``key`` here do not simulate it."""
    _surveys[key] = value
    _surveys.move_to_end(key)
    while len(_surveys) > SURVEY_CACHE_SIZE:
        _surveys.popitem(last=False)


def survey_key(spec: Mapping[str, Any]) -> SurveyKey | None:
    """The survey that the run of ``spec`` simulates (None for a survey-file spec, or a spec that
    does not build: its run fails by itself). The multibeam is simulated only when it is used: by
    the fit (``pairs.source = "icp"``) or for the 3-D map metrics (``maps``)."""
    if "survey" in spec:
        return None
    try:
        spec = normalise_spec(spec)
        scenario, config = _build(spec)
    except Exception:  # a bad spec is the run's own error, reported by run_one
        return None
    if not (spec["maps"] or config.pairs.source == "icp"):
        scenario = scenario.with_overrides({"multibeam.enabled": False})
    return scenario.to_toml(), spec["seed"]


def simulate_survey(key: SurveyKey) -> tuple[Any, Any] | None:
    """A sweep's task: the survey of ``key`` (:func:`simulated`), or None if the simulation
    raised (each run of it then simulates it again, and fails as a result)."""
    try:
        return simulated(key)
    except Exception:  # the runs report it, each as its own failed result
        return None


class SharedSurveys:
    """How run_one's surveys are shared, for the sweep's executor
    (``experiments.sweep_exec.run_all(..., surveys=SharedSurveys)``): the survey of a spec, its
    simulation, and its hand-over to a worker's cache."""

    key = staticmethod(survey_key)
    simulate = staticmethod(simulate_survey)
    keep = staticmethod(keep_survey)


def _flat_overrides(prefix: str, overrides: Mapping[str, Any]) -> dict[str, Any]:
    flat = {}
    for key, value in overrides.items():
        flat[f"{prefix}.{key}"] = json.dumps(value) if isinstance(value, list | tuple | dict) else value
    return flat


def run_one(spec: Mapping[str, Any]) -> dict[str, Any]:
    """Simulate, fit and evaluate one (scenario, method, seed), or fit one survey file (a spec
    with ``"survey"``: :func:`run_survey`). Returns one flat row."""
    if "survey" in spec:
        return run_survey(spec)
    spec = normalise_spec(spec)
    row: dict[str, Any] = {
        "scenario": spec["scenario"],
        "method": spec["method"],
        "seed": spec["seed"],
        "maps": spec["maps"],
        "known_heading": spec["known_heading"],
        "scenario_overrides": json.dumps(spec["scenario_overrides"], sort_keys=True),
        "method_overrides": json.dumps(spec["method_overrides"], sort_keys=True),
        **_flat_overrides("scenario", spec["scenario_overrides"]),
        **_flat_overrides("fit", spec["method_overrides"]),
        "status": "error",
        "error": "",
        "simulate_seconds": float("nan"),
        "fit_seconds": float("nan"),
    }
    try:
        from estimator import fit
        from experiments.metrics import evaluate

        scenario, config = _build(spec)
        if not (spec["maps"] or config.pairs.source == "icp"):
            scenario = scenario.with_overrides({"multibeam.enabled": False})
        start = time.perf_counter()
        survey, truth = simulated((scenario.to_toml(), spec["seed"]))  # ~0 s when already simulated
        row["simulate_seconds"] = time.perf_counter() - start
        start = time.perf_counter()
        heading = None
        if spec["known_heading"]:
            heading = (truth.motion_t_s, truth.motion_heading_rad, truth.motion_rate_rad_s)
        estimate = fit(survey, config, heading=heading)
        row["fit_seconds"] = time.perf_counter() - start
        row.update(evaluate(estimate, truth))
        if spec["maps"]:
            from experiments.map_metrics import evaluate_map

            row.update(evaluate_map(estimate, survey, truth))
        row.update(_fit_columns(estimate))
        row.update(_residual_columns(estimate, survey))
        row.update(_false_pair_counts(estimate, truth))
        row["warnings"] = "; ".join(map(str, estimate.diagnostics.get("warnings", ())))
        row["status"] = "ok"
    except Exception as exc:  # a failed run is a result, not a crash
        row["status"] = "error"
        row["error"] = f"{type(exc).__name__}: {exc}"
    return row


def _fit_columns(estimate) -> dict[str, Any]:
    """The fit's own diagnostics: pair source, outer iterations, screening and rejection counts."""
    diagnostics = estimate.diagnostics
    row: dict[str, Any] = {"pair_source": diagnostics.get("pair_source")}
    if "icp_failed" in diagnostics:
        row["icp_failed"] = bool(diagnostics["icp_failed"])
    for name in ("outer_iterations", "inner_solves", "converged", "condition_estimate", "variance_factor",
                 "loop_rate_rad_s"):
        if name in diagnostics:
            row[name] = diagnostics[name]
    screening = diagnostics.get("screening") or {}
    for name in ("sentinel_pings", "duplicate_time_pings", "velocity_outlier_pings"):
        row[f"n_{name}"] = len(screening.get(name, ()))
    row["n_bridged_gaps"] = len(screening.get("bridged_gaps_s", ()))
    for name, count in (diagnostics.get("rejected") or {}).items():
        row[f"n_{name}"] = count
    for name, value in (diagnostics.get("calibration") or {}).items():
        if isinstance(value, dict):     # estimator.calibration: an estimated sensor error and its σ
            row[f"calibration_{name}"], row[f"calibration_{name}_sigma"] = value["value"], value["sigma"]
    for name, value in (diagnostics.get("nees_sampled") or {}).items():   # the draws' own NEES spread
        row[f"nees_sampled_{name}"] = value
    return row


def _residual_columns(estimate, survey) -> dict[str, float]:
    """``A1_chi2_per_dof`` … : each objective's χ² per degree of freedom against the survey's stated
    noise (:func:`estimator.diagnostics.objective_chi2`, truth-free): how well the fitted motion
    explains the data, whatever the method's own weights. A diagnostic: never fails the run."""
    try:
        from estimator.diagnostics import objective_chi2

        chi2, _, _ = objective_chi2(estimate, survey)
    except Exception:  # a diagnostic that cannot be computed is left out
        return {}
    return {f"{name}_chi2_per_dof": c.chi2_per_dof for name, c in chi2.items()}


# ---- survey files (no truth) --------------------------------------------------------------------
def normalise_survey_spec(spec: Mapping[str, Any]) -> dict[str, Any]:
    """Fill defaults and check a survey spec's own keys (not their values)."""
    unknown = sorted(set(spec) - set(SURVEY_SPEC_KEYS))
    if unknown:
        raise ValueError(f"survey run spec has unknown key(s) {unknown}; allowed: {list(SURVEY_SPEC_KEYS)} "
                         "(a survey file has no scenario, seed or truth)")
    digest = spec.get("survey_sha256")
    if digest is not None and not (isinstance(digest, str) and len(digest) == 64):
        raise ValueError(f"run spec key 'survey_sha256' = {digest!r}: must be 64 hex digits (SHA-256)")
    return {"survey": str(spec["survey"]), "survey_sha256": digest,
            "method": str(spec.get("method", "paper")),
            "method_overrides": dict(spec.get("method_overrides") or {})}


def _survey_config(spec: dict[str, Any]):
    from estimator import method_preset

    if not Path(spec["survey"]).exists():
        raise ValueError(f"run spec key 'survey' = {spec['survey']!r}: no such file")
    return method_preset(spec["method"]).replace(**spec["method_overrides"])


def survey_digest(path: str | Path) -> str:
    """SHA-256 (hex) of a survey's content: of the file, or of a folder's files (their relative
    paths and bytes, in sorted order)."""
    path = Path(path)
    digest = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for file in files:
        if file != path:
            digest.update(file.relative_to(path).as_posix().encode() + b"\0")
        with open(file, "rb") as fh:
            for chunk in iter(functools.partial(fh.read, 1 << 20), b""):
                digest.update(chunk)
    return digest.hexdigest()


def _open_survey(path: str):
    """The runs' one place that opens a survey: a NetCDF-4 file, a table folder or a ROS 2 bag
    (:func:`estimator.importers.open_survey`)."""
    from estimator.importers import open_survey

    return open_survey(path)


def run_survey(spec: Mapping[str, Any]) -> dict[str, Any]:
    """Fit one survey file with one method: the truth-free row (never raises for a failed run)."""
    spec = normalise_survey_spec(spec)
    row: dict[str, Any] = {
        "survey": spec["survey"], "survey_sha256": spec["survey_sha256"], "method": spec["method"],
        "method_overrides": json.dumps(spec["method_overrides"], sort_keys=True),
        **_flat_overrides("fit", spec["method_overrides"]),
        "status": "error", "error": "", "read_seconds": float("nan"), "fit_seconds": float("nan"),
        "diagnostics_seconds": float("nan"),
    }
    try:
        from estimator import fit
        from estimator.diagnostics import truth_free

        config = _survey_config(spec)
        start = time.perf_counter()
        digest = survey_digest(spec["survey"])
        if spec["survey_sha256"] is not None and digest != spec["survey_sha256"]:
            raise ValueError(f"survey file {spec['survey']!r} has changed (or is another file here): "
                             f"its SHA-256 is {digest}, the run asked for {spec['survey_sha256']}")
        row["survey_sha256"] = digest
        survey = _open_survey(spec["survey"])
        row["read_seconds"] = time.perf_counter() - start
        start = time.perf_counter()
        estimate = fit(survey, config)
        row["fit_seconds"] = time.perf_counter() - start
        start = time.perf_counter()
        row.update(truth_free(estimate, survey))
        row["diagnostics_seconds"] = time.perf_counter() - start
        row.update(_fit_columns(estimate))
        row["warnings"] = "; ".join(map(str, estimate.diagnostics.get("warnings", ())))
        row["status"] = "ok"
    except Exception as exc:  # a failed run is a result, not a crash
        row["status"] = "error"
        row["error"] = f"{type(exc).__name__}: {exc}"
    return row


def _false_pair_counts(estimate, truth) -> dict[str, int]:
    """For survey loop closures: how many of the fit's pairs the truth marks false, and how many of
    those and of the true ones the robust loss rejected (``estimate.flags["A4_rejected"]``)."""
    import numpy as np

    record = estimate.diagnostics.get("pair_record_index")
    false = getattr(truth, "loop_closure_false", None)
    if record is None or false is None or np.size(false) == 0:
        return {}
    is_false = np.asarray(false, dtype=bool)[np.asarray(record, dtype=int)]
    out = {"n_false_pairs": int(is_false.sum())}
    rejected = estimate.flags.get("A4_rejected")
    if rejected is not None:
        rejected = np.asarray(rejected, dtype=bool)
        out["n_false_pairs_rejected"] = int((rejected & is_false).sum())
        out["n_true_pairs_rejected"] = int((rejected & ~is_false).sum())
    return out


def json_safe(row: Mapping[str, Any]) -> dict[str, Any]:
    """The row with numpy scalars made plain and NaN/inf made null, so that it is strict JSON."""
    out: dict[str, Any] = {}
    for key, value in row.items():
        if hasattr(value, "item"):
            value = value.item()
        if isinstance(value, float) and not math.isfinite(value):
            value = None
        out[key] = value
    return out


def main(argv: list[str] | None = None) -> int:
    """``python -m experiments.run`` (``iceberg-run``): one run, printed as JSON or a summary.

    The cyclic garbage collector is off for the call: a run's start-up imports NumPy, SciPy,
    numba, trimesh and the project (≈ 1 400 modules, ≈ 200 000 objects), during which CPython's
    collector would run ≈ 340 times, each pass over every object built so far (≈ 0.2 s of the
    start-up); the simulation and the fit allocate almost no cyclic garbage (no collection in a
    ``paper`` fit), and reference counting frees everything else as before. Restored on return."""
    from estimator.commandline import run

    was_enabled = gc.isenabled()
    gc.disable()
    try:
        return run(_main, argv)
    finally:
        if was_enabled:
            gc.enable()


def _build_parser():
    from estimator.commandline import add_standard_options, program_name

    parser = argparse.ArgumentParser(
        prog=program_name("experiments.run", "iceberg-run"),
        description="Simulate one survey, fit it with one method and evaluate the map against the "
        "truth. Prints one JSON row: the unit that sweeps are built from.",
        epilog="exit status: 0 for a run that succeeded, 1 for a run that failed (its row says why), "
        "2 for bad input (the message names the file, key or value).",
    )
    parser.add_argument("--scenario", default="paper",
                        help="scenario preset name (see python -m icesim --list-scenarios) or TOML path")
    parser.add_argument("--seed", default="0", help="random seed of the survey, an integer >= 0 "
                        "(default 0)")
    parser.add_argument("--method", default="paper",
                        help="estimator method preset (see python -m estimator --help; default paper)")
    parser.add_argument("--set", dest="scenario_set", action="append", default=[],
                        metavar="KEY=VALUE",
                        help="override a scenario key, dotted, value as TOML (repeatable), "
                        "e.g. --set motion.heading_rate_range_deg_h=[24,48]")
    parser.add_argument("--fit", dest="fit_set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a FitConfig field, value as TOML (repeatable), "
                        "e.g. --fit position_elements=8")
    parser.add_argument("--maps", action="store_true",
                        help="also simulate the multibeam and add the 3-D map metrics (map_rms_m, "
                        "mesh_rms_m, ...) to the row")
    parser.add_argument("--known-heading", action="store_true",
                        help="fit with the true heading given (the accuracy floor of the inner solve)")
    parser.add_argument("--json", action="store_true",
                        help="print the row as one JSON object (default: a readable summary)")
    add_standard_options(parser, progress=True)
    return parser


def _main(argv: list[str] | None) -> int:
    from estimator.commandline import (
        UsageError,
        configure_logging,
        parse_assignments,
        parse_seed,
        progress_steps,
    )

    args = _build_parser().parse_args(argv)
    configure_logging(args)
    spec = {
        "scenario": args.scenario,
        "seed": parse_seed(args.seed, "--seed"),
        "method": args.method,
        "scenario_overrides": parse_assignments(args.scenario_set, "--set"),
        "method_overrides": parse_assignments(args.fit_set, "--fit"),
        "maps": args.maps,
        "known_heading": args.known_heading,
    }
    try:
        validate_spec(spec)
    except ValueError as exc:
        message = str(exc)
        if args.scenario.endswith(".toml") and args.scenario not in message:
            message = f"scenario file {args.scenario!r}: {message}"
        raise UsageError(message) from None
    from estimator.heap import keep_freed_heap

    # Keep freed heap for reuse (glibc's M_TOP_PAD): the fit's temporaries then reuse touched
    # pages instead of faulting fresh ones in, ~10 000 fewer page faults per fit.
    keep_freed_heap()
    with progress_steps(["simulate, fit, evaluate"], enabled=args.progress, desc="run") as step:
        step("simulate, fit, evaluate")
        row = run_one(spec)
    if args.json:
        print(json.dumps(json_safe(row), allow_nan=False))
    else:
        for key, value in row.items():
            print(f"{key:>20s}: {value}")
    return 0 if row["status"] == "ok" else 1


if __name__ == "__main__":
    from estimator.commandline import exit_now

    exit_now(main())   # a run writes no file: skip the teardown of numba, SciPy, ... (~0.3 s)
