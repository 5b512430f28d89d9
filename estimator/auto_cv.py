"""Held-out DVL displacements: the cross-validation score by which the ``auto`` method
(:mod:`estimator.auto`) compares candidate splines.

The map is the chain of DVL displacements d̂_i (Eq. 10, A3: b_{i+1} − b_i = d̂_i), bent by the heading
and tied to the INS by A1 (Eq. 12: x̂_i = x_b(t_i) + R(ψ_i) b_i). A candidate's motion splines are
right when they turn the INS positions into the same ice-relative displacements the DVL measures.
So the soundings are cut into blocks of ``block_s`` seconds, dealt round-robin into ``folds`` folds;
for each fold the A3 rows of its blocks are left out (their weight scaled by 1e-12: the structure of
the solve is kept, and each held-out row's residual divided by its √weight is still its unwhitened
misfit), the heading is refitted from the candidate's own (Eq. 18), and each held-out block's
displacement is predicted by the soundings the rest of the data place there (A1 through the motion,
A4, the neighbouring chain):

    e_B = (b_end − b_start) − Σ_{i∈B} d̂_i        (m, in b; under the refitted heading)

The score is √(mean |e_B|²) over every block of every fold (m). A spline too stiff to follow the
motion predicts the block's displacement from the wrong heading and translation (bias); one with
freedom the data cannot fix trades heading against translation where the DVL rows are missing and
predicts them badly (variance). Only the survey and the fit enter; never the truth.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from estimator.errors import EstimatorError
from estimator.outer import outer_search

HELD_OUT_WEIGHT = 1e-12   # relative weight of a held-out A3 row: out of the fit, its residual still readable


def block_labels(t_s: np.ndarray, block_s: float) -> np.ndarray:
    """The block of each interval [t_i, t_{i+1}] (by its start time), 0, 1, … along the mission."""
    t = np.asarray(t_s, dtype=np.float64)
    return np.floor((t[:-1] - t[0]) / block_s).astype(np.int64)


def held_out_displacement_rms_m(prepared, config, c_free: np.ndarray, folds: int, block_s: float,
                                heading_ping=None) -> tuple[float, int]:
    """The cross-validation score (module docstring) of one candidate, and the number of blocks.

    ``prepared``: the candidate's :class:`estimator.fit.Prepared` (its σ's fixed at the fit's);
    ``c_free``: the candidate's fitted free heading control points (rad), the refits' start;
    ``heading_ping``: (ψ, ψ̇) at every DVL ping (rad, rad/s) when the heading is given rather than
    searched (the known-heading floor). Raises :class:`EstimatorError` without A3 or with < 2 blocks.
    """
    problem, search = prepared.problem, prepared.search
    if "A3" not in problem.objectives:
        raise EstimatorError("auto: the held-out score needs the DVL displacements (objective A3)")
    labels = block_labels(prepared.obs.t_s, block_s)
    blocks = np.unique(labels)
    if blocks.size < 2:
        raise EstimatorError(f"auto: the mission of {prepared.obs.t_s[-1] - prepared.obs.t_s[0]:.0f} s "
                             f"holds fewer than 2 held-out blocks of {block_s} s")
    errors: list[np.ndarray] = []
    for fold in range(min(folds, blocks.size)):
        out = (labels % folds) == fold
        w3 = np.where(out, problem.w3 * HELD_OUT_WEIGHT, problem.w3)
        trial = search.with_problem(dataclasses.replace(problem, w3=w3))
        if heading_ping is None:
            sol, _ = trial.evaluate(outer_search(trial, config, c_free).c_free)
        else:
            sol = trial.evaluate_heading(*heading_ping)
        misfit = sol.residual[sol.rows["A3"]].reshape(-1, 2) / np.sqrt(w3)[:, None]   # b_{i+1} − b_i − d̂_i
        for block in np.unique(labels[out]):
            errors.append(misfit[labels == block].sum(axis=0))
    e = np.asarray(errors)
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1)))), int(e.shape[0])
