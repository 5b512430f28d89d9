"""The realism study's outputs: the summary table (CSV + Markdown), one figure per axis, the
sensitivity overview, and ``findings.md`` of statements computed from the runs.

Every figure shows an axis's metric (``PlannedPoint.metric``): the map RMS after the best rigid
alignment of the DVL soundings (``rms_warp_m``, metres), or for a multibeam axis with map metrics the
multibeam map's point-to-keel RMS (``map_rms_m``, metres): the median over the seeds, with the
interquartile range as error bars, one colour per method
(:func:`experiments.sweep_plots.method_colours`), one line style per series. Matplotlib Agg.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from experiments.realism_axes import Axis, PlannedPoint
from experiments.study_runs import FLOOR
from experiments.sweep_plots import method_colours

EXTRA_METRICS = ("rms_warp_m", "map_rms_m", "loop_gap_rms_m", "loop_gap_p2p_rms_m", "heading_rmse_deg")
COLUMNS = ("axis", "group", "series", "point", "x", "case", "method", "status", "n_runs", "n_ok",
           "metric", "median", "q25", "q75", *(f"median_{m}" for m in EXTRA_METRICS), "note")
LABELS = {"rms_warp_m": "map RMS after rigid alignment (m)",
          "map_rms_m": "multibeam map RMS to the true keel (m)"}
LINESTYLES = ("-", "--", ":", "-.")
NOTABLE = 1.25   # a point whose median is 25 % above the axis's base point is named in the findings


def _median(vals: Sequence[float]) -> float:
    return float(np.median(vals)) if len(vals) else float("nan")


def _ok_values(rows: Sequence[Mapping[str, Any]], key: str) -> list[float]:
    out = []
    for row in rows:
        value = row.get(key)
        if row.get("status") == "ok" and isinstance(value, int | float) and math.isfinite(value):
            out.append(float(value))
    return out


def summarise(points: Sequence[PlannedPoint], axes: Sequence[Axis], methods: Sequence[str],
              rows_by: Mapping[tuple[str, str], Sequence[Mapping[str, Any]]],
              skipped_methods: Mapping[str, Sequence[str]]) -> list[dict[str, Any]]:
    """One summary row per (point, method). ``rows_by[(case, method)]``: that case's run rows;
    ``skipped_methods[axis]``: the methods not run on that axis (it cannot change their fit)."""
    groups = {a.name: a.group for a in axes}
    out = []
    for p in points:
        for method in methods:
            row: dict[str, Any] = {"axis": p.axis, "group": groups[p.axis], "series": p.series,
                                   "point": p.label, "x": p.x, "case": p.case, "method": method,
                                   "is_base": p.is_base, "n_runs": 0, "n_ok": 0, "metric": p.metric,
                                   "note": ""}
            if p.case is None:
                row.update(status="unavailable", note=p.reason)
            elif method in skipped_methods.get(p.axis, ()):
                row.update(status="not affected", note="the method's fit does not use the multibeam")
            else:
                runs = rows_by.get((p.case, method), [])
                vals = _ok_values(runs, p.metric)
                row.update(status="ok" if vals else ("failed" if runs else "no runs"), n_runs=len(runs),
                           n_ok=len(vals))
                if vals:
                    row["median"] = _median(vals)
                    row["q25"] = float(np.percentile(vals, 25))
                    row["q75"] = float(np.percentile(vals, 75))
                for key in EXTRA_METRICS:
                    extra = _ok_values(runs, key)
                    if extra:
                        row[f"median_{key}"] = _median(extra)
                errors = sorted({r.get("error", "") for r in runs if r.get("status") != "ok"})
                if errors:
                    row["note"] = "; ".join(errors)[:300]
            out.append(row)
    return out


def write_csv(summary: Sequence[Mapping[str, Any]], path: Path) -> None:
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS, extrasaction="ignore")
        writer.writeheader()
        for row in summary:
            writer.writerow({k: ("" if row.get(k) is None else row.get(k, "")) for k in COLUMNS})


def _cell(row: Mapping[str, Any]) -> str:
    if row["status"] != "ok":
        return row["status"]
    return f"{row['median']:.3f} [{row['q25']:.3f}, {row['q75']:.3f}]"


def markdown(summary: Sequence[Mapping[str, Any]], axes: Sequence[Axis], methods: Sequence[str],
             header: str) -> str:
    """Per axis, one table: a row per (series, point), a column per method, median [IQR] in m."""
    lines = [header, ""]
    for axis in axes:
        rows = [r for r in summary if r["axis"] == axis.name]
        if not rows:
            continue
        lines += [f"## {axis.title}", "", f"Median [IQR] of `{rows[0]['metric']}` over the seeds.", ""]
        if axis.note:
            lines += [axis.note, ""]
        if all(r["status"] == "unavailable" for r in rows):
            lines += [f"Not measured: {rows[0]['note']}", ""]
            continue
        lines += ["| series | point | " + " | ".join(methods) + " |",
                  "|---|---|" + "---|" * len(methods)]
        keys = list(dict.fromkeys((r["series"], r["point"], r["case"]) for r in rows))
        for series, point, case in keys:
            cells = {r["method"]: r for r in rows
                     if (r["series"], r["point"], r["case"]) == (series, point, case)}
            base = " (base)" if any(c["is_base"] for c in cells.values()) else ""
            lines.append(f"| {series or '-'} | {point}{base} | "
                         + " | ".join(_cell(cells[m]) if m in cells else "" for m in methods) + " |")
        lines.append("")
    return "\n".join(lines)


def _series_rows(summary, axis: Axis, series: str, method: str) -> list[Mapping[str, Any]]:
    return [r for r in summary if r["axis"] == axis.name and r["series"] == series
            and r["method"] == method and r["status"] == "ok"]


def write_figures(summary: Sequence[Mapping[str, Any]], axes: Sequence[Axis], methods: Sequence[str],
                  out: Path) -> list[Path]:
    """One PNG per axis with at least one measured point, and ``sensitivity.png``; their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = method_colours(list(methods))
    files = []
    for axis in axes:
        rows = [r for r in summary if r["axis"] == axis.name and r["status"] == "ok"]
        if not rows:
            continue
        labels = list(dict.fromkeys(r["point"] for r in summary if r["axis"] == axis.name
                                    and r["status"] != "unavailable"))
        is_numeric = all(r["x"] is not None for r in rows)
        fig, ax = plt.subplots(figsize=(6.4, 4.2), layout="constrained")
        for i, (series, _) in enumerate(axis.series):
            for method in methods:
                pts = _series_rows(summary, axis, series, method)
                if not pts:
                    continue
                xs = np.array([p["x"] if is_numeric else labels.index(p["point"]) for p in pts], float)
                med = np.array([p["median"] for p in pts])
                err = np.array([[m - p["q25"] for m, p in zip(med, pts, strict=True)],
                                [p["q75"] - m for m, p in zip(med, pts, strict=True)]])
                name = method + (f", {series}" if series else "")
                ax.errorbar(xs, med, yerr=np.clip(err, 0.0, None), color=colours[method], capsize=3,
                            linestyle=LINESTYLES[i % len(LINESTYLES)], marker="o", label=name)
        base_x = [r["x"] if is_numeric else labels.index(r["point"]) for r in rows if r["is_base"]]
        if base_x:
            ax.axvline(base_x[0], color="0.6", linestyle=":", linewidth=1.0, label="base scenario")
        if not is_numeric:
            ax.set_xticks(range(len(labels)), labels, rotation=15 if len(labels) > 3 else 0)
        ax.set_yscale("log")
        ax.set_xlabel(axis.title)
        metric = rows[0]["metric"]
        ax.set_ylabel(LABELS.get(metric, metric))
        ax.set_title(f"{axis.group}: {axis.name}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
        path = out / f"fig-{axis.name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        files.append(path)
    ratios = sensitivities(summary, axes, methods)
    if ratios:
        names = list(dict.fromkeys(a for a, _, _ in ratios))
        fig, ax = plt.subplots(figsize=(6.4, 0.35 * len(names) * max(1, len(methods)) / 2 + 1.5),
                               layout="constrained")
        width = 0.8 / max(1, len(methods))
        for j, method in enumerate(methods):
            ys = [names.index(a) + (j - (len(methods) - 1) / 2) * width for a, m, _ in ratios if m == method]
            vals = [r for _, m, r in ratios if m == method]
            ax.barh(ys, vals, height=width, color=colours[method], label=method)
        ax.axvline(1.0, color="0.3", linewidth=0.8)
        ax.set_yticks(range(len(names)), names)
        ax.invert_yaxis()   # the first axis of the table on top
        ax.set_xscale("log")
        ax.set_xlabel("worst / best median map RMS along the axis")
        ax.set_title("sensitivity of each method to each axis")
        ax.legend(fontsize=7)
        path = out / "sensitivity.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        files.append(path)
    return files


def _reference(pts: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
    """The base point of a series, else its first point."""
    return next((p for p in pts if p["is_base"]), pts[0])


def sensitivities(summary, axes: Sequence[Axis], methods: Sequence[str]) -> list[tuple[str, str, float]]:
    """(axis, method, worst median / best median) over the first series of every axis with two or
    more measured points: how much the axis moves the method's map error, whichever end is worse."""
    out = []
    for axis in axes:
        for method in methods:
            pts = _series_rows(summary, axis, axis.series[0][0], method)
            if len(pts) >= 2:
                meds = [p["median"] for p in pts]
                out.append((axis.name, method, max(meds) / min(meds)))
    return out


def findings(summary: Sequence[Mapping[str, Any]], axes: Sequence[Axis], methods: Sequence[str],
             context: Mapping[str, Any]) -> str:
    """``findings.md``: measured statements, every number computed from ``summary``."""
    lines = ["# Realism study: findings", "",
             f"Base scenario `{context['base']}`, seeds {context['seeds']}, methods "
             + ", ".join(f"`{m}`" for m in methods) + f"; {context['n_ok']} of {context['n_runs']} runs ok. "
             "Each number is a median over the seeds of the axis's metric: `rms_warp_m` (m, the DVL "
             "soundings after the best rigid 2-D alignment) unless the axis names `map_rms_m` (the "
             "multibeam map's RMS distance to the true keel).", ""]
    if context.get("missing_methods"):
        lines += ["Methods not available in this code (left out): "
                  + ", ".join(f"`{m}`" for m in context["missing_methods"]) + ".", ""]
    base = {r["method"]: r for r in summary if r["case"] == "base" and r["status"] == "ok"}
    if base:
        med = {m: r["median"] for m, r in base.items()}
        order = sorted(med, key=med.get)
        lines += ["## The base scenario", "",
                  "- median map RMS: " + ", ".join(f"`{m}` {med[m]:.3f} m" for m in order)
                  + f"; best `{order[0]}`, worst `{order[-1]}` ({med[order[-1]] / med[order[0]]:.1f} x).", ""]
    lines += ["## Axis by axis", ""]
    for axis in axes:
        measured = [r for r in summary if r["axis"] == axis.name and r["status"] == "ok"]
        unaffected = sorted({r["method"] for r in summary if r["axis"] == axis.name
                             and r["status"] == "not affected"})
        if not measured and not unaffected:
            continue
        metric = next(r["metric"] for r in summary if r["axis"] == axis.name)
        lines.append(f"### {axis.name}: {axis.title} (on `{metric}`)")
        if measured and len({(r["series"], r["point"]) for r in measured}) < 2:
            lines += [f"- one point measured ({measured[0]['point']}); the others are unavailable.", ""]
            continue
        for series, _ in axis.series:
            for method in methods:
                pts = _series_rows(summary, axis, series, method)
                if len(pts) < 2:
                    continue
                ref = _reference(pts)
                worst = max(pts, key=lambda p: p["median"])
                best = min(pts, key=lambda p: p["median"])
                tag = f" ({series})" if series else ""
                text = (f"- `{method}`{tag}: {pts[0]['median']:.3f} m at "
                        f"{pts[0]['point']} → {pts[-1]['median']:.3f} m at {pts[-1]['point']}; "
                        f"worst {worst['median']:.3f} m at {worst['point']}, best "
                        f"{best['median']:.3f} m at {best['point']} "
                        f"(worst / {'base' if ref['is_base'] else 'first'} = "
                        f"{worst['median'] / ref['median']:.2f})")
                notable = [p["point"] for p in pts
                           if p["median"] > NOTABLE * ref["median"]]
                if notable:
                    text += f"; more than {NOTABLE:g} x the reference at: {', '.join(notable)}"
                lines.append(text + ".")
        for series, _ in axis.series:
            winners = []
            for label in dict.fromkeys(r["point"] for r in measured if r["series"] == series):
                cells = [r for r in measured if r["series"] == series and r["point"] == label
                         and not r["method"].endswith(FLOOR)]    # a floor is not a method
                if len(cells) >= 2:
                    winners.append((label, min(cells, key=lambda r: r["median"])["method"]))
            if winners and len({w for _, w in winners}) > 1:
                lines.append(f"- the best method changes along the axis{f' ({series})' if series else ''}: "
                             + ", ".join(f"{label}: `{w}`" for label, w in winners) + ".")
            elif winners:
                lines.append(f"- best method at every point{f' ({series})' if series else ''}: "
                             f"`{winners[0][1]}`.")
        if unaffected:
            lines.append("- not run (the fit does not use the multibeam, so the axis cannot change it): "
                         + ", ".join(f"`{m}`" for m in unaffected) + ".")
        lines.append("")
    ranked = sorted(sensitivities(summary, axes, methods), key=lambda t: -t[2])
    if ranked:
        lines += ["## What hurts most", ""]
        for method in methods:
            mine = [(a, r) for a, m, r in ranked if m == method]
            if mine:
                lines.append(f"- `{method}`: " + ", ".join(f"{a} x{r:.2f}" for a, r in mine[:5])
                             + " (worst / best median map RMS along the axis).")
        lines.append("")
    unavailable = [r for r in summary if r["status"] == "unavailable"]
    if unavailable:
        lines += ["## Not measured: points the scenario schema rejects (keys or values not in this code)", ""]
        seen = {}
        for r in unavailable:
            seen.setdefault(r["axis"], (r["point"], r["note"]))
        for name, (point, note) in seen.items():
            count = len({(r["series"], r["point"]) for r in unavailable if r["axis"] == name})
            lines.append(f"- {name}: {count} point(s), e.g. {point}: {note}")
        lines.append("")
    failed = [r for r in summary if r["status"] in ("ok", "failed") and r["note"]]
    if failed:
        lines += ["## Failed runs", ""]
        for r in failed:
            where = " ".join(filter(None, (r["axis"], r["series"], r["point"])))
            lines.append(f"- {where}, `{r['method']}`: "
                         f"{r['n_runs'] - r['n_ok']} of {r['n_runs']} failed: {r['note']}")
        lines.append("")
    return "\n".join(lines)


def floor_findings(summary: Sequence[Mapping[str, Any]], axes: Sequence[Axis], methods: Sequence[str],
                   max_ratio: float) -> str:
    """The findings' section on the known-heading floor: per method, its median / its floor's median
    (the column ``"<method> floor"``) at every point where both were measured, and the points
    where the ratio exceeds ``max_ratio``."""
    from experiments.study_runs import floor_label

    names = {a.name for a in axes}
    lines = ["## Against the known-heading floor", "",
             f"Each method's median / the median of its own fit with the true heading given, at every point "
             f"where both ran; the points above {max_ratio:g} are named.", ""]
    floors = {(r["axis"], r["series"], r["point"], r["method"]): r for r in summary
              if r["status"] == "ok" and r["axis"] in names}
    for method in methods:
        ratios = []
        for r in summary:
            floor = floors.get((r["axis"], r["series"], r["point"], floor_label(method)))
            if r["method"] == method and r["status"] == "ok" and floor is not None and floor["median"] > 0:
                ratios.append((" ".join(filter(None, (r["axis"], r["series"], r["point"]))),
                               r["median"] / floor["median"]))
        if not ratios:
            lines.append(f"- `{method}`: no point with its floor measured.")
            continue
        over = [(where, q) for where, q in ratios if q > max_ratio]
        worst = max(ratios, key=lambda t: t[1])
        text = (f"- `{method}`: {len(ratios) - len(over)} of {len(ratios)} points within {max_ratio:g} × its "
                f"floor; worst {worst[1]:.2f} at {worst[0]}")
        if over:
            text += "; above: " + ", ".join(f"{where} ({q:.2f})" for where, q in over)
        lines.append(text + ".")
    lines.append("")
    return "\n".join(lines)
