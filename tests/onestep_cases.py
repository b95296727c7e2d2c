"""The one shared set of one-step problems every backend is tested on.

Every file of the Siconos test data (``lcp/`` and ``relay/``) with what their
READMEs state about it, plus a few synthetic cases for what the files do not
cover (mixed infinite bounds, a free component, degenerate ties, several
solutions of a non-monotone box VI). Known failures are data:
``KNOWN_FAILURES[(backend, case)] = reason``, each reason measured.

The data ships with the tests, in ``tests/data/siconos/`` (origin and licence
in its README).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from nonsmooth.onestep import BoxVI
from nonsmooth.siconos_data import read_lcp, read_relay


def data_dir() -> Path:
    """The Siconos test data directory, ``tests/data/siconos`` (holding ``lcp/`` and ``relay/``)."""
    return Path(__file__).resolve().parent / "data" / "siconos"


@dataclass(frozen=True, eq=False)
class Case:
    """One problem ``w = Mz + q, −w ∈ N_[lb,ub](z)`` and what is known about it.

    Attributes
    ----------
    feasible : whether a solution exists.
    solutions : known solutions; an enumerating backend must find each of them.
    unique : the solution is unique (``M`` is a P-matrix): every backend must return ``solutions[0]``.
    rtol : relative tolerance of the comparison with ``solutions`` (the READMEs give some to 6 digits).
    check : extra test of a returned ``z`` (``None`` if none), returning a message on failure.
    """

    name: str
    M: np.ndarray
    q: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    feasible: bool = True
    solutions: tuple = ()
    unique: bool = False
    rtol: float = 1e-9
    check: Callable[[np.ndarray], str | None] | None = None
    note: str = ""
    source: str = ""

    def problem(self) -> BoxVI:
        return BoxVI.from_arrays(self.M, self.q, self.lb, self.ub)

    @property
    def m(self) -> int:
        return self.q.shape[0]

    def matches(self, z: np.ndarray, s: np.ndarray) -> bool:
        return bool(np.allclose(z, s, rtol=self.rtol, atol=self.rtol * (1.0 + np.abs(s).max())))


def is_p_matrix(M: np.ndarray) -> bool:
    """Every principal minor positive (by the symmetric part's eigenvalues when that is PD)."""
    if np.linalg.eigvalsh(0.5 * (M + M.T))[0] > 0:
        return True
    m = M.shape[0]
    if m > 12:
        raise ValueError("principal-minor test limited to m <= 12")
    return all(np.linalg.det(M[np.ix_(S, S)]) > 0 for k in range(1, m + 1) for S in itertools.combinations(range(m), k))


# -- checks for solutions the READMEs describe without giving them exactly ---------------------


def _sum_is_one(z):
    return None if abs(z.sum() - 1.0) <= 1e-9 else f"z1 + z2 = {z.sum()!r}, the solution set is z1 + z2 = 1"


def _mmc(z):
    return None if abs(z.max() - 1.49139e-4) <= 1e-5 * 1.49139e-4 else f"max z = {z.max()!r}, README: 1.49139e-4"


def _relay1(z):
    if abs(z[14] - 0.1) > 1e-10:
        return f"z_15 = {z[14]!r}, README: 0.1 (upper bound)"
    if not (np.all(np.diff(z[:14]) > 0) and abs(z[0] - 9.4862e-4) <= 1e-8 and abs(z[13] - 0.0916534) <= 1e-7):
        return f"free components {z[:14]} should increase from 9.4862e-4 to 0.0916534"
    return None


# What the READMEs state: name -> (solutions, feasible, note, check, rtol).
_LCP_FACTS = {
    "lcp_CPS_1": ([(0, 1), (1, 0)], True, "continuum z1 + z2 = 1 (CPS Remark 4.1.14)", _sum_is_one, 1e-9),
    "lcp_CPS_2": ([(0, 1, 3)], True, "Cottle-Pang-Stone Example 4.4.7", None, 1e-9),
    "lcp_CPS_3": ([(0, 1 / 15, 0, 1 / 15), (0.1, 0, 0.1, 0), (1 / 90, 4 / 90, 1 / 90, 4 / 90)], True,
                  "bimatrix game CPS 4.4.23, 3 solutions (the README gives the first; the others are the game's "
                  "other two equilibria)", None, 1e-9),
    "lcp_CPS_4": ([(2, 2, 2, 92)], True, "convex-QP KKT", None, 1e-9),
    "lcp_CPS_4bis": ([(3, 3, 0, 83)], True, "convex-QP KKT, degenerate", None, 1e-9),
    "lcp_CPS_5": ([(0, 1)], True, "CPS Ex. 4.4.16 (every z = (t, 1 + t), t >= 0, solves it)", None, 1e-9),
    "lcp_Pang_isolated_sol": ([(1, 0, 0)], True, "isolated solution", None, 1e-9),
    "lcp_Pang_isolated_sol_perturbed": ([], False, "infeasible: must be reported as not solved", None, 1e-9),
    "lcp_deudeu": ([(4 / 3, 7 / 3)], True, "", None, 1e-9),
    "lcp_deudeu_block": ([(4 / 3, 7 / 3)], True, "SBM storage of lcp_deudeu", None, 1e-9),
    "lcp_enum_fails": ([(6.44988e-05, 3.7109e-06, 0, 8.01631e-05, 1.60326e-05, 5.21114e-05, 1.73101e-04,
                         1.72576e-05, 0)], True, "tiny q: scaling trap for tolerances", None, 1e-4),
    "lcp_exp_murty": ([(0, 0, 0, 0, 0, 1)], True, "Murty ch. 6", None, 1e-9),
    "lcp_exp_murty2": ([(0, 0, 0, 0, 0, 64)], True, "Murty: 2^n - 1 Lemke pivots", None, 1e-9),
    "lcp_inf_sol_perturbed": ([(1, 0, 1e-4)], True, "perturbed problem with infinitely many solutions", None, 1e-9),
    "lcp_mmc": ([], True, "badly scaled (entries ~1e5), max z = 1.49139e-4", _mmc, 1e-9),
    "lcp_ortiz": ([(2 / 3, 0, 1 / 3, 0)], True, "", None, 1e-9),
    "lcp_ortiz_block": ([(2 / 3, 0, 1 / 3, 0)], True, "SBM storage of lcp_ortiz", None, 1e-9),
    "lcp_tobenna": ([], True, "hard, m = 40, several solutions (README's has max z = 605.448)", None, 1e-9),
    "lcp_trivial": ([tuple(1 / i for i in range(1, 10))], True, "", None, 1e-9),
    "lcp_trivial_block": ([tuple(1 / i for i in range(1, 10))], True, "SBM storage of lcp_trivial", None, 1e-9),
}

_RELAY_FACTS = {
    "relay_2x2": ([(0.5, -0.5)], None),
    "relay_4x4": ([(1, 0.5, -0.5, -1)], None),
    "relay_simple2": ([(1, 1)], None),
    "step_1x1": ([(0,)], None),
    "step_2x2": ([(0.5, 0)], None),
    "step_4x4": ([(1, 0.5, 0.1, 0.1)], None),
    "relay1": ([], _relay1),
}

#: Problems whose M is a P-matrix (checked by test_siconos_data): unique solution.
_P_MATRIX = {"lcp_deudeu", "lcp_deudeu_block", "lcp_exp_murty", "lcp_exp_murty2", "lcp_mmc", "lcp_ortiz",
             "lcp_ortiz_block", "lcp_trivial", "lcp_trivial_block", *_RELAY_FACTS}


def _file_cases() -> list[Case]:
    root = data_dir()
    cases = []
    for name, (sols, feasible, note, check, rtol) in _LCP_FACTS.items():
        M, q = read_lcp(root / "lcp" / f"{name}.dat")
        cases.append(Case(name, M, q, np.zeros_like(q), np.full_like(q, np.inf), feasible,
                          tuple(np.array(s, dtype=float) for s in sols), name in _P_MATRIX, rtol, check, note,
                          f"lcp/{name}.dat"))
    for name, (sols, check) in _RELAY_FACTS.items():
        M, q, lb, ub = read_relay(root / "relay" / f"{name}.dat")
        cases.append(Case(name, M, q, lb, ub, True, tuple(np.array(s, dtype=float) for s in sols), True, 1e-9,
                          check, "SPD relay", f"relay/{name}.dat"))
    return cases


def _synthetic(name, M, z, w, lb, ub, note, unique=True, solutions=None) -> Case:
    """A box VI built from a solution: ``q = w − M z`` (``z, w`` complementary for the box)."""
    M = np.array(M, dtype=float)
    z = np.array(z, dtype=float)
    q = np.array(w, dtype=float) - M @ z
    sols = (z,) if solutions is None else tuple(np.array(s, dtype=float) for s in solutions)
    return Case(name, M, q, np.array(lb, dtype=float), np.array(ub, dtype=float), True, sols, unique, 1e-9, None,
                note, "synthetic")


INF = np.inf
SYNTHETIC = [
    _synthetic("syn_lcp_q0_P", [[1, 4, 0], [0, 1, 4], [4, 0, 1]], [0, 0, 0], [0, 0, 0], [0] * 3, [INF] * 3,
               "degenerate q = 0, non-symmetric P-matrix: z = 0 only"),
    _synthetic("syn_lcp_ties", [[2, 1, 1], [1, 2, 1], [1, 1, 2]], [1, 1, 1], [0, 0, 0], [0] * 3, [INF] * 3,
               "q = (-4, -4, -4): every ratio test ties"),
    _synthetic("syn_lcp_degenerate_pair", [[2, 1], [1, 2]], [0, 1], [0, 0], [0, 0], [INF, INF],
               "z_1 = w_1 = 0 at the solution (degenerate complementarity)"),
    _synthetic("syn_lcp_nonmonotone_P", [[1, 4], [0, 1]], [0, 1], [3, 0], [0, 0], [INF, INF],
               "P-matrix with indefinite symmetric part"),
    _synthetic("syn_box_mixed_bounds", [[4, 1, 0], [1, 3, 1], [0, 1, 2]], [1, 0, 0.5], [-2, 3, 0],
               [-INF, 0, -1], [1, INF, INF], "one-sided bounds of both kinds (upper-only at its bound)"),
    _synthetic("syn_box_free_component", [[2, 1], [1, 2]], [0.5, 1], [0, -1], [-INF, -1], [INF, 1],
               "an unbounded (free) component"),
    _synthetic("syn_box_nonmonotone_9", -np.eye(2), [0, 0], [0, 0], [-1, -1], [1, 1],
               "M = -I, q = 0 on [-1, 1]^2: 9 solutions", unique=False,
               solutions=[(a, b) for a in (-1, 0, 1) for b in (-1, 0, 1)]),
    _synthetic("syn_box_fixed_component", [[2, 1], [1, 2]], [0.5, 0.25], [1.5, 0], [0.5, -1], [0.5, 1],
               "lb = ub in the first component"),
]
SYNTHETIC.append(Case("syn_lcp_infeasible_psd", np.array([[1.0, -1.0], [-1.0, 1.0]]), np.array([-1.0, -1.0]),
                      np.zeros(2), np.full(2, INF), False, note="w1 + w2 = -2 for every z: infeasible, M symmetric PSD",
                      source="synthetic"))

CASES: list[Case] = [*_file_cases(), *SYNTHETIC]
BY_NAME = {c.name: c for c in CASES}

#: (backend, case) -> why it fails (measured). The test expects these to fail (strict xfail).
KNOWN_FAILURES: dict[tuple[str, str], str] = {
    ("lemke", "lcp_CPS_3"): "secondary ray after the first pivot (covering vector e), as the README reports",
    ("newton", "lcp_tobenna"): "FB line search fails after 20 iterations at residual ~5: a stationary point of the "
                               "merit that is not a solution (M not P0, m = 40)",
    ("pgs", "relay1"): "cond(M) = 2.2e5: no convergence in 10000 sweeps (residual ~7e-3)",
    ("daqp", "lcp_inf_sol_perturbed"): "M + Mᵀ = 0 (skew): DAQP's AVI mode returns NaN with exit flag 1",
    ("qpsolvers:clarabel", "lcp_mmc"): "interior point, entries ~1e5: residual 2e-9 at tol 1e-12 (2e-7 at 1e-10)",
    ("qpsolvers:clarabel", "relay1"): "cond(M) = 2.2e5: no solution reported at tol 1e-12 (residual 6e-3)",
    ("qpsolvers:clarabel", "syn_lcp_degenerate_pair"): "degenerate z_1 = w_1 = 0: interior point leaves residual 1e-7",
    ("qpsolvers:piqp", "syn_lcp_degenerate_pair"): "degenerate z_1 = w_1 = 0: interior point leaves residual 2e-7",
    ("qpsolvers:highs", "lcp_CPS_1"): "PSD-singular M: HiGHS' QP solver reports no optimum (residual 0.5)",
    ("qpsolvers:highs", "lcp_CPS_5"): "PSD-singular M: HiGHS' QP solver reports no optimum (residual 0.5)",
    ("qpsolvers:quadprog", "lcp_CPS_1"): "PSD-singular M: quadprog needs a positive definite P",
    ("qpsolvers:quadprog", "lcp_CPS_5"): "PSD-singular M: quadprog needs a positive definite P",
}
