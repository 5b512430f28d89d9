"""Missions of several loops (icesim.mission_loops), their GPS fixes at surfacings (icesim.nav),
and the pairs that connect every pass (estimator.pairs.passes)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from estimator import fit
from estimator.config import FitConfig
from estimator.observations import build_observations
from estimator.pairs.passes import pass_index, pass_pairs, winding_rad
from icesim import simulate
from icesim.mission import Mission
from icesim.mission_loops import CLIMB_RATE_M_S, MultiLoopMission, ramp_duration_s
from icesim.scenario import ScenarioError, load
from icesim.simulate import build_world

# a small iceberg (loop ≈ 1.1 km, ≈ 12 min a loop), slow clocks, multibeam off: 3 loops in seconds
SMALL = {"multibeam.enabled": False, "iceberg.perimeter_m": 900.0,
         "iceberg.area_m2": 0.61e6 * (900 / 3360) ** 2, "dvl.rate_hz": 1.0, "nav.rate_hz": 5.0}
THREE = {**SMALL, "vehicle.loops": 3, "faults.loop_closures": True}
SURFACING = {**THREE, "vehicle.loops": 2, "vehicle.loop_depths_m": [40.0, 60.0],
             "vehicle.surface_between_loops": True,
             "vehicle.surface_duration_s": 200.0}


@pytest.fixture(scope="module")
def three_loops():
    return simulate(load("paper").with_overrides(THREE), 3)


@pytest.fixture(scope="module")
def surfacing():
    sc = load("paper").with_overrides(SURFACING)
    return sc, build_world(sc, 3).mission, simulate(sc, 3)


@pytest.mark.parametrize(("key", "value"), [
    ("vehicle.loops", 0), ("vehicle.loops", 2.5), ("vehicle.loops", True),
    ("vehicle.loop_depths_m", [40.0, 50.0]), ("vehicle.surface_duration_s", -1.0),
    ("vehicle.surface_between_loops", 1),
])
def test_bad_keys_are_refused_by_name(key, value):
    overrides = {"vehicle.loops": 3, key: value} if key != "vehicle.loops" else {key: value}
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        load("paper").with_overrides(overrides)


def test_depth_below_the_draft_and_a_varying_mission_are_refused():
    with pytest.raises(ScenarioError, match=r"loop_depths_m\[1\]"):
        load("paper").with_overrides({"vehicle.loops": 2, "vehicle.loop_depths_m": [40.0, 130.0]})
    with pytest.raises(ScenarioError, match=r"vehicle\.loops"):
        load("paper").with_overrides({"vehicle.loops": 2, "vehicle.depth_range_m": [30.0, 50.0]})


def test_one_loop_is_the_mission_of_before():
    """loops = 1 (explicitly, with every new key at its default or unused) plans the one-loop
    Mission of before, field for field (tests/test_old_scenarios.py checks its surveys bit for bit)."""
    a = build_world(load("paper").with_overrides(SMALL), 1).mission
    b = build_world(load("paper").with_overrides({**SMALL, "vehicle.loops": 1, "vehicle.loop_depths_m": [],
                                                  "vehicle.surface_duration_s": 123.0}), 1).mission
    assert type(a) is type(b) is Mission
    assert (a.duration_s, a.loop_length_m, a.depth_m) == (b.duration_s, b.loop_length_m, b.depth_m)
    for x, y in zip(a.tck[1], b.tck[1], strict=True):
        np.testing.assert_array_equal(x, y)
    assert a.surface_fix_times_s.size == 0 and a.sensing(np.arange(5.0)).size == 5


def test_three_loops_run_three_times_around(three_loops):
    _, truth = three_loops
    sc = load("paper").with_overrides(THREE)
    length = truth.attrs["loop_length_m"]
    travel = (3 * length + sc.vehicle.overlap_m) / sc.vehicle.speed_m_s
    # the duration rounds up to the nav clock
    assert travel <= truth.attrs["duration_s"] < travel + 1.0 / sc.nav.rate_hz + 1e-9
    # the ice-relative path: three times around (winding of the true track about the loop's centre)
    q = truth.vehicle_pos_b_m[:, :2]
    turns = winding_rad(q)[-1] / (2 * math.pi)
    # (the overlap, 200 m of a 1.4 km loop, sweeps an angle about the centre that is not its share
    # of the length: the wall's distance to the centre varies)
    assert 3.0 < turns < 3.5
    np.testing.assert_allclose(truth.vehicle_pos_b_m[:, 2], sc.vehicle.depth_m)
    # the same horizontal path each loop: a loop later the vehicle is where it was (the mission's
    # exact path; the arc length's modulo rounds at 1e-12 of a km)
    mission = build_world(sc, 3).mission
    t = np.linspace(0.0, mission.duration_s - length / sc.vehicle.speed_m_s, 777)
    np.testing.assert_allclose(mission.pos_b_m(t + length / sc.vehicle.speed_m_s), mission.pos_b_m(t),
                               atol=1e-6)


def test_velocity_is_the_derivative_of_the_position(surfacing):
    _, mission, _ = surfacing
    t = np.linspace(10.0, mission.duration_s - 10.0, 4001)
    t = t[np.all(np.abs(t[:, None] - mission.knot_t_s[None, :]) > 1e-2, axis=1)]  # off the knots
    h = 1e-3
    numeric = (mission.pos_b_m(t + h) - mission.pos_b_m(t - h)) / (2 * h)
    # central difference error ≤ |q‴| h²/6 (q‴ ≲ v κ² ~ 1e-3 m/s³ here) + rounding 1e-12 m / h
    np.testing.assert_allclose(mission.vel_b_m_s(t), numeric, atol=1e-6)


def test_surfacing_depths_windows_and_fixes(surfacing):
    sc, mission, (survey, truth) = surfacing
    assert isinstance(mission, MultiLoopMission)
    assert len(mission.surface_windows_s) == 1
    # each loop at its own depth: the depth at the middle of each loop
    for i, z in enumerate(sc.vehicle.loop_depths_m):
        start = mission.loop_start_s[i]
        mid = start + 0.5 * truth.attrs["loop_length_m"] / sc.vehicle.speed_m_s
        assert mission.depth_m(np.array([mid]))[0][0] == pytest.approx(z, abs=1e-12)
    # the vehicle reaches the surface, climbs no faster than its climb rate
    assert truth.vehicle_pos_b_m[:, 2].min() == pytest.approx(0.0, abs=1e-9)
    assert np.max(np.abs(truth.vehicle_vel_ned_m_s[:, 2])) <= CLIMB_RATE_M_S + 1e-9
    # no DVL ping while it surfaces; every surfacing lasts ascent + stay + descent
    for (a, b), z0, z1 in zip(mission.surface_windows_s, sc.vehicle.loop_depths_m[:-1],
                              sc.vehicle.loop_depths_m[1:], strict=True):
        assert not np.any((survey.dvl.t_s >= a) & (survey.dvl.t_s < b))
        stay = sc.vehicle.surface_duration_s
        assert b - a == pytest.approx(ramp_duration_s(z0) + stay + ramp_duration_s(z1))
    # a GPS fix at the start, at each surfacing (at the surface) and at the end; the nav exact there
    gps = survey.nav.gps_t_s
    assert gps.size == 3
    fix = np.searchsorted(survey.nav.t_s, gps)
    np.testing.assert_array_equal(survey.nav.pos_ned_m[fix], truth.vehicle_pos_ned_m[fix])
    np.testing.assert_allclose(truth.vehicle_pos_b_m[fix[1:-1], 2], 0.0, atol=1e-9)
    # the back-smoothed error is the raw error minus a smooth correction (a cubic spline through
    # the fixes): the nav velocity integrates (trapezoid) to the nav position between the fixes, to
    # the trapezoid rule's error on the correction, |ℓ″| dt² T / 12 ≲ 1e-9 · 0.04 · 2000 / 12 m
    err = survey.nav.pos_ned_m - truth.vehicle_pos_ned_m
    dv = survey.nav.vel_ned_m_s - truth.vehicle_vel_ned_m_s
    dt = np.diff(survey.nav.t_s)
    for a, b in itertools.pairwise(fix):
        integral = np.sum(0.5 * (dv[a + 1:b + 1] + dv[a:b]) * dt[a:b, None], axis=0)
        np.testing.assert_allclose(integral, err[b] - err[a], atol=1e-6)
    # and the recorded velocity has no step at a fix (the correction is C²)
    for f in fix[1:-1]:
        assert np.all(np.abs(dv[f + 1] - dv[f]) < 1e-3 + np.abs(dv[f + 2] - dv[f + 1]) * 3)


def test_surfacing_with_one_depth_keeps_the_fast_cut():
    sc = load("paper").with_overrides({**THREE, "vehicle.surface_between_loops": True})
    mission = build_world(sc, 0).mission
    assert mission.constant_depth_m == sc.vehicle.depth_m
    assert mission.ramps  # it still goes up and down


def test_passes_pair_every_later_pass_with_every_earlier(three_loops):
    """The 'passes' source on a 3-loop survey: 3 loops + the overlap, every pair of passes linked,
    and every pair's two soundings on the same ice (their true points close)."""
    survey, truth = three_loops
    config = FitConfig()
    obs = build_observations(survey, config.sounding_interval_s)
    pairs, report = pass_pairs(survey, obs, config)
    details = report.diagnostics()
    assert details["pass_count"] == 4             # three loops and the overlap
    assert details["pass_pairs_linked"] == 6      # (1,0) (2,0) (2,1) (3,0) (3,1) (3,2)
    # the paper's slow rotation (2.4–4.8 deg/h): the constant-rate track lays its passes within
    # pairs.max_distance_m / 2 of one another, so no warning
    assert details["pass_closure_rms_m"] < 0.5 * config.pairs.max_distance_m and report.warnings == ()
    passes = pass_index(pairs.track_b_m)
    assert set(np.unique(passes[pairs.k])) == {1, 2, 3}
    # truth only to check: the ice point of each pair's late sounding against the early segment's
    point = truth.dvl_point_b_m[obs.ping_index, :2]
    early = (1 - pairs.alpha)[:, None] * point[pairs.j] + pairs.alpha[:, None] * point[pairs.j + 1]
    gap = np.linalg.norm(point[pairs.k] - early, axis=1)
    # the partner is found along the wall to within the DVL track's drift over a few loops
    # (a constant-rate track: metres), never a different stretch of wall (hundreds of metres)
    assert np.median(gap) < 5.0 and gap.max() < 25.0


def test_the_loop_closure_record_links_every_pass(three_loops):
    """faults.loop_closures on 3 loops: pairs one, two and three loops apart (the overlap on all
    three loops), each on the same ice (true distance < 2 m, icesim.faults.PAIR_MAX_DISTANCE_M)."""
    survey, truth = three_loops
    loop_s = truth.attrs["loop_length_m"] / load("paper").vehicle.speed_m_s
    apart = (survey.loop_closure.t_late_s - survey.loop_closure.t_early_s) / loop_s
    np.testing.assert_allclose(apart, np.round(apart), atol=0.05)  # whole loops apart
    assert set(np.round(apart).astype(int)) == {1, 2, 3}
    assert truth.loop_closure_distance_m.max() < 2.0
    assert not truth.loop_closure_false.any()


@pytest.mark.parametrize("side", ["starboard", "port"])
def test_yaw_is_the_direction_of_travel(side):
    sc = load("paper").with_overrides({**SMALL, "vehicle.loops": 2, "vehicle.side": side})
    mission = build_world(sc, 0).mission
    t = np.linspace(1.0, mission.duration_s - 1.0, 500)
    v = mission.vel_b_m_s(t)
    yaw = mission.yaw_b_rad(t)
    np.testing.assert_allclose(v[:, 0], sc.vehicle.speed_m_s * np.cos(yaw), atol=1e-6)
    np.testing.assert_allclose(v[:, 1], sc.vehicle.speed_m_s * np.sin(yaw), atol=1e-6)


def test_passes_at_other_depths_are_not_paired(surfacing):
    """Loops at 40 and 60 m: the two loops see different ice; a pair links soundings of one loop
    only (the overlap, at 60 m after the second loop, with the second loop)."""
    _, _, (survey, _) = surfacing
    config = FitConfig()
    obs = build_observations(survey, config.sounding_interval_s)
    pairs, report = pass_pairs(survey, obs, config)
    assert report.diagnostics()["pass_count"] == 3
    # truth only to check: every pair within one loop (the overlap counts to the last loop)
    _, mission, _ = surfacing
    loop_k, loop_j = mission.loop_index(obs.t_s[pairs.k]), mission.loop_index(obs.t_s[pairs.j + 1])
    np.testing.assert_array_equal(loop_k, loop_j)
    assert 1 in set(loop_k.tolist())   # the overlap closes the last loop
    np.testing.assert_allclose(obs.pos_ned_m[pairs.k, 2], obs.pos_ned_m[pairs.j, 2], atol=2.0)


def test_the_fit_uses_and_repairs_the_pass_pairs(three_loops):
    """pairs.source = "passes" in a fit: the pairs are DVL-track pairs of every pass (re-paired on
    the fitted heading by the fit's hook), and the heading follows the truth (to ≪ the 2π / loops
    ambiguity the rate search resolves: the wrong alias is off by > 60°)."""
    survey, truth = three_loops
    config = FitConfig().replace(**{"pairs.source": "passes", "position_elements": 12,
                                    "heading_elements": 12})
    est = fit(survey, config)
    assert est.diagnostics["pass_count"] == 4
    heading = np.interp(est.t_s, truth.motion_t_s, truth.motion_heading_rad)
    err = np.angle(np.exp(1j * (est.heading_rad(est.t_s) - heading)))
    assert np.sqrt(np.mean((err - err.mean()) ** 2)) < math.radians(1.0)
