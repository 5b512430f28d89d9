"""The return mission: hours after the mapping survey, a vehicle comes back to the same iceberg.

:func:`simulate_return` (scenario, seed, ``return.*`` keys: :mod:`icesim.return_plan`) → a
standard :class:`~estimator.io.Survey` (the documented NetCDF format: what the returning vehicle
recorded; the estimator reads it like any survey) and a :class:`~icesim.return_truth.ReturnTruth`.

The world is the mapping survey's (:func:`icesim.simulate.build_world` of the same scenario and
seed): the same outline, keel and :class:`~icesim.motion.IcebergMotion`, which is analytic in t and
is evaluated at T + Δ + t (T the mapping mission's duration as flown, Δ = ``return.hours_after``,
t the return's own clock from 0), so the iceberg has drifted and turned exactly as its motion model
says. Positions in I are in the mapping survey's NED frame (origin: its first GPS fix), so the
return's GPS fixes, its ``nav.pos_ned_m`` and the truth's ``motion_pos_ned_m`` compare directly
with the mapping survey's and its truth's.

The vehicle (:func:`icesim.return_plan.plan_return`: a partial circuit, another depth, or a transit)
has its own INS/DVL navigation with the scenario's nav error model (:func:`icesim.nav.nav_error`),
GPS fixes at its deployment (the first nav sample) and recovery (the last) only
(:func:`icesim.nav.make_nav_record`; the recorded ``pos_ned_m`` is back-smoothed between them, as
the mapping survey's), the scenario's DVL (ranges and velocities on the ice:
:func:`icesim.sensors.simulate_dvl`, or the beam model of :mod:`icesim.dvl_beams`) and, with
``return.multibeam = true``, its multibeam. No ``[faults]`` are applied.

Random streams: the return draws from ``SeedSequence(seed, spawn_key=(9,))``, the tenth child of
the seed after the mapping survey's nine (:data:`icesim.simulate.STREAMS`), split into nav, dvl,
multibeam and sensor_errors. The mapping survey draws nothing from it, so it is bit-identical
whether or not a return is simulated; the same scenario, seed and keys give the same return
survey bit for bit.

Command line (writes ``return_survey.nc``, ``return_truth.nc`` and the truth's TUM trajectories
into ``--out``; ``--mapping`` also the mapping ``survey.nc`` and ``survey.truth.nc``)::

    python -m icesim.return_mission --scenario paper --seed 0 --out DIR \\
        --set return.hours_after=4 --set return.track=transit [--mapping]
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from estimator.io import Survey
from estimator.io.epoch import iso_at, parse_epoch_utc
from icesim.dvl_beams import apply_scale_factor_error, simulate_beam_dvl
from icesim.multibeam_errors import apply_multibeam_errors, beam_times_s
from icesim.nav import make_nav_record, nav_error, path_length_m
from icesim.nav_faults import aborted_mission
from icesim.return_plan import ArcMission, ReturnPlan, ShiftedMotion, plan_return
from icesim.return_truth import ReturnTruth
from icesim.scenario import Scenario, ScenarioError, load
from icesim.sensors import RayMissError, simulate_dvl, simulate_multibeam
from icesim.shapes import outline_xy
from icesim.simulate import STREAMS, build_world

RETURN_STREAMS = ("nav", "dvl", "multibeam", "sensor_errors")


def return_streams(seed: int) -> dict[str, np.random.Generator]:
    """The return's generators: children of ``SeedSequence(seed, spawn_key=(9,))`` (module docstring)."""
    parent = np.random.SeedSequence(int(seed), spawn_key=(len(STREAMS),))
    return {name: np.random.default_rng(c)
            for name, c in zip(RETURN_STREAMS, parent.spawn(len(RETURN_STREAMS)), strict=True)}


def as_plan(plan: ReturnPlan | Mapping[str, Any] | None) -> ReturnPlan:
    """A :class:`ReturnPlan` from a plan, a mapping of ``return.*`` keys, or None (the defaults)."""
    if plan is None:
        return ReturnPlan()
    return plan if isinstance(plan, ReturnPlan) else ReturnPlan.from_mapping(plan)


def simulate_return(scenario: Scenario | str | Path, seed: int,
                    plan: ReturnPlan | Mapping[str, Any] | None = None, *, noise_free: bool = False
                    ) -> tuple[Survey, ReturnTruth]:
    """Simulate the return mission to the iceberg of ``scenario`` (a Scenario, a preset name or a
    TOML path) and ``seed`` (module docstring). ``plan``: a :class:`~icesim.return_plan.ReturnPlan`
    or a mapping of its keys (``{"hours_after": 4, "track": "transit"}``, or with the ``return.``
    prefix); None: the defaults (3 h after, a 500 m partial circuit from bearing 0 at the mapping
    depth). ``noise_free=True`` switches the INS, DVL and multibeam noise off.

    Returns the return ``Survey`` (times from 0 at the return's start; ``epoch_utc`` the mapping
    epoch + T + Δ; NED positions in the mapping survey's frame; ``attrs["mission"] = "return"``) and
    its :class:`~icesim.return_truth.ReturnTruth` (the vehicle's pose in b and the iceberg's NED pose
    and rates at the nav times). ScenarioError naming the key for a bad ``return.*`` value or a
    track that meets the ice or leaves the DVL's range."""
    sc = load(scenario)
    seed = int(seed)
    plan = as_plan(plan)
    world = build_world(sc, seed)
    mapping_t = aborted_mission(world.mission, sc.faults, sc.nav.rate_hz).duration_s  # T, as flown
    offset = mapping_t + plan.delay_s
    motion = ShiftedMotion(world.motion, offset)
    path = plan_return(sc, plan, world.outline, world.mesh)
    rngs = return_streams(seed)
    noise = not noise_free
    speed = path.speed_m_s

    # navigation: the scenario's INS error model, fixes at deployment and recovery
    t_nav = np.arange(round(path.duration_s * sc.nav.rate_hz) + 1) / sc.nav.rate_hz
    pos = path.pos_ned_m(t_nav, motion)
    vel = path.vel_ned_m_s(t_nav, motion)
    rpy = path.rpy_rad(t_nav, motion)
    distance = path_length_m(t_nav, vel)
    nav_err, stated, rpy_rec = nav_error(sc.nav, t_nav, vel, rpy, rngs["nav"], noise, distance,
                                         speed_m_s=speed, latitude_deg=sc.motion.latitude_deg)
    nav = make_nav_record(t_nav, pos, vel, rpy_rec, nav_err, stated.drift_fraction, stated)

    # DVL on the ice (the same models as the mapping survey's)
    try:
        if sc.dvl.beam_model:
            dvl = simulate_beam_dvl(sc.dvl, path, motion, world.mesh, rngs["dvl"], rngs["sensor_errors"],
                                    noise, side=sc.vehicle.side).dvl
        else:
            dvl = apply_scale_factor_error(simulate_dvl(sc.dvl, path, motion, world.mesh, rngs["dvl"], noise),
                                           sc.dvl)
    except RayMissError as exc:
        raise ScenarioError(f"scenario key 'return.length_m' = {plan.length_m!r} (return.track = "
                            f"{plan.track!r}, return.start_bearing_deg = {plan.start_bearing_deg!r}): "
                            f"the track leaves the DVL's range of the ice: {exc}") from None

    mb = None
    if plan.multibeam:
        cfg = replace(sc.multibeam, enabled=True)
        mb = simulate_multibeam(cfg, path, motion, world.mesh, rngs["multibeam"], noise)
        mb = apply_multibeam_errors(cfg, mb, path.pos_b_m(mb.record.t_s))
        mb = replace(mb, record=replace(mb.record, beam_t_s=beam_times_s(cfg, mb.record.t_s,
                                                                         mb.record.range_m)))

    epoch = sc.mission.epoch_utc
    epoch_return = None if epoch is None else iso_at(parse_epoch_utc(epoch), offset)
    survey = Survey(nav=nav, dvl=dvl.record, multibeam=None if mb is None else mb.record,
                    attrs={"source": "icesim", "scenario": sc.name, "seed": seed, "mission": "return"},
                    epoch_utc=epoch_return)
    t_dvl = dvl.record.t_s
    truth = ReturnTruth(
        outline_b_m=outline_xy(world.outline),
        mesh_vertices_b_m=np.asarray(world.mesh.vertices, dtype=float),
        mesh_faces=np.asarray(world.mesh.faces, dtype=np.int64),
        motion_t_s=t_nav,
        mapping_t_s=t_nav + offset,
        motion_pos_ned_m=motion.position_ned_m(t_nav),
        motion_vel_ned_m_s=motion.velocity_ned_m_s(t_nav),
        motion_heading_rad=motion.heading_rad(t_nav),
        motion_rate_rad_s=motion.rate_rad_s(t_nav),
        vehicle_pos_b_m=path.pos_b_m(t_nav),
        vehicle_vel_b_m_s=path.vel_b_m_s(t_nav),
        vehicle_yaw_b_rad=path.yaw_b_rad(t_nav),
        vehicle_pos_ned_m=pos,
        vehicle_vel_ned_m_s=vel,
        vehicle_rpy_rad=rpy,
        dvl_t_s=np.asarray(t_dvl, dtype=float),
        dvl_point_b_m=dvl.point_b_m,
        dvl_range_v_m=dvl.clean_range_v_m,
        dvl_vel_v_m_s=dvl.clean_vel_v_m_s,
        multibeam_point_b_m=np.zeros((0, 0, 3)) if mb is None else mb.point_b_m,
        attrs={"seed": seed, "scenario_name": sc.name, "scenario_toml": sc.to_toml(),
               "return_toml": _toml(plan.to_dict()), "track": plan.track,
               "hours_after": float(plan.hours_after), "mapping_duration_s": float(mapping_t),
               "start_on_mapping_clock_s": float(offset), "duration_s": float(path.duration_s),
               "distance_m": float(distance), "loop_length_m": float(path.loop_length_m),
               "start_arc_m": float(path.start_m) if isinstance(path, ArcMission) else float("nan"),
               "noise_free": int(noise_free), "epoch_utc": epoch_return, "mapping_epoch_utc": epoch},
    )
    return survey, truth


def _toml(keys: Mapping[str, Any]) -> str:
    import tomli_w

    return tomli_w.dumps({"return": dict(keys)})


# ---- command line ------------------------------------------------------------------------------------
EPILOG = """\
return keys (--set return.KEY=VALUE; see icesim.return_plan):
  hours_after (h, default 3), track = "partial" | "depth" | "transit", start_bearing_deg (in b,
  clockwise from x), length_m (default 500), depth_m, standoff_m, speed_m_s (unset: vehicle.*),
  multibeam (default false)

outputs (in --out):
  return_survey.nc          the return survey (the standard survey format)
  return_truth.nc           its truth: vehicle pose in b, iceberg pose and rates in NED (group /truth)
  return_truth.*.tum        the true trajectories as TUM (iceberg in NED, vehicle in b)
  survey.nc, survey.truth.nc  with --mapping: the mapping survey of the same scenario and seed

examples:
  python -m icesim.return_mission --scenario paper --seed 0 --out /tmp/ret --mapping
  python -m icesim.return_mission --scenario paper --set return.track=transit --set return.hours_after=6
exit status: 0 on success, 2 on bad input (the message names the key and value).
"""


def build_parser() -> argparse.ArgumentParser:
    from estimator.commandline import add_standard_options, program_name

    p = argparse.ArgumentParser(
        prog=program_name("icesim.return_mission", "icesim-return"),
        description="Simulate a return mission to the iceberg of a mapping survey, hours later: "
                    "writes a return survey and its truth.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="paper", help="preset name or scenario TOML (default: %(default)s)")
    p.add_argument("--seed", default="0", help="integer seed >= 0 (default: %(default)s)")
    p.add_argument("--out", default=".", help="output folder (made if missing; default: %(default)s)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="a scenario key (e.g. vehicle.depth_m=60) or a return key (return.track=depth); "
                        "value parsed as TOML; repeatable")
    p.add_argument("--mapping", action="store_true",
                   help="also write the mapping survey and its truth (survey.nc, survey.truth.nc)")
    p.add_argument("--noise-free", action="store_true", help="switch off every noise source")
    add_standard_options(p)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    from estimator.commandline import run
    from estimator.errors import SurveyError

    return run(_main, argv, errors=(ScenarioError, SurveyError))


def _main(argv: Sequence[str] | None) -> int:
    from estimator.commandline import check_output_dir, configure_logging, parse_assignments, parse_seed
    from icesim.__main__ import load_scenario
    from icesim.return_truth import write_return_truth
    from icesim.survey import write_survey, write_truth
    from icesim.truth_tum import write_truth_tum

    args = build_parser().parse_args(argv)
    configure_logging(args)
    seed = parse_seed(args.seed, "--seed")
    keys = parse_assignments(args.overrides, "--set")
    plan = ReturnPlan.from_mapping({k: v for k, v in keys.items() if k.startswith("return.")})
    scenario = load_scenario(args.scenario)
    others = {k: v for k, v in keys.items() if not k.startswith("return.")}
    if others:
        scenario = scenario.with_overrides(others)
    out = check_output_dir(args.out, "--out")
    survey, truth = simulate_return(scenario, seed, plan, noise_free=args.noise_free)
    out.mkdir(parents=True, exist_ok=True)
    write_survey(survey, out / "return_survey.nc")
    write_return_truth(truth, out / "return_truth.nc")
    write_truth_tum(truth, out, stem="return_truth")
    if args.mapping:
        from icesim.simulate import simulate

        m_survey, m_truth = simulate(scenario, seed, noise_free=args.noise_free)
        write_survey(m_survey, out / "survey.nc")
        write_truth(m_truth, out / "survey.truth.nc")
    heading = float(np.degrees(truth.motion_heading_rad[0])) % 360.0
    drift = float(np.linalg.norm(truth.motion_pos_ned_m[0, :2]))
    print(f"{scenario.name} seed {seed}: return {plan.track} of {truth.attrs['duration_s']:.1f} s, "
          f"{plan.hours_after:g} h after the mapping survey's end; iceberg heading "
          f"{heading:.2f} deg, b origin {drift:.1f} m from the NED origin; DVL "
          f"{survey.dvl.t_s.size} pings -> {out / 'return_survey.nc'}, {out / 'return_truth.nc'}"
          + (f", {out / 'survey.nc'}" if args.mapping else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
