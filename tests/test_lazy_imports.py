"""Start-up stays light: ``import estimator`` and ``import icesim`` (lazy package faces, PEP 562,
:mod:`estimator.lazy`), a configuration or a scenario, and a command's ``--help`` load none of the
heavy libraries; numba, SciPy and trimesh load only when a fit or a simulation uses them.

Each case runs in a fresh interpreter (this process has long imported everything) and reports
which of the heavy modules ``sys.modules`` then holds.
"""

import json
import subprocess
import sys

import pytest

HEAVY = ("numba", "llvmlite", "scipy", "scipy.sparse", "trimesh", "shapely", "xarray", "pandas",
         "matplotlib", "dask", "tqdm", "numpy")

CASES = {
    "import estimator, icesim": "import estimator, icesim",
    "the survey contract": "import estimator.io",
    "a method preset": "from estimator import method_preset; method_preset('full')",
    "a scenario as TOML": "from icesim import load; load('paper').with_overrides({}).to_toml()",
    "python -m estimator --help": "run('estimator', '--help')",
    "python -m icesim --help": "run('icesim', '--help')",
    "python -m experiments.run --help": "run('experiments.run', '--help')",
    "python -m experiments.run --version": "run('experiments.run', '--version')",
}

PRELUDE = """
import contextlib, importlib, io, json, sys
def run(module, *argv):  # the command's main(argv), as python -m module runs it
    command = importlib.import_module(module if "." in module else module + ".__main__")
    with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
        command.main(list(argv))
"""


def loaded(code: str) -> list[str]:
    report = f"print(json.dumps(sorted(m for m in {HEAVY!r} if m in sys.modules)))"
    proc = subprocess.run([sys.executable, "-c", f"{PRELUDE}\n{code}\n{report}"], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("code", CASES.values(), ids=CASES.keys())
def test_start_up_loads_no_heavy_library(code):
    assert loaded(code) == []


def test_the_check_sees_a_heavy_import():
    # the same check on a fit's module: it must report numba and scipy.sparse, or it proves nothing
    assert {"numba", "scipy.sparse", "numpy"} <= set(loaded("import estimator.fit"))
    assert {"trimesh", "numpy"} <= set(loaded("import icesim.simulate"))
