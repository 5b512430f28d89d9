"""The inner loop: sparse multi-objective linear least squares under a known heading (Eqs. 1, 12–17).

Unknowns θ = [P (N_x × 2 position control points, m), b_1..b_n (n × 2 b-frame soundings, m)].
Internally the columns are ordered b first (interleaved north/east per sounding) and P last, so
that a sparse LU of the normal equations fills in only the last rows. The rows are

- A1 (Eq. 7/12):  x̂_i = B(t_i) P + R(ψ_i) b_i
- A2 (Eq. 9/13):  ẋ̂_i = Ḃ(t_i) P + ψ̇_i R(ψ_i) J b_i
- A3 (Eq. 11/14): d̂_i = b_i − b_{i−1}
- A4 (Eq. 15, interpolated form): 0 = b_k − [(1−α) b_j + α b_{j+1}]
- A5 (Eq. 16):    0 = Σ_i b_i

each weighted by √w (Eq. 1). Eq. 17 is solved without a pseudoinverse: the normal equations of
A1..A4 are sparse; the one dense row pair A5 enters as a rank-2 Woodbury term, and the few position
control points (ordered last) are eliminated through a small dense Schur complement
(:class:`NormalSolver`). Cost and memory grow linearly in n.

:func:`solve` takes the structured path (:mod:`estimator.structured`: the heading-independent pattern
built once per problem, a banded Cholesky of the b–b block in reverse Cuthill–McKee order, A applied
matrix-free); :func:`solve_generic` is the explicit sparse assembly + ``splu`` path, kept as the
oracle and as the fallback when the pattern is not banded. The derivatives of this solve with
respect to the heading (variable projection, Eq. 18) are in :mod:`estimator.varpro`.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.linalg import cho_factor, cho_solve
from scipy.sparse.linalg import splu

from estimator import structured
from estimator.errors import EstimatorError
from estimator.frames import rotation_blocks

_I2 = sp.identity(2, format="csr")


@dataclass(frozen=True, eq=False)
class InnerProblem:
    """What stays fixed while the outer loop varies the heading.

    ``basis`` (n × N_x, sparse) and ``dbasis`` (n × N_x) are the position spline's value and
    derivative bases at the sounding times (Eqs. 2, 4). ``pairs`` is (k, j, α) with arrays.
    """

    pos_ned_m: np.ndarray      # (n, 2) x̂ (Eq. 6)
    vel_ned_m_s: np.ndarray    # (n, 2) ẋ̂ (Eq. 8)
    basis: sp.csr_array
    dbasis: sp.csr_array
    objectives: tuple[str, ...]
    w1: np.ndarray
    w2: np.ndarray
    w3: np.ndarray
    w4: float
    w5: float
    pair_k: np.ndarray
    pair_j: np.ndarray
    pair_alpha: np.ndarray
    # (p, 2, 2) square-root weight of each pair (anisotropic loop closure: stiff across the wall,
    # soft along it); None → the scalar weight w4 on both axes, as in the paper.
    pair_whiten: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(self.pos_ned_m.shape[0])

    @property
    def n_ctrl(self) -> int:
        return int(self.basis.shape[1])

    @property
    def n_unknowns(self) -> int:
        return 2 * (self.n + self.n_ctrl)


@dataclass(frozen=True, eq=False)
class InnerSolution:
    """θ* and its residuals. ``residual`` is whitened: √w (Aθ − y), stacked A1..A5 (present ones).

    ``system`` is the factorised normal matrix N = AᵀWA under this heading together with the
    whitened operator A: a :class:`estimator.structured.Heading` (the structured path) or a
    :class:`SparseSystem` (the generic sparse path, kept as the oracle).
    """

    control_points_m: np.ndarray   # (N_x, 2)
    sounding_b_m: np.ndarray       # (n, 2)
    residual: np.ndarray
    costs: dict[str, float]
    rows: dict[str, slice]
    system: object
    refined: bool = True           # False: the structured solve without its refinement step

    @property
    def total_cost(self) -> float:
        return float(sum(self.costs.values()))

    @property
    def theta(self) -> np.ndarray:
        """θ in the paper's order: P (N_x × 2, row-major) then b (n × 2, row-major)."""
        return np.concatenate([self.control_points_m.ravel(), self.sounding_b_m.ravel()])

    @property
    def internal_theta(self) -> np.ndarray:
        return np.concatenate([self.sounding_b_m.ravel(), self.control_points_m.ravel()])

    @property
    def matrix(self) -> sp.csr_array:
        """Whitened sparse rows A1..A4, internal column order (built on request on the structured path)."""
        return self.system.sparse()[0]

    @property
    def a5(self) -> np.ndarray | None:
        """Whitened A5 (2 × unknowns), or None."""
        return self.system.sparse()[1]

    def solve_normal(self, rhs: np.ndarray) -> np.ndarray:
        """N⁻¹ rhs for the full normal matrix N = AᵀWA (A5 included); rhs (unknowns,) or (unknowns, k)."""
        return self.system.solve(rhs)

    def apply_matrix(self, x: np.ndarray) -> np.ndarray:
        """Whitened A x (all rows including A5), internal column order."""
        return self.system.apply(x)

    def apply_matrix_t(self, r: np.ndarray) -> np.ndarray:
        """Whitened Aᵀ r (r over all rows including A5), internal column order."""
        return self.system.apply_t(r)


class SparseSystem:
    """The generic path's system: explicit sparse A (A1..A4), dense A5 rows and a :class:`NormalSolver`."""

    def __init__(self, matrix: sp.csr_array, a5: np.ndarray | None, lu: NormalSolver) -> None:
        self.matrix, self.a5_rows, self.lu = matrix, a5, lu

    def sparse(self) -> tuple[sp.csr_array, np.ndarray | None]:
        return self.matrix, self.a5_rows

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        return self.lu.solve(rhs)

    def apply(self, x: np.ndarray) -> np.ndarray:
        out = self.matrix @ x
        if self.a5_rows is not None:
            out = np.concatenate([out, _mm(self.a5_rows, x)])
        return out

    def apply_t(self, r: np.ndarray) -> np.ndarray:
        m = self.matrix.shape[0]
        out = self.matrix.T @ r[:m]
        if self.a5_rows is not None:
            out = out + np.einsum("ji,j...->i...", self.a5_rows, r[m:])
        return out

    def normal_abs_colsum(self) -> np.ndarray:
        col = np.asarray(abs(self.matrix.T @ self.matrix).sum(axis=0)).ravel()
        if self.a5_rows is not None:  # A5 entries are all >= 0
            col = col + np.einsum("ij,i->j", self.a5_rows, self.a5_rows.sum(axis=1))
        return col


class _StructuredSystem:
    """Adapter: a factored :class:`estimator.structured.Heading` as an InnerSolution system."""

    def __init__(self, heading: structured.Heading) -> None:
        self.heading = heading
        self._sparse = None

    def sparse(self) -> tuple[sp.csr_array, np.ndarray | None]:
        if self._sparse is None:
            self._sparse = self.heading.st.sparse_matrix(self.heading)
        return self._sparse

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        return self.heading.solve(rhs)

    def apply(self, x: np.ndarray) -> np.ndarray:
        return self.heading.st.apply(self.heading, np.asarray(x, dtype=np.float64))

    def apply_t(self, r: np.ndarray) -> np.ndarray:
        return self.heading.st.apply_t(self.heading, np.asarray(r, dtype=np.float64))

    def normal_abs_colsum(self) -> np.ndarray:
        return self.heading.normal_abs_colsum()


def _mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dense product through einsum: the tall-skinny products here are memory-bound, and threaded
    BLAS on a busy machine makes them orders of magnitude slower."""
    return np.einsum("ij,j...->i...", a, b)


def _block_diag2(blocks: np.ndarray) -> sp.bsr_array:
    n = blocks.shape[0]
    return sp.bsr_array((blocks, np.arange(n), np.arange(n + 1)), shape=(2 * n, 2 * n))


def assemble(problem: InnerProblem, psi_rad: np.ndarray, rate_rad_s: np.ndarray,
             disp_b_m: np.ndarray) -> tuple[sp.csr_array, np.ndarray, dict[str, slice],
                                            np.ndarray | None]:
    """Whitened sparse rows of A1..A4 and their right-hand side; A5 as a dense 2-row array.

    Columns: b (2n, interleaved) then P (2 N_x). Returns (A, y, row slices, A5 or None).
    """
    n, nc = problem.n, problem.n_ctrl
    blocks, rhs, rows = [], [], {}
    start = 0
    rot = rotation_blocks(psi_rad)

    def add(name, a_b, a_p, y, w):
        nonlocal start
        sw = np.repeat(np.sqrt(np.broadcast_to(w, (a_b.shape[0] // 2,))), 2)
        block = sp.hstack([a_b, a_p], format="csr")
        blocks.append(sp.diags_array(sw) @ block)
        rhs.append(sw * y.ravel())
        rows[name] = slice(start, start + a_b.shape[0])
        start += a_b.shape[0]

    objectives = problem.objectives
    if "A1" in objectives:  # Eq. 12: B P + R(ψ_i) b_i
        add("A1", _block_diag2(rot), sp.kron(problem.basis, _I2), problem.pos_ned_m, problem.w1)
    if "A2" in objectives:  # Eq. 13: Ḃ P + ψ̇ R J b_i
        rj = rot @ np.array([[0.0, -1.0], [1.0, 0.0]])
        add("A2", _block_diag2(rate_rad_s[:, None, None] * rj), sp.kron(problem.dbasis, _I2),
            problem.vel_ned_m_s, problem.w2)
    if "A3" in objectives:  # Eq. 14: b_i − b_{i−1}
        diff = sp.diags_array([-np.ones(n - 1), np.ones(n - 1)], offsets=[0, 1], shape=(n - 1, n))
        add("A3", sp.kron(diff, _I2), sp.csr_array((2 * (n - 1), 2 * nc)), disp_b_m, problem.w3)
    if "A4" in objectives and problem.pair_k.size:  # Eq. 15 (interpolated form)
        p = problem.pair_k.size
        r = np.arange(p)
        vals = np.concatenate([np.ones(p), -(1 - problem.pair_alpha), -problem.pair_alpha])
        cols = np.concatenate([problem.pair_k, problem.pair_j, problem.pair_j + 1])
        c = sp.coo_array((vals, (np.tile(r, 3), cols)), shape=(p, n)).tocsr()
        a4 = sp.kron(c, _I2)
        if problem.pair_whiten is None:
            add("A4", a4, sp.csr_array((2 * p, 2 * nc)), np.zeros((p, 2)), problem.w4)
        else:  # whitened per pair: L_p (b_k − [(1−α) b_j + α b_{j+1}])
            add("A4", _block_diag2(problem.pair_whiten) @ a4, sp.csr_array((2 * p, 2 * nc)),
                np.zeros((p, 2)), 1.0)
    a = sp.vstack(blocks, format="csr")
    y = np.concatenate(rhs)
    a5 = None
    if "A5" in objectives:  # Eq. 16: Σ b_i
        a5 = np.zeros((2, 2 * (n + nc)))
        a5[0, 0:2 * n:2] = a5[1, 1:2 * n:2] = np.sqrt(problem.w5)
        rows["A5"] = slice(start, start + 2)
    return a, y, rows, a5


class NormalSolver:
    """Factorisation of the full normal matrix N = AᵀWA (Eq. 17 without a pseudoinverse).

    With the b block first, N = [[M + U Uᵀ, C], [Cᵀ, D]]: M (b–b, from A1..A4) is sparse and
    symmetric positive definite (A1 alone gives it w1·I), U is the whitened dense A5 pair of rows
    (Eq. 16, a rank-2 term), C and D couple the few position control points. We factor M once with
    :func:`scipy.sparse.linalg.splu`, apply (M + UUᵀ)⁻¹ by the Sherman–Morrison–Woodbury identity,
    and eliminate P through its small dense Schur complement S = D − Cᵀ (M + UUᵀ)⁻¹ C. Every step
    is O(n); no dense n × n matrix is ever formed.
    """

    def __init__(self, normal: sp.csr_array, n_b: int, u_b: np.ndarray | None) -> None:
        normal = sp.csr_array(normal)
        self.n_b = n_b
        m_bb = sp.csc_array(normal[:n_b, :n_b])
        self.c = sp.csr_array(normal[:n_b, n_b:])
        self.ct = sp.csr_array(self.c.T)
        d = normal[n_b:, n_b:].toarray()
        try:
            self.lu = splu(m_bb, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                           options={"SymmetricMode": True})
        except RuntimeError as exc:  # exactly singular
            raise EstimatorError(f"inner least squares is singular ({exc})") from exc
        self.u = u_b
        if u_b is not None:
            self.z = self.lu.solve(u_b)                      # M⁻¹ U
            self.ut = np.ascontiguousarray(u_b.T)
            self.cap = np.linalg.inv(np.eye(u_b.shape[1]) + _mm(self.ut, self.z))
        self.y = self._solve_bb(self.c.toarray())            # (M + UUᵀ)⁻¹ C
        schur = d - self.ct @ self.y
        try:
            self.schur = cho_factor(schur)
        except np.linalg.LinAlgError as exc:
            raise EstimatorError("inner least squares is singular: the position spline control points "
                                 "are not determined (too few soundings per knot span?)") from exc

    def _solve_bb(self, v: np.ndarray) -> np.ndarray:
        t = self.lu.solve(v)
        if self.u is not None:                               # Woodbury for the A5 term
            t = t - _mm(self.z, _mm(self.cap, _mm(self.ut, t)))
        return t

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        rhs = np.asarray(rhs, dtype=np.float64)
        r_b, r_p = rhs[: self.n_b], rhs[self.n_b:]
        t = self._solve_bb(r_b)
        x_p = cho_solve(self.schur, r_p - self.ct @ t)
        return np.concatenate([t - _mm(self.y, x_p), x_p], axis=0)


# The heading-independent structure of each problem, built once (InnerProblem hashes by identity).
_STRUCTURES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def structure(problem: InnerProblem) -> structured.Structure | None:
    """The cached :class:`estimator.structured.Structure` of ``problem``, or None if it is not banded."""
    try:
        return _STRUCTURES[problem]
    except KeyError:
        pass
    try:
        st = structured.Structure(problem)
    except structured.NotBanded:
        st = None
    _STRUCTURES[problem] = st
    return st


def solve(problem: InnerProblem, psi_rad: np.ndarray, rate_rad_s: np.ndarray,
          disp_b_m: np.ndarray, refine: bool = True) -> InnerSolution:
    """θ* minimising Eq. 1 under the heading ψ(t_i), ψ̇(t_i) and the displacements d̂ (Eq. 17).

    Uses the structured banded solve (:mod:`estimator.structured`); falls back to
    :func:`solve_generic` when the problem's pattern is not banded or M is not numerically SPD.
    ``refine``: one step of iterative refinement (:func:`refined`). The outer search leaves it out
    (it moves θ by < 2e-8 m and the cost by < 1e-14 relative on the paper-sized loops, far below the
    outer tolerance) and refines the solution it returns.
    """
    st = structure(problem)
    if st is None:
        return solve_generic(problem, psi_rad, rate_rad_s, disp_b_m)
    try:
        heading = st.factor(psi_rad, rate_rad_s, disp_b_m)
    except structured.NotBanded:
        return solve_generic(problem, psi_rad, rate_rad_s, disp_b_m)
    x = heading.solve(heading.rhs)
    if refine:
        x = _refinement_step(st, heading, x)
    return _structured_solution(st, heading, x, refine)


def refined(sol: InnerSolution) -> InnerSolution:
    """``sol`` after one step of iterative refinement on the normal equations (the same θ* to
    rounding; no new factorisation). Already refined, or on the generic path: ``sol`` itself."""
    if sol.refined or not isinstance(sol.system, _StructuredSystem):
        return sol
    heading = sol.system.heading
    return _structured_solution(heading.st, heading,
                                _refinement_step(heading.st, heading, sol.internal_theta), True)


def _refinement_step(st: structured.Structure, heading: structured.Heading, x: np.ndarray) -> np.ndarray:
    # one step of iterative refinement on the normal equations, N x = Aᵀ W y, with N x = Aᵀ(A x)
    # applied matrix-free: it removes the rounding of the factorisation along the weakly observed
    # frame-origin direction (docs/method.md, "Gauges"), at the cost of one more back-substitution
    return x + heading.solve(heading.rhs - st.apply_t(heading, st.apply(heading, x)))


def _structured_solution(st: structured.Structure, heading: structured.Heading, x: np.ndarray,
                         refine: bool) -> InnerSolution:
    if not np.all(np.isfinite(x)):
        raise EstimatorError("inner least squares gave a non-finite solution; the problem is singular")
    res = heading.subtract_y(st.apply(heading, x))                # √w (A x − y)
    rows = heading.row_slices
    costs = {name: float(np.einsum("i,i->", res[s], res[s])) for name, s in rows.items()}
    n = st.n
    return InnerSolution(control_points_m=x[2 * n:].reshape(-1, 2), sounding_b_m=x[:2 * n].reshape(n, 2),
                         residual=res, costs=costs, rows=rows, system=_StructuredSystem(heading),
                         refined=refine)


def solve_generic(problem: InnerProblem, psi_rad: np.ndarray, rate_rad_s: np.ndarray,
                  disp_b_m: np.ndarray) -> InnerSolution:
    """The generic sparse path (explicit assembly, splu of the normal matrix): the oracle for
    :func:`solve` in the tests and the benchmark."""
    a, y, rows, a5 = assemble(problem, psi_rad, rate_rad_s, disp_b_m)
    n = problem.n
    normal = a.T @ a
    rhs = a.T @ y
    solver = NormalSolver(normal, 2 * n, None if a5 is None else a5[:, : 2 * n].T)
    x = solver.solve(rhs)
    if not np.all(np.isfinite(x)):
        raise EstimatorError("inner least squares gave a non-finite solution; the problem is singular")
    res = a @ x - y
    if a5 is not None:
        res = np.concatenate([res, _mm(a5, x)])
    costs = {name: float(np.einsum("i,i->", res[s], res[s])) for name, s in rows.items()}
    return InnerSolution(control_points_m=x[2 * n:].reshape(-1, 2), sounding_b_m=x[:2 * n].reshape(n, 2),
                         residual=res, costs=costs, rows=rows, system=SparseSystem(a, a5, solver))


def dense_system(problem: InnerProblem, psi_rad: np.ndarray, rate_rad_s: np.ndarray,
                 disp_b_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The whitened stacked system (dense, internal column order) — for tests and the Eq. 17 oracle."""
    a, y, _, a5 = assemble(problem, psi_rad, rate_rad_s, disp_b_m)
    dense = a.toarray()
    if a5 is not None:
        dense = np.vstack([dense, a5])
        y = np.concatenate([y, np.zeros(2)])
    return dense, y


def condition_estimate(sol: InnerSolution, max_iterations: int = 5) -> float:
    """1-norm condition estimate κ₁(N) of the inner normal matrix N = AᵀWA (A5 included):
    the exact ‖N‖₁ times Hager's estimate of ‖N⁻¹‖₁ (a few solves with the factors; N symmetric)."""
    col = sol.system.normal_abs_colsum()
    norm_n = float(col.max())
    m = col.size
    x = np.full(m, 1.0 / m)
    est = 0.0
    for _ in range(max_iterations):
        y = sol.solve_normal(x)
        new = float(np.abs(y).sum())
        if new <= est:
            break
        est = new
        z = sol.solve_normal(np.where(y >= 0, 1.0, -1.0))
        j = int(np.argmax(np.abs(z)))
        if np.abs(z[j]) <= np.einsum("i,i->", z, x):
            break
        x = np.zeros(m)
        x[j] = 1.0
    return norm_n * est
