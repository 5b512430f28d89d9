"""The localisation study's outputs: ``summary.csv``/``summary.md`` (one row per cell),
``acceptance.md`` (issue 22's acceptance per cell with a 200 m prior) and ``errors.png``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

CELL = ("scenario", "method", "prior_m", "hours", "length_m")


def _median(rows: list[dict], key: str) -> float:
    values = [r[key] for r in rows if r.get(key) is not None]
    return float(np.median(values)) if values else float("nan")


def cell_rows(rows: list[dict]) -> list[dict]:
    """One summary row per cell (CELL keys): counts and medians (after convergence)."""
    cells: dict[tuple, list[dict]] = {}
    for r in rows:
        cells.setdefault(tuple(r[k] for k in CELL), []).append(r)
    out = []
    for key, rs in sorted(cells.items(), key=lambda kv: tuple(str(v) for v in kv[0])):
        status = [r["status"] for r in rs]
        conv = [r for r in rs if r["status"] == "converged"]
        within = sum(1 for r in conv
                     if r.get("converge_distance_m") is not None and r["converge_distance_m"] <= 500)
        out.append({
            **dict(zip(CELL, key, strict=True)), "runs": len(rs), "converged": len(conv),
            "multimodal": status.count("multimodal"), "lost": status.count("lost"),
            "not_converged": status.count("not converged"), "failed": status.count("failed"),
            "confident_wrong": sum(1 for r in rs if r.get("confident_wrong")),
            "converged_within_500m": within,
            "pos_err_after_m": _median(conv, "pos_err_after_m"),
            "heading_err_after_deg": _median(conv, "heading_err_after_deg"),
            "rate_rel_err": _median(conv, "rate_rel_err"),
            "velocity_rel_err": _median(conv, "velocity_rel_err"),
            "converge_distance_m": _median(conv, "converge_distance_m"),
            "final_pos_err_sigmas": _median(conv, "final_pos_err_sigmas"),
            "map_rms_warp_m": _median(rs, "map_rms_warp_m"),
            "realtime_factor": _median(rs, "realtime_factor"),
        })
    return out


def _fmt(value) -> str:
    if isinstance(value, float):
        return "n/a" if not np.isfinite(value) else f"{value:.3g}"
    return str(value)


def markdown_table(rows: list[dict]) -> str:
    if not rows:
        return "(no runs)\n"
    keys = list(rows[0])
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(_fmt(r[k]) for k in keys) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def acceptance(cells: list[dict]) -> str:
    """Issue 22's acceptance per cell with a 200 m prior: PASS/FAIL per criterion."""
    lines = ["| cell | pos ≤ 2 m | heading ≤ 1° | rate ≤ 20 % | within 500 m | no confident wrong |",
             "|---|---|---|---|---|---|"]
    for c in cells:
        if c["prior_m"] != 200:
            continue
        ok = lambda flag: "PASS" if flag else "FAIL"  # noqa: E731
        lines.append(
            f"| {c['scenario']} {c['method']} {c['hours']:g} h ({c['converged']}/{c['runs']} converged) | "
            f"{ok(c['pos_err_after_m'] <= 2)} ({_fmt(c['pos_err_after_m'])} m) | "
            f"{ok(c['heading_err_after_deg'] <= 1)} ({_fmt(c['heading_err_after_deg'])}°) | "
            f"{ok(c['rate_rel_err'] <= 0.2)} ({_fmt(c['rate_rel_err'])}) | "
            f"{ok(c['converged_within_500m'] == c['converged'] and c['converged'] > 0)} "
            f"({c['converged_within_500m']}/{c['converged']}) | "
            f"{ok(c['confident_wrong'] == 0)} ({c['confident_wrong']}) |")
    return "\n".join(lines) + "\n"


def write_report(rows: list[dict], out: Path, command: str) -> None:
    import csv

    cells = cell_rows(rows)
    out.mkdir(parents=True, exist_ok=True)
    if cells:
        with open(out / "summary.csv", "w", newline="", encoding="utf-8") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(cells[0]))
            writer.writeheader()
            writer.writerows(cells)
    (out / "summary.md").write_text(
        f"# Localisation study: one row per cell\n\nmade by `{command}`\n\nmedians over the converged "
        "runs (errors after convergence; rates over the converged span), counts over all runs\n\n"
        + markdown_table(cells), encoding="utf-8")
    (out / "acceptance.md").write_text("# Issue 22's acceptance (prior 200 m, any heading)\n\n"
                                       + acceptance(cells), encoding="utf-8")
    _figure(rows, out / "errors.png")


def _figure(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cells: dict[str, list[dict]] = {}
    for r in rows:
        name = f"{r['scenario']}\n{r['method']}\n{r['prior_m']:g} m, {r['hours']:g} h"
        cells.setdefault(name, []).append(r)
    if not cells:
        return
    names = sorted(cells)
    fig, axes = plt.subplots(1, 2, figsize=(max(8, 2.2 * len(names)), 4.5), layout="constrained")
    for ax, key, label in ((axes[0], "pos_err_after_m", "vehicle position error in b after convergence, m"),
                           (axes[1], "heading_err_after_deg",
                            "iceberg heading error after convergence, deg")):
        data = [[r[key] for r in cells[n] if r.get(key) is not None] or [np.nan] for n in names]
        ax.boxplot(data, tick_labels=names)
        ax.set_yscale("log")
        ax.set_title(label, fontsize=9)
        ax.axhline(2.0 if key.startswith("pos") else 1.0, color="tab:red", ls="--", lw=1, label="acceptance")
        ax.legend(fontsize=8)
        ax.tick_params(axis="x", labelsize=7)
    fig.savefig(path, dpi=110)
    plt.close(fig)
