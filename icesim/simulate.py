"""Scenario + seed → (Survey, Truth): the simulator's one entry point.

Random streams: ``np.random.SeedSequence(seed).spawn(8)``, used in this fixed order:
0 motion, 1 nav, 2 dvl, 3 multibeam, 4–7 spare (future sensors). The iceberg's shape comes from
``iceberg.shape_seed`` alone. Switching one sensor's noise, or the multibeam itself, on or off thus
leaves every other record bit-identical.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
import trimesh

from estimator.survey import Survey
from icesim.mission import Mission
from icesim.motion import IcebergMotion
from icesim.nav import draw_nav_error, make_nav_record, path_length_m
from icesim.scenario import Scenario, load
from icesim.sensors import simulate_dvl, simulate_multibeam
from icesim.shapes import make_keel, make_outline, outline_xy
from icesim.survey import Truth

STREAMS = ("motion", "nav", "dvl", "multibeam", "spare4", "spare5", "spare6", "spare7")


def streams(seed: int) -> dict[str, np.random.Generator]:
    """One independent generator per component, in the documented order."""
    children = np.random.SeedSequence(seed).spawn(len(STREAMS))
    return {name: np.random.default_rng(c) for name, c in zip(STREAMS, children, strict=True)}


@dataclass(frozen=True)
class World:
    """The true world of one run: outline and keel (b), the loop (b), the iceberg motion (I)."""

    outline: shapely.Polygon
    mesh: trimesh.Trimesh
    mission: Mission
    motion: IcebergMotion


def build_world(scenario: Scenario | str | Path, seed: int,
                timings: dict[str, float] | None = None) -> World:
    """Shape, keel, mission and motion for ``scenario`` and ``seed`` (no sensors)."""
    sc = load(scenario)
    t0 = time.perf_counter()
    outline = make_outline(sc.iceberg)
    mesh = make_keel(sc.iceberg, outline)
    t1 = time.perf_counter()
    mission = Mission.from_outline(outline, sc.vehicle, sc.nav.rate_hz)
    motion = IcebergMotion.draw(sc.motion, streams(seed)["motion"]).anchored(mission.pos_b_m(0.0))
    t2 = time.perf_counter()
    if timings is not None:
        timings["shape"] = t1 - t0
        timings["mission"] = t2 - t1
    return World(outline, mesh, mission, motion)


def simulate_timed(scenario: Scenario | str | Path, seed: int, *, noise_free: bool = False
                   ) -> tuple[Survey, Truth, dict[str, float]]:
    """As :func:`simulate`, also returning wall times (s) per stage: shape, mission, nav, dvl,
    multibeam."""
    sc = load(scenario)
    seed = int(seed)
    timings: dict[str, float] = {}
    world = build_world(sc, seed, timings)
    rngs = streams(seed)
    mission, motion = world.mission, world.motion
    noise = not noise_free

    t0 = time.perf_counter()
    n = round(mission.duration_s * sc.nav.rate_hz)
    t_nav = np.arange(n + 1) / sc.nav.rate_hz
    pos = mission.pos_ned_m(t_nav, motion)
    vel = mission.vel_ned_m_s(t_nav, motion)
    rpy = mission.rpy_rad(t_nav, motion)
    distance = path_length_m(t_nav, vel)
    err = draw_nav_error(t_nav, distance, sc.nav.drift_fraction, rngs["nav"],
                         enabled=noise and sc.nav.noise_enabled,
                         schuler_ratio=sc.nav.schuler_ratio,
                         random_error_ratio=sc.nav.random_error_ratio,
                         correlation_s=sc.nav.error_correlation_s)
    nav = make_nav_record(t_nav, pos, vel, rpy, err, sc.nav.drift_fraction)
    timings["nav"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    dvl = simulate_dvl(sc.dvl, mission, motion, world.mesh, rngs["dvl"], noise)
    timings["dvl"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    mb = None
    if sc.multibeam.enabled:
        mb = simulate_multibeam(sc.multibeam, mission, motion, world.mesh, rngs["multibeam"], noise)
    timings["multibeam"] = time.perf_counter() - t0

    survey = Survey(nav=nav, dvl=dvl.record, multibeam=None if mb is None else mb.record,
                    attrs={"source": "icesim", "scenario": sc.name, "seed": seed})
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
        dvl_point_b_m=dvl.point_b_m,
        dvl_range_v_m=dvl.clean_range_v_m,
        dvl_vel_v_m_s=dvl.clean_vel_v_m_s,
        multibeam_point_b_m=np.zeros((0, 0, 3)) if mb is None else mb.point_b_m,
        attrs={"seed": seed, "scenario_name": sc.name, "scenario_toml": sc.to_toml(),
               "loop_length_m": mission.loop_length_m, "duration_s": mission.duration_s,
               "distance_m": distance, "noise_free": int(noise_free)},
    )
    return survey, truth, timings


def simulate(scenario: Scenario | str | Path, seed: int, *, noise_free: bool = False
             ) -> tuple[Survey, Truth]:
    """Simulate one survey. ``scenario``: a Scenario, a preset name or a TOML path.
    ``noise_free=True`` switches every noise source off (INS drift, DVL, multibeam)."""
    survey, truth, _ = simulate_timed(scenario, seed, noise_free=noise_free)
    return survey, truth


def total_rotation_deg(truth: Truth) -> float:
    """Iceberg rotation over the mission, degrees."""
    return math.degrees(float(truth.motion_heading_rad[-1] - truth.motion_heading_rad[0]))
