"""Faults the fit sees and flags (estimator.fault_checks): INS position jumps (flagged; removed with
``robust.nav_jumps = "remove"``) and a mission that stops before it overlaps its start.

The surveys are benchmarks.problems' analytic loops (1.5 m/s, a smooth 5 m nav error, white DVL
noise 0.01 m/s)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from benchmarks.problems import exact_pairs, make_survey, rigid_rms
from estimator import fit, method_preset
from estimator.config import ConfigError, RobustConfig
from estimator.errors import EstimatorError
from estimator.fault_checks import JUMP_FLOOR_M, nav_jumps, remove_jumps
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
