"""The ``auto`` method (estimator.auto): its candidate grid, its search, its config and its fit."""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from benchmarks.problems import Motion, make_survey, rigid_rms
from estimator import fit, method_preset
from estimator.auto import Scorer, element_ladder, fit_auto, held_out_pairs, stated_map_rms_m
from estimator.auto_config import AutoConfig
from estimator.config import ConfigError, FitConfig
from estimator.errors import EstimatorError


# ---- the candidate grid scales with the mission ------------------------------------------------
def test_the_ladder_grows_geometrically_up_to_the_missions_duration_over_the_shortest_span():
    assert element_ladder(2400.0, 120.0, 1.5) == [2, 3, 4, 6, 9, 14, 20]
    assert element_ladder(4800.0, 120.0, 1.5)[-1] == 40          # twice the mission: twice the elements
    assert element_ladder(100.0, 120.0, 1.5) == [2]               # always one candidate
    ladder = element_ladder(1e5, 60.0, 1.2)
    assert all(b > a for a, b in itertools.pairwise(ladder)) and ladder[-1] <= 1e5 / 60
    with pytest.raises(EstimatorError, match="duration nan"):
        element_ladder(float("nan"), 120.0, 1.5)


@pytest.mark.parametrize(("field", "value"), [("enabled", 1), ("min_span_s", 0.0), ("growth", 1.0),
                                              ("patience", 0), ("selection_interval_s", -2.0),
                                              ("folds", 1), ("block_s", 0),
                                              ("full_rate", "sometimes")])
def test_a_bad_auto_field_names_itself_and_its_value(field, value):
    with pytest.raises(ConfigError, match=rf"^AutoConfig\.{field} = {value!r}: "):
        AutoConfig(**{field: value})
    with pytest.raises(ConfigError, match=rf"^FitConfig\.auto\.{field} = {value!r}: "):
        FitConfig(**{f"auto.{field}": value})


def test_the_auto_preset_selects_and_the_other_presets_do_not():
    config = method_preset("auto")
    assert config.auto.enabled and config.weights.scheme == "sigma"
    assert config.weights.variance_iterations == 2
    for name in ("paper", "matched", "full", "baseline", "baseline-icp"):
        assert method_preset(name).auto == AutoConfig()
    assert FitConfig.from_dict(config.to_dict()) == config
    # auto holds under DVL outliers and INS jumps (issue 21): the ping screen and INS jumps taken out,
    # as in the robust preset; no robust loss, and the loop's rate on the points, as paper's (the
    # polyline rate moved auto's clean maps: docs/method.md, "The auto method")
    assert config.robust.pings and config.robust.nav_jumps == "remove"
    assert config.pairs.closure_distance == "point" and config.robust.loss == "linear"
    assert method_preset("paper").robust == type(config.robust)()      # paper keeps no screen


# ---- the search over the grid ------------------------------------------------------------------
@dataclass
class _FakeEstimate:
    sounding_shape_cov_b_m2: np.ndarray
    config: Any
    diagnostics: dict


def _stub(score, monkeypatch):
    """A fit_once whose candidate scores ``score(pe, he)``: its held-out part is that score (the
    Scorer's held-out refits stubbed), its stated part 0 (a zero covariance)."""
    calls = []

    def fit_once(survey, config, pairs, heading, pair_source):
        calls.append((config.position_elements, config.heading_elements, config.sounding_interval_s))
        est = _FakeEstimate(np.zeros((1, 2, 2)), config, {"sigmas": {"sigma_position_m": 1.0},
                                                         "fit_seconds": 0.0})
        return est, None

    def held_out(self, config, est):
        return score(config.position_elements, config.heading_elements), 1

    monkeypatch.setattr(Scorer, "_held_out", held_out)
    return fit_once, calls


def _fake_survey(duration_s):
    return SimpleNamespace(dvl=SimpleNamespace(t_s=np.array([0.0, duration_s])))


@pytest.mark.parametrize("minimum", [(9, 4), (2, 20), (20, 2), (3, 14)])
def test_the_coordinate_search_finds_the_minimum_of_a_bowl(minimum, monkeypatch):
    # a score minimal at ``minimum`` on the ladder [2, 3, 4, 6, 9, 14, 20], with a coupling term;
    # the search must reach it without fitting every candidate
    def bowl(pe, he):
        u, v = np.log(pe / minimum[0]), np.log(he / minimum[1])
        return 1.0 + u**2 + 0.5 * v**2 + 0.3 * u * v

    fit_once, calls = _stub(bowl, monkeypatch)
    est, _ = fit_auto(_fake_survey(2400.0), method_preset("auto"), None, None, None, fit_once, None)
    auto = est.diagnostics["auto"]
    assert (auto["position_elements"], auto["heading_elements"]) == minimum
    assert auto["score_m"] == pytest.approx(1.0)
    # the chosen candidate is the lowest score of all it tried, and it tried each candidate once
    assert auto["score_m"] == min(row["score_m"] for row in auto["candidates"])
    tried = [(r["position_elements"], r["heading_elements"]) for r in auto["candidates"]]
    assert len(tried) == len(set(tried)) < 7 * 7
    # the selection fits are at the selection interval, the final one at it too (full_rate "never")
    assert all(c[2] == 2.0 for c in calls) and calls[-1][:2] == minimum
    assert auto["final_rate"] == "selection interval"


def test_full_rate_select_keeps_the_final_fit_with_the_lower_score(monkeypatch):
    inner, _ = _stub(lambda pe, he: 1.0, monkeypatch)

    def by_rate(survey, config, *rest):
        est, report = inner(survey, config, *rest)
        if config.sounding_interval_s == 0.0:                     # every ping: half the score
            est.sounding_shape_cov_b_m2 = np.full((1, 2, 2), 0.0)
        return est, report

    def held_out(self, config, est):
        return (0.5 if config.sounding_interval_s == 0.0 else 1.0), 1

    monkeypatch.setattr(Scorer, "_held_out", held_out)
    config = method_preset("auto").replace(**{"auto.full_rate": "select"})
    est, _ = fit_auto(_fake_survey(600.0), config, None, None, None, by_rate, None)
    auto = est.diagnostics["auto"]
    assert auto["final_rate"] == "every ping"
    assert auto["final_scores_m"]["every ping"] == pytest.approx(0.5)
    assert est.config.sounding_interval_s == 0.0 and est.config.weights.correlated_noise


def test_no_fittable_candidate_is_a_clear_error():
    def failing(*args):
        raise EstimatorError("position spline: knot span [0, 1] s holds no sounding")

    with pytest.raises(EstimatorError, match=r"no candidate spline could be fitted.*holds no sounding"):
        fit_auto(_fake_survey(600.0), method_preset("auto"), None, None, None, failing, None)


def test_given_pairs_must_index_the_soundings_every_fit_uses():
    pairs = np.array([[10.0, 1.0, 0.0]])
    for change in ({"auto.full_rate": "always"}, {"auto.selection_interval_s": 4.0}):
        with pytest.raises(EstimatorError, match=r"auto: given pairs index the soundings of one interval"):
            fit_auto(_fake_survey(600.0), method_preset("auto").replace(**change), pairs, None, None,
                     None, None)


def test_stated_map_rms_is_inf_without_a_covariance():
    assert stated_map_rms_m(SimpleNamespace(sounding_shape_cov_b_m2=None)) == float("inf")
    cov = np.array([[[0.09, 0.0], [0.0, 0.16]]] * 3)
    assert stated_map_rms_m(SimpleNamespace(sounding_shape_cov_b_m2=cov)) == pytest.approx(0.5)


# ---- a real fit -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def noisy():
    # an iceberg whose yaw rate changes along the loop; nav error and DVL noise (a few cm/s)
    motion = Motion(rate0_rad_s=2e-4, rate1_rad_s2=4e-7)
    return make_survey(loop_period_s=600.0, dvl_rate_hz=2.0, nav_error_m=2.0, dvl_vel_noise_m_s=0.01,
                       motion=motion, seed=3)


def test_auto_fits_a_survey_and_reports_its_choice(noisy):
    config = method_preset("auto").replace(**{"auto.min_span_s": 150.0, "uncertainty.samples": 0})
    est = fit(noisy.survey, config)
    auto = est.diagnostics["auto"]
    assert est.config.name == "auto" and est.config.auto.enabled
    assert (est.config.position_elements, est.config.heading_elements) == \
        (auto["position_elements"], auto["heading_elements"])
    assert auto["ladder"] == element_ladder(auto["duration_s"], 150.0, 1.5) == [2, 3, 4]
    assert auto["score_m"] == min(row["score_m"] for row in auto["candidates"])
    assert np.all(np.isfinite(est.sounding_b_m)) and est.sounding_shape_cov_b_m2 is not None
    # the score: held-out and stated parts in quadrature; the final fit is the chosen candidate
    # refitted (same splines, same analytic covariance here), so it states the same map RMS
    row = next(r for r in auto["candidates"] if (r["position_elements"], r["heading_elements"]) ==
               (auto["position_elements"], auto["heading_elements"]))
    assert row["score_m"] == pytest.approx(np.hypot(row["held_out_m"], row["stated_m"]))
    assert stated_map_rms_m(est) == pytest.approx(row["stated_m"], rel=1e-6)
    # the map: the DVL points at the soundings against the truth, within a few times the stated RMS
    truth = noisy.point_b_m[est.ping_index]
    assert rigid_rms(est.sounding_b_m[:, :2], truth) < 5 * auto["score_m"] + 0.05


# ---- the held-out score --------------------------------------------------------------------------
def test_held_out_blocks_are_predicted_when_the_splines_can_follow_the_motion_and_not_otherwise():
    # noise-free: the iceberg's yaw is quadratic in time, which a cubic heading spline holds exactly
    # and a linear one cannot; the exact model predicts each held-out block's displacement to the
    # discretisation of Eq. 10 (2 Hz pings), the stiff one misses it by the heading's curvature
    from benchmarks.problems import exact_pairs
    from estimator.auto_cv import block_labels, held_out_displacement_rms_m
    from estimator.fit import prepare

    syn = make_survey(loop_period_s=600.0, dvl_rate_hz=2.0, motion=Motion(rate1_rad_s2=4e-7))
    scores = {}
    for degree in (3, 1):
        config = method_preset("paper").replace(heading_degree=degree, heading_elements=2,
                                                **{"uncertainty.covariance": False})
        t = syn.survey.dvl.t_s[::4]                       # the 2 s soundings of the selection
        est = fit(syn.survey, config, pairs=exact_pairs(syn, t))
        prepared = prepare(syn.survey, config, est.pairs)
        scores[degree], blocks = held_out_displacement_rms_m(prepared, config, est.heading_control_rad[1:],
                                                             folds=3, block_s=60.0)
        assert blocks == np.unique(block_labels(prepared.obs.t_s, 60.0)).size
    # exact: Eq. 10's trapezoid rule at 2 Hz errs by ~1e-4 m per 60-s block (measured 1e-4); 1 cm
    # leaves room. Stiff: the best line leaves the quadratic yaw off by up to ½·4e-7·345² ≈ 0.024 rad,
    # which turns a 60-s block (~110 m of track) by ~2.6 m (measured 1.6 m); a tenth of that bound
    assert scores[3] < 0.01
    assert scores[1] > 0.26


# ---- the selection's shortcuts give the fits they replace, bit for bit ----------------------------
def test_the_selection_searches_the_pairs_once_per_set_of_soundings(noisy):
    from estimator.pairs.sources import track_pairs

    calls = []

    def counted(survey, obs, config, given):
        calls.append((config.sounding_interval_s, obs.n))
        return track_pairs(survey, obs, config, given)

    config = method_preset("auto").replace(**{"auto.min_span_s": 150.0, "uncertainty.samples": 0,
                                             "pairs.source": "track"})
    est = fit(noisy.survey, config, pair_source=counted)
    # every candidate and its variance passes: some tens of fits, one search per set of soundings
    assert len(est.diagnostics["auto"]["candidates"]) > 1
    assert len(calls) == len(set(calls)) <= 2


def test_the_held_out_refits_without_the_given_pairs_rate_search_score_the_same(noisy):
    # the held-out prepare takes the candidate's pairs as the "given" source does, less its closing
    # rate (the refits start from the candidate's heading): the same score, bit for bit
    from estimator.auto_cv import held_out_displacement_rms_m
    from estimator.fit import prepare

    config = method_preset("matched").replace(heading_elements=3, **{"uncertainty.covariance": False,
                                                                     "weights.variance_iterations": 0})
    est = fit(noisy.survey, config)
    c_free = est.heading_control_rad[1:]
    scores = [held_out_displacement_rms_m(prepared, config, c_free, 4, 120.0)
              for prepared in (prepare(noisy.survey, config, est.pairs),
                               prepare(noisy.survey, config, None, held_out_pairs(est.pairs)))]
    assert scores[0] == scores[1] and np.isfinite(scores[0][0])


def test_the_final_fit_runs_only_the_last_variance_pass_and_gives_the_whole_fit(noisy):
    # the chosen candidate's passes before the last are the final fit's own: running only the last,
    # at the σ's they gave, must give the fit with every pass, bit for bit (covariance included)
    from estimator.fit import prepare

    auto = method_preset("auto").replace(**{"auto.enabled": False, "uncertainty.samples": 20},
                                         heading_elements=3)
    scored = auto.replace(**{"uncertainty.samples": 0})
    calls = []

    def fit_once(survey, config, pairs, heading, pair_source):   # as estimator.fit hands it
        calls.append(config)
        return fit(survey, config, pairs=pairs, heading=heading, pair_source=pair_source), None

    scorer = Scorer(noisy.survey, fit_once, prepare, None, None, None, 4, 120.0)
    scorer.fit_and_score(scored)
    short, _ = scorer.final_fit(auto, scored)
    assert calls[-1].weights.variance_iterations == 0            # one pass, not three
    whole = fit(noisy.survey, auto)
    for name in ("sounding_b_m", "position_control_m", "heading_control_rad", "sounding_cov_b_m2",
                 "sounding_shape_cov_b_m2", "heading_control_cov_rad2"):
        np.testing.assert_array_equal(getattr(short, name), getattr(whole, name), err_msg=name)
    assert short.costs == whole.costs
    assert short.diagnostics["sigmas"] == whole.diagnostics["sigmas"]
    assert short.diagnostics["variance_iterations"] == whole.diagnostics["variance_iterations"] == 2
    # a final fit that differs from the scored candidate in more than its uncertainty runs whole
    scorer.final_fit(auto.replace(**{"weights.correlated_noise": True}), scored)
    assert calls[-1].weights.variance_iterations == 2


def test_the_candidates_are_fitted_on_the_screened_survey(noisy, monkeypatch):
    """The ping screen runs before the selection: every candidate fit and the final fit see the
    survey with the outlying pings replaced, and the Estimate carries the screen's flags."""
    import dataclasses

    from estimator import auto, ping_robust
    rng = np.random.default_rng(5)
    dvl = noisy.survey.dvl
    bad = np.sort(rng.choice(np.arange(50, dvl.t_s.size - 50), size=12, replace=False))
    vel = np.array(dvl.vel_v_m_s, dtype=np.float64)
    vel[bad, :2] += rng.choice([-1.0, 1.0], size=(bad.size, 2)) * 0.5    # 0.5 m/s: ≈ 50 σ of 0.01 m/s
    survey = dataclasses.replace(noisy.survey, dvl=dataclasses.replace(dvl, vel_v_m_s=vel))
    screened = ping_robust.screen_pings(survey)
    assert screened.rejected[bad].all()
    seen = []
    real = auto.fit_auto

    def spy(survey_, *args):
        seen.append(survey_)
        return real(survey_, *args)
    monkeypatch.setattr(auto, "fit_auto", spy)
    config = method_preset("auto").replace(**{"auto.min_span_s": 150.0, "uncertainty.samples": 0})
    est = fit(survey, config)
    assert len(seen) == 1
    np.testing.assert_array_equal(seen[0].dvl.vel_v_m_s, screened.survey.dvl.vel_v_m_s)
    assert not np.array_equal(seen[0].dvl.vel_v_m_s, vel)
    np.testing.assert_array_equal(est.flags["dvl_ping_rejected"], screened.rejected)
