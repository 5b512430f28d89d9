"""estimator.localize: the map field, the compiled kernel against the NumPy route, the filter on a
cheap return mission (against its truth), a symmetric iceberg (never a confident wrong pose), the
command line, and bad input named."""

from __future__ import annotations

import json

import numpy as np
import pytest

from estimator.errors import EstimatorError
from estimator.localize import LocalizeConfig, MapField, localize
from estimator.localize.particles import ParticleFilter
from estimator.localize.steps import ReturnSteps


def _circle(radius: float, n: int = 2000) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return radius * np.column_stack([np.cos(a), np.sin(a)])


@pytest.fixture(scope="module")
def circle_field() -> MapField:
    return MapField.from_soundings(_circle(200.0), 0.5, cell_m=0.5, margin_m=100.0)


def test_field_distance_is_the_distance_to_the_wall(circle_field):
    rng = np.random.default_rng(0)
    a = rng.uniform(0, 2 * np.pi, 200)
    r = rng.uniform(180.0, 222.0, 200)
    pts = r[:, None] * np.column_stack([np.cos(a), np.sin(a)])
    # error budget: the bilinear interpolation of |d| on 0.5 m cells (≤ cell/2 near the wall's
    # kink) plus the chord of the 2000-point circle (2π·200/2000 = 0.63 m apart: sagitta < 0.001 m)
    assert np.max(np.abs(circle_field.distance(pts) - np.abs(r - 200.0))) <= 0.25
    assert circle_field.is_inside(np.array([[0.0, 0.0], [150.0, 0.0]])).all()
    assert not circle_field.is_inside(np.array([[230.0, 0.0]])).any()
    far = circle_field.distance(np.array([[400.0, 0.0], [1e4, 0.0]]))
    assert np.all(far == circle_field.band_m)


def test_kernel_weighs_as_the_numpy_route(circle_field):
    """The compiled likelihood (no prediction) equals the same formula on MapField's NumPy lookups."""
    from estimator.localize.kernels import predict_weigh

    rng = np.random.default_rng(1)
    n = 500
    x = rng.uniform(-250, 250, (n, 2))
    psi = rng.uniform(-np.pi, np.pi, n)
    rate = np.zeros(n)
    logw = np.zeros(n)
    r = np.array([10.0, -25.0])
    f = circle_field
    s2_floor, eps, expo, log_in = 0.09, 0.02, 0.2, np.log(1e-3)
    predict_weigh(x, psi, rate, logw, np.zeros((4, n)), np.zeros(2), np.zeros(2), 0.0, 0.0, 0.0, 0.0, r,
                  f.distance_m, f.sigma_m, f.inside.view(np.uint8), f.origin_m, f.cell_m, s2_floor, eps,
                  f.band_m, expo, log_in, False)
    c, s = np.cos(psi), np.sin(psi)
    pt = x + np.column_stack([c * r[0] + s * r[1], -s * r[0] + c * r[1]])
    d, sm = f.distance(pt), f.sigma(pt)
    s2 = s2_floor + sm ** 2
    want = expo * np.log((1 - eps) * np.exp(-0.5 * d * d / s2) / np.sqrt(2 * np.pi * s2) + eps / f.band_m)
    want += np.where(f.is_inside(x), log_in, 0.0)
    # the same operations, but map_coordinates returns the float32 grid's dtype: d and σ rounded at
    # 2^-24 relative, so the Gaussian's exponent −d²/2σ² (≤ ~50 here) moves by ≤ 50·2^-22 ≈ 1.2e-5
    np.testing.assert_allclose(logw, want, rtol=2e-6, atol=2e-5)


def _circling_steps(n: int = 400, radius: float = 230.0, wall: float = 200.0) -> ReturnSteps:
    """A vehicle circling a round iceberg at a 30 m stand-off, 1.5 m/s, the ice at rest in NED."""
    t = np.arange(n, dtype=float)
    a = 1.5 * t / radius
    pos = radius * np.column_stack([np.cos(a), np.sin(a)])
    disp = np.vstack([np.zeros((1, 2)), np.diff(pos, axis=0)])
    rng_v = -(radius - wall) * np.column_stack([np.cos(a), np.sin(a)])
    return ReturnSteps(t_s=t, disp_ned_m=disp, lever_ned_m_s=np.zeros((n, 2)), range_ned_m=rng_v,
                       pos_ned_m=np.column_stack([pos, np.full(n, 40.0)]), yaw_ned_rad=a + np.pi / 2,
                       disp_sigma_m=np.full(n, 0.01), range_sigma_m=0.1, depth_m=40.0,
                       heading_sigma_rad=0.0, gps_sigma_m=0.0)


def test_a_round_iceberg_is_never_a_confident_pose(circle_field):
    """On a circle the heading is unobservable: the filter must not report one confident mode."""
    from estimator.localize.result import summarise

    steps = _circling_steps()
    cfg = LocalizeConfig(n_particles=3000, mode_subsample=500, seed=3)
    trace = ParticleFilter(circle_field, steps, (0.0, 0.0), cfg).run()
    res = summarise(trace, steps, circle_field, cfg)
    assert res.status != "converged"
    assert not res.converged[-50:].any()


def test_bad_input_is_named(circle_field, tmp_path):
    with pytest.raises(EstimatorError, match=r"n_particles = 5"):
        LocalizeConfig(n_particles=5)
    with pytest.raises(EstimatorError, match=r"likelihood_exponent = 0"):
        LocalizeConfig(likelihood_exponent=0.0)
    with pytest.raises(EstimatorError, match=r"prior_origin_ned_m = \[nan, 0.0\]"):
        ParticleFilter(circle_field, _circling_steps(10), (np.nan, 0.0), LocalizeConfig(n_particles=100))
    with pytest.raises(EstimatorError, match=r"sounding_b_m\[3\]"):
        xy = _circle(100.0, 50)
        xy[3, 0] = np.inf
        MapField.from_soundings(xy, 0.5)
    with pytest.raises(EstimatorError, match=r"has no estimate\.nc"):
        MapField.from_map_dir(tmp_path)


@pytest.fixture(scope="module")
def small_return():
    """The `small` iceberg mapped (paper method, no multibeam) and returned to 1 h later."""
    from estimator import fit, method_preset
    from experiments.metrics import rigid_align_2d
    from icesim.return_mission import simulate_return
    from icesim.scenario import load
    from icesim.simulate import simulate

    sc = load("small").with_overrides({"multibeam.enabled": False})
    survey, truth = simulate(sc, 0)
    est = fit(survey, method_preset("paper"))
    rigid = rigid_align_2d(est.sounding_b_m[:, :2], truth.dvl_point_b_m[est.ping_index, :2])
    ret, rtruth = simulate_return(sc, 0, {"hours_after": 1, "length_m": 400})
    return est, rigid, ret, rtruth


def test_localizes_on_a_return_mission(small_return):
    est, rigid, ret, rtruth = small_return
    prior = rtruth.motion_pos_ned_m[0, :2] + np.array([120.0, -90.0])   # 150 m off, within 200 m
    res = localize(est, ret, prior, LocalizeConfig(n_particles=5000, seed=0))
    assert res.status == "converged"
    after = res.t_s >= res.converged_t_s
    t0 = rtruth.motion_t_s
    true = np.column_stack([np.interp(res.t_s, t0, rtruth.vehicle_pos_b_m[:, j]) for j in range(2)])
    err = np.linalg.norm(rigid.apply(res.pos_b_m) - true, axis=1)
    psi = np.interp(res.t_s, t0, np.unwrap(rtruth.motion_heading_rad))
    herr = np.angle(np.exp(1j * (res.heading_rad - rigid.angle_rad - psi)))
    assert np.median(err[after]) <= 2.0                     # issue 22's acceptance
    assert np.median(np.abs(np.rad2deg(herr[after]))) <= 1.0
    assert err[-1] <= 3 * res.pos_sigma_m[-1]               # the truth inside the reported 3σ
    assert abs(herr[-1]) <= 3 * res.heading_sigma_rad[-1]
    # the same seed, the same result
    again = localize(est, ret, prior, LocalizeConfig(n_particles=5000, seed=0))
    np.testing.assert_array_equal(again.pos_b_m, res.pos_b_m)


def test_command_line_writes_the_trajectories(small_return, tmp_path):
    import xarray as xr

    from estimator.io import write_survey
    from estimator.localize.__main__ import main

    est, _, ret, rtruth = small_return
    (tmp_path / "map").mkdir()
    est.write_netcdf(tmp_path / "map" / "estimate.nc")
    write_survey(ret, tmp_path / "ret.nc")
    n, e = rtruth.motion_pos_ned_m[0, :2] + 50.0
    code = main([str(tmp_path / "map"), str(tmp_path / "ret.nc"), "--out", str(tmp_path / "loc"),
                 "--prior", str(n), str(e), "--particles", "3000"])
    assert code == 0
    out = tmp_path / "loc"
    for name in ("localization.nc", "vehicle_in_b.tum", "iceberg_in_ned.tum", "summary.json",
                 "localization.png"):
        assert (out / name).is_file(), name
    with xr.open_dataset(out / "localization.nc") as ds:
        assert ds["pos_b_m"].attrs["units"] == "m"
        k = ds.sizes["time"]
    tum = np.loadtxt(out / "vehicle_in_b.tum")
    assert tum.shape == (k, 8)
    np.testing.assert_allclose(np.linalg.norm(tum[:, 4:], axis=1), 1.0, atol=1e-9)
    assert json.loads((out / "summary.json").read_text())["status"] in ("converged", "multimodal", "lost",
                                                                         "not converged")
    assert main([str(tmp_path), str(tmp_path / "ret.nc"), "--out", str(tmp_path / "x")]) == 2


def test_prior_from_the_map_needs_both_epochs(small_return):
    import dataclasses

    from estimator.localize.run import prior_from_map

    est, _, ret, rtruth = small_return
    with pytest.raises(EstimatorError, match=r"survey None"):
        prior_from_map(est, dataclasses.replace(ret, epoch_utc=None))
    north, east = prior_from_map(est, ret)
    # the map's last position carried on for an hour: the truth's b origin lies within the drift's
    # change over that hour (speed ≤ 0.15 m/s turning: well under 1 km) plus the gauge offset
    true = rtruth.motion_pos_ned_m[0, :2]
    assert np.hypot(north - true[0], east - true[1]) < 1000.0
