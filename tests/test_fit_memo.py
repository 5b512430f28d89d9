"""The parts of prepare() a fit's passes share (estimator.fit_memo) and the first fit's one-time
costs paid at import (estimator.preload): the same results, built fewer times."""

import subprocess
import sys

import numpy as np
import pytest

from benchmarks.problems import make_survey
from estimator import fit, fit_memo, method_preset
from estimator import observations as observations_mod
from estimator.fit import prepare
from estimator.pairs import sources

NOISY = make_survey(nav_error_m=5.0, vel_error_m_s=0.01, dvl_vel_noise_m_s=0.01, seed=3, dvl_rate_hz=1.0)
FIELDS = ("sounding_b_m", "position_control_m", "heading_control_rad", "pairs", "vehicle_pos_b_m")


def _counting(monkeypatch, module, name):
    calls = []
    original = getattr(module, name)

    def counted(*args, **kwargs):
        calls.append(1)
        return original(*args, **kwargs)

    monkeypatch.setattr(module, name, counted)
    return calls


@pytest.fixture(scope="module")
def matched():
    return fit(NOISY.survey, "matched")


def test_the_passes_of_one_fit_build_the_observations_and_the_rate_search_once(monkeypatch, matched):
    obs_calls = _counting(monkeypatch, fit_memo, "build_observations")
    rate_calls = _counting(monkeypatch, sources, "constant_rate_from_track")
    est = fit(NOISY.survey, "matched")
    # matched: a first fit and two variance-component passes, each one prepare()
    assert method_preset("matched").weights.variance_iterations == 2
    assert len(obs_calls) == 1
    assert len(rate_calls) == 1
    for name in FIELDS:   # and the fit is the one of the module's fixture, bit for bit
        assert np.array_equal(getattr(est, name), getattr(matched, name)), name


def test_sharing_changes_no_bit_of_the_fit(monkeypatch, matched):
    # every part built afresh for every pass, as before the memo: the same estimate, bit for bit
    monkeypatch.setattr(fit_memo, "memoised", lambda key, build, *alive: build())
    obs_calls = _counting(monkeypatch, fit_memo, "build_observations")
    est = fit(NOISY.survey, "matched")
    assert len(obs_calls) == 3
    for name in FIELDS:
        assert np.array_equal(getattr(est, name), getattr(matched, name)), name
    assert est.costs == matched.costs
    assert est.diagnostics["sigmas"] == matched.diagnostics["sigmas"]


def test_nothing_is_kept_outside_a_fit_nor_after_it():
    config = method_preset("paper")
    a, b = prepare(NOISY.survey, config), prepare(NOISY.survey, config)
    assert a.obs is not b.obs and a.loop is not b.loop
    assert not fit_memo.active()
    fit(NOISY.survey, "paper")
    assert not fit_memo.active()
    with fit_memo.fit_scope():
        c, d = prepare(NOISY.survey, config), prepare(NOISY.survey, config)
        assert c.obs is d.obs and c.loop is d.loop
        assert c.search is not d.search and c.search.integrator is d.search.integrator
        # another sounding interval: other observations
        e = prepare(NOISY.survey, config.replace(sounding_interval_s=2 * config.sounding_interval_s))
        assert e.obs is not c.obs and e.obs.n < c.obs.n
    assert not fit_memo.active()


def test_a_failed_pair_search_fails_every_pass(monkeypatch):
    # without pairs and with A4 an objective the error is raised again, not remembered as a success
    def fail(*args, **kwargs):
        raise observations_mod.EstimatorError("no loop-closure pairs found: test")

    monkeypatch.setattr(fit_memo, "find_pairs", fail)
    config = method_preset("paper")
    with fit_memo.fit_scope():
        for _ in range(2):
            with pytest.raises(observations_mod.EstimatorError, match="test"):
                prepare(NOISY.survey, config)
        free = config.replace(objectives=tuple(o for o in config.objectives if o != "A4"))
        prepared = prepare(NOISY.survey, free)
        assert prepared.loop is None and "no loop closure" in prepared.warnings[0]


def test_the_first_fit_of_a_process_compiles_and_imports_nothing():
    # the first fit loads no kernel from numba's cache and imports no module: estimator.preload did
    code = """
import sys
from benchmarks.problems import make_survey
from estimator.fit import fit
from numba.core.dispatcher import Dispatcher
survey = make_survey(seed=1).survey
before = set(sys.modules)
compiled = Dispatcher._compile_for_args
calls = []
Dispatcher._compile_for_args = lambda self, *a, **k: (calls.append(self.py_func.__name__),
                                                      compiled(self, *a, **k))[1]
fit(survey, "paper")
print(sorted(set(sys.modules) - before), calls)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[] []"
