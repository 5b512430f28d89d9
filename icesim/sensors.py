"""DVL and multibeam: ray casting against the true keel, exact kinematics, and noise.

Frames: b (iceberg, z down), I (NED), v (vehicle FRD); metres, seconds, radians. The vehicle is
level, so its y–z plane is the vertical plane through the vehicle normal to its forward axis.

DVL (side-looking, one range vector per ping). r_v = (0, ±ρ, 0): the ray along +y_v (ice to
starboard, ``vehicle.side = "starboard"``) or −y_v (port) cast against the keel's cross-section at
the vehicle's depth at the ping (a constant depth: one cut, as before; a varying depth: the exact
cut at each ping's own depth, :class:`icesim.keel_slices.KeelSlicer`). u_v = R_vI (ẋ_point − ẋ_v),
where ẋ_point = ṗ + ψ̇ J R_Ib x_point is the inertial velocity of the ensonified ice (rotation included).

DVL noise, model "paper": time is cut into blocks of ``noise_block_s``; per block and per v axis
ξ ~ N(0, 1), and u_noisy = u + f |u| ξ_block (f = displacement_noise_fraction). Integrated over a
block, the displacement relative to the ice is then off by σ = f × the distance travelled relative
to the ice in that block, per axis — the paper's "1 % of distance" at the raw-data level.
Model "physical": u_noisy = (1 + s) u + w with a per-survey scale factor s ~ N(0, scale_factor_σ²)
and white per-ping, per-axis w ~ N(0, velocity_noise_m_s²). Both models add range noise
N(0, range_noise_m²) along the beam.

Multibeam: ``n_beams`` beams at angles a = linspace(−fan/2, fan/2) in the v y–z plane, from +y
towards +z, direction (0, cos a, sin a); looking to port, the fan is centred on a = π: a =
linspace(π − fan/2, π + fan/2) (beam 0 the lowest, as the mirror image of the starboard fan read
from the other end, so a swath's triangles keep their winding), wrapped to (−π, π]. The fan plane
is the vertical plane through the vehicle at its depth at the ping. Ranges are the nearest hits
on the keel mesh (the mesh cut by the fan plane, then 2-D ray/segment intersection); misses and
hits beyond max_range_m are NaN. Noise N(0, range_noise_m²) on valid ranges.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from estimator.frames import j_times, rot_z
from estimator.io import DvlRecord, MultibeamRecord
from icesim.keel_slices import KeelSlicer
from icesim.mission import MissionPath
from icesim.motion import IcebergMotion
from icesim.scenario import Dvl, Multibeam, ScenarioError


class RayMissError(ScenarioError):
    """A DVL ping found no ice within range: the scenario is not a sane wall-following survey."""


def ping_times(rate_hz: float, duration_s: float) -> np.ndarray:
    """Ping clock k / rate_hz, strictly inside (0, T)."""
    n = int(np.ceil(duration_s * rate_hz)) + 1
    t = np.arange(1, n) / rate_hz
    return t[t < duration_s]


def cross_section_b_m(mesh: trimesh.Trimesh, depth_m: float) -> np.ndarray:
    """The keel cut by the horizontal plane z = depth_m: segments (S, 2, 2) in b (x, y)."""
    seg = trimesh.intersections.mesh_plane(mesh, plane_normal=[0.0, 0.0, 1.0],
                                           plane_origin=[0.0, 0.0, depth_m])
    return np.asarray(seg)[:, :, :2]


def cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def cast_rays_2d(origin: np.ndarray, direction: np.ndarray, seg: np.ndarray,
                 chunk: int = 256, reach: float | None = None) -> np.ndarray:
    """Nearest positive distance along unit rays (M, 2) from ``origin`` (M, 2) to segments
    (S, 2, 2); inf where a ray hits nothing.

    ``reach`` (m) prunes: each chunk of rays is cast against the segments whose box meets the
    chunk's origins' box grown by ``reach`` / 4 only (a hit that near lies in both boxes); a ray
    that finds nothing that near is cast again with ``reach``, and then against all segments. The
    distances are those of the full cast, bit for bit (the same operations on the same numbers; a
    minimum does not depend on what else it is taken over). The DVL's 12 500 pings against a
    2 048-segment cut: ~30 × fewer ray–segment pairs."""
    a, e = seg[:, 0], seg[:, 1] - seg[:, 0]
    if reach is None:
        return np.concatenate([_cast_chunk(origin[lo:lo + chunk], direction[lo:lo + chunk], a, e)
                               for lo in range(0, origin.shape[0], chunk)] or [np.zeros(0)])
    out = np.full(origin.shape[0], np.inf)
    s_lo, s_hi = np.minimum(seg[:, 0], seg[:, 1]), np.maximum(seg[:, 0], seg[:, 1])
    todo = np.arange(origin.shape[0])
    for near_m in (0.25 * reach, reach):
        for lo in range(0, todo.size, chunk):
            idx = todo[lo:lo + chunk]
            o = origin[idx]
            near = np.all((s_hi >= o.min(axis=0) - near_m) & (s_lo <= o.max(axis=0) + near_m), axis=1)
            out[idx] = _cast_chunk(o, direction[idx], a[near], e[near])
        todo = todo[~(out[todo] <= near_m)]
    if todo.size:
        out[todo] = cast_rays_2d(origin[todo], direction[todo], seg, chunk)
    return out


def _cast_chunk(o: np.ndarray, d: np.ndarray, a: np.ndarray, e: np.ndarray) -> np.ndarray:
    """:func:`cast_rays_2d` of rays ``o``, ``d`` (m, 2) against segments from ``a`` along ``e`` (S, 2)."""
    if a.shape[0] == 0:
        return np.full(o.shape[0], np.inf)
    o, d = o[:, None, :], d[:, None, :]
    rel = a[None] - o
    den = cross2(d, e[None])
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = cross2(rel, e[None]) / den
        tt = cross2(rel, d) / den
    ok = (den != 0) & (rho > 0) & (tt >= 0) & (tt <= 1)
    return np.where(ok, rho, np.inf).min(axis=1)


@dataclass(frozen=True)
class VehicleState:
    """Vehicle and iceberg state at a set of times (all arrays have leading dimension n)."""

    t_s: np.ndarray
    pos_b_m: np.ndarray
    yaw_b_rad: np.ndarray
    heading_rad: np.ndarray  # ψ
    rate_rad_s: np.ndarray  # ψ̇
    ice_vel_ned_m_s: np.ndarray  # ṗ
    vel_ned_m_s: np.ndarray  # ẋ_v
    yaw_rad: np.ndarray  # vehicle yaw in I

    @classmethod
    def at(cls, t_s: np.ndarray, mission: MissionPath, motion: IcebergMotion) -> VehicleState:
        rpy = mission.rpy_rad(t_s, motion)
        return cls(t_s, mission.pos_b_m(t_s), mission.yaw_b_rad(t_s), motion.heading_rad(t_s),
                   motion.rate_rad_s(t_s), motion.velocity_ned_m_s(t_s),
                   mission.vel_ned_m_s(t_s, motion), rpy[:, 2])

    def ice_point_velocity_v(self, point_b_m: np.ndarray) -> np.ndarray:
        """R_vI (ẋ_point − ẋ_v) for a b-frame point per time; (n, ..., 3) with broadcasting."""
        psi = self.heading_rad.reshape(self.heading_rad.shape + (1,) * (point_b_m.ndim - 2))
        rate = self.rate_rad_s.reshape(psi.shape)
        x_i = rot_z(psi, point_b_m)
        rel = (self.ice_vel_ned_m_s.reshape((*psi.shape, 3)) + rate[..., None] * j_times(x_i)
               - self.vel_ned_m_s.reshape((*psi.shape, 3)))
        return rot_z(-self.yaw_rad.reshape(psi.shape), rel)


@dataclass(frozen=True)
class DvlResult:
    record: DvlRecord
    point_b_m: np.ndarray
    clean_range_v_m: np.ndarray
    clean_vel_v_m_s: np.ndarray


def dvl_ranges(mesh: trimesh.Trimesh, mission: MissionPath, pos_b_m: np.ndarray, d_b: np.ndarray,
               max_range_m: float) -> np.ndarray:
    """Ranges (m; inf for no hit) along horizontal unit rays ``d_b`` (n, 2) from the vehicle
    positions ``pos_b_m`` (n, 3) to the keel at each position's depth. A constant-depth mission
    uses the one cut at its depth (as always); a varying depth the exact cut at every ping's depth
    (:class:`~icesim.keel_slices.KeelSlicer`; this is the one place to switch to another exact cut)."""
    if mission.constant_depth_m is not None:
        return cast_rays_2d(pos_b_m[:, :2], d_b, cross_section_b_m(mesh, mission.constant_depth_m),
                            chunk=64, reach=max_range_m)
    return KeelSlicer.from_mesh(mesh).cast_rays(pos_b_m[:, :2], d_b, pos_b_m[:, 2], max_range_m)


def simulate_dvl(cfg: Dvl, mission: MissionPath, motion: IcebergMotion, mesh: trimesh.Trimesh,
                 rng: np.random.Generator, noise: bool) -> DvlResult:
    """DVL pings at ``cfg.rate_hz`` (see the module docstring). Raises RayMissError on a miss."""
    t = mission.sensing(ping_times(cfg.rate_hz, mission.duration_s))  # none while it surfaces
    st = VehicleState.at(t, mission, motion)
    side = mission.side_sign
    d_b = side * np.column_stack([-np.sin(st.yaw_b_rad), np.cos(st.yaw_b_rad)])
    rho = dvl_ranges(mesh, mission, st.pos_b_m, d_b, cfg.max_range_m)
    bad = ~(rho <= cfg.max_range_m)
    if bad.any():
        k = int(np.argmax(bad))
        raise RayMissError(
            f"DVL ping {k} at t = {t[k]:.6g} s found no ice within dvl.max_range_m = {cfg.max_range_m}"
            f" m (nearest hit {rho[k]:.6g} m); increase dvl.max_range_m or reduce vehicle.standoff_m")
    point = np.column_stack([st.pos_b_m[:, :2] + rho[:, None] * d_b, st.pos_b_m[:, 2]])
    r_v = np.column_stack([np.zeros_like(rho), side * rho, np.zeros_like(rho)])
    u_v = st.ice_point_velocity_v(point)
    r_noisy, u_noisy = r_v, u_v
    if noise and cfg.noise_enabled:
        if cfg.noise_model == "paper":
            block = np.floor(t / cfg.noise_block_s).astype(np.int64)
            xi = rng.standard_normal((int(block[-1]) + 1, 3))
            u_noisy = u_v + cfg.displacement_noise_fraction * np.linalg.norm(u_v, axis=1)[:, None] * xi[block]
        else:
            scale = 1.0 + cfg.scale_factor_sigma * rng.standard_normal()
            u_noisy = scale * u_v + cfg.velocity_noise_m_s * rng.standard_normal(u_v.shape)
        r_noisy = r_v.copy()
        r_noisy[:, 1] = side * (rho + cfg.range_noise_m * rng.standard_normal(rho.size))
    record = DvlRecord(
        t_s=t, range_v_m=r_noisy, vel_v_m_s=u_noisy, noise_model=cfg.noise_model,
        displacement_noise_fraction=cfg.displacement_noise_fraction,
        velocity_noise_m_s=cfg.velocity_noise_m_s, range_noise_m=cfg.range_noise_m,
        scale_factor_sigma=cfg.scale_factor_sigma, noise_block_s=None)  # a simulator internal: not stated
    return DvlResult(record, point, r_v, u_v)


@dataclass(frozen=True)
class MultibeamResult:
    record: MultibeamRecord
    point_b_m: np.ndarray  # (P, B, 3), NaN where no return


_EDGES = ((0, 1), (1, 2), (2, 0))
_FAN_CHUNK = 16  # pings per face pre-filter
_FAN_CHECK = 8  # pings checked against the NumPy route


def _fan_segments(verts: np.ndarray, vxy: np.ndarray, faces: np.ndarray, q: np.ndarray,
                  fwd: np.ndarray, stb: np.ndarray) -> np.ndarray:
    """The mesh cut by the vertical plane through q with normal ``fwd``: segments (S, 2, 2) in the
    plane's coordinates (along ``stb``, the look side, from q, depth below q). ``faces`` may be a
    subset."""
    sd = vxy @ fwd - float(q[:2] @ fwd)
    side = sd >= 0
    s0, s1, s2 = side[faces[:, 0]], side[faces[:, 1]], side[faces[:, 2]]
    f = faces[(s0 != s1) | (s1 != s2)]
    d = sd[f]
    s = side[f]
    pts = []
    masks = []
    for i, j in _EDGES:
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = d[:, i] / (d[:, i] - d[:, j])
        pts.append(verts[f[:, i]] + tt[:, None] * (verts[f[:, j]] - verts[f[:, i]]))
        masks.append(s[:, i] != s[:, j])
    p = np.stack(pts, axis=1)
    m = np.stack(masks, axis=1)
    seg3 = p[m].reshape(-1, 2, 3)
    u = (seg3[..., :2] - q[:2]) @ stb
    w = seg3[..., 2] - q[2]
    seg = np.stack([u, w], axis=-1)
    return seg[seg[:, :, 0].max(axis=1) > 0]  # beams all point to the look side (u > 0)


def _beam_ranges(seg: np.ndarray, angles: np.ndarray, cos_a: np.ndarray, sin_a: np.ndarray) -> np.ndarray:
    """Nearest positive range per beam (sorted ``angles``) to 2-D segments; inf for no hit."""
    out = np.full(angles.size, np.inf)
    if seg.shape[0] == 0:
        return out
    a, b = seg[:, 0].copy(), seg[:, 1].copy()
    # Clip to the look side's half-plane u >= 0, where every beam lies (|angle| < π/2).
    for p, o in ((a, b), (b, a)):
        neg = p[:, 0] < 0
        if neg.any():
            lam = o[neg, 0] / (o[neg, 0] - p[neg, 0])
            p[neg] = o[neg] + lam[:, None] * (p[neg] - o[neg])
            p[neg, 0] = 0.0
    pa, pb = np.arctan2(a[:, 1], a[:, 0]), np.arctan2(b[:, 1], b[:, 0])
    lo = np.searchsorted(angles, np.minimum(pa, pb), side="left")
    hi = np.searchsorted(angles, np.maximum(pa, pb), side="right")
    count = hi - lo
    total = int(count.sum())
    if total == 0:
        return out
    si = np.repeat(np.arange(seg.shape[0]), count)
    bi = lo[si] + np.arange(total) - np.repeat(np.cumsum(count) - count, count)
    e = b[si] - a[si]
    dx, dy = cos_a[bi], sin_a[bi]
    den = dx * e[:, 1] - dy * e[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = (a[si, 0] * e[:, 1] - a[si, 1] * e[:, 0]) / den
    rho = np.where((den != 0) & (rho > 0), rho, np.inf)
    np.minimum.at(out, bi, rho)
    return out


def _fan_setup(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The mesh's vertices (V, 3), their x–y (V, 2), faces (F, 3) and the faces' x–y boxes."""
    verts = np.asarray(mesh.vertices, dtype=float)
    vxy = np.ascontiguousarray(verts[:, :2])
    faces = np.asarray(mesh.faces)
    fx = vxy[faces]  # (F, 3, 2)
    return verts, vxy, faces, fx.min(axis=1), fx.max(axis=1)


def fan_ranges_numpy(mesh: trimesh.Trimesh, q: np.ndarray, yaw: np.ndarray, side: int, angles: np.ndarray,
                     cos_a: np.ndarray, sin_a: np.ndarray, max_range_m: float) -> np.ndarray:
    """The nearest hit (P, B) per ping (positions ``q`` (P, 3), yaw in b ``yaw`` (P,)) and beam of
    the starboard-style fan (sorted ``angles``), inf for none; ``side`` +1 starboard, −1 port.
    NumPy, one ping at a time: the oracle of :func:`fan_ranges`' compiled route."""
    verts, vxy, faces, f_lo, f_hi = _fan_setup(mesh)
    rng_m = np.full((q.shape[0], angles.size), np.inf)
    # Faces are pre-filtered per chunk of pings: keep those whose horizontal bounding box meets
    # the chunk's positions' bounding box grown by the maximum range (conservative).
    for c0 in range(0, q.shape[0], _FAN_CHUNK):
        qc = q[c0:c0 + _FAN_CHUNK, :2]
        box_lo = qc.min(axis=0) - max_range_m
        box_hi = qc.max(axis=0) + max_range_m
        near = np.all((f_hi >= box_lo) & (f_lo <= box_hi), axis=1)
        sub = faces[near]
        for k in range(c0, min(c0 + _FAN_CHUNK, q.shape[0])):
            fwd = np.array([np.cos(yaw[k]), np.sin(yaw[k])])
            look = side * np.array([-fwd[1], fwd[0]])
            seg = _fan_segments(verts, vxy, sub, q[k], fwd, look)
            rng_m[k] = _beam_ranges(seg, angles, cos_a, sin_a)
    return rng_m


def _fan_ranges_compiled(mesh: trimesh.Trimesh, q: np.ndarray, yaw: np.ndarray, side: int,
                         angles: np.ndarray, cos_a: np.ndarray, sin_a: np.ndarray,
                         max_range_m: float) -> np.ndarray:
    from icesim import compiled  # numba loads when a multibeam is simulated

    verts, _, faces, f_lo, f_hi = _fan_setup(mesh)
    fwd = np.column_stack([np.cos(yaw), np.sin(yaw)])
    look = side * np.column_stack([-fwd[:, 1], fwd[:, 0]])
    ping, a, b = compiled.fan_segments(verts, np.ascontiguousarray(faces, dtype=np.int64), f_lo, f_hi,
                                       np.ascontiguousarray(q, dtype=float), fwd, look,
                                       float(max_range_m), _FAN_CHUNK)
    pa, pb = np.arctan2(a[:, 1], a[:, 0]), np.arctan2(b[:, 1], b[:, 0])  # NumPy's arctan2, as the oracle's
    return compiled.beam_ranges(ping, a, b, pa, pb, angles, cos_a, sin_a, q.shape[0])


def fan_ranges(mesh: trimesh.Trimesh, q: np.ndarray, yaw: np.ndarray, side: int, angles: np.ndarray,
               cos_a: np.ndarray, sin_a: np.ndarray, max_range_m: float) -> np.ndarray:
    """As :func:`fan_ranges_numpy`, through the compiled kernels (:mod:`icesim.compiled`), bit for
    bit: checked against the NumPy route on the first pings (a BLAS or CPU that rounds otherwise
    falls back to the NumPy route). `paper`'s 5 000 pings × 256 beams: ~8 × faster."""
    args = (mesh, q, yaw, side, angles, cos_a, sin_a, max_range_m)
    head = tuple(x[:_FAN_CHECK] if i in (1, 2) else x for i, x in enumerate(args))
    if not np.array_equal(_fan_ranges_compiled(*head), fan_ranges_numpy(*head)):
        return fan_ranges_numpy(*args)
    return _fan_ranges_compiled(*args)


def simulate_multibeam(cfg: Multibeam, mission: MissionPath, motion: IcebergMotion, mesh: trimesh.Trimesh,
                       rng: np.random.Generator, noise: bool) -> MultibeamResult:
    """Multibeam pings at ``cfg.rate_hz`` (see the module docstring)."""
    t = mission.sensing(ping_times(cfg.rate_hz, mission.duration_s))  # none while it surfaces
    q = mission.pos_b_m(t)
    yaw = mission.yaw_b_rad(t)
    side = mission.side_sign
    # the ray casting works in the starboard-style fan (angles −fan/2 … fan/2 from the look side);
    # port beam k is starboard-style beam n − 1 − k mirrored (module docstring)
    angles = np.linspace(-0.5 * cfg.fan_rad, 0.5 * cfg.fan_rad, cfg.n_beams)
    cos_a, sin_a = np.cos(angles), np.sin(angles)
    rng_m = fan_ranges(mesh, q, yaw, side, angles, cos_a, sin_a, cfg.max_range_m)
    rng_m = np.where(rng_m <= cfg.max_range_m, rng_m, np.nan)
    if side < 0:
        rng_m = rng_m[:, ::-1]
        angles = np.pi - angles[::-1]
        angles = np.where(angles > np.pi, angles - 2.0 * np.pi, angles)
        cos_a, sin_a = np.cos(angles), np.sin(angles)
    stb_all = np.column_stack([-np.sin(yaw), np.cos(yaw)])
    horiz = rng_m * cos_a[None, :]
    point = np.stack([q[:, None, 0] + horiz * stb_all[:, None, 0],
                      q[:, None, 1] + horiz * stb_all[:, None, 1],
                      q[:, None, 2] + rng_m * sin_a[None, :]], axis=-1)
    ranges = rng_m
    if noise and cfg.noise_enabled and cfg.range_noise_m > 0:
        xi = rng.standard_normal(rng_m.shape)
        ranges = rng_m + cfg.range_noise_m * xi  # NaN stays NaN
        ranges = np.where(ranges > 0, ranges, np.nan)  # a return pushed below 0 is dropped
    record = MultibeamRecord(t_s=t, beam_angle_rad=angles, range_m=ranges, range_noise_m=cfg.range_noise_m)
    return MultibeamResult(record, point)
