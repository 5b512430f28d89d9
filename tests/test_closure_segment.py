"""The loop's rate found on the early polyline (``pairs.closure_distance = "segment"``,
:func:`estimator.pairs.closure.polyline_closure_value`), the ``robust`` preset's choice.

Issue 21's silent case: on the own scenario of reports/faults/hard (irregular, 2–4 km, stand-off
40 m, depth 50 m), seed 9, 5 % DVL outliers at 5 σ took the ``robust`` map from 0.39 m to 0.88 m
unflagged. The ping screen caught all 497 outliers; what moved the map was the nearest-point closure
objective's ripple (a local minimum per early-point spacing), which the screen's tiny replacement
errors tipped from one minimum to the next: every pair slid 3.2 m along the wall.
"""

from functools import cache

import numpy as np
import pytest
from shapely.geometry import LineString, Point

from estimator import fit
from estimator.config import ConfigError, PairsConfig, method_preset
from estimator.pairs.closure import closure_value, polyline_closure_value, polyline_distances
from experiments.metrics import evaluate
from icesim import simulate
from icesim.scenario import preset

R_M, H_M = 500.0, 1.8     # a circular wall of radius R sampled every H (the decimated tracks' spacing)


def circle(arc_m: np.ndarray) -> np.ndarray:
    return R_M * np.column_stack([np.cos(arc_m / R_M), np.sin(arc_m / R_M)])


def loop(slide_m: float, offset_m: float = 0.7) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A track of one circuit and a third (early pass: the first 400 m; late: the last 400 m) whose
    late pass lies ``offset_m`` outside the early one and slid ``slide_m`` along it."""
    early_arc = np.arange(0.0, 400.0, H_M)
    late_arc = 2 * np.pi * R_M + np.arange(-40.0, 360.0, H_M) + slide_m
    mid = np.linspace(400.0, late_arc[0], 50)[1:-1]
    points = np.vstack([circle(early_arc), circle(mid),
                        circle(late_arc) * (1 + offset_m / R_M)])
    early = np.arange(early_arc.size)
    late = np.arange(points.shape[0] - late_arc.size, points.shape[0])
    return points, early, late


def test_polyline_distances_are_shapelys():
    points, early, late = loop(0.4)
    line = LineString(points[early])
    oracle = np.array([line.distance(Point(p)) for p in points[late]])
    inside = oracle < 5.0          # the overlap (the approach before the start lies off the early pass)
    got = polyline_distances(points, early, points[late])
    # exact but for rounding: coordinates of 500 m, distances of ~1 m → 1e-9 m is generous
    np.testing.assert_allclose(got[inside], oracle[inside], rtol=0, atol=1e-9)


def test_the_polyline_objective_has_no_ripple_in_the_slide():
    slides = np.linspace(0.0, 2 * H_M, 41)
    point = np.array([closure_value(*loop(s), cap=20.0) for s in slides])
    segment = np.array([polyline_closure_value(*loop(s), cap=20.0) for s in slides])
    # nearest points: d² + (u H)² with u ∈ [−½, ½] the slide's offset in spacings, a ripple of
    # (H/2)² peak to peak; the polyline: d² but for the chords' sagitta H²/(8R) ≈ 1 mm and the start
    # gap, still a nearest-point distance (within a spacing H of the start) but one term of the
    # overlap's ≈ 200: a ripple below H²/200
    overlap = 360.0 / H_M
    assert np.ptp(point) > 0.5 * (H_M / 2) ** 2
    assert np.ptp(segment) < H_M**2 / overlap
    np.testing.assert_allclose(segment, 0.7**2, rtol=0.05)


def test_closure_distance_is_checked():
    with pytest.raises(ConfigError, match="closure_distance"):
        PairsConfig(closure_distance="polyline")
    assert method_preset("paper").pairs.closure_distance == "point"     # paper: as the paper's
    assert method_preset("robust").pairs.closure_distance == "segment"


OWN = {"iceberg.family": "irregular", "iceberg.perimeter_range_m": [2000.0, 4000.0],
       "vehicle.standoff_m": 40.0, "vehicle.depth_m": 50.0, "motion.heading_rate_range_deg_h": [5.0, 12.0],
       "motion.speed_range_m_s": [0.08, 0.12], "multibeam.enabled": False}
OUTLIERS = {"faults.dvl_outlier_fraction": 0.05, "faults.dvl_outlier_sigma": 5.0}


@cache
def seed_9(outliers: bool):
    return simulate(preset("paper").with_overrides(OWN | (OUTLIERS if outliers else {})), 9)


@pytest.mark.parametrize("distance", ["segment", "point"])
def test_screened_outliers_leave_the_robust_map_of_issue_21s_seed_9(distance):
    config = method_preset("robust").replace(**{"pairs.closure_distance": distance})
    rms = {}
    for name, outliers in (("clean", False), ("outliers", True)):
        survey, truth = seed_9(outliers)
        rms[name] = evaluate(fit(survey, config), truth)["rms_warp_m"]
    ratio = rms["outliers"] / rms["clean"]
    if distance == "segment":
        assert ratio <= 1.15, rms          # issue 21's bound for 5 % outliers at 5 σ
    else:
        assert ratio > 2.0, rms            # the case as found: the nearest-point ripple tipped
