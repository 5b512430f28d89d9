"""Within one fit, what its passes share is built once: the observations, the bases, the pairs.

``matched`` and ``full`` fit three times (two variance-component passes after the first), ``auto``
once per candidate, and each pass changes only the rows' weights. The observations (Eqs. 6, 8 and
the ping series of Eq. 10), the spline bases and their matrices at the soundings, the loop-closure
pairs (the closing-rate search over hundreds of trial tracks) and the heading search's ping-level
operators depend on the survey and on the parts of the config a pass leaves alone, so
:func:`estimator.fit.prepare` takes them from here when an earlier pass of the same fit built them:
the very same objects, so the results are bit for bit those of building them again.

The memo lives for one :func:`estimator.fit.fit` call (:func:`fit_scope`, per thread): a second fit
of the same survey builds everything again, and memory is freed when the fit returns. Outside a
fit (``prepare`` called on its own) nothing is kept. Keys hold the identity of the objects they
name (survey, given pairs, pair source, observations) and the memo keeps those objects alive, so
an identity is never reused while its entry exists; a mutated survey inside one fit is not
supported (the fit never does that).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Hashable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import scipy.sparse as sp

from estimator import dvl_screen
from estimator.errors import EstimatorError
from estimator.observations import Observations, build_observations
from estimator.outer import HeadingSearch
from estimator.pairs.sources import find_pairs
from estimator.splines import SplineBasis

if TYPE_CHECKING:
    from estimator.config import FitConfig
    from estimator.io import Survey
    from estimator.pairs.types import LoopPairs, PairSource, SourceReport

_LOCAL = threading.local()


@contextmanager
def fit_scope() -> Iterator[None]:
    """Keep what :func:`memoised` builds until the outermost scope of this thread exits."""
    outer = getattr(_LOCAL, "memo", None)
    if outer is None:
        _LOCAL.memo = {}
    try:
        yield
    finally:
        if outer is None:
            _LOCAL.memo = None


def memoised(key: Hashable, build: Callable[[], Any], *alive: object) -> Any:
    """``build()``, or what it returned for ``key`` earlier in this fit; ``alive``: the objects whose
    identities ``key`` holds (kept alive with the entry). Outside a fit: ``build()``."""
    memo = getattr(_LOCAL, "memo", None)
    if memo is None:
        return build()
    if key not in memo:
        memo[key] = (build(), alive)
    return memo[key][0]


def memoised_last(slot: str, key: Hashable, build: Callable[[], Any], *alive: object) -> Any:
    """:func:`memoised` keeping only the latest ``key`` of ``slot``: for what is large and, once
    another key is asked for, not asked for again (the candidates of ``auto`` do not come back)."""
    memo = getattr(_LOCAL, "memo", None)
    if memo is None:
        return build()
    held = memo.get(slot)
    if held is None or held[0] != key:
        memo[slot] = held = (key, build(), alive)
    return held[1]


def active() -> bool:
    """Whether a fit's memo is open on this thread."""
    return getattr(_LOCAL, "memo", None) is not None


# what a fit's passes change and the pairs do not depend on: neutral values for the pairs' key
_PASS_FIELDS = {"weights.sigma_position_m": None, "weights.sigma_velocity_m_s": None,
                "weights.correlated_noise": False, "weights.variance_iterations": 0,
                "uncertainty.covariance": False, "uncertainty.samples": 0,
                "position_elements": 1, "heading_elements": 1}


@dataclass(frozen=True, eq=False)
class SharedParts:
    """Steps 1–3 of :func:`estimator.fit.prepare`, which do not depend on the rows' weights."""

    obs: Observations               # the selected soundings and the DVL ping series (Eqs. 6, 8)
    pos_basis: SplineBasis          # position spline over [t_1, t_n] (Eqs. 2, 4)
    psi_basis: SplineBasis          # heading spline over [t_1, t_n] (Eqs. 3, 5)
    basis: sp.csr_array             # B(t_i) of the position spline at the soundings
    dbasis: sp.csr_array            # Ḃ(t_i)
    loop: LoopPairs | None          # the loop-closure pairs (Eq. 15); None: none found
    report: SourceReport | None     # the pair source's report (None: no pairs)
    warnings: tuple[str, ...]       # why there are no pairs, if there are none


def shared_parts(survey: Survey, config: FitConfig, pairs, pair_source: PairSource | None
                 ) -> SharedParts:
    """The observations, the bases and the pairs of ``survey`` under ``config`` (steps 1–3 of
    :func:`estimator.fit.prepare`, in its order): built, or (within one fit) as an earlier pass built
    them. Raises what building them raises (a knot span without soundings; no pairs when A4 is an
    objective), every time."""
    screen = config.screening.dvl
    obs = memoised(("obs", id(survey), config.sounding_interval_s, screen),
                   lambda: build_observations(survey, config.sounding_interval_s,
                                              dvl_screen.ScreenConfig() if screen else None), survey)
    pos_basis, basis, dbasis = memoised(
        ("position", id(obs), config.position_degree, config.position_elements),
        lambda: _position_basis(obs, config), obs)
    psi_basis = memoised(("heading", id(obs), config.heading_degree, config.heading_elements),
                         lambda: _basis(obs, config.heading_degree, config.heading_elements,
                                        "heading spline"), obs)
    loop, report, warnings = memoised(
        ("pairs", id(survey), id(obs), config.replace(**_PASS_FIELDS), id(pairs), id(pair_source)),
        lambda: _pairs(survey, obs, config, pairs, pair_source), survey, obs, pairs, pair_source)
    return SharedParts(obs=obs, pos_basis=pos_basis, psi_basis=psi_basis, basis=basis, dbasis=dbasis,
                       loop=loop, report=report, warnings=warnings)


def heading_search(shared: SharedParts, problem, eq10: str) -> HeadingSearch:
    """The heading search (Eq. 18) over ``problem``; within one fit its ping-level operators (the
    heading basis at the pings, Eq. 10's integrator and Jacobian pattern) are the first pass's,
    shared through :meth:`HeadingSearch.with_problem` (only the latest: (pings × heading basis)
    arrays, and the candidates of ``auto`` each have their own heading basis)."""
    search = memoised_last("search", (id(shared.obs), id(shared.psi_basis), eq10),
                           lambda: HeadingSearch(obs=shared.obs, problem=problem, basis=shared.psi_basis,
                                                 eq10=eq10), shared.obs, shared.psi_basis)
    return search if search.problem is problem else search.with_problem(problem)


def _basis(obs: Observations, degree: int, elements: int, name: str) -> SplineBasis:
    basis = SplineBasis(float(obs.t_s[0]), float(obs.t_s[-1]), degree, elements, name=name)
    basis.check_coverage(obs.t_s)
    return basis


def _position_basis(obs: Observations, config: FitConfig):
    basis = _basis(obs, config.position_degree, config.position_elements, "position spline")
    return basis, basis.values(obs.t_s), sp.csr_array(basis.derivative(obs.t_s))


def _pairs(survey: Survey, obs: Observations, config: FitConfig, pairs, pair_source):
    """(loop, report, warnings); without A4 a failed pair search is a warning, not an error."""
    try:
        loop, report = find_pairs(survey, obs, config, pairs, pair_source)
    except EstimatorError as exc:
        if "A4" in config.objectives:
            raise
        return None, None, (f"no loop closure ({exc}); heading search starts from zeros",)
    return loop, report, ()
