"""The scenario's checks: :class:`ScenarioError` and the validators the section dataclasses
(:mod:`icesim.sections`, :mod:`icesim.sensor_sections`) call in ``__post_init__``; each names the
bad key and its value.
"""

from __future__ import annotations

import math
from typing import Any


class ScenarioError(ValueError):
    """A scenario value or key is invalid. The message names the key and the value."""


def fail(key: str, value: Any, why: str) -> None:
    raise ScenarioError(f"scenario key '{key}' = {value!r}: {why}")


def check_positive(section: str, obj: Any, *names: str, allow_zero: bool = False) -> None:
    for name in names:
        value = getattr(obj, name)
        if not isinstance(value, int | float) or isinstance(value, bool) or not math.isfinite(value):
            fail(f"{section}.{name}", value, "must be a finite number")
        if value < 0 or (value == 0 and not allow_zero):
            fail(f"{section}.{name}", value, "must be >= 0" if allow_zero else "must be > 0")


def check_fraction(section: str, obj: Any, *names: str) -> None:
    check_positive(section, obj, *names, allow_zero=True)
    for name in names:
        if getattr(obj, name) >= 1:
            fail(f"{section}.{name}", getattr(obj, name), "must be a fraction in [0, 1)")


def check_range(section: str, obj: Any, name: str, *, allow_negative: bool = False) -> None:
    value = getattr(obj, name)
    if not isinstance(value, tuple) or len(value) != 2:
        fail(f"{section}.{name}", value, "must be a pair [lo, hi]")
    lo, hi = value
    for v in value:
        if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v):
            fail(f"{section}.{name}", list(value), "both bounds must be finite numbers")
    if not allow_negative and lo < 0:
        fail(f"{section}.{name}", list(value), "bounds must be >= 0")
    if lo > hi:
        fail(f"{section}.{name}", list(value), "lo > hi")


def check_bool(section: str, obj: Any, name: str) -> None:
    if not isinstance(getattr(obj, name), bool):
        fail(f"{section}.{name}", getattr(obj, name), "must be true or false")


def check_unit_interval(section: str, obj: Any, *names: str) -> None:
    check_positive(section, obj, *names, allow_zero=True)
    for name in names:
        if getattr(obj, name) > 1:
            fail(f"{section}.{name}", getattr(obj, name), "must be a fraction in [0, 1]")


def check_finite_number(key: str, value: Any) -> None:
    if not isinstance(value, int | float) or isinstance(value, bool) or not math.isfinite(value):
        fail(key, value, "must be a finite number")


def check_loops(vehicle: Any) -> None:
    """The several-loop keys of ``[vehicle]`` (:mod:`icesim.mission_loops`)."""
    check_positive("vehicle", vehicle, "surface_duration_s", allow_zero=True)
    check_bool("vehicle", vehicle, "surface_between_loops")
    loops, depths = vehicle.loops, vehicle.loop_depths_m
    if not isinstance(loops, int) or isinstance(loops, bool) or loops < 1:
        fail("vehicle.loops", loops, "must be an integer >= 1")
    if not isinstance(depths, tuple) or len(depths) not in (0, loops):
        fail("vehicle.loop_depths_m", depths, f"must be [] or {loops} depths (m), one per loop")
    for i, z in enumerate(depths):
        if not isinstance(z, int | float) or isinstance(z, bool) or not math.isfinite(z) or z <= 0:
            fail(f"vehicle.loop_depths_m[{i}]", z, "must be a finite depth > 0 (m)")
    if (loops > 1 or depths) and vehicle.varies:
        fail("vehicle.loops", loops, "several loops need a constant stand-off, depth and speed (every "
             "vehicle.*_range key [0, 0])")
