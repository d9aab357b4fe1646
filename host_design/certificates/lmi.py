"""Condition 1 (`eqn: LMI BL`) and Condition 2 (`eqn: LMI reduced`) as SDPs.

Each condition is built once per dimension as a parametrised cvxpy problem
(the gains enter only through parameters, so a search re-solves without
re-compiling) and solved in two stages:

1. minimise gamma^2 (the paper's "minimum feasible value");
2. with gamma^2 capped at (1 + GAMMA_SLACK) times the stage-1 optimum,
   minimise trace(P_f) (Condition 1) or maximise eta_1 (Condition 2, through
   t = 1/eta_1 in a Schur complement), which selects a well-scaled P.

The quadratic term eta_1 P_s^T P_s of Condition 2 is linearised exactly by the
Schur complement [[X, P_s], [P_s, -t I]] <= 0 with t = 1/eta_1.

After the solve, gamma^2 is recomputed from the returned P (and eta_1) in
closed form by the Schur complement of the paper's block matrix, and the
block matrix itself is re-verified in numpy (largest eigenvalue). A result
that fails re-verification raises CertificateError; it is never returned.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import cvxpy as cp
import numpy as np

from host_design.certificates.protocol import ProtocolConstants
from host_design.errors import CertificateError, InfeasibleError, SolverError

GAMMA_SLACK = 1e-2  # relative slack on gamma^2 granted to stage 2
P_MIN = 1e-6  # P >= P_MIN I
SOLVERS = ("CLARABEL", "SCS")  # tried in order; SCS is the fallback
MARGINS = (1e-7, 1e-5, 1e-3)  # strictness margins tried in turn, relative to the LMI's scale
VERIFY_RTOL = 1e-9  # re-verification: lambda_max(LMI) <= VERIFY_RTOL * max(1, |LMI|)

_scs_solves = 0  # SCS calls so far (Condition.solve keeps no result SCS had a part in)


@dataclass
class LMIResult:
    """A certified solution of one condition."""

    P: np.ndarray
    gamma: float
    a_rho: float
    eta_1: float  # 0 for Condition 1
    lam_max: float  # largest eigenvalue of the paper's block matrix at the certified values
    margin: float  # -lam_max / max(1, |block matrix|)
    solver: str


def _solve(prob: cp.Problem, condition: str) -> str:
    """Solve with Clarabel, fall back to SCS; return the solver name or raise."""
    global _scs_solves
    last = ""
    for solver in SOLVERS:
        if solver == "SCS":
            _scs_solves += 1
        try:
            # "inaccurate" results are accepted only because every result is
            # re-verified afterwards; cvxpy's warning about them is noise here.
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                if solver == "SCS":
                    prob.solve(solver=solver, eps=1e-9, max_iters=200000)
                else:
                    prob.solve(solver=solver)
        except cp.error.SolverError as exc:
            last = f"{solver}: {exc}"
            continue
        status = prob.status
        if status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            return solver
        if status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
            raise InfeasibleError(condition, f"{solver} reports the LMI infeasible ({status})")
        last = f"{solver}: status {status}"
    raise SolverError(f"{condition}: no solver returned a solution ({last})")


def _top_left(
    P: np.ndarray, A: np.ndarray, AH: np.ndarray, a_rho: float, eta_1: float
) -> np.ndarray:
    """Top-left block X = P A + A^T P + eta_1 P^T P + a_rho I + A_H^T A_H of the block LMI."""
    return P @ A + A.T @ P + eta_1 * P.T @ P + a_rho * np.eye(A.shape[0]) + AH.T @ AH


def block_matrix(
    P: np.ndarray,
    A: np.ndarray,
    B: np.ndarray,
    AH: np.ndarray,
    a_rho: float,
    gamma: float,
    eta_1: float,
    a_w: float,
    abar_w: float,
) -> np.ndarray:
    """The paper's block matrix of `eqn: LMI BL` (eta_1 = 0) / `eqn: LMI reduced`."""
    k = B.shape[1]
    x = _top_left(P, A, AH, a_rho, eta_1)
    top = np.hstack([x, P @ B])
    bottom = np.hstack([B.T @ P, (a_rho * abar_w**2 - gamma**2 * a_w**2) * np.eye(k)])
    m = np.vstack([top, bottom])
    return 0.5 * (m + m.T)


def certify(
    name: str,
    P: np.ndarray,
    A: np.ndarray,
    B: np.ndarray,
    AH: np.ndarray,
    a_rho: float,
    eta_1: float,
    a_w: float,
    abar_w: float,
    solver: str = "",
) -> LMIResult:
    """Smallest gamma for which (P, a_rho, eta_1) satisfy the block LMI, re-verified.

    gamma^2 a_w^2 >= a_rho abar_w^2 + lambda_max(B^T P (-X)^{-1} P B) with X the
    top-left block, which must be negative definite.
    """
    P = 0.5 * (P + P.T)
    lam_p = float(np.linalg.eigvalsh(P)[0])
    if not lam_p > 0.0:
        raise CertificateError(f"{name}: P > 0", -lam_p, 0.0)
    x = _top_left(P, A, AH, a_rho, eta_1)
    x = 0.5 * (x + x.T)
    lam_x = float(np.linalg.eigvalsh(x)[-1])
    if not lam_x < 0.0:
        raise CertificateError(f"{name}: top-left block < 0", lam_x, 0.0)
    pb = P @ B
    schur = pb.T @ np.linalg.solve(-x, pb) if B.size else np.zeros((0, 0))
    extra = float(np.linalg.eigvalsh(0.5 * (schur + schur.T))[-1]) if schur.size else 0.0
    g2 = (a_rho * abar_w**2 + max(extra, 0.0)) / a_w**2
    g2 = g2 * (1.0 + 1e-8) + 1e-12
    gamma = float(np.sqrt(g2))
    m = block_matrix(P, A, B, AH, a_rho, gamma, eta_1, a_w, abar_w)
    lam = float(np.linalg.eigvalsh(m)[-1])
    scale = max(1.0, float(np.linalg.norm(m, 2)))
    if lam > VERIFY_RTOL * scale:
        raise CertificateError(name, lam, VERIFY_RTOL * scale)
    return LMIResult(P, gamma, a_rho, eta_1, lam, -lam / scale, solver)


class Condition:
    """Parametrised two-stage SDP for one block LMI."""

    def __init__(self, name: str, n: int, k: int, a_w: float, abar_w: float, slow: bool) -> None:
        self.name, self.n, self.k, self.a_w, self.abar_w, self.slow = name, n, k, a_w, abar_w, slow
        self.A = cp.Parameter((n, n))
        self.B = cp.Parameter((n, k))
        # A_H^T A_H: PSD in exact arithmetic, but cvxpy's PSD check of a parameter value
        # rejects the rounding of a large product; the LMI is affine in Q either way
        self.Q = cp.Parameter((n, n), symmetric=True)
        self.a = cp.Parameter(nonneg=True)
        self.gcap = cp.Parameter(nonneg=True)
        self.margin = cp.Parameter(nonneg=True)
        self.t_ref = cp.Parameter(pos=True)  # scale of t = 1/eta_1, from stage 1
        self.P = cp.Variable((n, n), symmetric=True)
        self.g = cp.Variable(nonneg=True)
        self.t = cp.Variable(nonneg=True)
        P = self.P
        x = P @ self.A + self.A.T @ P + self.a * np.eye(n) + self.Q + self.margin * np.eye(n)
        corner = (self.a * abar_w**2) * np.eye(k) - (a_w**2) * self.g * np.eye(k)
        rows = [[x, P @ self.B], [self.B.T @ P, corner]]
        first = cp.bmat(rows)
        base1 = [0.5 * (first + first.T) << 0, P >> P_MIN * np.eye(n)]
        # Stage 1 at eta_1 = 0: the infimum of gamma over eta_1 > 0 (t = 1/eta_1
        # unbounded would make the SDP ill-posed).
        self.stage1 = cp.Problem(cp.Minimize(self.g), base1)
        if slow:
            rows[0].append(P)
            rows[1].append(np.zeros((k, n)))
            rows.append([P, np.zeros((n, k)), -(self.t_ref * self.t) * np.eye(n)])
            big = cp.bmat(rows)
            base2 = [0.5 * (big + big.T) << 0, P >> P_MIN * np.eye(n)]
            second = cp.Minimize(self.t)
        else:
            base2 = base1
            second = cp.Minimize(cp.trace(P))
        self.stage2 = cp.Problem(second, [*base2, self.g <= self.gcap])
        self._solved: dict[tuple[object, ...], LMIResult] = {}

    def solve(self, A: np.ndarray, B: np.ndarray, AH: np.ndarray, a_rho: float) -> LMIResult:
        """Solve and certify; retry with a wider strictness margin if needed.

        A search meets the same data many times (Condition 1 does not depend on the
        slow gains at all); a result Clarabel alone produced is kept and returned again
        for the same data, since an interior-point solve of the same data gives the same
        result. SCS warm-starts from its previous solution, so a result it had a part in
        is recomputed each time, as is a failure.

        An interior-point result (Clarabel) certifies at the smallest margin. A
        first-order result (the SCS fallback) is accurate only to about 1e-4, and
        how close it lands depends on the BLAS kernels of the machine; a wider
        margin keeps the LMI strict enough for the re-verification in numpy to
        pass. The re-verification stays the only judge: the last failure is raised.
        """
        key = (*((m.shape, m.dtype.str, m.tobytes()) for m in (A, B, AH)), float(a_rho))
        hit = self._solved.get(key)
        if hit is not None:
            return replace(hit, P=hit.P.copy())
        scs_before = _scs_solves
        q = AH.T @ AH
        scale = 1.0 + float(np.linalg.norm(q, 2)) + a_rho
        for rel in MARGINS:
            try:
                out = self._solve_at(A, B, AH, a_rho, q, rel * scale)
            except CertificateError:
                if rel == MARGINS[-1]:
                    raise
                continue
            if _scs_solves == scs_before:
                self._solved[key] = replace(out, P=out.P.copy())
            return out
        raise AssertionError("unreachable")  # MARGINS is non-empty

    def _solve_at(
        self,
        A: np.ndarray,
        B: np.ndarray,
        AH: np.ndarray,
        a_rho: float,
        q: np.ndarray,
        margin: float,
    ) -> LMIResult:
        self.A.value, self.B.value, self.Q.value = A, B, 0.5 * (q + q.T)
        self.a.value = a_rho
        self.margin.value = margin
        _solve(self.stage1, self.name)
        g1 = float(self.g.value)
        self.gcap.value = g1 * (1.0 + GAMMA_SLACK) + 1e-12
        eta = 0.0
        if self.slow:
            # t = 1/eta_1 can be huge (slow error modes force a large P_s); scale
            # it by the value that makes stage 1's P feasible, so the SDP
            # variable is O(1).
            p1 = np.array(self.P.value)
            x0 = p1 @ A + A.T @ p1 + a_rho * np.eye(self.n) + self.Q.value
            lam_top = float(np.linalg.eigvalsh(0.5 * (x0 + x0.T))[-1])
            if lam_top < 0.0:
                sch = p1 @ np.linalg.solve(-x0, p1)
                self.t_ref.value = max(float(np.linalg.eigvalsh(0.5 * (sch + sch.T))[-1]), 1e-12)
            else:
                self.t_ref.value = 1.0
        solver = _solve(self.stage2, self.name)
        P = np.array(self.P.value)
        if self.slow:
            t = float(self.t.value) * float(self.t_ref.value)
            if not t > 0.0:
                raise SolverError(f"{self.name}: solver returned t = 1/eta_1 = {t}")
            # t sits at its lower bound; back off by 1 % so that X stays negative definite.
            eta = 0.99 / t
        return certify(self.name, P, A, B, AH, a_rho, eta, self.a_w, self.abar_w, solver)


class Conditions:
    """Both conditions for one plant (dimensions and protocol constants fixed)."""

    def __init__(
        self, nx: int, nes: int, nz: int, nyf: int, ps: ProtocolConstants, pf: ProtocolConstants
    ) -> None:
        self.fast = Condition("Condition 1 (eqn: LMI BL)", nz, nyf, pf.a_w, pf.abar_w, slow=False)
        self.slow = Condition(
            "Condition 2 (eqn: LMI reduced)", nx, nes, ps.a_w, ps.abar_w, slow=True
        )
