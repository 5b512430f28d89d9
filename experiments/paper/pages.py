"""One survey, fitted by several methods and drawn as Figs. 1–7 (the report's figure pages).

:func:`load_case` simulates a preset and fits each method; :func:`draw_all` lays out the seven
figures of :data:`FIGURES` and writes them as PNGs, returning the numbers the captions quote.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from experiments.paper.plots import (
    new_figure,
    plot_fig1_trajectory,
    plot_fig2_nav_error,
    plot_fig3_position_fit,
    plot_fig4_velocity_fit,
    save_png,
)
from experiments.paper.plots_map import plot_fig5_map, plot_fig6_loop_closure, plot_fig7_side_detail

# figure number → (file name, title)
FIGURES: dict[int, tuple[str, str]] = {
    1: ("fig1_trajectory.png", "Circumnavigation in NED"),
    2: ("fig2_nav_error.png", "Magnitude of the navigation error"),
    3: ("fig3_position_fit.png", "Least-squares fit of the inertial positions of surface points"),
    4: ("fig4_velocity_fit.png", "Least-squares fit of the inertial velocities of surface points"),
    5: ("fig5_map.png", "Estimated iceberg-frame soundings against the true shape"),
    6: ("fig6_loop_closure.png", "Detail at loop closure"),
    7: ("fig7_side_detail.png", "Detail along one side: extended method vs baseline"),
}


@dataclass
class Case:
    """One simulated survey, its truth and the estimates of several methods."""

    scenario: str
    seed: int
    survey: Any
    truth: Any
    estimates: dict[str, Any] = field(default_factory=dict)


def load_case(scenario: str = "paper", seed: int = 0, methods: Sequence[str] = ("paper", "baseline")) -> Case:
    """Simulate (multibeam off, as in experiments.run, so the DVL and nav records are the same
    bytes as in the seed table; through run_one's simulation cache, so that a seed table run in
    this process simulates it once) and fit each method."""
    from estimator import fit, method_preset
    from experiments.run import simulated
    from icesim.scenario import load

    sc = load(scenario).with_overrides({"multibeam.enabled": False})
    survey, truth = simulated((sc.to_toml(), seed))
    return Case(scenario, seed, survey, truth, {m: fit(survey, method_preset(m)) for m in methods})


def draw_all(case: Case, out_dir: Path) -> dict[int, dict[str, Any]]:
    """Draw Figs. 1–7 of ``case`` into ``out_dir``. Returns per-figure numbers for the captions."""
    out_dir.mkdir(parents=True, exist_ok=True)
    info: dict[int, dict[str, Any]] = {}
    paper = case.estimates["paper"]
    others = {m: e for m, e in case.estimates.items() if m == "baseline"}

    fig = new_figure((6.5, 6.5))
    plot_fig1_trajectory(fig.add_subplot(), case.survey, case.truth)
    save_png(fig, out_dir / FIGURES[1][0])

    fig = new_figure((7.5, 4.0))
    info[2] = plot_fig2_nav_error(fig.add_subplot(), case.survey, case.truth)
    save_png(fig, out_dir / FIGURES[2][0])

    fig = new_figure((7.5, 7.0))
    gs = fig.add_gridspec(2, 1, height_ratios=[2.0, 1])
    ax = fig.add_subplot(gs[0])
    info[3] = plot_fig3_position_fit(
        ax, case.survey, paper, ax_resid=fig.add_subplot(gs[1], sharex=ax), others=others, truth=case.truth
    )
    save_png(fig, out_dir / FIGURES[3][0])

    fig = new_figure((7.5, 6.5))
    ax = fig.add_subplot(2, 1, 1)
    info[4] = plot_fig4_velocity_fit(
        ax, case.survey, paper, ax_east=fig.add_subplot(2, 1, 2, sharex=ax), others=others, truth=case.truth
    )
    save_png(fig, out_dir / FIGURES[4][0])

    fig = new_figure((7.0, 7.0))
    info[5] = {"rms_m": plot_fig5_map(fig.add_subplot(), paper, case.truth)}
    save_png(fig, out_dir / FIGURES[5][0])

    fig = new_figure((11.0, 7.0))
    info[6] = plot_fig6_loop_closure(
        fig.add_subplot(1, 2, 1), paper, case.truth, ax_zoom=fig.add_subplot(1, 2, 2)
    )
    save_png(fig, out_dir / FIGURES[6][0])

    fig = new_figure((7.5, 9.0))
    gs = fig.add_gridspec(2, 1, height_ratios=[2.6, 1])
    info[7] = plot_fig7_side_detail(
        fig.add_subplot(gs[0]), case.estimates, case.truth, ax_err=fig.add_subplot(gs[1])
    )
    save_png(fig, out_dir / FIGURES[7][0])
    return info
