"""Faults the fit sees and flags (estimator.fault_checks): INS position jumps (flagged; removed with
``robust.nav_jumps = "remove"``) and a mission that stops before it overlaps its start.

The surveys are benchmarks.problems' analytic loops (1.5 m/s, a smooth 5 m nav error, white DVL
noise 0.01 m/s)."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from benchmarks.problems import exact_pairs, make_survey, rigid_rms
from estimator import fit, method_preset
from estimator.config import ConfigError, RobustConfig
from estimator.errors import EstimatorError
from estimator.fault_checks import (
    JUMP_FLOOR_M,
    LOOP_ACROSS_FACTOR,
    MEDIAN_TO_SIGMA,
    loop_inconsistency,
    nav_jumps,
    pair_residuals_across,
    remove_jumps,
)
from estimator.observations import build_observations

SYN = make_survey(nav_error_m=5.0, vel_error_m_s=0.01, dvl_vel_noise_m_s=0.01, seed=3, dvl_rate_hz=2.0)
PAIRS = exact_pairs(SYN, build_observations(SYN.survey, 2.0).t_s)
BASE = method_preset("paper").replace(**{"uncertainty.covariance": False})
STEP = np.array([3.0, -4.0])                                  # a 5 m reset
AT_S = 300.0


def _jumped(survey, step=STEP, at_s=AT_S):
    nav = survey.nav
    pos = np.array(nav.pos_ned_m)
    pos[nav.t_s >= at_s, :2] += step
    return dataclasses.replace(survey, nav=dataclasses.replace(nav, pos_ned_m=pos))


def _warp(est) -> float:
    return rigid_rms(est.sounding_b_m[:, :2], SYN.point_b_m[est.ping_index])


def test_a_clean_nav_has_no_jumps():
    assert nav_jumps(SYN.survey.nav) == []


def test_a_jump_is_found_where_and_as_large_as_it_is():
    jumps = nav_jumps(_jumped(SYN.survey).nav)
    assert len(jumps) == 1
    # the interval's trapezoid error (ẍ Δt²/12 ≈ 1e-5 m here) is all that separates the measured step
    np.testing.assert_allclose(jumps[0]["step_ned_m"], STEP, atol=1e-3)
    assert jumps[0]["t_s"] == pytest.approx(AT_S)
    # below the floor, nothing (a 5 cm step does not matter to the map)
    assert nav_jumps(_jumped(SYN.survey, step=np.array([0.03, 0.04])).nav) == []
    assert JUMP_FLOOR_M == 0.1


def test_removing_the_jump_restores_the_nav():
    jumped = _jumped(SYN.survey)
    restored = remove_jumps(jumped, nav_jumps(jumped.nav))
    np.testing.assert_allclose(restored.nav.pos_ned_m, SYN.survey.nav.pos_ned_m, rtol=0, atol=1e-3)
    np.testing.assert_array_equal(jumped.nav.pos_ned_m[-1, :2], SYN.survey.nav.pos_ned_m[-1, :2] + STEP)


def test_the_fit_flags_a_jump_and_the_robust_preset_takes_it_out():
    jumped = _jumped(SYN.survey)
    clean = _warp(fit(SYN.survey, BASE, pairs=PAIRS))
    flagged = fit(jumped, BASE, pairs=PAIRS)
    assert any("INS position jump" in w for w in flagged.diagnostics["warnings"])
    assert len(flagged.diagnostics["nav_jumps"]) == 1
    removed = fit(jumped, BASE.replace(**{"robust.nav_jumps": "remove"}), pairs=PAIRS)
    assert any("taken out" in w for w in removed.diagnostics["warnings"])
    # the step is taken out to 1e-3 m (above): the same map to well under 1 cm
    assert _warp(removed) == pytest.approx(clean, abs=5e-3)
    assert method_preset("robust").robust.nav_jumps == "remove"
    with pytest.raises(ConfigError, match=r"RobustConfig\.nav_jumps = 'fix'"):
        RobustConfig(nav_jumps="fix")


def test_a_mission_without_overlap_is_refused_or_flagged():
    # the loop stops 5 % short of its start: the constant-rate search forces one pair 20 m from its
    # partner; 10 % short: no pair at all
    short = make_survey(nav_error_m=5.0, vel_error_m_s=0.01, dvl_vel_noise_m_s=0.01, seed=3,
                        dvl_rate_hz=2.0, overlap_fraction=-0.05)
    est = fit(short.survey, BASE)
    assert est.diagnostics.get("loop_inconsistent") is True
    assert any("not the same ice" in w for w in est.diagnostics["warnings"])
    shorter = make_survey(nav_error_m=5.0, vel_error_m_s=0.01, dvl_vel_noise_m_s=0.01, seed=3,
                          dvl_rate_hz=2.0, overlap_fraction=-0.1)
    with pytest.raises(EstimatorError, match="no loop-closure pairs"):
        fit(shorter.survey, BASE)
    # a closed loop is not flagged (its gap after the fit: 0.01 m)
    assert "loop_inconsistent" not in fit(SYN.survey, BASE).diagnostics


def _pairs_map(offset_m: float, along_m: float = 0.0, n_pairs: int = 10):
    """An Estimate-like map: an early track along x (1 m spacing) and late soundings on it, moved
    ``offset_m`` across (y) and ``along_m`` along (x); pairs at α = 0.5; σ_loop 0.05 m stated."""
    early = np.c_[np.arange(40.0), np.zeros(40)]
    j = np.arange(5, 5 + n_pairs)
    late = np.c_[j + 0.5 + along_m, np.full(n_pairs, offset_m)]
    b = np.vstack([early, late])
    pairs = np.c_[40 + np.arange(n_pairs), j, np.full(n_pairs, 0.5)]
    return SimpleNamespace(pairs=pairs, sounding_b_m=b, diagnostics={"sigmas": {"sigma_loop_m": 0.05}},
                           loop_gaps_m=lambda: np.full(n_pairs, abs(offset_m)))


def test_the_across_wall_residual_is_the_offset_normal_to_the_early_track():
    # the along-wall slide (3 m) does not count: pairs found on the DVL-only track constrain only
    # the normal component (estimator.weights)
    est = _pairs_map(0.3, along_m=3.0)
    np.testing.assert_allclose(np.abs(pair_residuals_across(est)), 0.3, rtol=0, atol=1e-12)
    empty = SimpleNamespace(pairs=np.zeros((0, 3)), sounding_b_m=np.zeros((3, 2)))
    assert pair_residuals_across(empty).size == 0


@pytest.mark.parametrize("factor, flagged", [(0.8, False), (1.2, True)])
def test_pairs_the_fit_leaves_open_across_the_wall_are_flagged(factor, flagged):
    # a scale (median |r| / 0.674) just under / over LOOP_ACROSS_FACTOR × σ_loop (and far under the
    # RMS-gap check's 20 σ)
    warning = loop_inconsistency(_pairs_map(factor * LOOP_ACROSS_FACTOR * 0.05 * MEDIAN_TO_SIGMA))
    assert (warning is not None) is flagged
    if flagged:
        assert "cannot close" in warning and "do not trust this map" in warning


def test_a_few_pairs_left_open_do_not_flag_the_map():
    # 3 of 10 pairs 2 m open across the wall (false pairs the robust loss leaves open; RMS 1.1 m =
    # 22 σ): the median is that of the 7 closed ones
    est = _pairs_map(0.0)
    est.sounding_b_m[40:43, 1] = 2.0
    est.loop_gaps_m = lambda: np.zeros(10)
    assert loop_inconsistency(est) is None
    est.sounding_b_m[40:46, 1] = 2.0        # 6 of 10: flagged
    assert "cannot close" in loop_inconsistency(est)


def test_the_aborted_mission_of_the_faults_study_is_flagged():
    # reports/faults/hard's own scenario, seed 4, aborted at 85 % (no overlap): the constant-rate
    # search forces 61 pairs, the fit closes them to a 0.66 m RMS gap (under 20 σ_loop) and maps
    # 207 m wrong; across the wall at their partners they stay 0.61 m (12 σ) apart. The whole
    # survey's pairs: 0.04 m (0.8 σ) on seed 9.
    from icesim import simulate
    from icesim.scenario import load

    own = load("paper").with_overrides({
        "iceberg.family": "irregular", "iceberg.perimeter_range_m": [2000.0, 4000.0],
        "vehicle.standoff_m": 40.0, "vehicle.depth_m": 50.0, "multibeam.enabled": False,
        "motion.heading_rate_range_deg_h": [5.0, 12.0], "motion.speed_range_m_s": [0.08, 0.12]})
    config = method_preset("paper")
    est = fit(simulate(own.with_overrides({"faults.abort_fraction": 0.85}), 4)[0], config)
    assert est.diagnostics.get("loop_inconsistent") is True
    assert any("cannot close" in w and "do not trust this map" in w for w in est.diagnostics["warnings"])
    assert "loop_inconsistent" not in fit(simulate(own, 9)[0], config).diagnostics
