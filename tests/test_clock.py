"""A DVL-to-INS clock offset (estimator.clock, ``robust.dvl_clock_offset_s``): applied when given.

The survey is benchmarks.problems' analytic loop (1.5 m/s, noise-free DVL, smooth nav error); an
offset δ is injected as a real one is logged: the DVL's times run ahead, ``t_logged = t + δ``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from benchmarks.problems import exact_pairs, make_survey, rigid_rms
from estimator import fit, method_preset
from estimator.clock import apply_offset
from estimator.errors import EstimatorError
from estimator.io import FLAG_SENTINEL
from estimator.observations import build_observations

SYN = make_survey(nav_error_m=5.0, vel_error_m_s=0.01, dvl_vel_noise_m_s=0.01, seed=4, dvl_rate_hz=2.0)
PAIRS = exact_pairs(SYN, build_observations(SYN.survey, 2.0).t_s)
BASE = method_preset("paper").replace(**{"uncertainty.covariance": False})
DELTA = 0.5


def _logged_late(survey, delta: float):
    """The survey as a DVL running ``delta`` s ahead logs it (pings past the nav's end dropped)."""
    dvl = survey.dvl
    keep = np.flatnonzero(dvl.t_s + delta <= survey.nav.t_s[-1])
    moved = dataclasses.replace(dvl.select(keep), t_s=dvl.t_s[keep] + delta)
    return dataclasses.replace(survey, dvl=moved)


def _warp(est) -> float:
    return rigid_rms(est.sounding_b_m[:, :2], SYN.point_b_m[est.ping_index])


def test_apply_offset_shifts_times_and_keeps_every_ping():
    late = _logged_late(SYN.survey, DELTA)
    out = apply_offset(late, DELTA)
    assert out.dvl.t_s.size == late.dvl.t_s.size                  # ping_index keeps its meaning
    np.testing.assert_allclose(out.dvl.t_s, late.dvl.t_s - DELTA, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(late.dvl.t_s, SYN.survey.dvl.t_s[:late.dvl.t_s.size] + DELTA)  # unaltered
    assert apply_offset(late, 0.0) is late
    # ahead the other way: the first pings fall before the nav starts and become no-data pings
    early = apply_offset(SYN.survey, 1.2)
    outside = SYN.survey.dvl.t_s - 1.2 < SYN.survey.nav.t_s[0]
    assert outside.sum() == 3                                    # t = 0, 0.5, 1.0 s at 2 Hz
    assert (early.dvl.ping_flags[outside] & FLAG_SENTINEL).all()
    assert not early.dvl.ping_flags[~outside].any()


def test_a_given_offset_recovers_the_clean_map():
    late = _logged_late(SYN.survey, DELTA)
    pairs = PAIRS[PAIRS[:, 0] < build_observations(late, 2.0).n]     # the last sounding is gone
    same_pings = dataclasses.replace(SYN.survey, dvl=SYN.survey.dvl.select(np.arange(late.dvl.t_s.size)))
    clean = fit(same_pings, BASE, pairs=pairs)
    uncorrected = fit(late, BASE, pairs=pairs)
    est = fit(late, BASE.replace(**{"robust.dvl_clock_offset_s": DELTA}), pairs=pairs)
    # corrected, the DVL times are the clean ones to rounding (t + δ − δ, ~1e-13 s): the same map to
    # far below 0.1 mm. Uncorrected, every sounding slides ≈ 0.75 m along the wall (δ × 1.5 m/s; on
    # this ellipse a slide is nearly a rotation, which the rigid map error and, in part, the gauges
    # absorb: measured 0.11–0.28 m between the two fits' soundings)
    assert _warp(est) == pytest.approx(_warp(clean), abs=1e-4)
    np.testing.assert_allclose(est.sounding_b_m, clean.sounding_b_m, rtol=0, atol=1e-4)
    slide = np.linalg.norm(uncorrected.sounding_b_m[:, :2] - est.sounding_b_m[:, :2], axis=1)
    assert slide.min() >= 0.05 and np.median(slide) >= 0.15
    d = est.diagnostics
    assert (d["clock_offset_s"], d["clock_offset_sigma_s"], d["clock_offset_source"]) == (DELTA, 0.0, "given")


@pytest.mark.parametrize("bad", [float("nan"), 11.0, True, "0.5"])
def test_bad_offset_names_the_field_and_value(bad):
    with pytest.raises(EstimatorError, match=r"dvl_clock_offset_s = "):
        apply_offset(SYN.survey, bad)
