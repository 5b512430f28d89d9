"""The start-up's stand-ins give SciPy's numbers bit for bit: ``icesim.lti`` (``scipy.signal``'s
``cont2discrete`` and first-order ``lfilter``), ``estimator.savgol`` (``scipy.signal.savgol_filter``),
the χ quantile of ``estimator.ping_robust.threshold`` (``scipy.stats.chi2.isf``) and
``estimator.robust.mad_scale`` (``scipy.stats.median_abs_deviation``). Each is compared with
``array_equal`` (not a tolerance) on drawn inputs; a simulation and a fit load neither
``scipy.signal`` nor ``scipy.stats``; and ``experiments.run``'s command, which runs with the cyclic
garbage collector off, hands it back as it found it."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import scipy.signal
import scipy.stats
from hypothesis import given
from hypothesis import strategies as st

from estimator.errors import EstimatorError
from estimator.ping_robust import threshold
from estimator.robust import mad_scale
from estimator.savgol import savgol_coeffs, savgol_filter
from icesim import lti

seeds = st.integers(0, 2**32 - 1)


@given(seeds, st.integers(1, 2000), st.integers(1, 3), st.floats(1e-4, 8.0), st.booleans())
def test_lfilter_is_scipys(seed, n, k, dt_over_tau, with_state):
    rng = np.random.default_rng(seed)
    a = math.exp(-dt_over_tau)
    x = rng.standard_normal((n, k)) * 10.0 ** rng.uniform(-3, 3)
    if with_state:   # the second-order current's smoothing pole, started from a state
        zi = rng.standard_normal((1, k))
        y, zf = lti.lfilter([1.0 - a], [1.0, -a], x, axis=0, zi=zi)
        y_ref, zf_ref = scipy.signal.lfilter([1.0 - a], [1.0, -a], x, axis=0, zi=zi)
        assert zf.shape == zf_ref.shape and np.array_equal(zf, zf_ref)
    else:            # the Ornstein–Uhlenbeck recursion
        y, y_ref = lti.lfilter([1.0], [1.0, -a], x, axis=0), scipy.signal.lfilter([1.0], [1.0, -a], x, axis=0)
    assert np.array_equal(y, y_ref)
    along = rng.standard_normal((k, n))    # along the last axis (lfilter's default)
    assert np.array_equal(lti.lfilter([0.5], [2.0, -a], along), scipy.signal.lfilter([0.5], [2.0, -a], along))


@given(seeds, st.integers(1, 4), st.integers(1, 3), st.floats(1e-2, 10.0))
def test_cont2discrete_is_scipys(seed, m, p, dt):
    rng = np.random.default_rng(seed)
    a, b = rng.standard_normal((m, m)) * 10.0 ** rng.uniform(-4, 0), rng.standard_normal((m, p))
    system = (a, b, np.eye(m), np.zeros((m, p)))
    ours = lti.cont2discrete(system, dt, method="zoh")
    ref = scipy.signal.cont2discrete(system, dt, method="zoh")
    assert all(np.array_equal(u, v) for u, v in zip(ours[:4], ref[:4], strict=True)) and ours[4] == ref[4]


def test_lti_refuses_what_it_does_not_implement():
    with pytest.raises(ValueError, match="only 'zoh'"):
        lti.cont2discrete((np.eye(2), np.ones((2, 1)), np.eye(2), np.zeros((2, 1))), 1.0, method="bilinear")
    with pytest.raises(ValueError, match="b has 2 and a has 2"):
        lti.lfilter([1.0, 0.5], [1.0, -0.5], np.ones(5))
    with pytest.raises(ValueError, match="zi has 3 values: expected 2 "):
        lti.lfilter([1.0], [1.0, -0.5], np.ones((5, 2)), axis=0, zi=np.ones((1, 3)))


@given(seeds, st.integers(2, 41), st.integers(0, 5), st.integers(0, 400), st.integers(1, 3))
def test_savgol_filter_is_scipys(seed, window, order, extra, columns):
    order = min(order, window - 1)
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((window + extra, columns)) * 10.0 ** rng.uniform(-3, 3)
    assert np.array_equal(savgol_coeffs(window, order), scipy.signal.savgol_coeffs(window, order))
    ref = scipy.signal.savgol_filter(x, window, order, axis=0)
    assert np.array_equal(savgol_filter(x, window, order, axis=0), ref)
    assert np.array_equal(savgol_filter(x.T, window, order), scipy.signal.savgol_filter(x.T, window, order))


def test_savgol_filter_refuses_a_short_series():
    with pytest.raises(ValueError, match="window_length = 9 is more than the 5 samples"):
        savgol_filter(np.ones(5), 9, 3)
    with pytest.raises(ValueError, match="polyorder = 3 must be less than window_length = 3"):
        savgol_coeffs(3, 3)


@given(st.floats(1e-15, 0.999), st.integers(1, 6))
def test_threshold_is_the_chi_quantile_of_scipy_stats(p, dims):
    assert threshold(p, dims) == float(np.sqrt(scipy.stats.chi2.isf(p, dims)))


def test_threshold_still_names_a_bad_probability():
    with pytest.raises(EstimatorError, match=r"false_flag_probability = 1\.5"):
        threshold(1.5)


@given(seeds, st.integers(1, 300), st.booleans())
def test_mad_scale_is_scipys_normal_mad(seed, n, rounded):
    rng = np.random.default_rng(seed)
    z = rng.standard_normal(n) * 10.0 ** rng.uniform(-6, 6)
    z = np.round(z, 1) if rounded else z      # ties and zero MADs
    ref = max(float(scipy.stats.median_abs_deviation(z, scale="normal")), 1e-12)
    assert mad_scale(z) == ref
    assert mad_scale(z.reshape(-1, 1)) == ref


def test_a_simulation_and_a_fit_load_neither_scipy_signal_nor_stats():
    code = """
import json, sys
from icesim import load, simulate
from estimator import fit
survey, _ = simulate(load("paper").with_overrides({"multibeam.enabled": False}), 3)
fit(survey, "paper")
print(json.dumps([m for m in ("scipy.signal", "scipy.stats") if m in sys.modules]))
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == []


@pytest.mark.parametrize("enabled", [True, False])
def test_the_run_command_gives_the_collector_back_as_it_found_it(enabled, capsys):
    import gc

    from experiments.run import main

    was = gc.isenabled()
    (gc.enable if enabled else gc.disable)()
    try:
        assert main(["--scenario", "no-such-scenario"]) == 2     # a usage error, reported and returned
        assert gc.isenabled() is enabled
    finally:
        (gc.enable if was else gc.disable)()
    assert "no-such-scenario" in capsys.readouterr().err
