"""Direct certificate at the plant's epsilon: one clock per channel (docs/theory.md A12-A14).

The emulation argument of Carnevale, Teel & Nesic (2007), "A Lyapunov proof of
an improved maximum allowable transfer interval for networked control
systems", extended to one clock per channel, on the plain error system of
plain.py (zeta does not jump; each channel's transmissions reset only its own
error and clock). With

    U = zeta' P zeta + sum_i c_i^2 gamma_i phi_i(tau_i) W_i(kappa_i, e_i)^2,
    phi_i' = -2 L_i phi_i - gamma_i ((1 + eta_i) phi_i^2 + 1),   i in {s, f},

one LMI in (P, c_f^2, gamma_s^2, gamma_f^2, g_u, g_v1, g_v2) gives
U' <= -r U + g_u |e_us|^2 + g_v1 |v1_hat|^2 + g_v2 |v2_hat|^2 in flow and
U+ <= U at every jump, for every transmission sequence with intervals at most
tau_mati^i on channel i (theory.md A12). The held input error e_us is driven
by u alone and enters as an exogenous signal, |e_us| <= tau_mati^u ||u_dot||.

Every SDP result is judged in numpy: the gains are recomputed in closed form
from the returned P (Schur complement), the assembled block matrix must have
no positive eigenvalue beyond rounding, and T, the lemma and the sandwich
bounds are recomputed (theory.md A13). Anything else raises.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from host_design.certificates.matrices import norm2, quasi_steady
from host_design.certificates.plain import PlainSystem, plain_system
from host_design.certificates.protocol import ProtocolConstants
from host_design.certificates.timing import lambda_max_for, lemma_eta, mati_T
from host_design.errors import CertificateError, DesignError, InfeasibleError, SolverError
from host_design.plant.limits import TAU_LIMIT_S
from host_design.plant.plant import Plant

METHOD = "direct"
# certified tau_mati^i = (1 - MATI_MARGIN) T(L_i, gamma_i^0, lambda_i): half of the
# margin is the room of the LMI for a decay rate and the noise gains (gamma_i is
# raised to the value whose T is tau_mati^i / (1 - MATI_MARGIN / 2)), the other
# half gives the clocks their slack eta_i > 0 (theory.md A13).
MATI_MARGIN = 0.05
ALPHA_FRAC = 0.5  # decay alpha of V = zeta' P zeta: this fraction of the largest feasible one
LAMBDA_STAR_FRACS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
SIGMA_TOL = 1e-6  # closed-form correction a solver result may need before it counts as inaccurate
STRICT = (1e-9, 1e-7, 1e-5)  # stage-3 strictness margins tried in turn (relative to the LMI)
TAU_MAX = TAU_LIMIT_S  # s: no MATI beyond what the firmware's clock holds is certified
VERIFY_RTOL = 1e-9  # lambda_max(block matrix) <= VERIFY_RTOL * max(1, |block matrix|)
T_RTOL = 1e-2  # bisections on the MATI factor t and on alpha stop at this relative width
# Clarabel only: a first-order solver (SCS) is accurate to about 1e-4, which the closed-form
# judge (SIGMA_TOL) rejects anyway, and its long runs on a hard instance cost minutes
SOLVERS = ("CLARABEL",)
NAME = "direct certificate (theory.md A12)"


@dataclass(frozen=True)
class DissGains:
    """|err(t)| <= k |err(0)| e^(-rate t) + gamma_v1 |v1| + gamma_v2 |v2| + gamma_udot |u_dot|.

    The signal norms are sup norms over [0, t].

    Attributes
    ----------
    norm : str
        ``"plain"``: err = (delta_x, delta_z, e_ys, e_f, e_us); ``"paper"``: err = xi of
        the paper, |(delta_x, e_ys, e_us, delta_y, e_f)| (the |xi|_E of `eqn: DISS`).
    """

    norm: str
    k: float
    rate: float
    gamma_v1: float
    gamma_v2: float
    gamma_udot: float


@dataclass(frozen=True)
class DirectCertificate:
    """A direct certificate (theory.md A12-A14), every number re-verified.

    Attributes
    ----------
    tau_mati_s, tau_mati_f, tau_mati_u : float
        Certified MATIs of the slow, fast and input channels (s): any transmission
        sequence whose intervals on each channel do not exceed them.
    T_s, T_f : float
        T(L_i, gamma_i, lambda_i) at the certified gammas (> tau_mati_i).
    T_s_best, T_f_best : float
        T at the gammas of the MATI optimum (alpha = 0, no noise): the certified MATIs
        are (1 - MATI_MARGIN) of these.
    t_factor : float
        Largest common factor t with T_i >= t ref_i (objective ``mati``), or 1 for a
        required pair.
    ref : tuple of float
        The reference (``mati``) or required (``gamma``) MATI pair.
    gamma_s, gamma_f : float
        Certified L2 gains of the channels; c_f2 the weight of the fast channel in U.
    lambda_s_star, lambda_f_star, eta_s, eta_f : float
        Clock functions: phi_i from 1/lambda_i* falls to lambda_i* in tau_mati^i.
    alpha : float
        Decay of V in the LMI (2 alpha P term); rate_U = min(2 alpha, eta_i gamma_i
        lambda_i*) is the decay rate of U.
    g_u, g_v1, g_v2 : float
        Dissipation gains of |e_us|^2, |v1_hat|^2, |v2_hat|^2.
    a_U, abar_U : float
        a_U |x|^2 <= U <= abar_U |x|^2, x = (zeta, e_s, e_f).
    lam_max, margin : float
        Largest eigenvalue of the assembled block matrix and -lam_max / scale.
    sigma : float
        Closed-form correction of the solver's corner (<= 1: the solver result
        needed none).
    """

    method: str
    eps: float
    objective: str
    tau_mati_s: float
    tau_mati_f: float
    tau_mati_u: float
    T_s: float
    T_f: float
    T_s_best: float
    T_f_best: float
    t_factor: float
    ref: tuple[float, float]
    L_s: float
    L_f: float
    gamma_s: float
    gamma_f: float
    c_f2: float
    lambda_s: float
    lambda_f: float
    lambda_s_star: float
    lambda_f_star: float
    eta_s: float
    eta_f: float
    alpha: float
    rate_U: float
    g_u: float
    g_v1: float
    g_v2: float
    a_U: float
    abar_U: float
    P: np.ndarray
    lam_max: float
    margin: float
    sigma: float
    solver: str
    diss_plain: DissGains
    diss: DissGains


# ---- the block matrix (theory.md A12) ------------------------------------------------------


def _cols(s: PlainSystem, with_w: bool) -> np.ndarray:
    """Input columns of zeta' after zeta: (e_s, e_f) and, with w, (e_us, v1_hat, v2_hat)."""
    b = np.hstack([s.B_s, s.B_f])
    return np.hstack([b, s.B_w]) if with_w else b


def gram_rows(
    s: PlainSystem, prot_s: ProtocolConstants, prot_f: ProtocolConstants, with_w: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """K_s, K_f with H_i = K_i (zeta, e_s, e_f[, w]): what bounds M_i |e_i'| beyond L_i W_i.

    H_s = M_s C_s (A_c zeta + B_f e_f + B_w w), H_f = M_f C_f (A_c zeta + B_s e_s + B_w w)
    (theory.md A12; the own-channel term C_i B_i e_i is L_i W_i).
    """
    zs = np.zeros((s.k_s, s.k_s))
    zf = np.zeros((s.k_f, s.k_f))
    ws = [s.C_s @ s.B_w] if with_w else []
    wf = [s.C_f @ s.B_w] if with_w else []
    k_s = prot_s.m * np.hstack([s.C_s @ s.A_c, zs, s.C_s @ s.B_f, *ws])
    k_f = prot_f.m * np.hstack([s.C_f @ s.A_c, s.C_f @ s.B_s, zf, *wf])
    return k_s, k_f


def block_matrix(
    s: PlainSystem,
    prot_s: ProtocolConstants,
    prot_f: ProtocolConstants,
    P: np.ndarray,
    alpha: float,
    c_f2: float,
    corner: np.ndarray,
) -> np.ndarray:
    """The quadratic form of theory.md A12 in (zeta, e_s, e_f[, w]) as a symmetric matrix.

    ``corner`` is the diagonal subtracted from the (e_s, e_f[, w]) block:
    g_s = gamma_s^2 a_Ws^2 on e_s, g_f = c_f2 gamma_f^2 a_Wf^2 on e_f, then, when it is
    long enough to cover w, g_u, g_v1, g_v2 (the slow channel's weight c_s^2 is 1).
    """
    with_w = corner.size > s.k_s + s.k_f
    k_s, k_f = gram_rows(s, prot_s, prot_f, with_w)
    n = s.n
    b = _cols(s, with_w)
    dim = n + b.shape[1]
    m = np.zeros((dim, dim))
    m[:n, :n] = P @ s.A_c + s.A_c.T @ P + 2.0 * alpha * P
    m[:n, n:] = P @ b
    m[n:, :n] = b.T @ P
    m[n:, n:] = -np.diag(corner)
    m = m + k_s.T @ k_s + c_f2 * (k_f.T @ k_f)
    return 0.5 * (m + m.T)


def closed_form_sigma(
    s: PlainSystem,
    prot_s: ProtocolConstants,
    prot_f: ProtocolConstants,
    P: np.ndarray,
    alpha: float,
    c_f2: float,
    corner: np.ndarray,
) -> float:
    """Smallest sigma >= 0 with block_matrix(..., sigma * corner) <= 0, or inf.

    With X the zeta block (must be negative definite) and N the Schur complement of the
    rest without ``corner``, the matrix is <= 0 iff sigma diag(corner) >= N. A zero
    corner entry (an input that enters nowhere) must meet a zero row of N.
    """
    m = block_matrix(s, prot_s, prot_f, P, alpha, c_f2, np.zeros_like(corner))
    n = s.n
    x = m[:n, :n]
    if not float(np.linalg.eigvalsh(x)[-1]) < 0.0:
        return math.inf
    c = m[:n, n:]
    nmat = m[n:, n:] - c.T @ np.linalg.solve(x, c)
    nmat = 0.5 * (nmat + nmat.T)
    keep = corner > 0.0
    if not np.all(keep):
        rest = np.abs(nmat[~keep, :]).max() if nmat[~keep, :].size else 0.0
        if rest > 1e-12 * max(1.0, float(np.abs(nmat).max())):
            return math.inf
    d = 1.0 / np.sqrt(corner[keep])
    sub = nmat[np.ix_(keep, keep)] * np.outer(d, d)
    return max(float(np.linalg.eigvalsh(sub)[-1]), 0.0) if sub.size else 0.0


def corner_of(
    s: PlainSystem,
    prot_s: ProtocolConstants,
    prot_f: ProtocolConstants,
    gamma_s: float,
    gamma_f: float,
    c_f2: float,
    g: np.ndarray | None = None,
) -> np.ndarray:
    """The corner diagonal of block_matrix for the gains (and, with ``g``, the w part)."""
    parts = [
        np.full(s.k_s, gamma_s**2 * prot_s.a_w**2),
        np.full(s.k_f, c_f2 * gamma_f**2 * prot_f.a_w**2),
    ]
    if g is not None:
        parts += [np.full(s.n_u, g[0]), np.full(s.k_s, g[1]), np.full(s.k_f, g[2])]
    return np.concatenate(parts)


# ---- the SDPs (theory.md A13) ---------------------------------------------------------------


class _SDP:
    """Parametrised SDPs for one dimension; the gains enter only through parameters."""

    def __init__(self, s: PlainSystem) -> None:
        n, ks, kf, nw = s.n, s.k_s, s.k_f, s.B_w.shape[1]
        # fast coordinates of P scaled by sqrt(eps) and the fast channel's weight by eps^2,
        # so that every block of the LMI is O(1) whatever eps (theory.md A13)
        self.S = np.diag([1.0] * s.nx + [math.sqrt(s.eps)] * s.nz)
        self.q0 = s.eps**2
        d_e, d_all = n + ks + kf, n + ks + kf + nw
        self.A = cp.Parameter((n, n))
        self.B = cp.Parameter((n, ks + kf))
        self.Bw = cp.Parameter((n, nw))
        # K_i^T K_i: PSD in exact arithmetic, but cvxpy's PSD check of a parameter value
        # rejects the rounding of a large product; the LMI is affine in them either way
        self.Qs = cp.Parameter((d_all, d_all), symmetric=True)
        self.Qf = cp.Parameter((d_all, d_all), symmetric=True)
        self.Gs = cp.Parameter(nonneg=True)
        self.Gf = cp.Parameter(nonneg=True)
        self.alpha = cp.Parameter(nonneg=True)
        self.wts = cp.Parameter(3, nonneg=True)
        self.strict = cp.Parameter(nonneg=True)
        self.Pp = cp.Variable((n, n), symmetric=True)
        self.x = cp.Variable(nonneg=True)
        self.m = cp.Variable()
        self.g = cp.Variable(3, nonneg=True)
        P = self.S @ self.Pp @ self.S
        cf2 = self.q0 * self.x
        top = P @ self.A + self.A.T @ P + 2.0 * self.alpha * P
        pb = P @ self.B
        corner_e = cp.hstack([self.Gs * np.ones(ks), self.Gf * cf2 * np.ones(kf)])
        # stages 1 and 2: (zeta, e_s, e_f), the largest uniform margin m
        m1 = cp.bmat([[top, pb], [pb.T, -cp.diag(corner_e)]])
        m1 = m1 + self.Qs[:d_e, :d_e] + cf2 * self.Qf[:d_e, :d_e]
        self.feas = cp.Problem(
            cp.Maximize(self.m), [0.5 * (m1 + m1.T) << -self.m * np.eye(d_e), self.Pp >> 0]
        )
        # stage 3: with w, the weighted dissipation gains
        pbw = P @ self.Bw
        gw = cp.hstack([self.g[0] * np.ones(s.n_u), self.g[1] * np.ones(ks),
                        self.g[2] * np.ones(kf)])  # fmt: skip
        zer = np.zeros((ks + kf, nw))
        m3 = cp.bmat([[top, pb, pbw], [pb.T, -cp.diag(corner_e), zer],
                      [pbw.T, zer.T, -cp.diag(gw)]])  # fmt: skip
        m3 = m3 + self.Qs + cf2 * self.Qf
        self.gains = cp.Problem(
            cp.Minimize(self.wts @ self.g),
            [0.5 * (m3 + m3.T) << -self.strict * np.eye(d_all), self.Pp >> 0],
        )

    def load(self, s: PlainSystem, prot_s: ProtocolConstants, prot_f: ProtocolConstants) -> None:
        """Set the parameters for the error system ``s``."""
        k_s, k_f = gram_rows(s, prot_s, prot_f, with_w=True)
        self.A.value = s.A_c
        self.B.value = np.hstack([s.B_s, s.B_f])
        self.Bw.value = s.B_w
        qs, qf = k_s.T @ k_s, k_f.T @ k_f
        self.Qs.value = 0.5 * (qs + qs.T)
        self.Qf.value = 0.5 * (qf + qf.T)

    def P(self) -> np.ndarray:
        """The solver's P in plain coordinates."""
        p = self.S @ np.array(self.Pp.value) @ self.S
        return 0.5 * (p + p.T)


def _solve(prob: cp.Problem) -> str | None:
    """Solver name on an (accurate or inaccurate) optimum, None when no solver found one.

    Inaccurate results are accepted here only because each is judged in numpy after.
    """
    for solver in SOLVERS:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                if solver == "SCS":
                    prob.solve(solver=solver, eps=1e-9, max_iters=200000)
                else:
                    prob.solve(solver=solver)
        except (cp.error.SolverError, ArithmeticError, ValueError):
            continue
        if prob.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            return solver
        if prob.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
            return None
    return None


def gamma_cap(L: float, tau: float, lam: float) -> float | None:
    """Largest gamma with T(L, gamma, lam) >= tau (T decreases in gamma); None if none."""

    def t_of(g: float) -> float:
        try:
            return mati_T(L, g, lam)
        except ValueError:  # atanh argument at 1: T is infinite there
            return math.inf

    lo, hi = 1e-300, 1.0
    if not t_of(1e-12) > tau:
        return None
    while t_of(hi) > tau:
        lo, hi = hi, hi * 2.0
        if hi > 1e300:
            return None
    if lo == 1e-300:
        lo = 1e-12
        while t_of(hi / 2.0) <= tau and hi / 2.0 > lo:
            hi /= 2.0
        lo = max(lo, hi / 2.0)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if t_of(mid) >= tau:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-14 * hi:
            break
    return lo


@dataclass(frozen=True)
class _Point:
    """A solver point the numpy check accepted: P, fast weight, closed-form sigma < 1."""

    P: np.ndarray
    c_f2: float
    sigma: float
    solver: str


class DirectProblem:
    """The searches of theory.md A13 for one error system and its protocols.

    Parameters
    ----------
    s : PlainSystem
        The error system; :meth:`load` replaces it by another of the same dimensions.
    prot_s, prot_f : ProtocolConstants
        Slow and fast protocol constants (theory.md A1).
    """

    def __init__(
        self, s: PlainSystem, prot_s: ProtocolConstants, prot_f: ProtocolConstants
    ) -> None:
        self.prot_s, self.prot_f = prot_s, prot_f
        self.sdp = _SDP(s)
        self.load(s)

    def load(self, s: PlainSystem) -> None:
        """Use the error system ``s`` (same dimensions and epsilon)."""
        self.s = s
        self.sdp.load(s, self.prot_s, self.prot_f)
        self.known: list[_Point] = []  # accepted points of this system, newest last
        self.L = (
            self.prot_s.m * norm2(s.C_s @ s.B_s) / self.prot_s.a_w,
            self.prot_f.m * norm2(s.C_f @ s.B_f) / self.prot_f.a_w,
        )

    def try_caps(self, gs: float, gf: float, alpha: float) -> _Point | None:
        """A P certifying gamma_s <= gs, gamma_f <= gf and V decay alpha, or None."""
        sdp = self.sdp
        sdp.Gs.value = gs * gs * self.prot_s.a_w**2
        sdp.Gf.value = gf * gf * self.prot_f.a_w**2
        sdp.alpha.value = alpha
        solver = _solve(sdp.feas)
        cands: list[tuple[np.ndarray, float, str]] = []
        if solver is not None and sdp.Pp.value is not None and sdp.x.value is not None:
            cands.append((sdp.P(), max(float(sdp.x.value), 0.0) * sdp.q0, solver))
        # The margin of the SDP is uniform, so near the boundary the solver's optimum can be
        # worse than a P already accepted for smaller caps; a P that certifies is one.
        cands += [(k.P, k.c_f2, k.solver) for k in reversed(self.known)]
        for P, cf2, name in cands:
            if not (cf2 > 0.0 and float(np.linalg.eigvalsh(P)[0]) > 0.0):
                continue
            corner = corner_of(self.s, self.prot_s, self.prot_f, gs, gf, cf2)
            sig = closed_form_sigma(self.s, self.prot_s, self.prot_f, P, alpha, cf2, corner)
            if sig < 1.0:
                pt = _Point(P, cf2, sig, name)
                self.known = [*self.known[-7:], pt]
                return pt
        return None

    def caps_for(self, tau_s: float, tau_f: float) -> tuple[float, float] | None:
        """(gamma_s, gamma_f) whose T equals (tau_s, tau_f), None if T never reaches one."""
        gs = gamma_cap(self.L[0], tau_s, self.prot_s.lam)
        gf = gamma_cap(self.L[1], tau_f, self.prot_f.lam)
        return None if gs is None or gf is None else (gs, gf)

    def try_box(self, tau_s: float, tau_f: float, alpha: float = 0.0) -> _Point | None:
        """A P certifying MATIs (tau_s, tau_f) with decay alpha, or None."""
        caps = self.caps_for(tau_s, tau_f)
        return None if caps is None else self.try_caps(caps[0], caps[1], alpha)

    def best_factor(self, ref: tuple[float, float]) -> tuple[float, float, float] | None:
        """Largest t with MATIs t ref feasible, then each channel's own factor (slow first).

        Returns (t, t_s, t_f) or None when not even t = 1e-9 is feasible.
        """

        def grow(make: object, lo: float, cap: float) -> float:
            if lo >= cap:
                return cap
            hi = min(lo * 2.0, cap)
            while make(hi) is not None:  # type: ignore[operator]
                if hi >= cap:
                    return cap
                lo, hi = hi, min(hi * 2.0, cap)
            while hi / lo > 1.0 + T_RTOL:
                mid = math.sqrt(lo * hi)
                if make(mid) is None:  # type: ignore[operator]
                    hi = mid
                else:
                    lo = mid
            return lo

        t = 1.0
        while self.try_box(t * ref[0], t * ref[1]) is None:
            t /= 4.0
            if t < 1e-9:
                return None
        cap_s, cap_f = TAU_MAX / ref[0], TAU_MAX / ref[1]
        t = grow(lambda v: self.try_box(v * ref[0], v * ref[1]), t, min(cap_s, cap_f))
        t_s = grow(lambda v: self.try_box(v * ref[0], t * ref[1]), t, cap_s)
        t_f = grow(lambda v: self.try_box(t_s * ref[0], v * ref[1]), t, cap_f)
        return t, t_s, t_f

    def largest_alpha(self, gs: float, gf: float) -> float | None:
        """Largest alpha (to T_RTOL) for which the caps (gs, gf) stay feasible."""
        if self.try_caps(gs, gf, 0.0) is None:
            return None
        hi = -float(np.max(np.linalg.eigvals(self.s.A_c).real))
        if self.try_caps(gs, gf, hi * (1.0 - 1e-6)) is not None:
            return hi * (1.0 - 1e-6)
        lo = 0.0
        while hi - lo > T_RTOL * hi:
            mid = 0.5 * (lo + hi)
            if self.try_caps(gs, gf, mid) is None:
                hi = mid
            else:
                lo = mid
        return lo

    def noise_gains(
        self, gs: float, gf: float, alpha: float, tau_u: float, strict: float = STRICT[0]
    ) -> tuple[np.ndarray, float, np.ndarray, str]:
        """Stage 3: (P, c_f2, (g_u, g_v1, g_v2), solver) minimising g_u tau_u^2 + g_v1 + g_v2.

        ``strict``: the LMI is asked to be <= -strict (1 + |K_s^T K_s|) I.
        """
        sdp = self.sdp
        sdp.Gs.value = gs * gs * self.prot_s.a_w**2
        sdp.Gf.value = gf * gf * self.prot_f.a_w**2
        sdp.alpha.value = alpha
        sdp.wts.value = np.array([max(tau_u * tau_u, 1e-12), 1.0, 1.0])
        sdp.strict.value = strict * (1.0 + float(np.linalg.norm(sdp.Qs.value, 2)))
        solver = _solve(sdp.gains)
        if solver is None or sdp.g.value is None or sdp.Pp.value is None or sdp.x.value is None:
            raise SolverError(
                f"{NAME}: no solver returned the dissipation gains (stage 3 with "
                f"gamma_s <= {gs:.4g}, gamma_f <= {gf:.4g}, alpha = {alpha:.3g})"
            )
        g = np.maximum(np.array(sdp.g.value, dtype=float), 0.0)
        return sdp.P(), max(float(sdp.x.value), 0.0) * sdp.q0, g, solver


# ---- clocks and the DISS bound (theory.md A14) ------------------------------------------------


@dataclass(frozen=True)
class _Clock:
    lam_star: float
    eta: float
    rate: float  # eta gamma lambda*: decay of the clock term of U


def _clocks(L: float, gamma: float, lam: float, tau: float) -> list[_Clock]:
    """Admissible (lambda*, eta) of the lemma for one channel: phi falls in exactly tau."""
    top = lambda_max_for(L, gamma, tau, lam)
    out = []
    for f in LAMBDA_STAR_FRACS:
        ls = lam + f * (top - lam)
        if not ls > 0.0:
            continue
        try:
            eta = lemma_eta(L, gamma, ls, tau)
        except InfeasibleError:
            continue
        out.append(_Clock(ls, eta, eta * gamma * ls))
    return out


def paper_map(
    plant: Plant, gains: dict[str, np.ndarray]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(T_x, H_ys, H_v2): xi_E = T_x (delta_x, delta_z, e_ys, e_f, e_us) - H_ys v1 - H_v2 v2 on
    the delta_y rows, i.e. the paper's coordinates (delta_x, e_ys, e_us, delta_y, e_f)."""
    q = quasi_steady(plant, gains)
    nx, nz, nys, nyf, nu = plant.n_x, plant.n_z, plant.n_ys, plant.n_yf, plant.n_u
    dim = nx + nz + nys + nyf + nu
    # plain column offsets
    cx, cz, cs, cf, cu = 0, nx, nx + nz, nx + nz + nys, nx + nz + nys + nyf
    # paper row offsets
    rx, rs, ru, ry, rf = 0, nx, nx + nys, nx + nys + nu, nx + nys + nu + nz
    t = np.zeros((dim, dim))
    t[rx : rx + nx, cx : cx + nx] = np.eye(nx)
    t[rs : rs + nys, cs : cs + nys] = np.eye(nys)
    t[ru : ru + nu, cu : cu + nu] = np.eye(nu)
    t[ry : ry + nz, cz : cz + nz] = np.eye(nz)
    t[ry : ry + nz, cx : cx + nx] = -q.Hx
    t[ry : ry + nz, cs : cs + nys] = -q.Hys
    t[ry : ry + nz, cu : cu + nu] = -q.Hus
    t[rf : rf + nyf, cf : cf + nyf] = np.eye(nyf)
    return t, q.Hys, q.Hv2


def diss_gains(
    r: float,
    a_u: float,
    abar_u: float,
    g: np.ndarray,
    tau_u: float,
    tmap: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
) -> tuple[DissGains, DissGains | None]:
    """The DISS constants of theory.md A14 in the plain norm and (with ``tmap``) the paper's."""
    g_u, g_v1, g_v2 = (float(v) for v in g)
    k1 = math.sqrt(abar_u / a_u)
    k2 = math.sqrt(g_u * tau_u * math.exp(r * tau_u) / a_u) + math.exp(0.5 * r * tau_u)
    k = math.hypot(k1, k2)
    gv1 = math.sqrt(g_v1 / (r * a_u))
    gv2 = math.sqrt(g_v2 / (r * a_u))
    gud = (math.sqrt(g_u / (r * a_u)) + 1.0) * tau_u
    plain = DissGains("plain", k, 0.5 * r, gv1, gv2, gud)
    if tmap is None:
        return plain, None
    t, hys, hv2 = tmap
    nt, ni = norm2(t), norm2(np.linalg.inv(t))
    h1, h2 = norm2(hys), norm2(hv2)
    paper = DissGains(
        "paper", nt * ni * k, 0.5 * r,
        nt * (gv1 + k * ni * h1) + h1, nt * (gv2 + k * ni * h2) + h2, nt * gud,
    )  # fmt: skip
    return plain, paper


# ---- the certificate -------------------------------------------------------------------------


def direct_certificate(
    plant: Plant,
    gains: dict[str, np.ndarray],
    prot_s: ProtocolConstants,
    prot_f: ProtocolConstants,
    ref: tuple[float, float],
    objective: str = "mati",
    problem: DirectProblem | None = None,
) -> DirectCertificate:
    """The direct certificate of theory.md A12-A14 at the plant's epsilon.

    Parameters
    ----------
    plant : Plant
        Validated plant (its epsilon, matrices and nodes).
    gains : dict of ndarray
        Observer gains L1s, L1f, L2s, L2f.
    prot_s, prot_f : ProtocolConstants
        Protocol constants of the slow and fast channels.
    ref : (float, float)
        ``objective = "mati"``: the reference pair (tau_s, tau_f); the MATIs are made as
        large as possible, first by a common factor t of the pair, then each on its own.
        ``objective = "gamma"``: the required pair, certified as given, with the smallest
        noise gains.
    objective : {"mati", "gamma"}
    problem : DirectProblem, optional
        Reused SDPs (a gain search loads each candidate into the same problem).

    Returns
    -------
    DirectCertificate

    Raises
    ------
    InfeasibleError
        No certificate: the reason names the failing inequality and by how much.
    SolverError, CertificateError
        A solver result that is missing, inaccurate or fails the numpy re-verification.
    """
    if objective not in ("mati", "gamma"):
        raise ValueError(
            f"direct certificate: objective must be 'mati' or 'gamma', not {objective!r}"
        )
    if not (ref[0] > 0.0 and ref[1] > 0.0):
        raise ValueError(f"direct certificate: MATI pair must be positive, got {ref}")
    s = plain_system(plant, gains)
    top_eig = float(np.max(np.linalg.eigvals(s.A_c).real))
    if not top_eig < 0.0:
        raise InfeasibleError(
            NAME,
            f"A_c (the error flow with every network error zero) has an eigenvalue with real "
            f"part {top_eig:+.4g} >= 0: no MATI can be certified for these gains",
        )
    if problem is None:
        problem = DirectProblem(s, prot_s, prot_f)
    else:
        problem.load(s)
    L_s, L_f = problem.L
    if objective == "mati":
        best = problem.best_factor(ref)
        if best is None:
            raise InfeasibleError(
                NAME,
                "the LMI of theory.md A12 is infeasible even for MATIs 1e-9 times "
                f"({ref[0]:.4g} s, {ref[1]:.4g} s)",
            )
        t, t_s, t_f = best
        caps0 = problem.caps_for(t_s * ref[0], t_f * ref[1])
        pt0 = None if caps0 is None else problem.try_caps(caps0[0], caps0[1], 0.0)
        if caps0 is None or pt0 is None:  # the search accepted exactly these caps
            raise SolverError(f"{NAME}: the MATI optimum found by the search does not re-verify")
        root = math.sqrt(pt0.sigma)
        T_best = (
            mati_T(L_s, caps0[0] * max(root, 1e-12), prot_s.lam),
            mati_T(L_f, caps0[1] * max(root, 1e-12), prot_f.lam),
        )
        box = (
            min((1.0 - MATI_MARGIN) * T_best[0], TAU_MAX),
            min((1.0 - MATI_MARGIN) * T_best[1], TAU_MAX),
        )
    else:
        t = 1.0
        box = ref
        T_best = (ref[0] / (1.0 - MATI_MARGIN), ref[1] / (1.0 - MATI_MARGIN))
    if objective == "gamma":
        return _finish(plant, gains, s, problem, prot_s, prot_f, box, T_best, t, ref, objective)
    # The largest box first; if its dissipation stage does not solve (a channel whose own
    # factor went far beyond the common one can leave a nearly vanishing corner), the
    # channels' own factors are pulled back towards the common factor t, geometrically.
    common = ((1.0 - MATI_MARGIN) * t * ref[0], (1.0 - MATI_MARGIN) * t * ref[1])
    last: DesignError | None = None
    for e in (1.0, 0.5, 0.25, 0.125, 0.0):
        trial = tuple(
            min(full, c ** (1.0 - e) * full**e) for full, c in zip(box, common, strict=True)
        )
        try:
            return _finish(
                plant, gains, s, problem, prot_s, prot_f, (trial[0], trial[1]), T_best, t,
                ref, objective,
            )  # fmt: skip
        except (SolverError, InfeasibleError) as exc:
            last = exc
    assert last is not None
    raise last


def _finish(
    plant: Plant,
    gains: dict[str, np.ndarray],
    s: PlainSystem,
    problem: DirectProblem,
    prot_s: ProtocolConstants,
    prot_f: ProtocolConstants,
    box: tuple[float, float],
    T_best: tuple[float, float],
    t: float,
    ref: tuple[float, float],
    objective: str,
) -> DirectCertificate:
    """Stages 2 and 3 of theory.md A13 for the MATI box ``box``, the judge, clocks and DISS."""
    L_s, L_f = problem.L
    half = 1.0 - 0.5 * MATI_MARGIN
    caps = problem.caps_for(box[0] / half, box[1] / half)
    if caps is None or problem.try_caps(caps[0], caps[1], 0.0) is None:
        best = problem.best_factor(ref)
        detail = (
            "no common factor t >= 1e-9 is feasible"
            if best is None
            else f"the largest feasible common factor is t* = {best[0]:.4g}, i.e. at most "
            f"({best[0] * ref[0] * (1.0 - MATI_MARGIN):.4g} s, "
            f"{best[0] * ref[1] * (1.0 - MATI_MARGIN):.4g} s) can be certified"
        )
        raise InfeasibleError(
            NAME,
            f"the LMI of theory.md A12 is infeasible for the MATI pair ({box[0]:.4g} s, "
            f"{box[1]:.4g} s) (with the margin of theory.md A13): {detail}",
        )
    alpha_max = problem.largest_alpha(caps[0], caps[1])
    if alpha_max is None:
        raise SolverError(f"{NAME}: the MATI box that re-verified at alpha = 0 no longer does")
    alpha = ALPHA_FRAC * alpha_max
    tau_u = box[0]
    # ---- the numpy judge (theory.md A13); a first-order-accurate optimum gets a wider
    # strictness margin before it counts as inaccurate ----
    for strict in STRICT:
        P, cf2, g, solver = problem.noise_gains(caps[0], caps[1], alpha, tau_u, strict)
        lam_p = np.linalg.eigvalsh(P)
        if not lam_p[0] > 0.0:
            raise CertificateError(f"{NAME}: P > 0", -float(lam_p[0]), 0.0)
        if not cf2 > 0.0:
            raise SolverError(f"{NAME}: solver returned a fast-channel weight c_f^2 = {cf2:g} <= 0")
        corner = corner_of(s, prot_s, prot_f, caps[0], caps[1], cf2, g)
        sigma = closed_form_sigma(s, prot_s, prot_f, P, alpha, cf2, corner)
        if sigma <= 1.0 + SIGMA_TOL:
            break
    else:
        raise SolverError(
            f"{NAME}: the solver's result is inaccurate: its dissipation gains must be raised by "
            f"a factor {sigma:.6g} (> 1 + {SIGMA_TOL:g}) for the block matrix to be <= 0, at "
            f"every strictness margin {STRICT}"
        )
    fac = max(sigma, 1.0) * (1.0 + 1e-9)
    gamma_s, gamma_f = caps[0] * math.sqrt(fac), caps[1] * math.sqrt(fac)
    g = g * fac
    corner = corner * fac
    mat = block_matrix(s, prot_s, prot_f, P, alpha, cf2, corner)
    lam_max = float(np.linalg.eigvalsh(mat)[-1])
    scale = max(1.0, float(np.linalg.norm(mat, 2)))
    if lam_max > VERIFY_RTOL * scale:
        raise CertificateError(NAME, lam_max, VERIFY_RTOL * scale)
    T_s, T_f = mati_T(L_s, gamma_s, prot_s.lam), mati_T(L_f, gamma_f, prot_f.lam)
    if not (T_s > box[0] and T_f > box[1]):
        raise CertificateError(
            f"{NAME}: T(L_i, gamma_i, lambda_i) > tau_mati^i", max(box[0] - T_s, box[1] - T_f), 0.0
        )
    # ---- clocks and DISS (theory.md A14) ----
    tmap = None
    try:
        tmap = paper_map(plant, gains)
    except np.linalg.LinAlgError:
        tmap = None  # A22 - L2f C2f singular: the paper's coordinates do not exist
    best_c: tuple[float, _Clock, _Clock, DissGains, DissGains | None, float, float] | None = None
    for cs_ in _clocks(L_s, gamma_s, prot_s.lam, box[0]):
        for cf_ in _clocks(L_f, gamma_f, prot_f.lam, box[1]):
            r = min(2.0 * alpha, cs_.rate, cf_.rate)
            if not r > 0.0:
                continue
            a_u = min(float(lam_p[0]), gamma_s * cs_.lam_star * prot_s.a_w**2,
                      cf2 * gamma_f * cf_.lam_star * prot_f.a_w**2)  # fmt: skip
            abar_u = max(float(lam_p[-1]), gamma_s * prot_s.abar_w**2 / cs_.lam_star,
                         cf2 * gamma_f * prot_f.abar_w**2 / cf_.lam_star)  # fmt: skip
            dp, dpaper = diss_gains(r, a_u, abar_u, g, tau_u, tmap)
            score = dp.gamma_v1 + dp.gamma_v2 + dp.gamma_udot
            if best_c is None or score < best_c[0]:
                best_c = (score, cs_, cf_, dp, dpaper, a_u, abar_u)
    if best_c is None:
        raise InfeasibleError(NAME, "no clock function of the lemma fits the certified MATIs")
    _, c_s, c_f, dp, dpaper, a_u, abar_u = best_c
    return DirectCertificate(
        method=METHOD, eps=plant.epsilon, objective=objective,
        tau_mati_s=box[0], tau_mati_f=box[1], tau_mati_u=tau_u, T_s=T_s, T_f=T_f,
        T_s_best=T_best[0], T_f_best=T_best[1], t_factor=t, ref=(float(ref[0]), float(ref[1])),
        L_s=L_s, L_f=L_f, gamma_s=gamma_s, gamma_f=gamma_f, c_f2=cf2,
        lambda_s=prot_s.lam, lambda_f=prot_f.lam, lambda_s_star=c_s.lam_star,
        lambda_f_star=c_f.lam_star, eta_s=c_s.eta, eta_f=c_f.eta, alpha=alpha,
        rate_U=min(2.0 * alpha, c_s.rate, c_f.rate), g_u=float(g[0]), g_v1=float(g[1]),
        g_v2=float(g[2]), a_U=a_u, abar_U=abar_u, P=P, lam_max=lam_max,
        margin=-lam_max / scale, sigma=sigma, solver=solver, diss_plain=dp,
        diss=dpaper if dpaper is not None else dp,
    )  # fmt: skip
