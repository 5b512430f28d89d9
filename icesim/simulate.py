"""Scenario + seed → (Survey, Truth): the simulator's one entry point.

Random streams: ``np.random.SeedSequence(seed).spawn(9)``, used in this fixed order:
0 motion, 1 nav, 2 dvl, 3 multibeam, 4 faults, 5 shape, 6 sensor_errors (the Janus DVL's beam
dropouts, :mod:`icesim.dvl_beams`; unused when they are off), 7 spare (future sensors), 8 mission
(the vehicle's stand-off, depth and speed variations; appended last, so the first eight are
the children ``spawn(8)`` gave, bit for bit, and unused when nothing varies). The
iceberg's shape comes from ``iceberg.shape_seed`` alone when it is set, else from the "shape"
stream (:func:`icesim.shapes.draw_shape`). Switching one sensor's noise, or the multibeam itself, on
or off thus leaves every other record bit-identical. The faults stream is split once more, one
child per fault kind (:func:`icesim.faults.fault_rngs`); with every fault off it is not used, and
the survey is bit-identical to one simulated without a ``[faults]`` table.

The survey states its sensors' mounts (``Survey.mounting``): the simulated INS, DVL and multibeam
all sit at the vehicle reference point, aligned with ``v`` (the default, identity mounts), and
every multibeam beam's time (``MultibeamRecord.beam_t_s``) is its ping's (``multibeam.beam_timing =
"ping"``, the default; "sequential": its reception, :mod:`icesim.multibeam_errors`). Its ``origin`` (the
geodetic position of ``I``) is not stated.

Faults (:mod:`icesim.faults`) are applied after the sensors, also when ``noise_free=True`` (they
are faults, not noise); the navigation's (:mod:`icesim.nav_faults`: GPS fix errors, an INS jump)
to the finished nav record, the multibeam's water-column and second-side returns
(:mod:`icesim.multibeam_faults`) after its spikes, and an abort (``faults.abort_fraction``) to the
mission before any sensor is simulated. The truth's per-DVL-ping arrays follow the DVL record as
logged: one row per logged ping (a duplicate gets a copy of its truth row, a dropped ping loses its
row), mapped through ``truth.dvl_source_index``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import shapely
import trimesh

from estimator.io import LoopClosureRecord, Survey
from icesim.dvl_beams import apply_scale_factor_error, faulted_beams, simulate_beam_dvl
from icesim.faults import (
    apply_dvl_faults,
    apply_multibeam_spikes,
    fault_rngs,
    loop_closure_pairs,
    velocity_sigma_m_s,
)
from icesim.mission import MissionPath
from icesim.mission_loops import MultiLoopMission, pass_loop_closures
from icesim.mission_plan import plan_mission
from icesim.motion import IcebergMotion
from icesim.multibeam_errors import apply_multibeam_errors, beam_times_s
from icesim.multibeam_faults import apply_second_side, apply_water_column
from icesim.nav import make_nav_record, nav_error, path_length_m
from icesim.nav_faults import aborted_mission, apply_nav_faults, draw_nav_faults
from icesim.scenario import Scenario, load
from icesim.sensors import simulate_dvl, simulate_multibeam
from icesim.shapes import KeelRings, draw_shape, outline_xy
from icesim.survey import Truth

STREAMS = ("motion", "nav", "dvl", "multibeam", "faults", "shape", "sensor_errors", "spare7", "mission")


def stream_seeds(seed: int) -> dict[str, np.random.SeedSequence]:
    """The SeedSequence of each component, in the documented order."""
    children = np.random.SeedSequence(seed).spawn(len(STREAMS))
    return dict(zip(STREAMS, children, strict=True))


def streams(seed: int) -> dict[str, np.random.Generator]:
    """One independent generator per component, in the documented order."""
    return {name: np.random.default_rng(c) for name, c in stream_seeds(seed).items()}


@dataclass(frozen=True)
class World:
    """The true world of one run: outline and keel (b), the loop (b), the iceberg motion (I);
    ``keel_rings`` are the rings the keel mesh is built from (:func:`icesim.shapes.cross_section_at`
    cuts them at any depth)."""

    outline: shapely.Polygon
    mesh: trimesh.Trimesh
    mission: MissionPath
    motion: IcebergMotion
    keel_rings: KeelRings | None = None


def build_world(scenario: Scenario | str | Path, seed: int,
                timings: dict[str, float] | None = None) -> World:
    """Shape, keel, mission and motion for ``scenario`` and ``seed`` (no sensors)."""
    sc = load(scenario)
    t0 = time.perf_counter()
    rngs = streams(seed)
    shape = draw_shape(sc.iceberg, rngs["shape"])
    outline, mesh = shape.outline, shape.mesh
    t1 = time.perf_counter()
    mission = plan_mission(sc, outline, mesh, rngs["mission"])
    motion = IcebergMotion.draw(sc.motion, rngs["motion"], mission.duration_s).anchored(
        mission.pos_b_m(0.0))
    t2 = time.perf_counter()
    if timings is not None:
        timings["shape"] = t1 - t0
        timings["mission"] = t2 - t1
    return World(outline, mesh, mission, motion, shape.rings)


def simulate_timed(scenario: Scenario | str | Path, seed: int, *, noise_free: bool = False
                   ) -> tuple[Survey, Truth, dict[str, float]]:
    """As :func:`simulate`, also returning wall times (s) per stage: shape, mission, nav, dvl,
    multibeam, faults."""
    sc = load(scenario)
    seed = int(seed)
    timings: dict[str, float] = {}
    world = build_world(sc, seed, timings)
    rngs = streams(seed)
    mission = aborted_mission(world.mission, sc.faults, sc.nav.rate_hz)  # the mission as flown
    motion = world.motion
    noise = not noise_free
    frngs = fault_rngs(stream_seeds(seed)["faults"])

    t0 = time.perf_counter()
    n = round(mission.duration_s * sc.nav.rate_hz)
    t_nav = np.arange(n + 1) / sc.nav.rate_hz
    pos = mission.pos_ned_m(t_nav, motion)
    vel = mission.vel_ned_m_s(t_nav, motion)
    rpy = mission.rpy_rad(t_nav, motion)
    distance = path_length_m(t_nav, vel)
    nav_err, stated, rpy_rec = nav_error(sc.nav, t_nav, vel, rpy, rngs["nav"], noise, distance,
                                         speed_m_s=sc.vehicle.speed_m_s,
                                         latitude_deg=sc.motion.latitude_deg)
    fixes_t = mission.surface_fix_times_s          # surfacings before the end (an abort may cut them)
    burst = (sc.nav.gps_fixes_per_surfacing, sc.nav.gps_fix_interval_s)
    nav = make_nav_record(t_nav, pos, vel, rpy_rec, nav_err, stated.drift_fraction, stated,
                          surface_fix_t_s=fixes_t[fixes_t < t_nav[-1]], burst=burst)
    nav_faults = draw_nav_faults(sc.faults, t_nav, frngs, burst[0])
    nav = apply_nav_faults(nav, nav_faults, sc.faults)
    timings["nav"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    if sc.dvl.beam_model:  # a Janus array or a misaligned look axis (icesim.dvl_beams)
        dvl = simulate_beam_dvl(sc.dvl, mission, motion, world.mesh, rngs["dvl"], rngs["sensor_errors"],
                                noise, side=sc.vehicle.side).dvl
    else:
        dvl = apply_scale_factor_error(simulate_dvl(sc.dvl, mission, motion, world.mesh, rngs["dvl"], noise),
                                       sc.dvl)
    timings["dvl"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    mb = None
    if sc.multibeam.enabled:
        mb = simulate_multibeam(sc.multibeam, mission, motion, world.mesh, rngs["multibeam"], noise)
        mb = apply_multibeam_errors(sc.multibeam, mb, mission.pos_b_m(mb.record.t_s))
    timings["multibeam"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    faults = sc.faults
    t_ping = dvl.record.t_s
    n_ping = t_ping.size
    dvl_record = dvl.record
    source = np.arange(n_ping, dtype=np.int64)
    dvl_flags = np.zeros(n_ping, dtype=np.uint8)
    windows = np.zeros((0, 2))
    if faults.any_dvl:
        res = apply_dvl_faults(
            t_ping, dvl.record.range_v_m, dvl.record.vel_v_m_s,
            velocity_sigma_m_s(sc.dvl, dvl.clean_vel_v_m_s), faults, frngs,
            duration_s=mission.duration_s, ping_interval_s=1.0 / sc.dvl.rate_hz,
            t_bounds_s=(float(t_nav[0]), float(t_nav[-1])))
        dvl_record = faulted_beams(replace(dvl.record.select(res.source_index), t_s=res.t_s,
                                           range_v_m=res.range_v_m, vel_v_m_s=res.vel_v_m_s),
                                   dvl.record, res.source_index)
        source, dvl_flags, windows = res.source_index, res.fault_flags, res.dropout_windows_s
    mb_record = None if mb is None else mb.record
    mb_flags = np.zeros((0, 0), dtype=np.uint8)
    if mb is not None:
        spiked, mb_flags = apply_multibeam_spikes(mb.record.range_m, faults, frngs["multibeam_spike"])
        # each beam's time by multibeam.beam_timing (the ping's, or its reception), stated
        beam_t = beam_times_s(sc.multibeam, mb.record.t_s, mb.record.range_m)
        ranges = spiked if faults.multibeam_spike_fraction > 0 else mb.record.range_m
        ranges, side_flags = apply_second_side(ranges, mb.point_b_m, mission.pos_b_m(mb.record.t_s),
                                               world.mesh, faults, sc.multibeam.max_range_m,
                                               frngs["multibeam_second_side"])
        ranges, column_flags = apply_water_column(ranges, faults, sc.multibeam.max_range_m,
                                                  frngs["multibeam_water_column"])
        mb_flags = mb_flags | side_flags | column_flags
        mb_record = replace(mb.record, beam_t_s=beam_t, range_m=ranges)
    span = (float(dvl_record.t_s[0]), float(dvl_record.t_s[-1]))
    if isinstance(mission, MultiLoopMission):  # several loops: every pass with every earlier one
        lc = pass_loop_closures(mission, t_ping, dvl.point_b_m, faults, span)
    else:
        lc = loop_closure_pairs(t_ping, dvl.point_b_m, dvl.clean_vel_v_m_s, faults, frngs["loop_closure"],
                                span)
    lc_record = (LoopClosureRecord(lc.t_late_s, lc.t_early_s, source="icesim")
                 if faults.loop_closures else None)
    timings["faults"] = time.perf_counter() - t0

    survey = Survey(nav=nav, dvl=dvl_record, multibeam=mb_record, loop_closure=lc_record,
                    attrs={"source": "icesim", "scenario": sc.name, "seed": seed},
                    epoch_utc=sc.mission.epoch_utc)
    truth = Truth(
        outline_b_m=outline_xy(world.outline),
        mesh_vertices_b_m=np.asarray(world.mesh.vertices, dtype=float),
        mesh_faces=np.asarray(world.mesh.faces, dtype=np.int64),
        motion_t_s=t_nav,
        motion_pos_ned_m=motion.position_ned_m(t_nav),
        motion_vel_ned_m_s=motion.velocity_ned_m_s(t_nav),
        motion_heading_rad=motion.heading_rad(t_nav),
        motion_rate_rad_s=motion.rate_rad_s(t_nav),
        vehicle_pos_ned_m=pos,
        vehicle_vel_ned_m_s=vel,
        vehicle_pos_b_m=mission.pos_b_m(t_nav),
        vehicle_rpy_rad=rpy,
        dvl_point_b_m=dvl.point_b_m[source],
        dvl_range_v_m=dvl.clean_range_v_m[source],
        dvl_vel_v_m_s=dvl.clean_vel_v_m_s[source],
        multibeam_point_b_m=np.zeros((0, 0, 3)) if mb is None else mb.point_b_m,
        dvl_t_true_s=t_ping[source],
        dvl_source_index=source,
        dvl_fault_flags=dvl_flags,
        dvl_dropout_windows_s=windows,
        multibeam_fault_flags=mb_flags,
        loop_closure_t_late_s=lc.t_late_s,
        loop_closure_t_early_s=lc.t_early_s,
        loop_closure_true_t_early_s=lc.true_t_early_s,
        loop_closure_false=lc.false,
        loop_closure_distance_m=lc.distance_m,
        gps_fix_error_ned_m=nav_faults.gps_error_ned_m,
        ins_jump_t_s=nav_faults.jump_t_s,
        ins_jump_ned_m=nav_faults.jump_ned_m,
        attrs={"seed": seed, "scenario_name": sc.name, "scenario_toml": sc.to_toml(),
               "loop_length_m": mission.loop_length_m, "duration_s": mission.duration_s,
               "planned_duration_s": world.mission.duration_s,
               "distance_m": distance, "noise_free": int(noise_free), "epoch_utc": sc.mission.epoch_utc},
    )
    return survey, truth, timings


def simulate(scenario: Scenario | str | Path, seed: int, *, noise_free: bool = False
             ) -> tuple[Survey, Truth]:
    """Simulate one survey. ``scenario``: a Scenario, a preset name or a TOML path.
    ``noise_free=True`` switches every noise source off (INS drift, DVL, multibeam); the
    scenario's ``[faults]`` are still applied (see the module docstring)."""
    survey, truth, _ = simulate_timed(scenario, seed, noise_free=noise_free)
    return survey, truth


def total_rotation_deg(truth: Truth) -> float:
    """Iceberg rotation over the mission, degrees."""
    return math.degrees(float(truth.motion_heading_rad[-1] - truth.motion_heading_rad[0]))
