"""``localize(map, survey, prior)``: the map loaded, the survey cut into steps, filtered, summarised."""

from __future__ import annotations

from pathlib import Path

from estimator.errors import EstimatorError
from estimator.io import Survey
from estimator.localize.map_field import MapField
from estimator.localize.particles import LocalizeConfig, ParticleFilter
from estimator.localize.result import Localization, summarise
from estimator.localize.steps import return_steps


def load_map(source, **kwargs) -> MapField:
    """A :class:`MapField` from a map folder (``python -m estimator``'s ``--out``), an Estimate, or
    itself."""
    if isinstance(source, MapField):
        return source
    if isinstance(source, str | Path):
        return MapField.from_map_dir(source, **kwargs)
    if hasattr(source, "sounding_b_m"):
        return MapField.from_estimate(source, **kwargs)
    raise EstimatorError(f"map = {source!r} must be a map folder, an Estimate or a MapField")


def localize(map_source, survey: Survey, prior_origin_ned_m, config: LocalizeConfig | None = None, *,
             step_s: float = 1.0) -> Localization:
    """Localise the return ``survey``'s vehicle on the map (see :mod:`estimator.localize`).

    ``prior_origin_ned_m``: where the ship saw the iceberg, as the position (north, east; m, in the
    survey's NED frame) of the map's b origin (the A5 centre of its soundings: the middle of the
    iceberg at the mapped depth), trusted to ``config.prior_radius_m``; the heading is unknown.
    """
    if not isinstance(survey, Survey):
        raise EstimatorError(f"survey = {survey!r} must be an estimator.io.Survey")
    config = config or LocalizeConfig()
    field = load_map(map_source)
    steps = return_steps(survey, step_s)
    trace = ParticleFilter(field, steps, prior_origin_ned_m, config).run()
    return summarise(trace, steps, field, config, epoch_utc=survey.epoch_utc)


def prior_from_map(estimate, survey: Survey) -> tuple[float, float]:
    """A sighting from the map alone: b's origin at the map's last fitted time, carried on at the
    map's last velocity to the return survey's start (needs both epochs; NED frames shared)."""
    from datetime import datetime

    if estimate.epoch_utc is None or survey.epoch_utc is None:
        raise EstimatorError("the prior needs --prior NORTH EAST: the map's or the survey's epoch_utc is "
                             f"unknown (map {estimate.epoch_utc!r}, survey {survey.epoch_utc!r})")

    def instant(text: str) -> datetime:
        return datetime.fromisoformat(text.replace("Z", "+00:00"))

    t_end = float(estimate.position_knots_s[-1])
    ahead = (instant(survey.epoch_utc) - instant(estimate.epoch_utc)).total_seconds() - t_end
    if ahead < 0:
        raise EstimatorError(f"the survey starts {-ahead:.0f} s before the map's end (epochs "
                             f"{survey.epoch_utc} and {estimate.epoch_utc}): not a return")
    pos = estimate.position_ned_m(t_end)[0] + estimate.velocity_ned_m_s(t_end)[0] * ahead
    return float(pos[0]), float(pos[1])
