"""The checks of the fit configuration's fields (:mod:`estimator.config`): each failure raises a
:class:`ConfigError` naming the config, the field and the value."""

from __future__ import annotations

import math
from typing import Any

from estimator.errors import ConfigError

__all__ = ["ConfigError", "choice", "fail", "flag", "integer", "is_number", "objective_tuple", "positive"]


# ---- checks (each names the config, the field and the value) -----------------------------------
def fail(config: Any, name: str, why: str) -> None:
    raise ConfigError(type(config).__name__, name, getattr(config, name), why)


def is_number(value: Any) -> bool:
    try:
        return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    except OverflowError:  # an int too large for a float
        return False


def integer(config: Any, name: str, minimum: int) -> None:
    value = getattr(config, name)
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        fail(config, name, f"must be an integer >= {minimum}")


def positive(config: Any, name: str, optional: bool = False) -> None:
    value = getattr(config, name)
    if optional and value is None:
        return
    if not is_number(value) or not value > 0:
        fail(config, name, "must be None (derived from the survey) or a finite number > 0" if optional
              else "must be a finite number > 0")


def flag(config: Any, name: str) -> None:
    if not isinstance(getattr(config, name), bool):
        fail(config, name, "must be true or false")


def choice(config: Any, name: str, choices: tuple[str, ...]) -> None:
    value = getattr(config, name)
    if not isinstance(value, str) or value not in choices:
        fail(config, name, f"unknown option; expected one of {list(choices)}")


def objective_tuple(config: Any, name: str, allowed: tuple[str, ...], what: str) -> None:
    """Make a list (or one string) of objective names a tuple, and check its names."""
    value = getattr(config, name)
    if isinstance(value, str):
        value = (value,)
    if isinstance(value, list):
        value = tuple(value)
    object.__setattr__(config, name, value)
    if not isinstance(value, tuple):
        fail(config, name, "must be a list of objective names")
    for obj in value:
        if not isinstance(obj, str) or obj not in allowed:
            fail(config, name, f"unknown objective {obj!r}; {what} {allowed}")
    if len(set(value)) != len(value):
        fail(config, name, "must be a tuple without repeats")
