"""The report of :mod:`benchmarks.user_path`: medians, ranges, paired ratios, the results check and
PASS/FAIL against issue 19's targets, as Markdown. Pure functions of the run data (no timing here)."""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable

import numpy as np

from benchmarks.user_path_child import STAGE_FUNCTIONS, STAGE_TITLES, STAGES

# (figure key, what, limit): issue 19's targets, checked on this tree's medians
TARGETS = (
    ("fit/paper/paper/warm", "`paper` warm fit (paper survey, n ≈ 1 250)", 0.05, "s"),
    ("fit/paper/paper/fresh", "`paper` fresh-process fit", 0.10, "s"),
    ("fit/paper/matched/warm", "`matched` warm fit", 0.08, "s"),
    ("fit/paper/matched/fresh", "`matched` fresh-process fit", 0.15, "s"),
    ("fit/paper/full/warm", "`full` warm fit, end to end (n ≈ 12 500)", 0.40, "s"),
    ("fit/paper/full/fresh", "`full` fresh-process fit, end to end", 0.60, "s"),
    ("auto/paper", "`auto` / `full` on paper (fresh fits)", 2.0, "×"),
    ("auto/typical", "`auto` / `full` on typical (fresh fits)", 2.0, "×"),
    ("simulate/off", "simulate `paper` without multibeam", 0.5, "s"),
    ("simulate/on", "simulate `paper` with its multibeam", 2.0, "s"),
    ("run/wall", "whole `experiments.run` for `paper` (wall, start-up included)", 1.5, "s"),
    ("sweep/wall", "the README's quick sweep (wall)", 8.0, "s"),
    ("rss/full", "peak RSS of `full` with its covariance (process)", 600.0, "MB"),
    ("scaling/time", "`full` time against n, log–log exponent", 1.1, ""),
    ("scaling/memory", "`full` memory against n, log–log exponent", 1.1, ""),
)
MAP_TOL_M = 1e-9        # the results rule: map within 1e-9 m ...
COV_TOL_REL = 1e-9      # ... and covariance blocks within 1e-9 relative


# ---- statistics ------------------------------------------------------------------------------------
def values(runs: list[dict], get: Callable[[dict], float | None]) -> list[float]:
    out = []
    for run in runs:
        try:
            v = get(run)
        except (KeyError, IndexError, TypeError):
            v = None
        if v is not None and math.isfinite(v):
            out.append(float(v))
    return out


def summary(vals: list[float]) -> dict | None:
    if not vals:
        return None
    return {"median": statistics.median(vals), "min": min(vals), "max": max(vals), "n": len(vals)}


def paired_ratio(this: list[dict], base: list[dict], get) -> dict | None:
    """The median of the ratios this/base pair by pair (pairs where either failed are left out)."""
    ratios = []
    for a, b in zip(this, base, strict=False):
        va, vb = values([a], get), values([b], get)
        if va and vb and vb[0] > 0:
            ratios.append(va[0] / vb[0])
    return summary(ratios)


def exponent(ns: list[float], ys: list[float]) -> float:
    """The log–log least-squares slope of ``ys`` against ``ns`` (nan with fewer than two sizes)."""
    if len(ns) < 2 or min(ns) <= 0 or min(ys) <= 0:
        return math.nan
    return float(np.polyfit(np.log(ns), np.log(ys), 1)[0])


def number(x: float, unit: str) -> str:
    if unit == "MB":
        return f"{x:.0f}"
    if unit == "s" and abs(x) < 5e-4:
        return "0.000"
    return f"{x:.3g}"


def fmt(s: dict | None, unit: str = "s") -> str:
    """``median unit [min–max]`` (the range left out for one value)."""
    if s is None:
        return "—"
    text = f"{number(s['median'], unit)} {unit}".strip()
    if s["n"] > 1:
        text += f" [{number(s['min'], unit)}–{number(s['max'], unit)}]"
    return text


def fmt_ratio(s: dict | None) -> str:
    return "—" if s is None else f"{s['median']:.2f}× [{s['min']:.2f}–{s['max']:.2f}]"


def cells(runs: dict, get, unit: str = "s") -> str:
    """"this | base | this/base" for a figure of paired runs."""
    this, base = runs["this"], runs["base"]
    return (f"{fmt(summary(values(this, get)), unit)} | {fmt(summary(values(base, get)), unit)} | "
            f"{fmt_ratio(paired_ratio(this, base, get))}")


def both(runs: dict, get) -> dict:
    return {"this": summary(values(runs["this"], get)), "base": summary(values(runs["base"], get)),
            "ratio": paired_ratio(runs["this"], runs["base"], get)}


def fit_get(index: int, field: str = "seconds", stage: str | None = None):
    def get(run):
        fit = run["result"]["fits"][index]
        return fit["stages"][stage] if stage else fit[field]
    return get


# ---- the results check ---------------------------------------------------------------------------
def max_abs(a: np.ndarray, b: np.ndarray) -> float:
    if a.shape != b.shape:
        return math.inf
    return float(np.max(np.abs(a - b))) if a.size else 0.0


def compare_results(entry: dict) -> list[dict]:
    """Per method: rms_warp_m of both trees, the largest difference of the soundings (m), of the
    covariance blocks (relative to the largest entry of the block array) and of any metric."""
    rows = []
    sides = {}
    for label in ("this", "base"):
        proc = entry[label]["proc"]
        result = proc.get("result") or {}
        try:
            arrays = dict(np.load(entry[label]["npz"]))
        except OSError:
            arrays = {}
        sides[label] = (result.get("rows") or {}, arrays, proc.get("stderr"))
    for method in entry["methods"]:
        (rows_a, aa, ea), (rows_b, ab, eb) = sides["this"], sides["base"]
        ra, rb = rows_a.get(method), rows_b.get(method)
        row = {"method": method, "status": "ok"}
        if ra is None or rb is None or "error" in ra or "error" in rb:
            why_a, why_b = (ra or {}).get("error") or ea or "ok", (rb or {}).get("error") or eb or "ok"
            row["status"] = f"failed: this {why_a}; base {why_b}"
            row["identical"] = (ra is not None and rb is not None and ra.get("error") == rb.get("error"))
            rows.append(row)
            continue
        ma, mb = ra["metrics"], rb["metrics"]
        row["rms_this"], row["rms_base"] = ma.get("rms_warp_m"), mb.get("rms_warp_m")
        diffs = {k: abs(ma[k] - mb[k]) for k in set(ma) & set(mb)
                 if not (math.isnan(ma[k]) and math.isnan(mb[k]))}
        worst = max(diffs, key=lambda k: diffs[k]) if diffs else None
        row["metric_worst"] = None if worst is None else (worst, diffs[worst])
        row["sounding_m"] = max_abs(aa[f"{method}/sounding_b_m"], ab[f"{method}/sounding_b_m"])
        rel = []
        for name in ("sounding_cov_b_m2", "sounding_shape_cov_b_m2"):
            key = f"{method}/{name}"
            if (key in aa) != (key in ab):
                rel.append(math.inf)
            elif key in aa:
                scale = float(np.max(np.abs(ab[key]))) or 1.0
                rel.append(max_abs(aa[key], ab[key]) / scale)
        row["cov_rel"] = max(rel) if rel else None
        row["identical"] = row["sounding_m"] <= MAP_TOL_M and (row["cov_rel"] or 0.0) <= COV_TOL_REL \
            and set(ma) == set(mb)
        rows.append(row)
    return rows


# ---- the report ----------------------------------------------------------------------------------
def figures(data: dict) -> dict:
    """Figure key → {"this": summary, "base": summary, "ratio": paired ratio}."""
    out = {}
    for case in data.get("fits", []):
        runs = case["runs"]
        for index, when in enumerate(("fresh", "warm")[:case["fits"]]):
            get = fit_get(index)
            out[f"fit/{case['scenario']}/{case['method']}/{when}"] = both(runs, get)
        if case["method"] == "full" and case["scenario"] == "paper":
            get = lambda run: run["peak_rss_mb"]    # noqa: E731 - the process's own peak (wait4)
            out["rss/full"] = both(runs, get)
    for scenario in ("paper", "typical"):
        auto, full = out.get(f"fit/{scenario}/auto/fresh"), out.get(f"fit/{scenario}/full/fresh")
        if auto and full:
            out[f"auto/{scenario}"] = {
                side: (None if not (auto[side] and full[side]) else
                       {"median": auto[side]["median"] / full[side]["median"], "min": math.nan,
                        "max": math.nan, "n": 1}) for side in ("this", "base")}
    for case in data.get("simulate", []):
        get = lambda run: run["result"]["seconds"]    # noqa: E731
        out[f"simulate/{'on' if case['multibeam'] else 'off'}"] = both(case["runs"], get)
    for name in ("run", "sweep"):
        if name in data:
            get = lambda run: run["wall_s"] if run["rc"] == 0 else None    # noqa: E731
            out[f"{name}/wall"] = both(data[name]["runs"], get)
    scaling = scaling_rows(data, "this")
    if len(scaling) >= 2:
        ns = [r["n"] for r in scaling]
        for key, field in (("scaling/time", "warm_s"), ("scaling/memory", "fit_mb")):
            ys = [r[field]["median"] if r[field] else math.nan for r in scaling]
            ok = all(math.isfinite(y) for y in ys)
            value = exponent(ns, ys) if ok else math.nan
            out[key] = {"this": {"median": value, "min": math.nan, "max": math.nan, "n": 1}, "base": None}
    return out


def scaling_rows(data: dict, side: str) -> list[dict]:
    rows = []
    for case in data.get("scaling", []):
        if case["side"] != side:
            continue
        runs = case["runs"]
        ok = [r for r in runs if r.get("result")]
        fit_mb = summary(values(runs, lambda r: r["peak_rss_mb"] - r["result"]["rss_before_fit_mb"]))
        rows.append({"rate_hz": case["rate_hz"], "n": ok[0]["result"]["n"] if ok else case["n_dvl"],
                     "fresh_s": summary(values(runs, fit_get(0))),
                     "warm_s": summary(values(runs, fit_get(1))), "fit_mb": fit_mb,
                     "peak_mb": summary(values(runs, lambda r: r["peak_rss_mb"]))})
    return rows


def verdict(value: float | None, limit: float) -> str:
    if value is None or not math.isfinite(value):
        return "n/a"
    return "PASS" if value <= limit else "FAIL"


def targets_table(fig: dict) -> list[str]:
    lines = ["| target | limit | this tree | base tree | this/base | verdict |",
             "|---|---:|---:|---:|---:|:---:|"]
    for key, what, limit, unit in TARGETS:
        f = fig.get(key)
        if f is None:
            continue
        this = f["this"]["median"] if f["this"] else None
        bound = f"≤ {limit:g} {unit}".strip()
        lines.append(f"| {what} | {bound} | {fmt(f['this'], unit)} | {fmt(f.get('base'), unit)} | "
                     f"{fmt_ratio(f.get('ratio'))} | {verdict(this, limit)} |")
    return lines


def render(data: dict) -> str:
    fig = figures(data)
    head = ["# The user's path: issue 19's targets, this tree against the base tree", ""]
    for side in data["sides"]:
        head.append(f"- **{side['label']}**: `{side['root']}` at {side['commit'] or '?'}"
                    + (" (with uncommitted changes)" if side["dirty"] else ""))
    load = ", ".join(f"{a:.2f}" for a in data.get("load_before", ())) + " → " + \
        ", ".join(f"{a:.2f}" for a in data.get("load_after", ()))
    head += [f"- {data.get('date_utc', '')}; {data['runs']} pair(s) of fresh processes per figure, this and "
             f"base alternating; load average (1, 5, 15 min) {load}; {data.get('total_s', 0):.0f} s in all"
             + ("; **--quick** smoke run" if data.get("quick") else ""),
             "- Figures: median [min–max] of the runs; ratio: the median [min–max] of the pairs' "
             "ratios this/base (below 1: this tree is faster).", "", "## Targets", ""]
    return "\n".join(head + targets_table(fig) + [""] + sections(data, fig)) + "\n"


def sections(data: dict, fig: dict) -> list[str]:
    out = []
    if data.get("fits"):
        out += fits_section(data, fig)
    if data.get("simulate"):
        out += simulate_section(data)
    if "run" in data:
        out += run_section(data, fig)
    if "sweep" in data:
        out += sweep_section(data, fig)
    if data.get("scaling"):
        out += scaling_section(data, fig)
    if data.get("results") or "sweep" in data:
        out += results_section(data)
    return out


def fits_section(data: dict, fig: dict) -> list[str]:
    out = ["## (a) Fits as `python -m estimator` runs them: the first in a fresh process, the second warm",
           "",
           "The survey read from a file that each tree simulated (multibeam off); the heap pad set first, "
           "as the command line does. Peak RSS: the whole process (wait4).", "",
           "| survey | method | n | fit | this tree | base tree | this/base |",
           "|---|---|---:|---|---:|---:|---:|"]
    for case in data["fits"]:
        ok = [r for r in case["runs"]["this"] + case["runs"]["base"] if r.get("result")]
        n = ok[0]["result"]["n"] if ok else "?"
        label = f"{case['scenario']} seed {case['seed']}"
        if not case["surveys_identical"]:
            label += " (surveys DIFFER)"
        for index, when in enumerate(("fresh", "warm")[:case["fits"]]):
            out.append(f"| {label} | `{case['method']}` | {n} | {when} | "
                       f"{cells(case['runs'], fit_get(index))} |")
        out.append(f"| {label} | `{case['method']}` | {n} | peak RSS | "
                   f"{cells(case['runs'], lambda run: run['peak_rss_mb'], 'MB')} |")
    failed = [(case["method"], side, r.get("stderr", "")[-300:]) for case in data["fits"]
              for side in ("this", "base") for r in case["runs"][side] if not r.get("result")]
    for method, side, err in failed[:6]:
        last = err.strip().splitlines()[-1] if err.strip() else "?"
        out.append(f"\n- failed: `{method}` in the {side} tree: `{last}`")
    out += ["", "## (b) Stage breakdown (exclusive seconds, medians of the runs)", "",
            "Wrapped in the subprocess: " + ", ".join(f"{STAGE_TITLES[s]}" for s in STAGES) + ". Calls: "
            "`_fit` = fits (variance passes and pilot fits), `outer_search` = outer searches.", ""]
    for side in ("this", "base"):
        seen = {name for case in data["fits"] for r in case["runs"][side] if r.get("result")
                for name in r["result"]["wrapped"]}
        missing = [f"{m}.{f}" for _, m, f in STAGE_FUNCTIONS if f"{m}.{f}" not in seen]
        if seen and missing:
            out.append(f"Not wrapped in the {side} tree (absent, or not loaded by `import estimator.fit`): "
                       + ", ".join(f"`{name}`" for name in missing) + ".\n")
    for case in data["fits"]:
        whens = ("fresh", "warm")[:case["fits"]]
        cols = [f"{side} {when}" for when in whens for side in ("this", "base")]
        out += [f"**`{case['method']}` on {case['scenario']} seed {case['seed']}**", "",
                "| stage | " + " | ".join(cols) + " |", "|---|" + "---:|" * len(cols)]
        for stage in STAGES:
            row = []
            for index, _ in enumerate(whens):
                for side in ("this", "base"):
                    s = summary(values(case["runs"][side], fit_get(index, stage=stage)))
                    row.append("—" if s is None else f"{s['median']:.3f}")
            out.append(f"| {STAGE_TITLES[stage]} | " + " | ".join(row) + " |")
        for call in ("estimator.fit._fit", "estimator.fit.outer_search"):
            row = []
            for index, _ in enumerate(whens):
                for side in ("this", "base"):
                    s = summary(values(case["runs"][side],
                                       lambda r, i=index, c=call: r["result"]["fits"][i]["calls"].get(c)))
                    row.append("—" if s is None else f"{s['median']:g}")
            out.append(f"| calls of `{call.rsplit('.', 1)[1]}` | " + " | ".join(row) + " |")
        out.append("")
    return out


def simulate_section(data: dict) -> list[str]:
    out = ["## (c) Simulation of `paper` seed 7 (`simulate_timed`, after the imports)", "",
           "| multibeam | stage | this tree | base tree | this/base |", "|---|---|---:|---:|---:|"]
    for case in data["simulate"]:
        runs = case["runs"]
        ok = [r["result"] for r in runs["this"] + runs["base"] if r.get("result")]
        stages = list(ok[0]["stages"]) if ok else []
        mb = "on" if case["multibeam"] else "off"
        for stage in [*stages, "total"]:
            get = (lambda r: r["result"]["seconds"]) if stage == "total" else \
                (lambda r, s=stage: r["result"]["stages"][s])
            out.append(f"| {mb} | {stage} | {cells(runs, get)} |")
        digests = {side: {r["result"]["digest"] + r["result"]["truth_digest"]
                          for r in runs[side] if r.get("result")} for side in ("this", "base")}
        same = len(digests["this"] | digests["base"]) == 1
        out.append(f"| {mb} | survey and truth identical (every array, both trees, every run) | "
                   f"{'yes' if same else 'NO'} | | |")
    return [*out, ""]


def run_section(data: dict, fig: dict) -> list[str]:
    runs = data["run"]["runs"]
    out = ["## (d) A whole `python -m experiments.run` (wall, start-up included)", "",
           "`python " + " ".join(data["run"]["argv"]) + "`", "",
           "| figure | this tree | base tree | this/base |", "|---|---:|---:|---:|",
           f"| wall | {cells(runs, lambda r: r['wall_s'] if r['rc'] == 0 else None)} |"]
    for name in ("simulate_seconds", "fit_seconds"):
        out.append(f"| its {name} | {cells(runs, lambda r, n=name: (r.get('row') or {}).get(n))} |")
    out.append(f"| peak RSS | {cells(runs, lambda r: r['peak_rss_mb'], 'MB')} |")
    return [*out, ""]


def sweep_section(data: dict, fig: dict) -> list[str]:
    runs = data["sweep"]["runs"]
    bad = sum(r["rc"] != 0 for side in ("this", "base") for r in runs[side])
    return ["## (e) The README's quick sweep (`python -m experiments.sweep` in an empty folder)", "",
            "| figure | this tree | base tree | this/base |", "|---|---:|---:|---:|",
            f"| wall | {cells(runs, lambda r: r['wall_s'] if r['rc'] == 0 else None)} |",
            f"| peak RSS (largest process) | {cells(runs, lambda r: r['peak_rss_mb'], 'MB')} |",
            *([f"\n{bad} sweep run(s) exited non-zero."] if bad else []), ""]


def scaling_section(data: dict, fig: dict) -> list[str]:
    out = ["## (g) `full` (with its covariance) against n: the paper survey, DVL rate raised", "",
           "Fit memory: the process's peak RSS less its peak before the first fit.", "",
           "| tree | DVL rate (Hz) | n | fresh fit | warm fit | fit memory | peak RSS |",
           "|---|---:|---:|---:|---:|---:|---:|"]
    for side in ("this", "base"):
        for r in scaling_rows(data, side):
            out.append(f"| {side} | {r['rate_hz']:g} | {r['n']} | {fmt(r['fresh_s'])} | {fmt(r['warm_s'])} | "
                       f"{fmt(r['fit_mb'], 'MB')} | {fmt(r['peak_mb'], 'MB')} |")
    for side in ("this", "base"):
        rows = scaling_rows(data, side)
        if len(rows) >= 2 and all(r["warm_s"] and r["fit_mb"] for r in rows):
            ns = [r["n"] for r in rows]
            t_exp = exponent(ns, [r["warm_s"]["median"] for r in rows])
            m_exp = exponent(ns, [r["fit_mb"]["median"] for r in rows])
            out.append(f"\nlog–log exponents ({side}, warm fits): time {t_exp:.2f}, memory {m_exp:.2f}")
    return [*out, ""]


def results_section(data: dict) -> list[str]:
    out = ["## (h) The results check: the same presets and seeds in both trees", "",
           f"Identical: soundings within {MAP_TOL_M:g} m, covariance blocks within {COV_TOL_REL:g} of the "
           "largest entry, the same metrics.", "",
           "| survey | method | rms_warp_m this | rms_warp_m base | max Δ soundings (m) | max rel Δ cov | "
           "largest Δ of a metric | identical |", "|---|---|---:|---:|---:|---:|---|:---:|"]
    for entry in data.get("results", []):
        for row in entry["compare"]:
            label = f"{entry['scenario']} seed {entry['seed']}"
            if row["status"] != "ok":
                out.append(f"| {label} | `{row['method']}` | {row['status'][:120]} | | | | | "
                           f"{'yes' if row['identical'] else 'NO'} |")
                continue
            worst = row["metric_worst"]
            cov = "—" if row["cov_rel"] is None else f"{row['cov_rel']:.1e}"
            out.append(f"| {label} | `{row['method']}` | {row['rms_this']:.6f} | {row['rms_base']:.6f} | "
                       f"{row['sounding_m']:.1e} | {cov} | "
                       f"{'none' if worst is None or worst[1] == 0 else f'{worst[0]} {worst[1]:.1e}'} | "
                       f"{'yes' if row['identical'] else 'NO'} |")
    if "sweep" in data:
        tables = data["sweep"]["tables"]
        if {"this", "base"} <= set(tables):
            a, b = tables["this"].splitlines(), tables["base"].splitlines()
            diff = [(i + 1, x, y) for i, (x, y) in enumerate(zip(a, b, strict=False)) if x != y]
            same = not diff and len(a) == len(b)
            out += ["", f"Quick sweep `summary.md`, as text: {'identical' if same else 'DIFFERENT'} "
                    f"({len(a)} lines this, {len(b)} base)."]
            out += [f"- line {i}: this `{x}` / base `{y}`" for i, x, y in diff[:5]]
        else:
            missing = ", ".join(sorted({"this", "base"} - set(tables)))
            out += ["", f"Quick sweep `summary.md`: missing in {missing}"]
    return [*out, ""]
