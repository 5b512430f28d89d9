"""The return mission (icesim.return_mission): determinism, the mapping survey untouched, the iceberg's
pose at T + Δ from its motion model, the DVL on the same ice, the tracks, bad keys named, files."""

from __future__ import annotations

import functools
import math
import subprocess
import sys

import numpy as np
import pytest
import shapely
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from estimator.frames import rot_z
from estimator.io.epoch import iso_at, parse_epoch_utc
from icesim.mission_plan import envelope
from icesim.return_mission import simulate_return
from icesim.return_plan import ReturnPlan, plan_return
from icesim.return_truth import read_return_truth, write_return_truth
from icesim.scenario import ScenarioError, load
from icesim.sensors import cross_section_b_m
from icesim.simulate import build_world, simulate
from icesim.survey import read_survey, write_survey

SCENARIO = load("small").with_overrides({"multibeam.enabled": False})
SEED = 4
PLAN = {"hours_after": 2.5, "length_m": 300.0, "start_bearing_deg": 120.0}


@pytest.fixture(scope="module")
def ret():
    return simulate_return(SCENARIO, SEED, PLAN)


@pytest.fixture(scope="module")
def ret_clean():
    return simulate_return(SCENARIO, SEED, PLAN, noise_free=True)


def _arrays(survey, truth):
    nav, dvl = survey.nav, survey.dvl
    return [nav.t_s, nav.pos_ned_m, nav.pos_raw_ned_m, nav.vel_ned_m_s, nav.rpy_rad, nav.gps_pos_ned_m,
            dvl.t_s, dvl.range_v_m, dvl.vel_v_m_s, truth.motion_pos_ned_m, truth.motion_heading_rad,
            truth.vehicle_pos_b_m, truth.dvl_point_b_m]


def test_same_seed_same_return_and_other_seeds_differ(ret):
    again = simulate_return(SCENARIO, SEED, ReturnPlan(**PLAN))
    for a, b in zip(_arrays(*ret), _arrays(*again), strict=True):
        np.testing.assert_array_equal(a, b)
    assert ret[0].epoch_utc == again[0].epoch_utc
    other = simulate_return(SCENARIO, SEED + 1, PLAN)
    assert not np.array_equal(other[0].nav.pos_raw_ned_m, ret[0].nav.pos_raw_ned_m)


def test_mapping_survey_bit_identical_with_or_without_a_return():
    before = simulate(SCENARIO, SEED)
    simulate_return(SCENARIO, SEED, PLAN)
    after = simulate(SCENARIO, SEED)
    for a, b in zip(_arrays(before[0], before[1]), _arrays(after[0], after[1]), strict=True):
        np.testing.assert_array_equal(a, b)


def test_iceberg_pose_at_t_plus_delta_is_the_motion_models(ret):
    survey, truth = ret
    _, mapping_truth = simulate(SCENARIO, SEED)
    world = build_world(SCENARIO, SEED)
    big_t = mapping_truth.attrs["duration_s"]
    delta = 3600.0 * PLAN["hours_after"]
    assert truth.attrs["mapping_duration_s"] == big_t
    t_map = truth.motion_t_s + (big_t + delta)  # the offset T + Δ, then each time
    np.testing.assert_array_equal(truth.mapping_t_s, t_map)
    # the world's motion is the mapping truth's (the same IcebergMotion) ...
    np.testing.assert_array_equal(world.motion.heading_rad(mapping_truth.motion_t_s),
                                  mapping_truth.motion_heading_rad)
    np.testing.assert_array_equal(world.motion.position_ned_m(mapping_truth.motion_t_s),
                                  mapping_truth.motion_pos_ned_m)
    # ... and the return's is it at T + Δ + t
    np.testing.assert_array_equal(truth.motion_heading_rad, world.motion.heading_rad(t_map))
    np.testing.assert_array_equal(truth.motion_pos_ned_m, world.motion.position_ned_m(t_map))
    np.testing.assert_array_equal(truth.motion_vel_ned_m_s, world.motion.velocity_ned_m_s(t_map))
    np.testing.assert_array_equal(truth.motion_rate_rad_s, world.motion.rate_rad_s(t_map))
    # the turn and the drift over Δ lie inside the scenario's rate and speed ranges (no waves here)
    lo, hi = SCENARIO.motion.heading_rate_range_rad_s
    turn = truth.motion_heading_rad[0] - mapping_truth.motion_heading_rad[-1]
    assert lo * delta <= turn <= hi * delta
    v_lo, v_hi = SCENARIO.motion.speed_range_m_s
    drift = np.linalg.norm(truth.motion_pos_ned_m[0, :2] - mapping_truth.motion_pos_ned_m[-1, :2])
    assert v_lo * delta <= drift <= v_hi * delta
    # the vehicle in I is the b-frame pose carried by the iceberg (x = p + R(ψ) q), in the mapping NED
    x = truth.motion_pos_ned_m + rot_z(truth.motion_heading_rad, truth.vehicle_pos_b_m)
    np.testing.assert_allclose(x, truth.vehicle_pos_ned_m, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(survey.nav.gps_pos_ned_m, truth.vehicle_pos_ned_m[[0, -1]])
    epoch = iso_at(parse_epoch_utc(SCENARIO.mission.epoch_utc), big_t + delta)
    assert survey.epoch_utc == epoch == truth.attrs["epoch_utc"]


def test_dvl_ranges_hit_the_mapped_ice(ret_clean):
    survey, truth = ret_clean
    _, mapping_truth = simulate(SCENARIO, SEED)
    np.testing.assert_array_equal(truth.mesh_vertices_b_m, mapping_truth.mesh_vertices_b_m)
    np.testing.assert_array_equal(truth.mesh_faces, mapping_truth.mesh_faces)
    # every ensonified point lies on the keel (distance to the mesh at rounding level)
    dist = trimesh.proximity.signed_distance(mapping_truth.mesh(), truth.dvl_point_b_m)
    assert np.abs(dist).max() < 1e-6
    # and is the recorded (noise-free) range along the look axis from the vehicle's true pose in b
    k = np.searchsorted(truth.motion_t_s, survey.dvl.t_s - 1e-9)
    np.testing.assert_allclose(truth.motion_t_s[k], survey.dvl.t_s, rtol=0, atol=1e-9)
    yaw = truth.vehicle_yaw_b_rad[k]
    rho = survey.dvl.range_v_m[:, 1]  # + to starboard
    look = np.column_stack([-np.sin(yaw), np.cos(yaw)])
    point = truth.vehicle_pos_b_m[k, :2] + rho[:, None] * look
    np.testing.assert_allclose(point, truth.dvl_point_b_m[:, :2], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(survey.dvl.range_v_m, truth.dvl_range_v_m)


@functools.cache
def _world(side):
    return build_world(SCENARIO.with_overrides({"vehicle.side": side}), SEED)


@settings(max_examples=10, deadline=None)
@given(bearing=st.floats(-180.0, 540.0), hours=st.floats(0.1, 48.0), depth=st.floats(10.0, 70.0),
       track=st.sampled_from(["partial", "depth", "transit"]), side=st.sampled_from(["starboard", "port"]))
def test_any_plan_senses_the_mapped_ice_from_the_standoff(bearing, hours, depth, track, side):
    sc = SCENARIO.with_overrides({"vehicle.side": side})
    plan = {"start_bearing_deg": bearing, "hours_after": hours, "track": track, "length_m": 100.0}
    if track == "depth":
        plan["depth_m"] = depth
    try:
        survey, truth = simulate_return(sc, SEED, plan, noise_free=True)
    except ScenarioError as exc:
        # a transit may be refused by the DVL's reach; a depth track at the mapping depth is no
        # other depth
        if track == "depth" and depth == sc.vehicle.depth_m:
            assert "return.depth_m" in str(exc)
            return
        assert track == "transit" and "return.length_m" in str(exc)
        return
    # each ensonified point lies on the keel's cut at the vehicle's depth (exact: the DVL casts
    # against that cut; the mesh's own distance is checked in test_dvl_ranges_hit_the_mapped_ice)
    z = truth.vehicle_pos_b_m[0, 2]
    cut = shapely.MultiLineString(list(cross_section_b_m(truth.mesh(), z)))
    assert np.all(truth.dvl_point_b_m[:, 2] == z)
    assert shapely.distance(cut, shapely.points(truth.dvl_point_b_m[:, :2])).max() < 1e-6
    rho = np.abs(survey.dvl.range_v_m[:, 1])
    assert rho.max() <= sc.dvl.max_range_m
    # ice on the look side: the range vector's sign is the side's
    assert np.all(np.sign(survey.dvl.range_v_m[:, 1]) == (1 if side == "starboard" else -1))
    if track != "transit":  # the loop keeps the stand-off from the keel at the vehicle's depth
        ice = envelope(truth.outline(), truth.mesh(), z, z)
        clearance = shapely.distance(ice, shapely.points(truth.vehicle_pos_b_m[:, :2]))
        # the loop is a smoothed offset (splprep, σ 0.25 m) with concave bends rounded: never nearer
        # than the stand-off less the smoothing's few σ
        assert clearance.min() >= sc.vehicle.standoff_m - 1.0
    lo, hi = sc.motion.heading_rate_range_rad_s
    world_turn = truth.motion_heading_rad[0] - _world(side).motion.heading_rad(
        np.array(truth.attrs["mapping_duration_s"]))
    assert lo * 3600.0 * hours <= world_turn <= hi * 3600.0 * hours


def test_multibeam_returns_lie_on_the_mapped_ice():
    sc = load("small")
    survey, truth = simulate_return(sc, SEED, {**PLAN, "multibeam": True}, noise_free=True)
    mb = survey.multibeam
    assert mb is not None and mb.range_m.shape == truth.multibeam_point_b_m.shape[:2]
    assert mb.range_m.shape[1] == sc.multibeam.n_beams
    points = truth.multibeam_point_b_m[np.isfinite(mb.range_m)]
    assert points.shape[0] > 0.5 * mb.range_m.size
    assert np.abs(trimesh.proximity.signed_distance(truth.mesh(), points)).max() < 1e-6


def _bearing_gap(q, deg):
    return abs(math.remainder(math.atan2(q[1], q[0]) - math.radians(deg), 2 * math.pi))


def test_partial_track_runs_its_length_from_its_bearing(ret):
    _, truth = ret
    v = np.linalg.norm(truth.vehicle_vel_b_m_s[:, :2], axis=1)
    travelled = float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(truth.motion_t_s)))
    # the duration is rounded up to the nav clock: at most one period (speed / rate_hz) more
    step = SCENARIO.vehicle.speed_m_s / SCENARIO.nav.rate_hz
    assert PLAN["length_m"] - 1e-6 <= travelled <= PLAN["length_m"] + step + 1e-6
    # starts at the loop's point nearest the bearing (the loop is searched every 1 m)
    q0 = truth.vehicle_pos_b_m[0]
    assert _bearing_gap(q0, PLAN["start_bearing_deg"]) <= 1.0 / np.hypot(*q0[:2])
    np.testing.assert_array_equal(truth.vehicle_pos_b_m[:, 2], SCENARIO.vehicle.depth_m)
    # a circuit longer than the loop keeps circling: it ends where it began + the excess
    loop = truth.attrs["loop_length_m"]
    _, full = simulate_return(SCENARIO, SEED, {**PLAN, "length_m": loop + 60.0})
    v = np.linalg.norm(full.vehicle_vel_b_m_s[:, :2], axis=1)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(full.motion_t_s))])
    assert loop + 60.0 - 1e-6 <= s[-1] <= loop + 60.0 + step + 1e-6
    k = int(np.searchsorted(s, loop))
    np.testing.assert_allclose(full.vehicle_pos_b_m[k], truth.vehicle_pos_b_m[0], rtol=0, atol=step)


def test_the_mapping_loop_reused_is_the_loop_built_again():
    world = build_world(SCENARIO, SEED)
    for plan in (ReturnPlan(**PLAN), ReturnPlan(**{**PLAN, "track": "transit", "length_m": 120.0})):
        built = plan_return(SCENARIO, plan, world.outline, world.mesh)
        reused = plan_return(SCENARIO, plan, world.outline, world.mesh, world.mission)
        t = np.linspace(0.0, built.duration_s, 500)
        assert reused.duration_s == built.duration_s
        np.testing.assert_array_equal(reused.pos_b_m(t), built.pos_b_m(t))
        np.testing.assert_array_equal(reused.vel_b_m_s(t), built.vel_b_m_s(t))


def test_gps_fix_errors_are_spread_stated_and_move_nothing_else(ret):
    survey0, truth0 = ret
    survey, truth = simulate_return(SCENARIO, SEED, {**PLAN, "gps_fix_sigma_m": 5.0})
    g = truth.gps_fix_error_ned_m
    assert g.shape == (2, 3) and np.all(g[:, 2] == 0) and np.all(g[:, :2] != 0)
    np.testing.assert_array_equal(truth0.gps_fix_error_ned_m, 0.0)
    np.testing.assert_allclose(survey.nav.gps_pos_ned_m, truth.vehicle_pos_ned_m[[0, -1]] + g, rtol=0,
                               atol=1e-9)
    assert survey.nav.gps_sigma_m == 5.0 and survey0.nav.gps_sigma_m is None
    # the back-smoothing spreads them: a constant g0 plus a ramp to g1
    t = survey.nav.t_s
    ramp = g[0] + ((t - t[0]) / (t[-1] - t[0]))[:, None] * (g[1] - g[0])
    np.testing.assert_allclose(survey.nav.pos_ned_m - survey0.nav.pos_ned_m, ramp, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(survey.dvl.range_v_m, survey0.dvl.range_v_m)
    np.testing.assert_array_equal(survey.dvl.vel_v_m_s, survey0.dvl.vel_v_m_s)
    np.testing.assert_array_equal(survey.nav.rpy_rad, survey0.nav.rpy_rad)


def test_depth_track_runs_at_its_depth():
    survey, truth = simulate_return(SCENARIO, SEED, {**PLAN, "track": "depth", "depth_m": 55.0})
    np.testing.assert_array_equal(truth.vehicle_pos_b_m[:, 2], 55.0)
    np.testing.assert_array_equal(truth.dvl_point_b_m[:, 2], 55.0)
    assert np.all(survey.nav.gps_pos_ned_m[:, 2] == 55.0)


def test_transit_is_straight_at_the_standoff():
    length = 120.0  # the small iceberg is ~250 m across: a longer run passes its ends
    _, truth = simulate_return(SCENARIO, SEED, {**PLAN, "track": "transit", "length_m": length})
    q = truth.vehicle_pos_b_m[:, :2]
    d = (q[-1] - q[0]) / np.linalg.norm(q[-1] - q[0])
    off_line = (q[:, 0] - q[0, 0]) * d[1] - (q[:, 1] - q[0, 1]) * d[0]
    assert np.abs(off_line).max() < 1e-9
    step = SCENARIO.vehicle.speed_m_s / SCENARIO.nav.rate_hz
    assert length <= np.linalg.norm(q[-1] - q[0]) <= length + step + 1e-9
    world = build_world(SCENARIO, SEED)
    ice = envelope(world.outline, world.mesh, SCENARIO.vehicle.depth_m, SCENARIO.vehicle.depth_m)
    clearance = shapely.distance(ice, shapely.points(q))
    # pushed out to the stand-off within the push's tolerance (0.01 m); the samples lie 0.15 m
    # apart along a line whose distance to the ice changes by at most that much per sample
    assert SCENARIO.vehicle.standoff_m - 0.011 <= clearance.min() <= SCENARIO.vehicle.standoff_m + step


@pytest.mark.parametrize(("keys", "named"), [
    ({"return.speed": 2.0}, "return.speed"),
    ({"track": "loop"}, "return.track"),
    ({"hours_after": -1.0}, "return.hours_after"),
    ({"hours_after": 100.0}, "return.hours_after"),
    ({"length_m": float("nan")}, "return.length_m"),
    ({"start_bearing_deg": "north"}, "return.start_bearing_deg"),
    ({"multibeam": 1}, "return.multibeam"),
    ({"track": "depth"}, "return.depth_m"),
    ({"standoff_m": 0.0}, "return.standoff_m"),
    ({"gps_fix_sigma_m": -2.0}, "return.gps_fix_sigma_m"),
])
def test_bad_keys_are_named(keys, named):
    with pytest.raises(ScenarioError, match=named.replace(".", r"\.")) as err:
        ReturnPlan.from_mapping(keys)
    value = next(iter(keys.values()))
    if keys != {"track": "depth"}:
        assert repr(value) in str(err.value)


@pytest.mark.parametrize(("keys", "named"), [
    ({"track": "depth", "depth_m": SCENARIO.vehicle.depth_m}, "return.depth_m"),
    ({"depth_m": SCENARIO.iceberg.draft_m + 1.0}, "return.depth_m"),
    ({"track": "transit", "length_m": 5000.0}, "return.length_m"),
])
def test_tracks_the_world_refuses_are_named(keys, named):
    with pytest.raises(ScenarioError, match=named.replace(".", r"\.")):
        simulate_return(SCENARIO, SEED, keys)


def test_files_round_trip(ret, tmp_path):
    survey, truth = ret
    write_survey(survey, tmp_path / "return_survey.nc")
    write_return_truth(truth, tmp_path / "return_truth.nc")
    back = read_survey(tmp_path / "return_survey.nc")
    for a, b in zip(_arrays(survey, truth)[:9], _arrays(back, truth)[:9], strict=True):
        np.testing.assert_array_equal(a, b)
    assert back.epoch_utc == survey.epoch_utc and back.attrs["mission"] == "return"
    t2 = read_return_truth(tmp_path / "return_truth.nc")
    for name in ("motion_t_s", "mapping_t_s", "motion_pos_ned_m", "motion_heading_rad", "motion_rate_rad_s",
                 "vehicle_pos_b_m", "vehicle_yaw_b_rad", "dvl_t_s", "dvl_point_b_m", "mesh_faces",
                 "gps_fix_error_ned_m"):
        np.testing.assert_array_equal(getattr(t2, name), getattr(truth, name))
    assert t2.attrs["hours_after"] == PLAN["hours_after"] and t2.attrs["track"] == "partial"


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "icesim.return_mission", *args], capture_output=True,
                          text=True, timeout=300)


def test_cli_writes_the_return_and_the_mapping(tmp_path):
    res = _cli("--scenario", "small", "--seed", "2", "--set", "multibeam.enabled=false", "--set",
               "return.length_m=200", "--set", "return.hours_after=1", "--mapping", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    for name in ("return_survey.nc", "return_truth.nc", "return_truth.vehicle_in_b.tum",
                 "return_truth.iceberg_in_ned.tum", "survey.nc", "survey.truth.nc",
                 "survey.truth.vehicle_in_b.tum"):
        assert (tmp_path / name).is_file(), name
    survey, _ = simulate_return(load("small").with_overrides({"multibeam.enabled": False}), 2,
                                    {"length_m": 200, "hours_after": 1})
    np.testing.assert_array_equal(read_survey(tmp_path / "return_survey.nc").dvl.range_v_m,
                                  survey.dvl.range_v_m)
    res = _cli("--scenario", "small", "--set", "return.track=zigzag", "--out", str(tmp_path))
    assert res.returncode == 2 and "return.track" in res.stderr and "zigzag" in res.stderr
    assert "Traceback" not in res.stderr
