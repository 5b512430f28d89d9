"""The return mission's plan: when it starts, which track it follows, at which depth, stand-off and
speed. Frame b (= B, the iceberg frame: metres, z down, origin at the waterline outline's
centroid); seconds from the return's own start; angles in degrees in the keys, radians inside.

Keys (``return.*``, given as ``--set return.KEY=VALUE`` to ``python -m icesim.return_mission`` or
as a mapping to :meth:`ReturnPlan.from_mapping`; they are not part of the mapping
:class:`~icesim.scenario.Scenario`, so the mapping survey and its truth do not depend on them):

- ``hours_after`` (h, default 3, in (0, 48]): the return starts this long after the mapping survey
  ended (the mapping mission's duration as flown, T): at t = T + Δ on the mapping clock.
- ``track``: ``"partial"`` (default: the mapping survey's wall-following loop, from
  ``start_bearing_deg`` along ``length_m`` of the loop, at the mapping depth unless ``depth_m`` is
  set), ``"depth"`` (the same at another depth: ``depth_m`` must be set and differ from
  ``vehicle.depth_m``), or ``"transit"`` (a straight run of ``length_m`` along the tangent of the
  loop at ``start_bearing_deg``, centred there: the vehicle is at the stand-off from the ice at the
  middle of the run and farther at its ends).
- ``start_bearing_deg`` (default 0): where the track starts (partial, depth) or passes closest
  (transit): the point of the loop whose bearing from b's origin, clockwise from b's x axis, is
  nearest to this.
- ``length_m`` (m, default 500): the track's length; a partial circuit at most one loop (a full
  circuit is ``length_m`` = the loop's length or more: it is then cut to exactly one loop).
- ``depth_m``, ``standoff_m``, ``speed_m_s``: unset (default) takes the scenario's ``vehicle.*``.
- ``multibeam`` (default false): simulate the multibeam (the scenario's ``[multibeam]`` table,
  whether or not the mapping survey had it on).

The vehicle looks at the ice on the scenario's ``vehicle.side`` and runs the loop in the mapping
survey's sense. Its stand-off, depth and speed are constant (no ``*_range`` variation), it makes
one pass (no several loops, no surfacing in between) and no ``[faults]`` are applied.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
import shapely
import trimesh

from icesim.mission import Mission, MissionPath
from icesim.mission_plan import envelope
from icesim.motion import IcebergMotion
from icesim.scenario import Scenario, ScenarioError
from icesim.section_checks import check_bool, check_positive, fail

TRACKS = ("partial", "depth", "transit")
MAX_HOURS_AFTER = 48.0
_BEARING_STEP_M = 1.0  # the loop is sampled this finely to find the start bearing
_TRANSIT_ITERATIONS = 20  # pushes of a transit line out to the stand-off
_TRANSIT_TOLERANCE_M = 0.01


@dataclass(frozen=True)
class ReturnPlan:
    """The ``return.*`` keys (module docstring); ``None``: the scenario's ``vehicle.*`` value."""

    hours_after: float = 3.0
    track: str = "partial"
    start_bearing_deg: float = 0.0
    length_m: float = 500.0
    depth_m: float | None = None
    standoff_m: float | None = None
    speed_m_s: float | None = None
    multibeam: bool = False

    def __post_init__(self) -> None:
        check_positive("return", self, "hours_after", "length_m")
        if self.hours_after > MAX_HOURS_AFTER:
            fail("return.hours_after", self.hours_after, f"must be at most {MAX_HOURS_AFTER:g} h")
        if self.track not in TRACKS:
            fail("return.track", self.track, f"must be one of {list(TRACKS)}")
        value = self.start_bearing_deg
        if not isinstance(value, int | float) or isinstance(value, bool) or not math.isfinite(value):
            fail("return.start_bearing_deg", value, "must be a finite number")
        for name in ("depth_m", "standoff_m", "speed_m_s"):
            if getattr(self, name) is not None:
                check_positive("return", self, name)
        check_bool("return", self, "multibeam")
        if self.track == "depth" and self.depth_m is None:
            fail("return.depth_m", None, "must be set for return.track = 'depth'")

    @classmethod
    def from_mapping(cls, keys: Mapping[str, Any]) -> ReturnPlan:
        """A plan from ``{"hours_after": 2, ...}`` or ``{"return.hours_after": 2, ...}``; an
        unknown key is a ScenarioError naming it."""
        known = {f.name for f in fields(cls)}
        out = {}
        for key, value in keys.items():
            name = key.removeprefix("return.")
            if name not in known:
                fail(f"return.{name}", value, f"unknown key; the return's keys are {sorted(known)}")
            out[name] = float(value) if isinstance(value, int) and not isinstance(value, bool) and \
                name not in ("track", "multibeam") else value
        return cls(**out)

    @property
    def start_bearing_rad(self) -> float:
        return math.radians(self.start_bearing_deg)

    @property
    def delay_s(self) -> float:
        """Δ, the time from the mapping survey's end to the return's start, s."""
        return 3600.0 * self.hours_after

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}


@dataclass(frozen=True)
class ShiftedMotion:
    """The iceberg's motion on the return's clock: ``base`` (analytic in t, :class:`IcebergMotion`)
    evaluated at t + ``offset_s`` (offset = T + Δ on the mapping clock). Positions in I (NED, m),
    heading ψ (rad, unwrapped), rates (m/s, rad/s)."""

    base: IcebergMotion
    offset_s: float

    def position_ned_m(self, t_s: np.ndarray) -> np.ndarray:
        return self.base.position_ned_m(np.asarray(t_s, dtype=float) + self.offset_s)

    def velocity_ned_m_s(self, t_s: np.ndarray) -> np.ndarray:
        return self.base.velocity_ned_m_s(np.asarray(t_s, dtype=float) + self.offset_s)

    def heading_rad(self, t_s: np.ndarray) -> np.ndarray:
        return self.base.heading_rad(np.asarray(t_s, dtype=float) + self.offset_s)

    def rate_rad_s(self, t_s: np.ndarray) -> np.ndarray:
        return self.base.rate_rad_s(np.asarray(t_s, dtype=float) + self.offset_s)


@dataclass(frozen=True)
class ArcMission(Mission):
    """The mapping survey's kind of loop (:class:`~icesim.mission.Mission`) run from arc length
    ``start_m`` (m along the loop from its northernmost point) for ``duration_s``."""

    start_m: float = 0.0

    def _u(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = np.mod(self.start_m + self.side_sign * self.speed_m_s * np.asarray(t_s, dtype=float),
                   self.loop_length_m)
        u = s / self.loop_length_m + self.u_of_s(s)
        du_ds = 1.0 / self.loop_length_m + self.u_of_s(s, 1)
        return np.mod(u, 1.0), du_ds


@dataclass(frozen=True)
class TransitMission(MissionPath):
    """A straight run in b from ``start_b_m`` (x, y; m) along the unit ``direction_b`` (x, y) at
    ``speed_m_s`` and the constant ``depth_m``; ice on the side ``side_sign`` (+1 starboard)."""

    start_b_m: tuple[float, float]
    direction_b: tuple[float, float]
    speed_m_s: float
    depth_m: float
    duration_s: float
    side_sign: int
    loop_length_m: float

    @property
    def constant_depth_m(self) -> float:
        return self.depth_m

    def pos_b_m(self, t_s: np.ndarray) -> np.ndarray:
        t = np.asarray(t_s, dtype=float)
        xy = np.asarray(self.start_b_m) + self.speed_m_s * t[..., None] * np.asarray(self.direction_b)
        return np.concatenate([xy, np.full((*t.shape, 1), self.depth_m)], axis=-1)

    def vel_b_m_s(self, t_s: np.ndarray) -> np.ndarray:
        t = np.asarray(t_s, dtype=float)
        v = np.array([*(self.speed_m_s * np.asarray(self.direction_b)), 0.0])
        return np.broadcast_to(v, (*t.shape, 3)).copy()


def _nav_duration_s(length_m: float, speed_m_s: float, clock_hz: float) -> float:
    """length / speed rounded up to a whole number of nav-clock periods (as the mapping mission)."""
    return math.ceil(length_m / speed_m_s * clock_hz - 1e-9) / clock_hz


def start_arc_m(loop: Mission, bearing_rad: float) -> float:
    """The arc length (m) of the loop's point whose bearing from b's origin (clockwise from x) is
    nearest to ``bearing_rad``."""
    s = np.arange(0.0, loop.loop_length_m, _BEARING_STEP_M)
    q = loop.pos_b_m(loop.side_sign * s / loop.speed_m_s)  # the Mission runs s = side · v · t
    gap = np.angle(np.exp(1j * (np.arctan2(q[:, 1], q[:, 0]) - bearing_rad)))
    return float(s[int(np.argmin(np.abs(gap)))])


def plan_return(sc: Scenario, plan: ReturnPlan, outline: shapely.Polygon, mesh: trimesh.Trimesh
                ) -> MissionPath:
    """The return's path in b for scenario ``sc`` around the keel ``mesh`` (waterline ``outline``).
    ScenarioError naming the key for a depth below the keel or a transit that meets the ice."""
    veh = sc.vehicle
    depth = veh.depth_m if plan.depth_m is None else float(plan.depth_m)
    if plan.track == "depth" and depth == veh.depth_m:
        fail("return.depth_m", plan.depth_m, f"must differ from vehicle.depth_m = {veh.depth_m} for "
             "return.track = 'depth'")
    if depth >= sc.iceberg.draft_m:
        fail("return.depth_m", depth, f"must be shallower than the keel draft {sc.iceberg.draft_m} m")
    vehicle = replace(veh, depth_m=depth,
                      standoff_m=veh.standoff_m if plan.standoff_m is None else float(plan.standoff_m),
                      speed_m_s=veh.speed_m_s if plan.speed_m_s is None else float(plan.speed_m_s),
                      standoff_range_m=(0.0, 0.0), depth_range_m=(0.0, 0.0), speed_range_m_s=(0.0, 0.0),
                      loops=1, loop_depths_m=())
    loop = Mission.from_outline(envelope(outline, mesh, depth, depth), vehicle, sc.nav.rate_hz)
    s0 = start_arc_m(loop, plan.start_bearing_rad)
    clock = sc.nav.rate_hz
    if plan.track in ("partial", "depth"):
        length = min(plan.length_m, loop.loop_length_m)
        return ArcMission(loop.tck, loop.u_of_s, loop.loop_length_m, loop.speed_m_s, loop.depth_m,
                          _nav_duration_s(length, loop.speed_m_s, clock), loop.side_sign, start_m=s0)
    arc = ArcMission(loop.tck, loop.u_of_s, loop.loop_length_m, loop.speed_m_s, loop.depth_m, 1.0,
                     loop.side_sign, start_m=s0)
    mid = arc.pos_b_m(np.zeros(1))[0, :2]
    v = arc.vel_b_m_s(np.zeros(1))[0, :2]
    direction = v / np.linalg.norm(v)
    away = -loop.side_sign * np.array([-direction[1], direction[0]])  # from the ice (opposite the look)
    ice = envelope(outline, mesh, depth, depth)
    start = mid - 0.5 * plan.length_m * direction
    for _ in range(_TRANSIT_ITERATIONS):  # push the line out until its nearest ice is at the stand-off
        segment = shapely.LineString([start, start + plan.length_m * direction])
        clearance = float(shapely.distance(segment, ice))
        if clearance >= vehicle.standoff_m - _TRANSIT_TOLERANCE_M:
            break
        start = start + (vehicle.standoff_m - clearance) * away
    else:
        fail("return.start_bearing_deg", plan.start_bearing_deg,
             f"no straight transit of return.length_m = {plan.length_m} m keeps the stand-off "
             f"{vehicle.standoff_m} m there; pick another bearing or a shorter transit")
    return TransitMission((float(start[0]), float(start[1])), (float(direction[0]), float(direction[1])),
                          loop.speed_m_s, depth, _nav_duration_s(plan.length_m, loop.speed_m_s, clock),
                          loop.side_sign, plan.length_m)


__all__ = ["ArcMission", "ReturnPlan", "ScenarioError", "ShiftedMotion", "TransitMission", "plan_return",
           "start_arc_m"]
