"""icesim: a simulated world of drifting icebergs and an AUV's sensors.

``simulate(scenario, seed) -> (Survey, Truth)``; see :mod:`icesim.simulate` for the random
streams and :mod:`icesim.scenario` for the configuration. The heavy parts (trimesh, shapely,
xarray) are imported on first use, so ``python -m icesim --help`` stays quick.
"""

import sys
import types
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


class _Package(types.ModuleType):
    """The package module. ``icesim.simulate`` is the function: importing the submodule of that
    name (``from icesim.simulate import streams``) would otherwise rebind the package attribute to
    the submodule, and a later ``from icesim import simulate`` would get a module. The submodule
    stays importable through ``sys.modules``."""

    def __setattr__(self, name: str, value: Any) -> None:
        if name in _LAZY and isinstance(value, types.ModuleType) and value.__name__ == _LAZY[name]:
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'icesim' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
