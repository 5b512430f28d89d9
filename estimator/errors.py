"""The estimator's error classes. Every message names the field, the index and the value."""


class EstimatorError(ValueError):
    """Bad input to, or an impossible request of, the estimator."""


class SurveyError(EstimatorError):
    """A survey (in memory or on disk) violates the documented format."""


class ConfigError(EstimatorError):
    """A config field has a bad value. ``owner.field = value: why``; the message names all four."""

    def __init__(self, owner: str, field: str, value, why: str) -> None:
        super().__init__(f"{owner}.{field} = {value!r}: {why}")
        self.owner, self.field, self.value, self.why = owner, field, value, why
