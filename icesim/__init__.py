"""icesim: a simulated world of drifting icebergs and an AUV's sensors.

``simulate(scenario, seed) -> (Survey, Truth)``; see :mod:`icesim.simulate` for the random
streams and :mod:`icesim.scenario` for the configuration. The heavy parts (trimesh, shapely,
xarray) are imported on first use, so ``python -m icesim --help`` stays quick.
"""

from typing import Any

from icesim.scenario import Scenario, ScenarioError, list_presets, load, preset

_LAZY = {
    "simulate": "icesim.simulate",
    "Survey": "icesim.survey",
    "Truth": "icesim.survey",
    "read_survey": "icesim.survey",
    "read_truth": "icesim.survey",
    "truth_path_for": "icesim.survey",
    "write_survey": "icesim.survey",
    "write_truth": "icesim.survey",
}

__all__ = [
    "Scenario",
    "ScenarioError",
    "Survey",
    "Truth",
    "list_presets",
    "load",
    "preset",
    "read_survey",
    "read_truth",
    "simulate",
    "truth_path_for",
    "write_survey",
    "write_truth",
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'icesim' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
