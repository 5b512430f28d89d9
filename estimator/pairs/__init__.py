"""Loop closure for A4 (Eq. 15): which late soundings re-ensonify the early track, and where.

A *pair* ``(k, j, α)`` says that late sounding k lies on the early track between soundings j and
j+1, at ``(1−α) b_j + α b_{j+1}`` (Eq. 15 in its interpolated form). The modules, each one idea:

- :mod:`~estimator.pairs.types`: :class:`LoopPairs`, the :class:`PairSource` protocol and the
  sources' :class:`PairReport`.
- :mod:`~estimator.pairs.tracks`: the DVL-only sounding tracks under a trial heading (the corrected
  Eq. 10 of :mod:`estimator.eq10`), one rate or a compiled grid of constant rates at once.
- :mod:`~estimator.pairs.closure`: the closure objective, the constant-rate search, and the pairs of
  the late pass on the early track.
- :mod:`~estimator.pairs.register`: the pairs of the late pass registered onto the early pass by a
  rigid 2-D motion at the arc-length lag the wall's shape gives (``pairs.track_matching``).
- :mod:`~estimator.pairs.sources`: the pair sources ``track``, ``given``, ``survey`` and ``icp``, in
  one registry (:data:`~estimator.pairs.sources.PAIR_SOURCES`). Each takes
  ``(survey, obs, config, given)`` and returns ``(LoopPairs, report)``.
- :mod:`~estimator.pairs.icp`: point-to-plane ICP in yaw and horizontal translation.
- :mod:`~estimator.pairs.icp_pairs`: pairs from aligning the multibeam swaths of the two passes.
"""
