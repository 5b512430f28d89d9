"""Estimation of iceberg motion for mapping by AUVs (Kimball & Rock), Survey → Estimate.

    from estimator import fit, read_survey
    est = fit(read_survey("survey.nc"), "paper")   # or "baseline", "matched", or a FitConfig

``estimator`` never imports the simulator: it sees only a :class:`~estimator.survey.Survey`.
"""

from estimator.config import FitConfig, list_methods, method_preset
from estimator.errors import EstimatorError, SurveyError
from estimator.estimate import Estimate, read_estimate
from estimator.fit import fit
from estimator.survey import Survey, read_survey, write_survey

__all__ = [
    "Estimate",
    "EstimatorError",
    "FitConfig",
    "Survey",
    "SurveyError",
    "fit",
    "list_methods",
    "method_preset",
    "read_estimate",
    "read_survey",
    "write_survey",
]
