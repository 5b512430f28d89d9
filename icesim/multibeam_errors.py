"""Multibeam sensor errors: a sound-speed error, constant-gradient ray bending, per-beam timing.
Keys in ``[multibeam]`` (:class:`icesim.sections.Multibeam`); with their defaults the sonar is as
before. They act on the straight-ray result of :func:`icesim.sensors.simulate_multibeam`.

Frames and units: a beam lies in the sonar's y–z plane (v, the vehicle is level) at angle a from
+y towards +z (down); plane coordinates (y, z), the sonar at the origin; metres, seconds, m/s.

The sonar assumes the sound speed c_a (``sound_speed_m_s``) and turns each beam's one-way travel
time τ₁ into the range r = c_a τ₁ along the straight beam. The true speed is
c(z) = c_s + g z, with c_s = c_a + ``sound_speed_error_m_s`` at the sonar and g =
``sound_speed_gradient_s_1`` (dc/dz, z down).

- g = 0: the ray is straight, τ₁ = L / c_s for a hit at distance L: r = L c_a / c_s.
- g ≠ 0 (Snell, cos θ / c constant): the true ray is a circular arc of radius
  R = c_s / (|g| |cos a|), bending towards the slower water (up for g > 0). After a turn φ the
  chord from the sonar has length L = 2 R sin(φ/2) and angle a_c = a − σ φ/2
  (σ = sign(g) sign(cos a)), and τ₁ = |artanh(sin a_e) − artanh(sin a)| / |g| with the end
  angle a_e = a − σ φ (∫ ds / c along the arc).
  The hit: the fixed point of L ↦ the range along the chord at a_c to the wall, the wall being
  the line through the straight-beam hits of the two neighbouring beams around a_c (the polyline
  of the fan's straight hits, extended linearly beyond the fan's edges). This is exact where both
  neighbours hit the same facet of the keel (beams are ~0.5° apart, a chord turns by
  L / (2R) ≲ 0.3° at 300 m for g = 0.05 1/s); at an edge between facets it cuts the corner. A beam
  whose neighbour has no return keeps its straight hit. The true point (truth) moves to the hit.
- ``beam_timing = "sequential"``: each beam's time is its reception, the ping's transmit time
  plus the two-way travel time 2 r / c_a of its recorded range (NaN where no return); the
  geometry stays that of the transmit instant. "ping": every beam at the ping's time.

All of this is systematic (no random draw): ``noise_free`` keeps it. The survey states the
assumed speed (``MultibeamRecord.sound_speed_m_s``, per ping) when a speed error or gradient is on.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from icesim.scenario import Multibeam
from icesim.sensors import MultibeamResult


@dataclass(frozen=True)
class BentRays:
    """Per beam (P, B): the chord length L to the hit, the one-way travel time τ₁ (s), and the
    interpolation of the hit between straight-beam hits: neighbour index j and weight λ
    (hit = h_j + λ (h_{j+1} − h_j)); j = −1 where the beam kept its straight hit."""

    chord_m: np.ndarray
    travel_time_s: np.ndarray
    j: np.ndarray
    lam: np.ndarray


def arc_chord_angle(angle_rad: np.ndarray, chord_m: np.ndarray, c_s: float, g: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(chord angle a_c, end angle a_e) of the arc that leaves at ``angle_rad`` and has a chord of
    ``chord_m`` (see the module docstring); g ≠ 0."""
    cos_a = np.cos(angle_rad)
    radius = c_s / (abs(g) * np.abs(cos_a))
    half = np.arcsin(np.clip(chord_m / (2.0 * radius), 0.0, 1.0))
    sigma = np.sign(g) * np.sign(cos_a)
    return angle_rad - sigma * half, angle_rad - 2.0 * sigma * half


def arc_travel_time_s(angle_rad: np.ndarray, end_angle_rad: np.ndarray, g: float) -> np.ndarray:
    """One-way travel time along a constant-gradient arc from ``angle_rad`` to ``end_angle_rad``:
    |artanh(sin a_e) − artanh(sin a)| / |g| (g ≠ 0)."""
    return np.abs(np.arctanh(np.sin(end_angle_rad)) - np.arctanh(np.sin(angle_rad))) / abs(g)


def bend_rays(angle_rad: np.ndarray, straight_m: np.ndarray, c_s: float, g: float,
              iterations: int = 12) -> BentRays:
    """The arcs' hits on the wall sampled by the straight-beam ranges ``straight_m`` (P, B) at
    beam angles ``angle_rad`` (B,), increasing, not wrapped (see the module docstring)."""
    a = np.asarray(angle_rad, dtype=float)
    n_ping, n_beam = straight_m.shape
    if g == 0 or n_beam < 2:
        j = np.full(straight_m.shape, -1)
        return BentRays(straight_m, straight_m / c_s, j, np.zeros(straight_m.shape))
    hy, hz = straight_m * np.cos(a), straight_m * np.sin(a)          # straight hits (P, B)
    # Per beam (as arc_chord_angle computes them on the fan's angles): cos a, 2 R, the arc's side.
    cos_a = np.cos(a[None, :])
    two_radius = (2.0 * (c_s / (abs(g) * np.abs(cos_a))))[0]
    sigma = (np.sign(g) * np.sign(cos_a))[0]
    # Each iteration is a function of the chord alone, elementwise: a beam whose chord came back
    # bit for bit unchanged stays so, and only the others are iterated again (the same numbers
    # as iterating all of them until the last one has converged; `typical`: ~4 × fewer).
    chord = straight_m.ravel().copy()
    j = np.zeros(chord.size, dtype=np.int64)
    lam = np.zeros(chord.size)
    hy, hz = hy.ravel(), hz.ravel()
    active = np.arange(chord.size)
    for _ in range(iterations):
        beam, c = active % n_beam, chord[active]
        half = np.arcsin(np.clip(c / two_radius[beam], 0.0, 1.0))
        a_c = a[beam] - sigma[beam] * half
        ja = np.clip(np.searchsorted(a, a_c) - 1, 0, n_beam - 2)
        at = active - beam + ja                                      # (ping, j) in the flat arrays
        y0, z0 = hy[at], hz[at]
        ey, ez = hy[at + 1] - y0, hz[at + 1] - z0
        dy, dz = np.cos(a_c), np.sin(a_c)
        with np.errstate(divide="ignore", invalid="ignore"):
            den = dy * ez - dz * ey
            la = -(dy * z0 - dz * y0) / den
            new = (y0 * ez - z0 * ey) / den
        new = np.where(np.isfinite(new) & (new > 0), new, c)
        done = np.nanmax(np.abs(new - c), initial=0.0) < 1e-10
        j[active], lam[active], chord[active] = ja, la, new
        if done:
            break
        active = active[~((new == c) | (np.isnan(new) & np.isnan(c)))]
    chord, j, lam = chord.reshape(n_ping, n_beam), j.reshape(n_ping, n_beam), lam.reshape(n_ping, n_beam)
    kept = ~np.isfinite(lam) | np.isnan(chord)       # no neighbour to interpolate: the straight hit
    j = np.where(kept, -1, j)
    a_c, a_e = arc_chord_angle(a[None, :], chord, c_s, g)
    return BentRays(chord, arc_travel_time_s(a[None, :], a_e, g), j, np.where(kept, 0.0, lam))


def apply_multibeam_errors(cfg: Multibeam, result: MultibeamResult, sonar_pos_b_m: np.ndarray
                           ) -> MultibeamResult:
    """``result`` with the sound-speed error and ray bending of ``cfg`` (``sonar_pos_b_m`` (P, 3):
    the sonar at each ping, b). Returns ``result`` itself when both are off. The range noise
    already in ``result.record.range_m`` is kept (added to the new ranges)."""
    if not cfg.sound_speed_errors:
        return result
    rec = result.record
    clean_range_m = np.linalg.norm(result.point_b_m - sonar_pos_b_m[:, None, :], axis=-1)  # NaN: none
    unwrapped = np.unwrap(rec.beam_angle_rad)       # a port fan about π may wrap at ±π
    order = np.argsort(unwrapped, kind="stable")
    a = unwrapped[order]
    straight = clean_range_m[:, order]
    bent = bend_rays(a, straight, cfg.true_sound_speed_m_s, cfg.sound_speed_gradient_s_1)
    measured = np.empty_like(straight)
    measured[:, order] = cfg.sound_speed_m_s * bent.travel_time_s
    noise = rec.range_m - clean_range_m                      # NaN where no return
    ranges = measured + noise
    ranges = np.where(ranges > 0, ranges, np.nan)
    point = result.point_b_m
    if cfg.sound_speed_gradient_s_1 != 0:
        p = point[:, order]
        rows = np.arange(p.shape[0])[:, None]
        jj = np.maximum(bent.j, 0)
        nxt = p[rows, np.minimum(jj + 1, p.shape[1] - 1)]
        moved = p[rows, jj] + bent.lam[..., None] * (nxt - p[rows, jj])
        new = np.where((bent.j >= 0)[..., None] & np.isfinite(moved), moved, p)
        point = np.empty_like(new)
        point[:, order] = new
    speed = np.full(rec.t_s.size, cfg.sound_speed_m_s)
    record = replace(rec, range_m=ranges, sound_speed_m_s=speed)
    return replace(result, record=record, point_b_m=point)


def beam_times_s(cfg: Multibeam, t_s: np.ndarray, range_m: np.ndarray) -> np.ndarray:
    """(P, B) beam times by ``cfg.beam_timing``: the ping's (``"ping"``) or its reception,
    t + 2 r / c_a (``"sequential"``; NaN where no return)."""
    ping = np.repeat(t_s[:, None], range_m.shape[1], axis=1)
    if cfg.beam_timing == "ping":
        return ping
    return ping + 2.0 * range_m / cfg.sound_speed_m_s
