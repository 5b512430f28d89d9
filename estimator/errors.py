"""The estimator's error classes. Every message names the field, the index and the value."""


class EstimatorError(ValueError):
    """Bad input to, or an impossible request of, the estimator."""


class SurveyError(EstimatorError):
    """A survey (in memory or on disk) violates the documented format."""
