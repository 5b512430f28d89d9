"""Track pairs by registering the passes (estimator.pairs.register, pairs.track_matching)."""

from dataclasses import dataclass

import numpy as np
import pytest

from benchmarks.problems import Motion, make_survey, rigid_rms
from estimator import fit, method_preset
from estimator.config import ConfigError
from estimator.errors import EstimatorError
from estimator.frames import rotate
from estimator.observations import build_observations
from estimator.pairs import register
from estimator.pairs.register import arc_length, register_passes, rigid_fit
from estimator.pairs.sources import find_pairs


@dataclass(frozen=True)
class Wobble(Motion):
    """The analytic survey's motion with a sinusoidal yaw rate ω0 + A sin(2π t / P): a rate that a
    constant-rate track cannot follow (A = 8e-4 rad/s reverses the rate twice in the loop)."""

    amp: float = 0.0
    period_s: float = 500.0

    def heading(self, t):
        w = 2 * np.pi / self.period_s
        return self.psi0_rad + self.rate0_rad_s * t + self.amp / w * (1 - np.cos(w * t))

    def rate(self, t):
        return self.rate0_rad_s + self.amp * np.sin(2 * np.pi * t / self.period_s)


def _survey(amp):
    return make_survey(motion=Wobble(amp=amp), a_m=300.0, b_m=150.0, dvl_vel_noise_m_s=0.005, seed=1)


def _config(matching, **extra):
    return method_preset("paper").replace(**{"pairs.source": "track", "pairs.track_matching": matching,
                                             **extra})


def _true_gaps(syn, obs, loop):
    p = syn.point_b_m[obs.ping_index]
    partner = (1 - loop.alpha)[:, None] * p[loop.j] + loop.alpha[:, None] * p[loop.j + 1]
    return np.linalg.norm(p[loop.k] - partner, axis=1)


def _pairs(syn, matching):
    config = _config(matching)
    obs = build_observations(syn.survey, config.sounding_interval_s)
    loop, report = find_pairs(syn.survey, obs, config)
    return obs, loop, report


def test_rigid_fit_recovers_a_rigid_motion_exactly():
    rng = np.random.default_rng(0)
    late = rng.normal(size=(50, 2)) * 30.0
    phi, shift = 0.4, np.array([12.0, -7.0])
    early = rotate(np.full(50, phi), late) + shift
    rms, got_phi, got_shift = rigid_fit(late, early)
    assert rms < 1e-9
    assert got_phi == pytest.approx(phi, abs=1e-12)
    np.testing.assert_allclose(got_shift, shift, atol=1e-9)


def test_the_lag_of_a_rotated_and_shifted_late_pass_is_found():
    # a wall with bends traced 1.1 times; the last part (the re-ensonified start) turned by 0.3 rad
    # and moved 40 m, as an accrued heading error moves it
    u = np.linspace(0.0, 2.2 * np.pi, 1500)
    radius = 300.0 * (1 + 0.15 * np.cos(3 * u) + 0.05 * np.sin(7 * u))
    wall = np.column_stack([radius * np.cos(-u), radius * np.sin(-u)])
    late = u >= 0.8 * u[-1]
    wall[late] = rotate(np.full(late.sum(), 0.3), wall[late]) + np.array([40.0, -25.0])
    s = arc_length(wall)   # (its jump at the move included: the lag is in the moved track's arc)
    loop_length = s[np.searchsorted(u, 2 * np.pi)]
    reg = register_passes(wall, _config("register"))
    spacing = float(np.median(np.diff(s)))
    # the resampled grid, refined between neighbours: within a fraction of a sounding spacing
    assert reg.lag_m == pytest.approx(loop_length, abs=0.5 * spacing)
    assert reg.phi_rad == pytest.approx(-0.3, abs=1e-3)
    assert reg.rms_m < 0.05 * spacing
    # a re-pairing scans only near the lag it had: the same lag from near it, a refusal far from it
    near = register_passes(wall, _config("register"), near_lag_m=loop_length + 5.0)
    assert near.lag_m == pytest.approx(reg.lag_m, abs=1e-6)
    with pytest.raises(EstimatorError, match="lies outside"):
        register_passes(wall, _config("register"), near_lag_m=100.0)


@pytest.mark.parametrize("amp", [4e-4, 8e-4])
def test_registered_pairs_hold_under_a_varying_rate(amp):
    # nearest points on the constant-rate track slip along the wall as the rate varies more; the
    # registered pairs stay within a few metres (measured 1.3 and 2.4 m: the arc length of the
    # constant-rate track itself depends on the rate, by ω × r of Eq. 10)
    syn = _survey(amp)
    obs, nearest, _ = _pairs(syn, "nearest")
    obs, registered, report = _pairs(syn, "register")
    assert registered.matching == "register" and registered.size >= 20
    gaps_registered = _true_gaps(syn, obs, registered)
    assert np.median(gaps_registered) < 4.0
    assert np.median(gaps_registered) < 0.5 * np.median(_true_gaps(syn, obs, nearest))
    assert report.diagnostics()["register_rms_m"] < 1.0


def test_checked_keeps_agreeing_nearest_pairs_and_takes_registered_ones_when_they_disagree():
    syn = _survey(0.0)   # the constant rate follows the motion: both pairings agree
    obs, nearest, _ = _pairs(syn, "nearest")
    _, checked, report = _pairs(syn, "checked")
    assert report.diagnostics()["track_matching"] == "nearest"
    np.testing.assert_array_equal(checked.k, nearest.k)
    np.testing.assert_array_equal(checked.j, nearest.j)
    assert checked.rate_rad_s == nearest.rate_rad_s
    syn = _survey(8e-4)  # two reversals: the nearest pairs slip tens of metres
    obs, checked, report = _pairs(syn, "checked")
    details = report.diagnostics()
    assert details["track_matching"] == "register"
    assert details["register_disagreement_m"] > _config("checked").pairs.max_distance_m
    assert np.median(_true_gaps(syn, obs, checked)) < 4.0


def test_fit_with_registered_pairs_maps_a_reversing_rate_better():
    # the pairs as found decide the map (no re-pairing): measured 0.48 m registered, 0.96 m nearest
    syn = _survey(8e-4)
    warp = {}
    for matching in ("nearest", "register"):
        est = fit(syn.survey, _config(matching, **{"pairs.refine_iterations": 0}))
        warp[matching] = rigid_rms(est.sounding_b_m[:, :2], syn.point_b_m[est.ping_index])
    assert warp["register"] < 0.7 * warp["nearest"]


def test_config_names_the_bad_field():
    with pytest.raises(ConfigError, match="track_matching"):
        _config("closest")


def test_a_track_too_short_for_the_overlap_is_refused(monkeypatch):
    syn = _survey(0.0)
    monkeypatch.setattr(register, "MIN_OVERLAP_M", 5000.0)
    config = _config("register")
    obs = build_observations(syn.survey, config.sounding_interval_s)
    with pytest.raises(EstimatorError, match=r"MIN_OVERLAP_M = 5000\.0 m"):
        find_pairs(syn.survey, obs, config)
