"""The simulator's fast routes against the routes they replaced, bit for bit (icesim.compiled, the
pruned casts, the leaner loops): the multibeam fan, the Janus DVL's 3-D casts, the aided-INS
recursion against scipy's dlsim, the DVL's pruned 2-D cast and the ray bending's shrinking
iteration. Equality is exact (``np.array_equal``): each fast route computes the same
floating-point operations on the same numbers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import dlsim

from icesim.ins_grades import GRADES
from icesim.multibeam_errors import arc_chord_angle, bend_rays
from icesim.nav import aided_loop, lti_states
from icesim.ray_mesh import RayCaster
from icesim.scenario import load
from icesim.sensors import (
    _fan_ranges_compiled,
    cast_rays_2d,
    cross_section_b_m,
    fan_ranges_numpy,
    ping_times,
)
from icesim.simulate import build_world


@pytest.fixture(scope="module")
def world():
    return build_world(load("small"), 3)


def _fan(world, side):
    sc = load("small")
    m = world.mission
    t = ping_times(sc.multibeam.rate_hz, m.duration_s)[::3]
    angles = np.linspace(-0.5 * sc.multibeam.fan_rad, 0.5 * sc.multibeam.fan_rad, 64)
    return (world.mesh, m.pos_b_m(t), m.yaw_b_rad(t), side, angles, np.cos(angles), np.sin(angles),
            sc.multibeam.max_range_m)


@pytest.mark.parametrize("side", ["starboard", "port"])
def test_compiled_fan_is_the_numpy_fan(side):
    w = build_world(load("small").with_overrides({"vehicle.side": side}), 3)
    args = _fan(w, w.mission.side_sign)
    want = fan_ranges_numpy(*args)
    got = _fan_ranges_compiled(*args)
    assert np.isfinite(want).sum() > 0.3 * want.size      # the fan sees the keel
    assert np.array_equal(got, want)


def test_compiled_fan_with_a_short_reach_keeps_every_hit_within_it(world):
    args = list(_fan(world, 1))
    args[-1] = 40.0                                       # a reach shorter than many hits
    want = fan_ranges_numpy(*args)
    got = _fan_ranges_compiled(*args)
    near = want <= 40.0
    assert near.any() and (~near & np.isfinite(want)).any()
    assert np.array_equal(got[near], want[near])
    assert not (got[~near] <= 40.0).any()


def test_compiled_mesh_casts_are_the_numpy_casts(world):
    caster = RayCaster(world.mesh)
    m = world.mission
    t = ping_times(2.0, m.duration_s)
    yaw = m.yaw_b_rad(t)
    q = m.pos_b_m(t)
    beams = []
    for along, down in ((0.5, 0.3), (-0.5, 0.3), (0.2, -0.4), (0.0, 0.0)):  # fore/aft, up/down
        d = np.stack([-np.sin(yaw) + along * np.cos(yaw), np.cos(yaw) + along * np.sin(yaw),
                      np.full(t.size, down)], axis=-1)
        beams.append(d / np.linalg.norm(d, axis=1, keepdims=True))
    direction = np.stack(beams, axis=1)
    want = caster.ranges_numpy(q, direction, 200.0)
    assert np.isfinite(want).mean() > 0.5
    assert np.array_equal(caster.ranges(q, direction, 200.0), want)


@pytest.mark.parametrize("name", sorted(GRADES))
def test_ins_recursion_is_dlsim(name):
    dt = 0.1
    phi, gamma = aided_loop(GRADES[name].aiding_tau_s, dt)
    rng = np.random.default_rng(0)
    n = 5000
    u = np.column_stack([0.05 * rng.standard_normal(n), np.full(n, 1e-4), 1e-6 * rng.standard_normal(n)])
    x0 = np.array([0.0, 1e-5, 1e-7])
    sys_d = (phi, gamma, np.eye(3), np.zeros((3, 3)), dt)
    _, _, want = dlsim(sys_d, u, x0=x0)
    assert np.array_equal(lti_states(sys_d, u, x0), want)


def test_pruned_dvl_cast_is_the_full_cast(world):
    m = world.mission
    t = ping_times(5.0, m.duration_s)
    q = m.pos_b_m(t)[:, :2]
    yaw = m.yaw_b_rad(t)
    d = np.column_stack([-np.sin(yaw), np.cos(yaw)])
    seg = cross_section_b_m(world.mesh, float(m.pos_b_m(0.0)[2]))
    want = cast_rays_2d(q, d, seg)
    assert np.isfinite(want).all()
    for reach in (200.0, 30.0, 5.0):                      # beyond, about and below the stand-off
        assert np.array_equal(cast_rays_2d(q, d, seg, chunk=64, reach=reach), want)
    away = cast_rays_2d(q, -d, seg, chunk=64, reach=30.0)  # rays away from the wall: inf as before
    assert np.array_equal(away, cast_rays_2d(q, -d, seg), equal_nan=True)


def _bend_rays_every_beam(a, straight_m, c_s, g, iterations=12):
    """The ray bending iterated over every beam until the last has converged (the route before)."""
    n_ping, n_beam = straight_m.shape
    hy, hz = straight_m * np.cos(a), straight_m * np.sin(a)
    chord = straight_m.copy()
    rows = np.arange(n_ping)[:, None]
    for _ in range(iterations):
        a_c, _ = arc_chord_angle(a[None, :], chord, c_s, g)
        j = np.clip(np.searchsorted(a, a_c) - 1, 0, n_beam - 2)
        y0, z0 = hy[rows, j], hz[rows, j]
        ey, ez = hy[rows, j + 1] - y0, hz[rows, j + 1] - z0
        dy, dz = np.cos(a_c), np.sin(a_c)
        with np.errstate(divide="ignore", invalid="ignore"):
            den = dy * ez - dz * ey
            lam = -(dy * z0 - dz * y0) / den
            new = (y0 * ez - z0 * ey) / den
        new = np.where(np.isfinite(new) & (new > 0), new, chord)
        done = np.nanmax(np.abs(new - chord), initial=0.0) < 1e-10
        chord = new
        if done:
            break
    return chord, j, lam


@pytest.mark.parametrize("g", [0.03, -0.05])
def test_bend_rays_iterating_the_changing_beams_only_is_iterating_all(g):
    rng = np.random.default_rng(1)
    a = np.linspace(-1.2, 1.2, 96)
    straight = 60.0 + 40.0 * rng.random((40, 1)) + 5.0 * np.sin(3.0 * a)[None, :]
    straight[rng.random(straight.shape) < 0.05] = np.nan  # missing returns
    chord, j, lam = _bend_rays_every_beam(a, straight, 1450.0, g)
    got = bend_rays(a, straight, 1450.0, g)
    assert not np.array_equal(got.chord_m, straight, equal_nan=True)  # the rays do bend
    kept = ~np.isfinite(lam) | np.isnan(chord)
    assert np.array_equal(got.chord_m, chord, equal_nan=True)
    assert np.array_equal(got.j, np.where(kept, -1, j))
    assert np.array_equal(got.lam, np.where(kept, 0.0, lam))
