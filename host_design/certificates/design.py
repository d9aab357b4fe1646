"""The design procedure: gains -> conditions -> MATI -> appendix constants.

For given gains (``gains.mode = "given"``) the procedure is deterministic:

1. error matrices, L_s, L_f;
2. Condition 1 and Condition 2 for each candidate a_rho_f, a_rho_s (the
   plant file's value, or the grid A_RHO_GRID), each re-verified;
3. for each candidate lambda_s* (given, or LAMBDA_FRACS of the admissible
   interval) eta_s from Lemma `Lemma phi_s`; for each lambda_f* (given, or
   LAMBDA_FRACS of [lambda_f, 1)) T* = T(L_f, gamma_f, lambda_f*);
4. the appendix constants, and the objective: eps*·T* (``eps_T``),
   -(gamma_s + gamma_f) (``gamma``), T(L_s, gamma_s, lambda_s) (``tau_mati_s``),
   or one of the direct certificate (theory.md A16): the common factor t of the
   certified MATIs over the reference pair (``mati``), or minus the sum of its DISS
   gains at the required pair (``noise``).
The best candidate wins; ties keep the first in grid order.

For the final point, :meth:`Designer.run` adds the certificates of theory.md
A12-A16: the direct certificate at the reference pair and at its largest MATIs,
and the repaired singular-perturbation chain; a method that cannot certify
records its reason in ``DesignPoint.refusals`` (certify.py issues the result).

For ``gains.mode = "search"`` the gains are affine in named parameters; the
search is a full grid of ``design.grid`` points per parameter over the box,
then ``design.refine`` rounds of compass search (step halves when no move
improves), all deterministic. Candidates that are infeasible score -inf.
"""

from __future__ import annotations

import itertools
import math
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from host_design.certificates.appendix import (
    Appendix,
    FastTerms,
    SlowTerms,
    appendix_constants,
    fast_terms,
    slow_terms,
)
from host_design.certificates.chain import ChainCertificate, repaired_chain
from host_design.certificates.direct import DirectCertificate, DirectProblem, direct_certificate
from host_design.certificates.lmi import Condition, Conditions, LMIResult
from host_design.certificates.matrices import ErrorMatrices, error_matrices
from host_design.certificates.plain import plain_system
from host_design.certificates.protocol import ProtocolConstants, protocol_constants
from host_design.certificates.timing import lambda_max_for, lemma_eta, mati_T
from host_design.errors import DesignError, InfeasibleError
from host_design.plant.plant import Plant

A_RHO_GRID = (1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0)
A_RHO_GRID_SEARCH = (1e-2, 1e-1, 1.0, 10.0)
LAMBDA_FRACS = (0.1, 0.3, 0.5, 0.7, 0.9)
LAMBDA_FRACS_SEARCH = (0.3, 0.7)
MAX_GRID_POINTS = 2000  # about two minutes of coarse evaluations
DIRECT_OBJECTIVES = ("mati", "noise")  # objectives scored by the direct certificate


@dataclass
class DesignPoint:
    """One fully evaluated, certified design."""

    params: dict[str, float]
    gains: dict[str, np.ndarray]
    em: ErrorMatrices
    slow: LMIResult
    fast: LMIResult
    T_s: float
    lambda_s_star: float
    eta_s: float
    lambda_f_star: float
    T_star: float
    app: Appendix
    score: float
    evaluations: int = 0
    search_log: list[dict[str, Any]] = field(default_factory=list)
    slow_terms: SlowTerms | None = None
    fast_terms: FastTerms | None = None
    # certificates of theory.md A12-A16 for the final point (Designer.run)
    direct: DirectCertificate | None = None  # at the reference / required MATI pair
    direct_max: DirectCertificate | None = None  # the largest certified MATIs
    chain: ChainCertificate | None = None  # repaired singular-perturbation chain
    refusals: dict[str, str] = field(default_factory=dict)  # method -> why it did not certify


class Designer:
    """Runs the design procedure for one plant."""

    def __init__(self, plant: Plant) -> None:
        self.plant = plant
        self.ps: ProtocolConstants = protocol_constants(
            plant.protocol["slow"], len(plant.channel_nodes("slow"))
        )
        self.pf: ProtocolConstants = protocol_constants(
            plant.protocol["fast"], len(plant.channel_nodes("fast"))
        )
        self.cond = Conditions(
            plant.n_x, plant.n_ys + plant.n_u, plant.n_z, plant.n_yf, self.ps, self.pf
        )
        self.evaluations = 0
        self._check_lambda_stars()
        self._direct_problem: DirectProblem | None = None
        self._ref: tuple[float, float] | None = None

    def _check_lambda_stars(self) -> None:
        """lambda_s* > lambda_s and lambda_f* >= lambda_f (Lemma phi_s, Theorem H) depend
        only on the plant file and the protocols: check them once, before any search,
        so a bad value is named instead of failing every candidate."""
        opts = self.plant.options
        if opts.lambda_s_star is not None and not opts.lambda_s_star > self.ps.lam:
            raise DesignError(
                f"design.lambda_s_star = {opts.lambda_s_star} must exceed "
                f"lambda_s = {self.ps.lam:.4g}"
            )
        if opts.lambda_f_star is not None and opts.lambda_f_star < self.pf.lam:
            raise DesignError(
                f"design.lambda_f_star = {opts.lambda_f_star} must be >= "
                f"lambda_f = {self.pf.lam:.4g}"
            )

    def _score(self, app: Appendix, gs: float, gf: float, t_s: float, t_star: float) -> float:
        obj = self.plant.options.objective
        if obj == "eps_T":
            return app.eps_star * t_star
        if obj == "gamma":
            return -(gs + gf)
        return t_s

    def reference_pair(self, point: DesignPoint) -> tuple[float, float]:
        """The MATI pair the direct certificate is measured against (theory.md A16).

        ``design.required_mati = [tau_s, tau_f]`` when the plant sets it (read from
        the options; plant.py does not know the key yet), otherwise
        (timing.tau_mati_s, eps T*) of the first point evaluated, so that one search
        compares every candidate with the same pair.
        """
        req = getattr(self.plant.options, "required_mati", None)
        if req is not None:
            return float(req[0]), float(req[1])
        if self._ref is None:
            self._ref = (self.plant.tau_mati_s, self.plant.epsilon * point.T_star)
        return self._ref

    def direct_for(
        self, gains: dict[str, np.ndarray], ref: tuple[float, float], mode: str
    ) -> DirectCertificate:
        """The direct certificate for ``gains`` (the SDPs are built once per designer)."""
        if self._direct_problem is None:
            self._direct_problem = DirectProblem(plain_system(self.plant, gains), self.ps, self.pf)
        return direct_certificate(
            self.plant, gains, self.ps, self.pf, ref, objective=mode, problem=self._direct_problem
        )

    def _direct_score(self, point: DesignPoint) -> float:
        ref = self.reference_pair(point)
        if self.plant.options.objective == "mati":
            return self.direct_for(point.gains, ref, "mati").t_factor
        cert = self.direct_for(point.gains, ref, "gamma")
        return -(cert.diss.gamma_v1 + cert.diss.gamma_v2 + cert.diss.gamma_udot)

    @staticmethod
    def _solve_all(
        cond: Condition, a: np.ndarray, b: np.ndarray, ah: np.ndarray, rhos: tuple[float, ...]
    ) -> list[LMIResult]:
        """Certified solutions for each candidate a_rho; a candidate that fails (solver
        or re-verification) is skipped; if all fail, the first failure is raised."""
        out: list[LMIResult] = []
        first: DesignError | None = None
        for rho in rhos:
            try:
                out.append(cond.solve(a, b, ah, rho))
            except DesignError as exc:
                first = first or exc
        if not out:
            assert first is not None
            raise first
        return out

    def _lambda_f_list(self, fracs: tuple[float, ...]) -> list[float]:
        """Candidates for lambda_f*: the plant file's value, or fractions of [lambda_f, 1)."""
        lam_f_star = self.plant.options.lambda_f_star
        if lam_f_star is not None:
            return [lam_f_star]
        lo = max(self.pf.lam, 0.05)
        return [lo + f * (0.95 - lo) for f in fracs]

    def evaluate(self, values: dict[str, float], coarse: bool = False) -> DesignPoint:
        """Best certified design point for gain parameters ``values``."""
        self.evaluations += 1
        plant, opts = self.plant, self.plant.options
        gains = plant.gains.evaluate(values)
        em = error_matrices(plant, gains, self.ps, self.pf)
        grid = A_RHO_GRID_SEARCH if coarse else A_RHO_GRID
        fracs = LAMBDA_FRACS_SEARCH if coarse else LAMBDA_FRACS
        rho_f = (opts.a_rho_f,) if opts.a_rho_f is not None else grid
        rho_s = (opts.a_rho_s,) if opts.a_rho_s is not None else grid
        fasts = self._solve_all(self.cond.fast, em.A11f, em.A12f, em.AHf, rho_f)
        slows = self._solve_all(self.cond.slow, em.A11s, em.A12s, em.AHs, rho_s)
        fast_parts: list[FastTerms] = []  # filled when first needed, as before the hoisting
        lam_f_list: list[float] = []
        tau = plant.tau_mati_s
        best: DesignPoint | None = None
        reasons: list[str] = []
        for rs in slows:
            t_s = mati_T(em.L_s, rs.gamma, self.ps.lam)
            if not tau < t_s:
                reasons.append(
                    f"a_rho_s={rs.a_rho:g}: tau_mati_s={tau:g} s >= T(L_s, gamma_s, lambda_s)"
                    f"={t_s:.4g} s"
                )
                continue
            if opts.lambda_s_star is not None:
                lam_s_list = [opts.lambda_s_star]
            else:
                top = lambda_max_for(em.L_s, rs.gamma, tau, self.ps.lam)
                lam_s_list = [self.ps.lam + f * (top - self.ps.lam) for f in fracs]
                lam_s_list = [x for x in lam_s_list if x > 0.0]
            st = slow_terms(plant, em, self.ps, rs)
            for lam_s in lam_s_list:
                try:
                    eta_s = lemma_eta(em.L_s, rs.gamma, lam_s, tau)
                except InfeasibleError as exc:
                    reasons.append(str(exc))
                    continue
                if not fast_parts:  # the same for every slow candidate: built once
                    lam_f_list = self._lambda_f_list(fracs)
                    fast_parts = [fast_terms(plant, em, self.ps, self.pf, rf) for rf in fasts]
                for rf, ft in zip(fasts, fast_parts, strict=True):
                    for lam_f in lam_f_list:
                        t_star = mati_T(em.L_f, rf.gamma, lam_f)
                        app = appendix_constants(
                            plant, em, self.ps, self.pf, st, ft, lam_s, eta_s, lam_f, opts
                        )
                        score = self._score(app, rs.gamma, rf.gamma, t_s, t_star)
                        if best is None or score > best.score:
                            best = DesignPoint(
                                params=dict(values), gains=gains, em=em, slow=rs, fast=rf,
                                T_s=t_s, lambda_s_star=lam_s, eta_s=eta_s,
                                lambda_f_star=lam_f, T_star=t_star, app=app, score=score,
                                slow_terms=st, fast_terms=ft,
                            )  # fmt: skip
        if best is None:
            why = "; ".join(reasons[:3]) or "no admissible candidate"
            raise InfeasibleError("Theorem H - Observer (tau_mati_s)", why)
        if opts.objective in DIRECT_OBJECTIVES:
            # the direct certificate depends on the gains only: one per evaluation
            best.score = self._direct_score(best)
        return best

    def certify(self, point: DesignPoint) -> DesignPoint:
        """Add the certificates of theory.md A12-A16 to ``point``; return it.

        A method that cannot certify records why in ``point.refusals`` instead of
        raising: the paper's outputs of the point stay what they are.
        """
        opts = self.plant.options
        ref = self.reference_pair(point)
        mode = "mati" if opts.objective == "mati" else "gamma"
        jobs = {
            "direct": lambda: self.direct_for(point.gains, ref, mode),
            "direct_max": lambda: self.direct_for(point.gains, ref, "mati"),
            "singular_perturbation": lambda: self._chain(point),
        }
        for key, job in jobs.items():
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("error", RuntimeWarning)
                    result = job()
            except DesignError as exc:
                point.refusals[key] = str(exc)
                continue
            except (np.linalg.LinAlgError, ArithmeticError, ValueError, Warning) as exc:
                # a warning made an error (here, or by the caller's filters): no number of
                # that certificate is trusted, and the paper's outputs are not affected
                point.refusals[key] = f"numerical failure: {type(exc).__name__}: {exc}"
                continue
            if key == "direct":
                point.direct = result  # type: ignore[assignment]
            elif key == "direct_max":
                point.direct_max = result  # type: ignore[assignment]
            else:
                point.chain = result  # type: ignore[assignment]
        return point

    def _chain(self, point: DesignPoint) -> ChainCertificate:
        st = point.slow_terms or slow_terms(self.plant, point.em, self.ps, point.slow)
        ft = point.fast_terms or fast_terms(self.plant, point.em, self.ps, self.pf, point.fast)
        return repaired_chain(
            self.plant, point.em, self.ps, self.pf, st, ft, point.app, point.lambda_s_star,
            point.lambda_f_star, point.T_star, self.plant.options.theta_frac,
        )  # fmt: skip

    def run(self, certificates: bool = True) -> DesignPoint:
        """The design: analysis of given gains, or the deterministic search.

        With ``certificates`` the final point also gets the certificates of
        theory.md A12-A16 (:meth:`certify`).
        """
        spec = self.plant.gains
        if spec.mode == "given":
            point = self.evaluate({})
            point.evaluations = self.evaluations
            return self.certify(point) if certificates else point
        names = sorted(spec.params)
        grid = self.plant.options.grid
        if grid ** len(names) > MAX_GRID_POINTS:
            raise DesignError(
                f"gains.params: {grid}^{len(names)} grid points exceed {MAX_GRID_POINTS}; "
                "lower design.grid or parametrise the gains with fewer parameters"
            )
        axes = [np.linspace(*spec.params[n], grid) for n in names]
        log: list[dict[str, Any]] = []

        def score_of(vals: dict[str, float]) -> float:
            try:
                s = self.evaluate(vals, coarse=True).score
            except (DesignError, np.linalg.LinAlgError, ArithmeticError, RuntimeWarning):
                # a candidate the conditions reject, or on which the numerics break down
                # (singular block, overflow), is not a design; the search goes on
                s = -math.inf
            log.append({"params": dict(vals), "score": s})
            return s

        best_vals: dict[str, float] | None = None
        best_s = -math.inf
        starts = [dict(zip(names, (float(v) for v in combo), strict=True))
                  for combo in itertools.product(*axes)]  # fmt: skip
        if spec.initial:
            starts.insert(
                0, {n: spec.initial.get(n, float(np.mean(spec.params[n]))) for n in names}
            )
        for vals in starts:
            s = score_of(vals)
            if s > best_s:
                best_s, best_vals = s, vals
        if best_vals is None:
            raise InfeasibleError(
                "gain search", "no grid point of gains.params gives a certified design"
            )
        steps = {n: (spec.params[n][1] - spec.params[n][0]) / (2.0 * (grid - 1)) for n in names}
        for _ in range(self.plant.options.refine):
            moved = False
            for n in names:
                for sign in (1.0, -1.0):
                    cand = dict(best_vals)
                    lo, hi = spec.params[n]
                    cand[n] = min(hi, max(lo, cand[n] + sign * steps[n]))
                    if cand[n] == best_vals[n]:
                        continue
                    s = score_of(cand)
                    if s > best_s:
                        best_s, best_vals, moved = s, cand, True
            if not moved:
                steps = {n: v / 2.0 for n, v in steps.items()}
        point = self.evaluate(best_vals, coarse=False)
        point.evaluations = self.evaluations
        point.search_log = log
        return self.certify(point) if certificates else point
