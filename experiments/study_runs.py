"""What the acceptance studies share (:mod:`experiments.rotation_study`, :mod:`experiments.unseen`):
each method's run beside its known-heading floor, run and stored as the sweep runs and stores.

A *cell* is one world (a scenario and its overrides) × one method label × the seeds. A label is a
method preset (``paper``) or its floor (``paper floor``: the same spec with ``known_heading``
true, i.e. the method's own inner solve on the true heading, :func:`experiments.run.run_one`).
Every spec is one run of :func:`experiments.run.run_one` through the sweep's executor
(:func:`experiments.sweep_exec.run_all`) and is stored exactly as the sweep stores it
(:mod:`experiments.sweep_store`: ``OUT/runs/<key>.json``, the key a hash of the spec and the code
version, written atomically; ``resume`` skips the keys whose file exists). So a study can be
resumed after a crash, and a summary reads the run files back by spec.

Statistics (:func:`cell_stats`): a failed run gave no map, so it counts as an infinite error; the
median of a cell is then finite only while fewer than half of its seeds failed. A run whose
*simulation* failed (no survey exists: e.g. the DVL found no ice within its range on that seed's
outline; its row has no ``simulate_seconds``) says nothing about the method: it is left out and
counted as ``n_no_survey``. A missing run (not computed yet) is left out and counted.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

FLOOR = " floor"      # a floor's label: "<method> floor"
METRIC = "rms_warp_m"


def floor_label(method: str) -> str:
    return f"{method}{FLOOR}"


def floor_spec(spec: Mapping[str, Any]) -> dict[str, Any]:
    """The known-heading floor of a method's spec: the same run with the true heading given."""
    return dict(spec) | {"known_heading": True}


def floor_methods(methods: Sequence[str], floor: str) -> dict[str, str | None]:
    """Per method, the method whose floor is its reference: ``floor = "own"`` each its own,
    ``"none"`` none, otherwise the named method's floor for every method."""
    if floor == "own":
        return {m: m for m in methods}
    if floor == "none":
        return dict.fromkeys(methods)
    return dict.fromkeys(methods, floor)


def identity(spec: Mapping[str, Any]) -> str:
    """The spec's canonical text, as the sweep matches records (``known_heading`` false is the
    default and is left out, so a method's spec reads as the sweep wrote it)."""
    from experiments.sweep_grid import spec_identity

    spec = dict(spec)
    if not spec.get("known_heading", False):
        spec.pop("known_heading", None)
    spec.pop("scenario_toml", None)
    return spec_identity(spec)


def execute(out: Path, specs: Sequence[Mapping[str, Any]], *, tool: str, arguments: Mapping[str, Any],
            workers: int | None = None, scheduler: str | None = None, resume: bool = False,
            on_start: Callable[[int, int], None] | None = None,
            progress: Callable[[], None] | None = None) -> dict[str, Any]:
    """Run every spec whose run file is missing (all of them without ``resume``), each written by
    :func:`experiments.sweep_store.write_run` as it finishes; write ``OUT/manifest.json`` (the
    tool, its arguments, the code version, the environment). Returns the manifest."""
    from experiments import sweep_exec, sweep_store
    from experiments.run import SharedSurveys
    from experiments.sweep import run_in_worker

    version = sweep_store.code_version()
    texts: dict[str, str] = {}
    keyed: dict[str, Mapping[str, Any]] = {}
    for spec in specs:
        keyed.setdefault(sweep_store.run_key(sweep_store.with_scenario_text(spec, texts), version), spec)
    done = sweep_store.finished_keys(out) if resume else set()
    todo = [(key, spec) for key, spec in keyed.items() if key not in done]
    out.mkdir(parents=True, exist_ok=True)
    manifest: dict[str, Any] = {"tool": tool, "arguments": dict(arguments), "code_version": version,
                                **sweep_store.environment(), "started_at": sweep_store.now(),
                                "total_runs": len(keyed), "skipped": len(keyed) - len(todo)}
    sweep_store.write_manifest(out, manifest)
    if on_start is not None:
        on_start(len(keyed), len(keyed) - len(todo))

    def on_done(key: str, row: Mapping[str, Any], wall_seconds: float | None) -> None:
        sweep_store.write_run(out, key, version, keyed[key], row, wall_seconds)
        if progress is not None:
            progress()

    shipped = [(key, sweep_store.with_scenario_text(spec, texts)) for key, spec in todo]
    where = sweep_exec.run_all(shipped, on_done, run_fn=run_in_worker, workers=workers,
                               scheduler=scheduler, version=version, surveys=SharedSurveys)
    manifest.update({"finished_at": sweep_store.now(), "computed": len(todo), "execution": where})
    sweep_store.write_manifest(out, manifest)
    return manifest


def load(out: Path) -> dict[str, Mapping[str, Any]]:
    """The rows of the run files in ``out``, by spec identity (:func:`identity`). Where several code
    versions ran one spec, the current version's row wins, else the one read last."""
    from experiments import sweep_store

    version = sweep_store.code_version()
    records = sorted(sweep_store.load_runs(out), key=lambda r: r.get("code_version") == version)
    return {identity(r["spec"]): r["row"] for r in records}


def cell_rows(rows: Mapping[str, Mapping[str, Any]], specs: Iterable[Mapping[str, Any]]
              ) -> tuple[list[Mapping[str, Any]], int]:
    """The rows of ``specs`` that have run, and how many have not."""
    found, missing = [], 0
    for spec in specs:
        row = rows.get(identity(spec))
        if row is None:
            missing += 1
        else:
            found.append(row)
    return found, missing


def _value(row: Mapping[str, Any], key: str) -> float:
    value = row.get(key)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return math.nan
    return float(value)


def cell_stats(rows: Sequence[Mapping[str, Any]], missing: int = 0, metric: str = METRIC,
               extras: Sequence[str] = ()) -> dict[str, Any]:
    """Median and quartiles of ``metric`` over a cell's rows, a failed run (status not ok, or no
    finite metric) counting as +inf and a run whose simulation failed left out; the messages of
    both by count; the medians of ``extras`` over the ok runs (NaN when none has it)."""
    no_survey = [r for r in rows if r.get("status") != "ok" and math.isnan(_value(r, "simulate_seconds"))]
    rows = [r for r in rows if not any(r is x for x in no_survey)]
    vals = [(_value(r, metric) if r.get("status") == "ok" else math.nan) for r in rows]
    failed = [r for r, v in zip(rows, vals, strict=True) if math.isnan(v)]
    errors = Counter(str(r.get("error") or f"no finite {metric}") for r in failed)
    x = np.array([math.inf if math.isnan(v) else v for v in vals])
    out: dict[str, Any] = {"n": len(rows), "n_ok": len(rows) - len(failed), "n_failed": len(failed),
                           "n_missing": missing, "n_no_survey": len(no_survey),
                           "errors": dict(errors.most_common()),
                           "no_survey_errors": dict(Counter(str(r.get("error")) for r in no_survey))}
    # quartiles by order statistics ("lower"/"higher"): interpolating towards an inf gives NaN
    out["median"] = float(np.median(x)) if x.size else math.nan
    out["q25"] = float(np.percentile(x, 25, method="lower")) if x.size else math.nan
    out["q75"] = float(np.percentile(x, 75, method="higher")) if x.size else math.nan
    ok = [r for r, v in zip(rows, vals, strict=True) if not math.isnan(v)]
    for key in extras:
        vals_k = [v for v in (_value(r, key) for r in ok) if not math.isnan(v)]
        out[f"median_{key}"] = float(np.median(vals_k)) if vals_k else math.nan
    return out


def ratio(a: float, b: float) -> float:
    """a / b; NaN when either is NaN or b is not > 0, inf when only a is infinite."""
    if math.isnan(a) or math.isnan(b) or b <= 0 or math.isinf(b):
        return math.nan
    return a / b


def fmt(value: Any, digits: int = 3) -> str:
    """A table cell: ``0.548`` (``digits`` decimals below 10), ``12.3``, ``188``, ``2.5e+04``; ``inf``
    (more than half the runs failed), ``–`` (no value)."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if isinstance(value, float) and math.isinf(value):
        return "inf"
    if isinstance(value, float):
        size = abs(value)
        if size >= 1e4 or 0 < size < 1e-3:
            return f"{value:.2e}"
        return f"{value:.0f}" if size >= 100 else f"{value:.1f}" if size >= 10 else f"{value:.{digits}f}"
    return str(value)


def cell_text(stats: Mapping[str, Any]) -> str:
    """``median [q25–q75] n=ok/runs`` of :func:`cell_stats`, or ``not run`` when no run has."""
    if not stats["n"]:
        return "no survey" if stats.get("n_no_survey") else f"not run (0/{stats['n_missing']})"
    return (f"{fmt(stats['median'])} [{fmt(stats['q25'])}–{fmt(stats['q75'])}] "
            f"n={stats['n_ok']}/{stats['n'] + stats['n_missing']}")


def errors_text(errors: Mapping[str, int], limit: int = 160) -> str:
    """The failures' messages, most frequent first, each with its count, cut to ``limit`` chars."""
    text = "; ".join(f"{n}× {msg}" for msg, n in errors.items())
    return text if len(text) <= limit else text[:limit - 1] + "…"


def split_methods(values: Sequence[str]) -> list[str]:
    """``--methods paper,matched`` or ``--methods paper matched``: the names, in order, once each."""
    out: list[str] = []
    for value in values:
        for name in value.split(","):
            name = name.strip()
            if name and name not in out:
                out.append(name)
    return out


def check_methods(methods: Sequence[str]) -> tuple[list[str], list[str]]:
    """(the methods the estimator has, the ones it has not), in the given order."""
    from estimator import list_methods

    known = list_methods()
    return [m for m in methods if m in known], [m for m in methods if m not in known]
