"""FitConfig: components with dotted names, the deprecated flat names, presets, dict round trips."""

from __future__ import annotations

import dataclasses
import json
import warnings

import pytest
from hypothesis import given
from hypothesis import strategies as st

from estimator.config import (
    ALIASES,
    COMPONENTS,
    ConfigError,
    FitConfig,
    PairsConfig,
    WeightsConfig,
    canonical_name,
    list_methods,
    method_preset,
)
from estimator.errors import EstimatorError

# These tests use the deprecated flat names on purpose; their warnings are checked by
# test_a_deprecated_name_warns_at_the_line_that_uses_it and silenced elsewhere in this file.
pytestmark = pytest.mark.filterwarnings(r"ignore:FitConfig\.\w+ is a deprecated name:DeprecationWarning")

# The paper preset as the previous release wrote it (FitConfig.to_dict() of the flat dataclass),
# and what each other preset changed: the golden values that the presets must keep.
OLD_PAPER = {
    "position_elements": 4, "position_degree": 3, "heading_elements": 4, "heading_degree": 3,
    "sounding_interval_s": 2.0, "weighting": "mu", "mu2": 5000000.0, "mu3": 100000.0,
    "mu4": 10000.0, "mu5": 0.01, "sigma_position_m": None, "sigma_velocity_m_s": None,
    "sigma_displacement_fraction": None, "sigma_loop_m": None, "sigma_loop_along_m": None,
    "sigma_center_m": None, "objectives": ["A1", "A2", "A3", "A4", "A5"], "outer": "varpro",
    "eq10": "corrected", "pair_source": "auto", "outer_max_iterations": 200, "outer_tolerance": 1e-12,
    "gradient_max_iterations": 20000, "heading_start": "loop", "loop_rate_bound_rad_s": 0.001,
    "loop_rate_grid": 201, "loop_early_fraction": 0.3, "loop_late_fraction": 0.3,
    "loop_pair_distance_m": 10.0, "loop_cap_m": 20.0, "loop_max_pairs": 2000,
    "loop_heading_model": "constant", "variance_iterations": 0, "loop_refine_iterations": 1,
    "covariance": True, "covariance_samples": 0, "correlated_noise": False, "dvl_screen": True,
    "robust_loss": "linear", "robust_iterations": 8, "robust_objectives": ["A2", "A4"],
    "name": "paper",
}
OLD_PRESETS = {
    "paper": OLD_PAPER,
    "baseline": {**OLD_PAPER, "name": "baseline", "position_elements": 1, "position_degree": 1,
                 "heading_elements": 1, "heading_degree": 1, "objectives": ["A1", "A4", "A5"]},
    "matched": {**OLD_PAPER, "name": "matched", "weighting": "sigma", "variance_iterations": 2},
    "full": {**OLD_PAPER, "name": "full", "sounding_interval_s": 0.0, "weighting": "sigma",
             "variance_iterations": 2, "correlated_noise": True, "covariance_samples": 200},
}
OWN_FIELDS = [f.name for f in dataclasses.fields(FitConfig) if f.name not in COMPONENTS]


def plain(value):
    return list(value) if isinstance(value, tuple) else value


def test_every_old_name_has_a_new_home_and_the_method_list_is_unchanged():
    assert set(OLD_PAPER) == set(ALIASES) | set(OWN_FIELDS)
    assert not set(ALIASES) & set(OWN_FIELDS)
    new_fields = {"pairs.icp_track", "pairs.track_matching", "pairs.closure_distance",   # no alias: added
                  # after the flat names
                  "robust.pings", "robust.dvl_clock_offset_s", "robust.nav_jumps"}
    new_fields |= {n for n in FitConfig.names() if n.startswith("calibration.")}
    new_fields |= {n for n in FitConfig.names() if n.startswith("auto.")}
    dotted = [n for n in FitConfig.names() if "." in n and n not in new_fields]
    assert sorted(ALIASES.values()) == sorted(dotted)
    # the old methods keep their names and order; methods added since ("baseline-icp") follow
    assert list(list_methods())[:4] == ["paper", "baseline", "matched", "full"]


@pytest.mark.parametrize("method", list(OLD_PRESETS))
def test_old_flat_names_read_the_same_values_as_the_new_dotted_names(method):
    config = method_preset(method)
    for old, value in OLD_PRESETS[method].items():
        new = ALIASES.get(old, old)
        group, _, leaf = new.partition(".")
        via_new = getattr(getattr(config, group), leaf) if leaf else getattr(config, group)
        assert getattr(config, old) is via_new or getattr(config, old) == via_new, old
        assert config.get(old) == config.get(new) == via_new
        assert plain(via_new) == value and type(plain(via_new)) is type(value), (old, via_new, value)


def _other_value(value):
    """A valid value different from ``value``, of the same kind."""
    alternatives = {"mu": "sigma", "auto": "track", "constant": "quadratic", "varpro": "gradient",
                    "loop": "zeros", "linear": "huber", "corrected": "literal", "paper": "mine"}
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        return value + 2
    if isinstance(value, float):
        return value * 0.5 if value else 5.0
    if value is None:
        return 0.5
    if isinstance(value, tuple):
        return ("A3",) if value != ("A3",) else ("A2",)
    return alternatives[value]


@pytest.mark.parametrize("old", sorted(ALIASES))
def test_replace_by_old_and_new_names_gives_equal_configs(old):
    base = method_preset("paper")
    new = ALIASES[old]
    value = _other_value(base.get(new))
    by_old = base.replace(**{old: value})
    by_new = base.replace(**{new: value})
    group, leaf = new.split(".")
    nested = base.with_overrides({group: {leaf: value}})
    assert by_old == by_new == nested and hash(by_old) == hash(by_new)
    assert by_old != base and getattr(by_old, old) == by_new.get(new) == value
    assert by_new.replace(**{old: base.get(new)}) == base


def test_a_component_is_set_whole_or_by_its_fields():
    base = FitConfig()
    whole = base.replace(pairs=PairsConfig(cap_m=5.0, max_count=10))
    assert whole == base.replace(**{"pairs.cap_m": 5.0, "pairs.max_count": 10})
    assert whole.pairs.source == "auto"
    assert FitConfig(pair_source="icp", mu3=2.0) == FitConfig(**{"pairs.source": "icp", "weights.mu3": 2.0})


@given(elements=st.integers(1, 40), cap=st.floats(1e-3, 1e3), mu3=st.floats(1e-6, 1e12),
       robust=st.lists(st.sampled_from(["A2", "A3", "A4"]), unique=True),
       sigma=st.none() | st.floats(1e-3, 10.0), source=st.sampled_from(["auto", "track", "icp"]),
       samples=st.sampled_from([0, 2, 200]), screen=st.booleans())
def test_to_dict_from_dict_round_trip(elements, cap, mu3, robust, sigma, source, samples, screen):
    config = FitConfig(name="h", heading_elements=elements, **{
        "pairs.cap_m": cap, "weights.mu3": mu3, "robust.objectives": robust,
        "weights.sigma_loop_m": sigma, "pairs.source": source, "uncertainty.samples": samples,
        "screening.dvl": screen})
    data = config.to_dict()
    assert FitConfig.from_dict(data) == config
    assert FitConfig.from_dict(json.loads(json.dumps(data))) == config  # as estimate.nc stores it
    assert data["pairs"]["cap_m"] == cap and data["robust"]["objectives"] == robust


@pytest.mark.parametrize("method", list(OLD_PRESETS))
def test_an_old_flat_dict_loads(method):
    assert FitConfig.from_dict(OLD_PRESETS[method]) == method_preset(method)
    assert FitConfig.from_dict(json.loads(json.dumps(OLD_PRESETS[method]))) == method_preset(method)
    partial = {"loop_cap_m": 7.0, "weighting": "sigma", "robust_objectives": ["A3"]}
    assert FitConfig.from_dict(partial) == FitConfig(**{
        "pairs.cap_m": 7.0, "weights.scheme": "sigma", "robust.objectives": ("A3",)})


@pytest.fixture(scope="module")
def old_estimate_file(tmp_path_factory):
    """An estimate file whose config attribute is the previous release's flat JSON."""
    import xarray as xr

    from benchmarks.problems import make_survey
    from estimator import fit

    syn = make_survey(dvl_rate_hz=0.5, loop_period_s=400.0)
    config = method_preset("paper").replace(sounding_interval_s=4.0, pair_source="track")
    path = fit(syn.survey, config).write_netcdf(tmp_path_factory.mktemp("old") / "estimate.nc")
    old = {**OLD_PAPER, "sounding_interval_s": 4.0, "pair_source": "track"}
    with xr.open_dataset(path, engine="netcdf4") as ds:
        ds = ds.load()
    ds.attrs["config"] = json.dumps(old)
    ds.to_netcdf(path.with_name("old.nc"), engine="netcdf4")
    return path.with_name("old.nc"), config


def test_an_estimate_written_by_the_old_code_reads(old_estimate_file):
    from estimator import read_estimate

    path, config = old_estimate_file
    assert read_estimate(path).config == config


@pytest.mark.parametrize(("name", "suggested"), [
    ("mu6", "weights.mu2"), ("pairs.loop_cap_m", "pairs.cap_m"), ("loop_cap", "pairs.cap_m"),
    ("weights.mu", "weights.mu2"), ("robust_los", "robust.loss"), ("heading_element", "heading_elements"),
])
def test_unknown_names_error_with_close_matches(name, suggested):
    with pytest.raises(EstimatorError, match=rf"no field '{name}' \(= 1\); close matches: .*{suggested}"):
        FitConfig().replace(**{name: 1})
    with pytest.raises(EstimatorError, match=f"no field '{name}'"):
        FitConfig.from_dict({name: 1})


def test_a_name_without_close_matches_lists_the_fields():
    with pytest.raises(EstimatorError, match=r"no close match; fields are name, .* pairs\.\*"):
        canonical_name("zzzz")
    assert canonical_name("loop_cap_m") == "pairs.cap_m" == canonical_name("pairs.cap_m")


def test_bad_values_name_the_field_as_given():
    with pytest.raises(ConfigError, match=r"^FitConfig\.pairs\.cap_m = -1: must be a finite number > 0$"):
        FitConfig().replace(**{"pairs.cap_m": -1})
    with pytest.raises(ConfigError, match=r"^FitConfig\.loop_cap_m = -1: .* deprecated name of pairs\.cap_m"):
        FitConfig().replace(loop_cap_m=-1)
    with pytest.raises(ConfigError, match=r"^PairsConfig\.cap_m = -1: "):
        PairsConfig(cap_m=-1)
    with pytest.raises(ConfigError, match=r"FitConfig\.weights = 3: must be a WeightsConfig"):
        FitConfig(weights=3)
    with pytest.raises(EstimatorError, match=r"FitConfig\.pairs\.cap_m is set twice, as 'loop_cap_m'"):
        FitConfig().replace(loop_cap_m=1.0, **{"pairs.cap_m": 2.0})


def test_configs_are_frozen():
    config = method_preset("paper")
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.pairs.cap_m = 3.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.weights = WeightsConfig()
    with pytest.raises(AttributeError):
        config.loop_cap_m = 3.0
    assert method_preset("paper").pairs.cap_m == 20.0


JSON = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=6),
                    lambda inner: st.lists(inner, max_size=3)
                    | st.dictionaries(st.text(max_size=6), inner, max_size=3), max_leaves=8)
NAMES = st.sampled_from([*FitConfig.names(), *ALIASES, *COMPONENTS, "mu6"])


@given(st.dictionaries(NAMES, JSON, max_size=4))
def test_from_dict_of_any_json_raises_only_estimator_error(data):
    """A mangled config attribute in an estimate file reads or raises EstimatorError, never a
    TypeError (the estimate reader turns EstimatorError into a SurveyError naming the file)."""
    try:
        config = FitConfig.from_dict(data)
    except EstimatorError:
        return
    assert FitConfig.from_dict(config.to_dict()) == config
    hash(config)


ALIAS_USES = {
    "FitConfig()": lambda: FitConfig(loop_cap_m=3.0),
    "replace": lambda: FitConfig().replace(mu3=2.0),
    "with_overrides": lambda: FitConfig().with_overrides({"outer": "gradient"}),
    "from_dict": lambda: FitConfig.from_dict({"dvl_screen": False}),
    "property": lambda: FitConfig().loop_cap_m,
    "get": lambda: FitConfig().get("covariance_samples"),
}


@pytest.mark.parametrize("use", list(ALIAS_USES.values()), ids=list(ALIAS_USES))
def test_a_deprecated_name_warns_at_the_line_that_uses_it(use):
    message = r"^FitConfig\.\w+ is a deprecated name of FitConfig\.\w+\.\w+;"
    with pytest.warns(DeprecationWarning, match=message) as record:
        use()
    assert len(record) == 1
    assert (record[0].filename, record[0].lineno) == (__file__, use.__code__.co_firstlineno)


def test_the_dotted_names_do_not_warn():
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        config = FitConfig(**{"pairs.cap_m": 3.0}).replace(**{"weights.mu3": 2.0})
        config = config.with_overrides({"search": {"method": "gradient"}, "name": "n"})
        assert FitConfig.from_dict(config.to_dict()) == config
        assert config.get("pairs.cap_m") == config.pairs.cap_m == 3.0
        assert [method_preset(name).name for name in list_methods()] == list(list_methods())
