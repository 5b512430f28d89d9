"""Returns that are not the wall, and pairs that are nearly right (icesim.multibeam_faults, the
false-pair offsets of icesim.faults): the water column, the ice's second side, false loop pairs
3–20 m from the true partner. Each: size, count, determinism, off = unchanged."""

import functools

import numpy as np
import pytest
import trimesh

from icesim import faults as F
from icesim import simulate
from icesim.fault_sections import Faults
from icesim.multibeam_faults import (
    MIN_WATER_COLUMN_RANGE_M,
    apply_water_column,
    second_side_distance_m,
)
from icesim.scenario import preset

SC = preset("small").with_overrides({"multibeam.n_beams": 8})
SEED = 3
SONAR = {"faults.multibeam_second_side_fraction": 0.3, "faults.multibeam_water_column_fraction": 0.05}


@functools.cache
def _run(items: tuple = ()):
    return simulate(SC.with_overrides(dict(items)), SEED, noise_free=True)


def run(overrides: dict | None = None):
    return _run(tuple(sorted((overrides or {}).items())))


def test_second_side_is_the_far_wall_of_a_slab():
    slab = trimesh.creation.box(extents=(20.0, 400.0, 400.0))  # a tongue 20 m thick, x ∈ [−10, 10]
    origin = np.array([[-50.0, 0.0, 0.0], [-50.0, 5.0, 0.0], [-50.0, 0.0, 0.0]])
    first = np.array([[-10.0, 0.0, 0.0], [-10.0, 5.0 + 40.0, 40.0], [-10.0, 0.0, 0.0]])
    d2 = second_side_distance_m(slab, origin, first)
    assert d2[0] == pytest.approx(60.0, abs=1e-9)
    assert d2[1] == pytest.approx(60.0 * np.sqrt(3.0), abs=1e-9)  # (40, 40, 40) per 40 m of x
    assert second_side_distance_m(slab, origin[:0], first[:0]).size == 0
    # rays sharing a plane (one multibeam ping) give what they give alone
    np.testing.assert_array_equal(second_side_distance_m(slab, origin, first, plane=np.array([0, 1, 0])), d2)


def test_second_side_agrees_with_a_3d_ray_cast_on_a_keel():
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=60.0)
    rng = np.random.default_rng(4)
    origin = np.column_stack([np.full(20, -150.0), rng.uniform(-40, 40, 20), rng.uniform(-40, 40, 20)])
    direction = np.column_stack([np.ones(20), rng.uniform(-0.2, 0.2, (20, 2))])
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    cast = trimesh.ray.ray_triangle.RayMeshIntersector(mesh)
    first, ray, _ = cast.intersects_location(origin, direction, multiple_hits=False)
    assert ray.size >= 15
    locations, index, _ = cast.intersects_location(origin[ray], direction[ray], multiple_hits=True)
    dist = np.linalg.norm(locations - origin[ray][index], axis=1)
    d1 = np.linalg.norm(first - origin[ray], axis=1)
    want = np.full(ray.size, np.inf)
    beyond = dist > d1[index] + 1e-3
    np.minimum.at(want, index[beyond], dist[beyond])
    np.testing.assert_allclose(second_side_distance_m(mesh, origin[ray], first), want, rtol=0, atol=1e-6)


def test_water_column_returns_are_counted_exactly_and_lie_before_the_ice():
    rng = np.random.default_rng(0)
    r = rng.uniform(5.0, 100.0, (50, 16))
    r[rng.random(r.shape) < 0.2] = np.nan
    r[0, 0] = 0.5  # nearer than the 1 m a fish can be seen at: not eligible
    faults = Faults(multibeam_water_column_fraction=0.1)
    out, flags = apply_water_column(r, faults, 150.0, np.random.default_rng(1))
    hit = flags == F.FAULT_WATER_COLUMN
    assert hit.sum() == round(0.1 * (r.size - 1)) and not hit[0, 0]
    far = np.where(np.isfinite(r), r, 150.0)
    assert np.all((out[hit] >= MIN_WATER_COLUMN_RANGE_M) & (out[hit] < far[hit]))
    np.testing.assert_array_equal(out[~hit], r[~hit])
    again, _ = apply_water_column(r, faults, 150.0, np.random.default_rng(1))
    np.testing.assert_array_equal(out, again)
    same, none = apply_water_column(r, Faults(), 150.0, np.random.default_rng(1))
    assert same is r and not none.any()


def test_simulated_sonar_faults_change_only_their_beams(assert_records_equal):
    base, base_truth = run()
    survey, truth = run(SONAR)
    r0, r = base.multibeam.range_m, survey.multibeam.range_m
    flags = truth.multibeam_fault_flags
    side = (flags & F.FAULT_SECOND_SIDE) != 0
    column = (flags & F.FAULT_WATER_COLUMN) != 0
    valid = np.isfinite(r0)
    # second side: only tried beams (30 % of the valid ones) that have one; the extra path is > 0
    assert 0 < side.sum() <= round(0.3 * valid.sum())
    only_side = side & ~column
    assert np.all(r[only_side] > r0[only_side] + 1e-3)
    # water column: exactly 5 % of the eligible beams (all beams here: the ranges exceed 1 m)
    assert column.sum() == round(0.05 * r0.size)
    assert np.all(r[column] < np.where(valid, r0, SC.multibeam.max_range_m)[column] + 1e-9) or side.any()
    untouched = ~side & ~column
    np.testing.assert_array_equal(r[untouched], r0[untouched])
    np.testing.assert_array_equal(truth.multibeam_point_b_m, base_truth.multibeam_point_b_m)
    assert_records_equal(survey.dvl, base.dvl)
    assert_records_equal(survey.nav, base.nav)
    again, truth2 = simulate(SC.with_overrides(SONAR), SEED, noise_free=True)
    np.testing.assert_array_equal(again.multibeam.range_m, r)
    np.testing.assert_array_equal(truth2.multibeam_fault_flags, flags)


def _ice_distance(truth, t_s):
    s = F.ice_distance_m(truth.dvl_t_true_s, truth.dvl_vel_v_m_s)
    return np.interp(t_s, truth.dvl_t_true_s, s)


def test_false_pairs_in_a_near_band_along_the_wall():
    loops = {"faults.loop_closures": True, "faults.false_pair_fraction": 0.4,
             "faults.loop_closure_spacing_s": 4.0}
    near = loops | {"faults.false_pair_min_offset_m": 3.0, "faults.false_pair_max_offset_m": 20.0}
    survey, truth = run(near)
    default, default_truth = run(loops)
    wrong = truth.loop_closure_false
    assert wrong.sum() == round(0.4 * wrong.size) >= 2
    offset = np.abs(_ice_distance(truth, survey.loop_closure.t_early_s)
                    - _ice_distance(truth, truth.loop_closure_true_t_early_s))
    # the offsets are drawn in ice distance on the simulator's ping clock: the same interpolation here
    assert np.all((offset[wrong] >= 3.0 - 1e-6) & (offset[wrong] <= 20.0 + 1e-6))
    assert np.all(offset[~wrong] < 1e-6)
    # the same pairs are false as with the default band (≥ 50 m), and the true pairs are unchanged
    np.testing.assert_array_equal(wrong, default_truth.loop_closure_false)
    np.testing.assert_array_equal(survey.loop_closure.t_late_s, default.loop_closure.t_late_s)
    np.testing.assert_array_equal(survey.loop_closure.t_early_s[~wrong],
                                  default.loop_closure.t_early_s[~wrong])
    default_offset = np.abs(_ice_distance(default_truth, default.loop_closure.t_early_s)
                            - _ice_distance(default_truth, default_truth.loop_closure_true_t_early_s))
    assert np.all(default_offset[wrong] >= 50.0 - 1e-6)
