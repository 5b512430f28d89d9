"""The DVL beam by beam: a misaligned look axis, a 4-beam Janus array, per-beam noise and dropouts,
and the DVL's fixed scale-factor error. Keys in ``[dvl]`` (:class:`icesim.sections.Dvl`).

Frames: b (iceberg, z down), v (vehicle FRD; the vehicle is level), d (the DVL's own frame, in
which it reports); metres, seconds, radians. The survey states an identity DVL mount, so the
estimator reads d as v: a misalignment is an error it does not know.

- Misalignment: R_vd = Rz(yaw) Ry(pitch) (``misalignment_yaw_deg``, ``misalignment_pitch_deg``).
  A beam of direction e_d in d points along R_vd e_d in v; what the DVL reports in d is R_vdᵀ of
  the v vector.
- Look axis e = (0, ±1, 0) in d: +y (starboard) when the ice is to starboard, −y to port.
- ``beams = "vector"`` (with a misalignment; without one :func:`icesim.sensors.simulate_dvl`
  runs as before): one ray along the look axis, cast in 3-D against the keel (a pitched ray
  leaves the vehicle's depth). Range vector ρ e and velocity R_vdᵀ u_v in d, with the noise of
  ``noise_model`` per d axis, as in :mod:`icesim.sensors`.
- ``beams = "janus"``: four beams, a "+" about the look axis at ``beam_angle_deg`` β: in the
  horizontal plane (forward, aft) e_d = (±sin β, ±cos β, 0) and in the vertical plane (down, up)
  e_d = (0, ±cos β, ±sin β) (the middle sign is the look axis's). Per beam i: the slant range ρ_i
  to the keel and the radial velocity m_i = e_i · u_d(P_i), the velocity of the ice at its hit
  P_i relative to the DVL along the beam (positive: the ice recedes). Noise per beam: model
  "physical": m_i (1 + s) + N(0, velocity_noise_m_s²) (s the per-survey scale factor); model
  "paper": per noise block and beam, f |u| ξ (f = displacement_noise_fraction, |u| the look
  point's speed); range noise N(0, range_noise_m²) per beam. Then ``beam_dropout_fraction`` of
  the beams are lost (independently, "sensor_errors" stream), as is a beam finding no ice within
  max_range_m. A beam more than 1.5 × the ping's shortest beam range saw ice off the near wall
  (past a corner) and is not used (:data:`RANGE_SCREEN`). From the k ≥ 3 valid beams the DVL
  derives the velocity in d by least squares, min Σ (e_i · u − m_i)², and the range vector as
  the look axis's intersection with the least-squares plane n · p = 1 through the hit points
  p_i = ρ_i e_i (exact for 3 beams, and for 4 on a plane wall). A ping with fewer than 3 valid
  beams is logged as lock loss: RDI no-data −32768 in every component. A per-beam noise σ gives
  the derived velocity, per axis, σ/(√2 sin β) along x and z and σ/(2 cos β) along the look
  axis (four valid beams).
- ``scale_factor_error`` k: every velocity reported (the beams' and the derived, or the vector's)
  is (1 + k) × the noisy one.

Random draws: the noise from the "dvl" stream (vector: as in :mod:`icesim.sensors`; Janus: the
scale factor then (n, 4) beam draws, then (n, 4) range draws), the dropouts from the
"sensor_errors" stream (one uniform (n, 4) draw, made only when beam_dropout_fraction > 0).
Misalignment, scale error and dropouts are sensor errors, not noise: ``noise_free`` keeps them.

The truth of a ping (``DvlResult.point_b_m``, ``clean_range_v_m``, ``clean_vel_v_m_s``) is the
DVL's true look axis's hit on the keel, its range vector in v and the noise-free velocity of that
ice relative to the vehicle, in v.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import trimesh

from estimator.frames import rot_z
from estimator.io import DvlRecord
from estimator.io.records import FLAG_SENTINEL
from icesim.mission import MissionPath
from icesim.motion import IcebergMotion
from icesim.ray_mesh import RayCaster
from icesim.scenario import Dvl
from icesim.sensors import DvlResult, RayMissError, VehicleState, ping_times

NO_DATA = -32768.0
"""The RDI no-data value a lock-lost ping is logged with."""

MIN_BEAMS = 3
"""Valid beams a Janus ping needs for a 3-D velocity."""

RANGE_SCREEN = 1.5
"""A Janus beam whose range exceeds this × the ping's shortest valid beam range is not used for
the derived vectors (it saw ice off the near wall, e.g. past a corner); it stays in the beam
records."""


def misalignment_rotation(cfg: Dvl) -> np.ndarray:
    """R_vd = Rz(yaw) Ry(pitch) (3, 3): the true DVL frame d in v."""
    cy, sy = np.cos(cfg.misalignment_yaw_rad), np.sin(cfg.misalignment_yaw_rad)
    cp, sp = np.cos(cfg.misalignment_pitch_rad), np.sin(cfg.misalignment_pitch_rad)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    return rz @ ry


def look_axis(side: str = "starboard") -> np.ndarray:
    """The DVL's look axis in d: +y to starboard, −y to port."""
    return np.array([0.0, 1.0 if side == "starboard" else -1.0, 0.0])


def beam_directions(cfg: Dvl, side: str = "starboard") -> np.ndarray:
    """Unit beam directions in d, (B, 3): the look axis ("vector"), or the Janus "+" (forward,
    aft, down, up) at ``beam_angle_deg`` about it."""
    y = look_axis(side)[1]
    if cfg.beams == "vector":
        return look_axis(side)[None, :]
    c, s = np.cos(cfg.beam_angle_rad), np.sin(cfg.beam_angle_rad)
    return np.array([[s, y * c, 0.0], [-s, y * c, 0.0], [0.0, y * c, s], [0.0, y * c, -s]])


@dataclass(frozen=True)
class BeamDvlResult:
    """The DVL result (record with the beam fields, and the truth per ping)."""

    dvl: DvlResult
    hit_b_m: np.ndarray  # (n, B, 3) true beam hits in b; NaN where a beam found no ice


def _directions_b(st: VehicleState, dirs_v: np.ndarray) -> np.ndarray:
    """(n, B, 3): v directions turned by the vehicle's yaw in b (the vehicle is level)."""
    return rot_z(st.yaw_b_rad[:, None], np.broadcast_to(dirs_v, (st.t_s.size, *dirs_v.shape)))


def velocity_noise(cfg: Dvl, t_s: np.ndarray, clean: np.ndarray, speed: np.ndarray,
                   rng: np.random.Generator) -> np.ndarray:
    """``clean`` (n, K) velocity components with the noise of ``cfg.noise_model``: "paper", per
    block of noise_block_s and component f |u| ξ; "physical", (1 + s) clean + white
    velocity_noise_m_s (s ~ N(0, scale_factor_sigma²), one per survey)."""
    if cfg.noise_model == "paper":
        block = np.floor(t_s / cfg.noise_block_s).astype(np.int64)
        xi = rng.standard_normal((int(block[-1]) + 1, clean.shape[1]))
        return clean + cfg.displacement_noise_fraction * speed[:, None] * xi[block]
    scale = 1.0 + cfg.scale_factor_sigma * rng.standard_normal()
    return scale * clean + cfg.velocity_noise_m_s * rng.standard_normal(clean.shape)


def janus_solution(dirs_d: np.ndarray, beam_range_m: np.ndarray, beam_vel_m_s: np.ndarray,
                   look_d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The DVL's own derivation per ping from its valid beams (not NaN, and within
    :data:`RANGE_SCREEN` × the shortest): velocity (n, 3) by least
    squares, the range vector (n, 3) along ``look_d`` to the least-squares plane n·p = 1 through
    the hits, and the mask (n,) of pings with at least :data:`MIN_BEAMS` valid beams (elsewhere
    the outputs are NaN)."""
    valid = np.isfinite(beam_range_m) & np.isfinite(beam_vel_m_s)
    with np.errstate(invalid="ignore"):
        nearest = np.nanmin(np.where(valid, beam_range_m, np.inf), axis=1)
        valid &= ~(beam_range_m > RANGE_SCREEN * nearest[:, None])   # a return off the near wall
    ok = valid.sum(axis=1) >= MIN_BEAMS
    w = valid.astype(float)
    m = np.where(valid, beam_vel_m_s, 0.0)
    hth = np.einsum("nb,bi,bj->nij", w, dirs_d, dirs_d)
    htm = np.einsum("nb,bi,nb->ni", w, dirs_d, m)
    vel = np.full((beam_range_m.shape[0], 3), np.nan)
    vel[ok] = np.linalg.solve(hth[ok], htm[ok][..., None])[..., 0]
    p = np.where(valid[..., None], beam_range_m[..., None] * dirs_d[None], 0.0)   # hits in d
    ptp = np.einsum("nbi,nbj->nij", p, p)
    pt1 = p.sum(axis=1)
    rng_v = np.full_like(vel, np.nan)
    normal = np.linalg.solve(ptp[ok], pt1[ok][..., None])[..., 0]
    rng_v[ok] = (1.0 / (normal @ look_d))[:, None] * look_d[None]
    return vel, rng_v, ok


def simulate_beam_dvl(cfg: Dvl, mission: MissionPath, motion: IcebergMotion, mesh: trimesh.Trimesh,
                      rng: np.random.Generator, rng_errors: np.random.Generator, noise: bool,
                      side: str = "starboard", caster: RayCaster | None = None) -> BeamDvlResult:
    """DVL pings at ``cfg.rate_hz``, beam by beam (see the module docstring). Raises RayMissError
    when the true look axis finds no ice within max_range_m."""
    t = mission.sensing(ping_times(cfg.rate_hz, mission.duration_s))  # none while it surfaces
    st = VehicleState.at(t, mission, motion)
    caster = RayCaster(mesh) if caster is None else caster
    r_vd = misalignment_rotation(cfg)
    look_d = look_axis(side)
    dirs_d = beam_directions(cfg, side)
    janus = cfg.beams == "janus"
    all_d = np.vstack([look_d[None], dirs_d]) if janus else dirs_d
    dirs_b = _directions_b(st, all_d @ r_vd.T)
    rho = caster.ranges(st.pos_b_m, dirs_b, cfg.max_range_m)
    bad = ~(rho[:, 0] <= cfg.max_range_m)
    if bad.any():
        k = int(np.argmax(bad))
        raise RayMissError(
            f"DVL ping {k} at t = {t[k]:.6g} s: the look axis found no ice within dvl.max_range_m = "
            f"{cfg.max_range_m} m; increase dvl.max_range_m or reduce vehicle.standoff_m")
    hit = st.pos_b_m[:, None, :] + np.where(np.isfinite(rho), rho, np.nan)[..., None] * dirs_b
    u_v = st.ice_point_velocity_v(hit)                          # (n, B', 3), NaN where no hit
    look_v = r_vd @ look_d
    clean_range_v = rho[:, :1] * look_v[None]
    clean_vel_v = u_v[:, 0]
    speed = np.linalg.norm(clean_vel_v, axis=1)
    k_scale = 1.0 + cfg.scale_factor_error
    stated = dict(noise_model=cfg.noise_model, displacement_noise_fraction=cfg.displacement_noise_fraction,
                  velocity_noise_m_s=cfg.velocity_noise_m_s, range_noise_m=cfg.range_noise_m,
                  scale_factor_sigma=cfg.scale_factor_sigma, noise_block_s=None)  # a simulator internal
    if not janus:
        vel_d = clean_vel_v @ r_vd                              # R_vdᵀ u_v per row
        range_d = rho[:, :1] * look_d[None]
        if noise and cfg.noise_enabled:
            vel_d = velocity_noise(cfg, t, vel_d, speed, rng)
            range_d = (rho[:, :1] + cfg.range_noise_m * rng.standard_normal((t.size, 1))) * look_d[None]
        record = DvlRecord(t_s=t, range_v_m=range_d, vel_v_m_s=k_scale * vel_d, **stated)
        return BeamDvlResult(DvlResult(record, hit[:, 0], clean_range_v, clean_vel_v), hit)
    beam_rho = np.where(rho[:, 1:] <= cfg.max_range_m, rho[:, 1:], np.nan)
    beam_vel = np.einsum("bi,nbi->nb", dirs_d @ r_vd.T, u_v[:, 1:])   # e_i·R_vdᵀ u = (R_vd e_i)·u
    if noise and cfg.noise_enabled:
        beam_vel = velocity_noise(cfg, t, beam_vel, speed, rng)
        beam_rho = beam_rho + cfg.range_noise_m * rng.standard_normal(beam_rho.shape)
    beam_vel = k_scale * beam_vel
    if cfg.beam_dropout_fraction > 0:
        lost = rng_errors.random(beam_rho.shape) < cfg.beam_dropout_fraction
        beam_rho = np.where(lost, np.nan, beam_rho)
    beam_rho = np.where(beam_rho > 0, beam_rho, np.nan)
    beam_vel = np.where(np.isnan(beam_rho), np.nan, beam_vel)
    vel_d, range_d, ok = janus_solution(dirs_d, beam_rho, beam_vel, look_d)
    vel_d[~ok] = NO_DATA
    range_d[~ok] = NO_DATA
    record = DvlRecord(t_s=t, range_v_m=range_d, vel_v_m_s=vel_d, beam_dir_v=dirs_d,
                       beam_range_m=beam_rho, beam_vel_m_s=beam_vel, **stated)
    return BeamDvlResult(DvlResult(record, hit[:, 0], clean_range_v, clean_vel_v), hit[:, 1:])


def apply_scale_factor_error(result: DvlResult, cfg: Dvl) -> DvlResult:
    """``result`` (from :func:`icesim.sensors.simulate_dvl`) with its velocities × (1 +
    scale_factor_error); ``result`` itself when the error is 0."""
    if cfg.scale_factor_error == 0:
        return result
    record = replace(result.record, vel_v_m_s=(1.0 + cfg.scale_factor_error) * result.record.vel_v_m_s)
    return replace(result, record=record)


def faulted_beams(record: DvlRecord, before: DvlRecord, source: np.ndarray) -> DvlRecord:
    """``record`` (after :mod:`icesim.faults`, its pings ``source`` of ``before``) with the beam
    records kept consistent: a ping the DVL itself logged as lock loss (too few beams) stays so
    whatever a fault did to it, and a sentinel ping (lock loss, bad velocity) has no beam returns."""
    if not record.has_beams:
        return record
    was_lost = (before.ping_flags[source] & FLAG_SENTINEL) != 0
    if was_lost.any():
        no_data = np.where(was_lost[:, None], NO_DATA, 0.0)
        keep = ~was_lost[:, None]
        record = replace(record, range_v_m=np.where(keep, record.range_v_m, no_data),
                         vel_v_m_s=np.where(keep, record.vel_v_m_s, no_data))
    lost = (record.ping_flags & FLAG_SENTINEL) != 0
    if not lost.any():
        return record
    nan = np.where(lost[:, None], np.nan, 1.0)
    return replace(record, beam_range_m=record.beam_range_m * nan, beam_vel_m_s=record.beam_vel_m_s * nan)
