"""Localise a returning vehicle on the map it built, while the iceberg keeps drifting (issue 22).

    from estimator.localize import localize
    result = localize("fit/", return_survey, prior_origin_ned_m=(n, e))   # fit/: python -m estimator's --out

From the map (the Estimate's soundings in its iceberg frame b and their σ's,
:mod:`estimator.localize.map_field`) and a return survey (a standard Survey: the vehicle's own
INS/DVL navigation and its DVL ranges, :mod:`estimator.localize.steps`), a particle filter
(:mod:`estimator.localize.particles`, its compiled kernels :mod:`estimator.localize.kernels`)
estimates the vehicle's pose in b over time, the iceberg's heading and the position of b's origin
in NED, each with its σ, from a coarse prior (b's origin within ``prior_radius_m`` of a sighting,
any heading); it reports multimodality and a lost map (:mod:`estimator.localize.result`). The
command line: ``python -m estimator.localize MAP_DIR RETURN_SURVEY.nc --out DIR``.
"""

from estimator.lazy import lazy_face

_LAZY = {
    "LocalizeConfig": "estimator.localize.particles",
    "Localization": "estimator.localize.result",
    "MapField": "estimator.localize.map_field",
    "localize": "estimator.localize.run",
    "return_steps": "estimator.localize.steps",
}

__all__ = sorted(_LAZY)

__getattr__, __dir__ = lazy_face(__name__, _LAZY)
