"""The survey states only datasheet σ's; the estimator's correlated-noise handling is measured, not read.

- Every stated (non-array) attribute of the nav, DVL and multibeam records, the loop-closure record,
  the mounting and the survey's attrs (but the seed) is the same for two seeds of one scenario, for
  every preset: a realised noise draw differs between seeds, a datasheet figure does not.
- A written survey file holds, as group attributes, only names on a datasheet allow-list, with the
  scenario's own values; ``noise_block_s`` (a simulator internal) is not among them.
- ``estimator.uncertainty.dvl_noise_correlation_s`` recovers the correlation time of white and of
  block-held noise under a smooth, larger error; the ``full`` method's inflation uses it and ignores
  any ``noise_block_s`` a survey states.
"""

from __future__ import annotations

import dataclasses
from functools import cache

import numpy as np
import pytest

from estimator import fit
from estimator.config import method_preset
from estimator.uncertainty import dvl_noise_correlation_s
from icesim import list_presets, preset, simulate, write_survey

# WP-D ("ins") makes the legacy nav model state its nominal INS error instead of the drawn amplitude
# (today nav.schuler_velocity_m_s / velocity_error_m_s are the draw after rescaling to the end error).
# Until that lands the nav rows fail; strict, so that the lead removes this flag at the merge.
NAV_STATES_A_DRAW = False

SEEDS = (0, 1)
IDENTITY = {"seed"}          # survey attrs that name the run, not the sensors


@cache
def _survey(name: str, seed: int):
    sc = preset(name)
    if name != "small":       # the multibeam's statement does not depend on the iceberg; keep it quick
        sc = sc.with_overrides({"multibeam.enabled": False})
    return simulate(sc, seed)


def _stated(record) -> dict:
    """The record's non-array fields (its stated values), arrays left out."""
    if record is None:
        return {}
    out = {}
    for f in dataclasses.fields(record):
        value = getattr(record, f.name)
        if isinstance(value, np.ndarray):
            continue
        out[f.name] = value
    return out


def _group(survey, group: str) -> dict:
    if group == "survey":
        return {k: v for k, v in survey.attrs.items() if k not in IDENTITY} | {"epoch_utc": survey.epoch_utc}
    if group == "mounting":
        m = survey.mounting          # each sensor's lever arm and angles (the installation sheet)
        mounts = {s.name: getattr(m, s.name) for s in dataclasses.fields(m)}
        return {f"{name}.{g.name}": np.asarray(getattr(mount, g.name)).tolist()
                for name, mount in mounts.items() for g in dataclasses.fields(mount)}
    return _stated(getattr(survey, group))


GROUPS = ("nav", "dvl", "multibeam", "loop_closure", "mounting", "survey")
CASES = [pytest.param(name, group, marks=pytest.mark.xfail(
             NAV_STATES_A_DRAW and group == "nav", strict=True,
             reason="legacy nav states its drawn Schuler amplitude (WP-D removes it)"))
         for name in list_presets() for group in GROUPS]


@pytest.mark.parametrize(("name", "group"), CASES)
def test_stated_values_do_not_depend_on_the_seed(name, group):
    a, b = (_group(_survey(name, seed)[0], group) for seed in SEEDS)
    assert a.keys() == b.keys()
    differ = {k: (a[k], b[k]) for k in a if a[k] != b[k]}
    assert not differ, f"{name}: {group} states a realised draw (seed {SEEDS[0]} vs {SEEDS[1]}): {differ}"


# Group attributes a datasheet (or the file layout) states. A new datasheet figure goes here, with
# its source; a value that differs per seed never does (see the test above).
ALLOWED = {
    "/": {"format", "format_version", "Conventions", "epoch_utc", "time_coverage_start",
          "time_coverage_end", "origin_lat_deg", "origin_lon_deg", "origin_height_m",
          "source", "scenario", "seed"},
    "nav": {"drift_fraction", "schuler_velocity_m_s", "velocity_error_m_s", "velocity_error_tau_s",
            # the INS grade's name and its datasheet heading accuracy and gyro bias (icesim/ins_grades.py)
            "ins_grade", "heading_sigma_rad", "heading_drift_rad_s",
            # the velocity error's Gauss–Markov order (the scenario's current model) and the aiding
            # DVL's datasheet scale-factor σ (icesim/ins_grades.py water_track_scale)
            "velocity_error_order", "velocity_scale_sigma",
            # the GPS receiver's stated fix σ (faults.gps_fix_sigma_m, not the drawn error)
            "gps_sigma_m"},
    "dvl": {"noise_model", "displacement_noise_fraction", "velocity_noise_m_s", "range_noise_m",
            "scale_factor_sigma"},
    "multibeam": {"range_noise_m"},
    "loop_closure": {"source"},
    "mounting": set(),
}
# the stated values that must equal the scenario's configured ones
FROM_SCENARIO = {"dvl": ("noise_model", "displacement_noise_fraction", "velocity_noise_m_s",
                         "range_noise_m", "scale_factor_sigma"),
                 "multibeam": ("range_noise_m",)}


@pytest.mark.parametrize("name", ["small", "paper-physical"])
def test_written_survey_states_only_datasheet_values(name, tmp_path):
    import netCDF4

    survey, truth = _survey(name, 0)
    path = write_survey(survey, tmp_path / "s.nc")
    sc = preset(name)
    found = {}
    with netCDF4.Dataset(path) as ds:
        found["/"] = {k: ds.getncattr(k) for k in ds.ncattrs()}
        for group, g in ds.groups.items():
            found[group] = {k: g.getncattr(k) for k in g.ncattrs()}
    for group, attrs in found.items():
        extra = set(attrs) - ALLOWED.get(group, set())
        assert not extra, f"{name}: /{group} states {sorted(extra)}, not on the datasheet allow-list"
    assert "noise_block_s" not in found["dvl"]
    for group, keys in FROM_SCENARIO.items():
        for key in keys:
            if key in found.get(group, {}):
                want = getattr(getattr(sc, group), key)
                got = found[group][key]
                assert got == want, f"{name}: /{group}.{key} = {got!r}, the scenario says {want!r}"
    # no stated number is one of the run's realised quantities (the truth's non-zero numbers:
    # loop length, duration, distance travelled)
    realised = [float(v) for k, v in truth.attrs.items()
                if isinstance(v, int | float) and k != "seed" and v != 0]
    assert realised
    for group, attrs in found.items():
        for key, value in attrs.items():
            if isinstance(value, int | float | np.floating | np.integer) and key != "seed":
                assert not np.any(np.isclose(float(value), realised, rtol=1e-12, atol=0.0)), (group, key)


def _block_noise(rng, n: int, block: int) -> np.ndarray:
    return np.repeat(rng.standard_normal((n // block + 1, 2)), block, axis=0)[:n]


@pytest.mark.parametrize("block", [1, 10])
def test_dvl_noise_correlation_recovers_white_and_block_noise(block):
    # 12 000 pings at 5 Hz (the paper's loop); the smooth part: a Schuler oscillation 5× the noise
    dt, n = 0.2, 12_000
    rng = np.random.default_rng(3)
    t = dt * np.arange(n)
    smooth = 5.0 * np.column_stack([np.sin(2 * np.pi * t / 5064.0), np.cos(2 * np.pi * t / 5064.0 + 1)])
    tau = dvl_noise_correlation_s(smooth + _block_noise(rng, n, block), t)
    # error estimate: the 30 s high-pass biases a 2 s block's τ low by ≈ 17 % (1.63–1.71 s over six
    # noise seeds, sd ≈ 2 %); white noise gives the interval (the estimate's floor) up to Geyer's
    # first pair sum, ≈ ±2/√N. Band: 4 sd around the bias, and the floor
    if block == 1:
        assert tau == pytest.approx(dt, rel=0.1)          # white stays white: no inflation
    else:
        assert 0.75 * block * dt < tau < 0.92 * block * dt


def test_full_measures_the_dvl_correlation_and_ignores_a_stated_block():
    survey, _ = _survey("small", 0)
    assert survey.dvl.noise_block_s is None
    config = method_preset("full").replace(**{"uncertainty.samples": 0, "uncertainty.covariance": False})
    est = fit(survey, config)
    # the paper DVL model holds each draw over 2 s blocks (dvl.noise_block_s = 2 in the scenario):
    # the fit finds that from its own residuals, biased low as above (1.62–1.67 s on seeds 0–2;
    # N ≈ 3 300 pings, sd ≈ 4 %): the band of the test above, widened by the shorter record
    tau = est.diagnostics["dvl_correlation_inflation_s"]
    assert 0.7 * preset("small").dvl.noise_block_s < tau < 0.95 * preset("small").dvl.noise_block_s
    stated = dataclasses.replace(survey, dvl=dataclasses.replace(survey.dvl, noise_block_s=50.0))
    again = fit(stated, config)
    np.testing.assert_array_equal(again.sounding_b_m, est.sounding_b_m)


def test_correlated_noise_without_variance_components_measures_on_a_pilot_fit():
    survey, _ = _survey("small", 0)
    config = method_preset("full").replace(**{"uncertainty.samples": 0, "uncertainty.covariance": False,
                                              "weights.variance_iterations": 0})
    est = fit(survey, config)
    tau = est.diagnostics["dvl_correlation_inflation_s"]
    assert 0.7 * 2.0 < tau < 0.95 * 2.0          # the band of the test above
    plain = fit(survey, config.replace(**{"weights.correlated_noise": False}))
    assert plain.diagnostics["dvl_correlation_inflation_s"] is None
    assert not np.array_equal(plain.sounding_b_m, est.sounding_b_m)   # the inflation acts
