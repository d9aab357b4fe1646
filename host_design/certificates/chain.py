"""The repaired singular-perturbation chain (docs/theory.md A15).

The paper's composite U = U_s + d U_f (appendix.py keeps it, for comparison)
loses about nine orders of magnitude of eps* on the paper's own design. The
chain here keeps the paper's Conditions 1 and 2, its U_s and U_f, the reduced
and boundary-layer decreases and the coordinates, and replaces four steps:

1. cross terms bounded in the weighted coordinates z = (p, q, r, s) with
   p^2 = V_s, q^2 = gamma_s phi_s W_s^2, r^2 = V_f, s^2 = gamma_f phi_f W_f^2
   (so U_s = p^2 + q^2, U_f = r^2 + s^2 exactly) by 2x2 matrices of
   matrix-weighted norms, instead of b1 |xi_s| |w| and the sandwich constants;
2. the decrease of U_s at slow jumps, U_s+ <= U_s - kappa_s W_s^2, is kept
   and pays for the slow jump of delta_y;
3. the composite is clock-weighted, U = U_s + d exp(rho tau_s) U_f: the growth
   of V_f at a slow jump is paid by the fast decay between slow jumps, so
   U+ <= U + a_v |nu|^2 (a_d = 1) and the cap d <= (0.9 mu1 tau_miati / b)^2
   disappears;
4. d (and the jump split kappa) are chosen to maximise eps*; the decay mu
   needs only mu > 0, so eps* is the supremum over mu and the DISS constants
   use the largest mu whose eps* still covers the plant's epsilon.

Everything is closed-form arithmetic on 2x2 matrices, cheap enough to run for
every candidate of the gain search.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import sqrtm

from host_design.certificates.appendix import Appendix, FastTerms, SlowTerms, _projections
from host_design.certificates.matrices import ErrorMatrices, norm2
from host_design.certificates.protocol import ProtocolConstants
from host_design.plant.plant import Plant

METHOD = "singular_perturbation"
NAME = "repaired singular-perturbation chain (theory.md A15)"
KAPPA_GRID = tuple(10.0 ** (k / 4.0) for k in range(-16, 13))  # 1e-4 .. 1e3
D_POINTS = 48  # log-spaced d candidates below the cap (then golden-section refinement)
NOISE_SPLIT_MIN = 1.0  # (a + b)^2 <= (1 + k2) a^2 + (1 + 1/k2) b^2 with k2 >= this
MU_FRACS = (0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2, 0.1, 0.05, 0.02, 0.01)


@dataclass(frozen=True)
class ChainDiss:
    """|xi(t)|_E <= k |xi(0)|_E e^(-rate t) + gamma_v1 |v1| + gamma_v2 |v2| + gamma_udot |u_dot|.

    Attributes
    ----------
    mu : float
        Flow decay of U: U' <= -mu U + Gamma for every eps <= eps_star_mu.
    eps_star_mu : float
        eps* of this (d, kappa, mu): at least the plant's epsilon.
    a_Delta : tuple of float
        Coefficients of |v1_hat|^2, |v2_hat|^2, |u_dot|^2 in the fast perturbation.
    g : tuple of float
        Gamma <= g1 ||v1||^2 + g2 ||v2||^2 + g3 ||u_dot||^2.
    """

    mu: float
    eps_star_mu: float
    a_Delta: tuple[float, float, float]
    g: tuple[float, float, float]
    k: float
    rate: float
    gamma_v1: float
    gamma_v2: float
    gamma_udot: float


@dataclass(frozen=True)
class ChainCertificate:
    """Result of the repaired chain for one design point (theory.md A15).

    Attributes
    ----------
    eps_star : float
        Supremum of the certified epsilons (mu -> 0+).
    certified : bool
        Whether the plant's epsilon is at most eps_star.
    d, kappa, rho, kappa2 : float
        Weight of U_f, growth allowance of V_f at slow jumps, clock rate
        rho = ln(1 + kappa) / tau_miati_s, and the split of the slow-jump bound.
    d_cap : float
        Largest d the slow-jump decrease of U_s can pay for (inf without coupling).
    rates : tuple of float
        (rho_p, rho_q, rho_r, rho_s): decreases of p^2, q^2 (reduced) and of r^2, s^2
        (boundary layer, per unit of fast time).
    B1, B2, B3 : tuple of tuple of float
        Matrix-weighted cross-term bounds (rows/cols in (p, q) and (r, s)).
    g_e, g_v, kappa_s : float
        Slow-jump coupling of delta_y with e_s and with the noise; U_s decrease coefficient.
    a_v : float
        U+ <= U + a_v |nu|^2 at slow jumps.
    diss : ChainDiss or None
        DISS constants at the largest mu of MU_FRACS whose eps* covers the plant's
        epsilon (None when it is not certified).
    """

    method: str
    eps: float
    eps_star: float
    certified: bool
    tau_mati_s: float
    tau_mati_f: float
    T_star: float
    d: float
    kappa: float
    rho: float
    kappa2: float
    d_cap: float
    rates: tuple[float, float, float, float]
    B1: tuple[tuple[float, float], tuple[float, float]]
    B2: tuple[tuple[float, float], tuple[float, float]]
    B3: tuple[tuple[float, float], tuple[float, float]]
    g_e: float
    g_v: float
    kappa_s: float
    theta_frac: float
    a_v: float
    a_U: float
    abar_U: float
    diss: ChainDiss | None


def _lmax2(a: float, b: float, c: float) -> float:
    """Largest eigenvalue of [[a, b], [b, c]]."""
    h = 0.5 * (a - c)
    return 0.5 * (a + c) + math.sqrt(h * h + b * b)


class Chain:
    """The constants of theory.md A15 fixed by one design point, and its eps*."""

    def __init__(
        self,
        plant: Plant,
        em: ErrorMatrices,
        ps: ProtocolConstants,
        pf: ProtocolConstants,
        st: SlowTerms,
        ft: FastTerms,
        lam_s: float,
        lam_f: float,
    ) -> None:
        gs, gf = st.lmi.gamma, ft.lmi.gamma
        P_s, P_f = st.lmi.P, ft.lmi.P
        rs_half = np.real(sqrtm(P_s))
        rs_ihalf = np.linalg.inv(rs_half)
        rf_half = np.real(sqrtm(P_f))
        rf_ihalf = np.linalg.inv(rf_half)
        nx, nz = plant.n_x, plant.n_z
        c1s, c2s = plant.mats["C1s"], plant.mats["C2s"]
        # |e_s| <= om_s q, |e_f| <= om_f s; 2 gamma phi W M |X| <= 2 nu q |X|
        om_s = 1.0 / (ps.a_w * math.sqrt(gs * lam_s))
        om_f = 1.0 / (pf.a_w * math.sqrt(gf * lam_f))
        nu_s = ps.m * math.sqrt(gs / lam_s)
        nu_f = pf.m * math.sqrt(gf / lam_f)
        e_y, e_e = em.E[:, :nz], em.E[:, nz:]
        s_x, s_e = em.S[:, :nx], em.S[:, nx:]
        kmat = em.Hx + em.Hys @ c1s
        b1 = (
            (2.0 * norm2(rs_half @ e_y @ rf_ihalf), 2.0 * norm2(rs_half @ e_e) * om_f),
            (2.0 * nu_s * norm2(c1s @ e_y @ rf_ihalf), 2.0 * nu_s * norm2(c1s @ e_e) * om_f),
        )
        pk = rf_half @ kmat
        b2 = (
            (2.0 * norm2(pk @ s_x @ rs_ihalf), 2.0 * norm2(pk @ s_e) * om_s),
            (2.0 * nu_f * norm2(c2s @ s_x @ rs_ihalf), 2.0 * nu_f * norm2(c2s @ s_e) * om_s),
        )
        b3 = (
            (2.0 * norm2(pk @ e_y @ rf_ihalf), 2.0 * norm2(pk @ e_e) * om_f),
            (2.0 * nu_f * norm2(c2s @ e_y @ rf_ihalf), 2.0 * nu_f * norm2(c2s @ e_e) * om_f),
        )
        self.B1, self.B2, self.B3 = b1, b2, b3
        # noise cross terms: r-row (v1, v2, udot), s-row (v1, v2, 0)
        self.beta_r = (
            2.0 * norm2(pk @ em.A14r), 2.0 * norm2(pk @ em.A15r), 2.0 * norm2(rf_half @ em.Hus)
        )  # fmt: skip
        self.beta_s = (2.0 * nu_f * norm2(c2s @ em.A14r), 2.0 * nu_f * norm2(c2s @ em.A15r), 0.0)
        lam_ps = np.linalg.eigvalsh(P_s)
        lam_pf = np.linalg.eigvalsh(P_f)
        a_rs, a_rf = st.lmi.a_rho, ft.lmi.a_rho
        self.rates = (
            a_rs / float(lam_ps[-1]),
            a_rs * lam_s / gs,
            a_rf / float(lam_pf[-1]),
            a_rf * lam_f / gf,
        )
        # slow jumps (theory.md A8): delta_y+ - delta_y = [Hys Hus] Psi_j e_s + Hys Psi_yj nu
        proj_es, proj_ys = _projections(plant)
        hes = np.hstack([em.Hys, em.Hus])
        self.g_e = max(norm2(rf_half @ hes @ p) for p in proj_es)
        self.g_v = max(norm2(rf_half @ em.Hys @ q) for q in proj_ys)
        self.kappa_s = gs * (lam_s - ps.lam**2 / lam_s)
        self.a_ws2 = ps.a_w**2
        self.tau_m, self.tau_M = plant.tau_miati_s, plant.tau_mati_s
        self.lam_s, self.lam_f = lam_s, lam_f
        self.sandwich = (
            float(lam_ps[0]), float(lam_ps[-1]), float(lam_pf[0]), float(lam_pf[-1]),
            gs * lam_s * ps.a_w**2, gs * ps.abar_w**2 / lam_s,
            gf * lam_f * pf.a_w**2, gf * pf.abar_w**2 / lam_f,
        )  # fmt: skip

    def d_cap(self, kappa: float) -> float:
        """Largest d whose slow-jump coupling the U_s decrease pays for, with k2 -> 0."""
        if self.g_e == 0.0:
            return math.inf
        return self.kappa_s * self.a_ws2 / ((1.0 + 1.0 / kappa) * self.g_e**2)

    def inv_eps(self, d: float, kappa: float, mu: float) -> float:
        """1/eps* (without the noise budget theta) for weight d, jump allowance kappa, decay mu.

        The flow condition of theory.md A15 is R/eps >= (rho + mu) I + sym(B3)
        + C^T A^-1 C / D with C = (B1 + D B2^T)/2, A = diag(rho_p - mu, rho_q - mu),
        for D at both ends of [d, d e^{rho tau_mati_s}] (it is affine in D).
        """
        rp, rq, rr, rs = self.rates
        ap, aq = rp - mu, rq - mu
        if not (ap > 0.0 and aq > 0.0 and d > 0.0):
            return math.inf
        rho = math.log1p(kappa) / self.tau_m if kappa > 0.0 else 0.0
        (b1a, b1b), (b1c, b1d) = self.B1
        (b2a, b2b), (b2c, b2d) = self.B2
        (b3a, b3b), (b3c, b3d) = self.B3
        worst = 0.0
        for D in (d, d * math.exp(rho * self.tau_M)):
            # C = (B1 + D B2^T)/2, rows (p, q), cols (r, s)
            c11, c12 = 0.5 * (b1a + D * b2a), 0.5 * (b1b + D * b2c)
            c21, c22 = 0.5 * (b1c + D * b2b), 0.5 * (b1d + D * b2d)
            # C^T A^-1 C / D
            y11 = (c11 * c11 / ap + c21 * c21 / aq) / D
            y12 = (c11 * c12 / ap + c21 * c22 / aq) / D
            y22 = (c12 * c12 / ap + c22 * c22 / aq) / D
            m11 = rho + mu + b3a + y11
            m22 = rho + mu + b3d + y22
            m12 = 0.5 * (b3b + b3c) + y12
            worst = max(worst, _lmax2(m11 / rr, m12 / math.sqrt(rr * rs), m22 / rs))
        return worst

    def best(self, mu: float, theta_frac: float) -> tuple[float, float, float, float]:
        """(eps*, d, kappa, kappa2): the largest eps* over d and kappa at decay mu."""
        best = (0.0, math.nan, math.nan, math.nan)
        for kappa in KAPPA_GRID:
            cap0 = self.d_cap(kappa)
            top = cap0 / (1.0 + NOISE_SPLIT_MIN) if math.isfinite(cap0) else 1e12
            lo = top * 1e-14
            grid = [lo * (top / lo) ** (i / (D_POINTS - 1)) for i in range(D_POINTS)]
            vals = [self.inv_eps(d, kappa, mu) for d in grid]
            i = int(np.argmin(vals))
            a, b = grid[max(i - 1, 0)], grid[min(i + 1, D_POINTS - 1)]
            d_best, v_best = grid[i], vals[i]
            # golden-section refinement in log d between the neighbours
            la, lb = math.log(a), math.log(b)
            g = (math.sqrt(5.0) - 1.0) / 2.0
            for _ in range(40):
                x1, x2 = lb - g * (lb - la), la + g * (lb - la)
                f1, f2 = (
                    self.inv_eps(math.exp(x1), kappa, mu),
                    self.inv_eps(math.exp(x2), kappa, mu),
                )
                if f1 < f2:
                    lb = x2
                    if f1 < v_best:
                        d_best, v_best = math.exp(x1), f1
                else:
                    la = x1
                    if f2 < v_best:
                        d_best, v_best = math.exp(x2), f2
            if not math.isfinite(v_best) or v_best <= 0.0:
                continue
            eps = 1.0 / ((1.0 + theta_frac) * v_best)
            if eps > best[0]:
                k2 = cap0 / d_best - 1.0 if math.isfinite(cap0) else math.inf
                best = (eps, d_best, kappa, k2)
        return best


def repaired_chain(
    plant: Plant,
    em: ErrorMatrices,
    ps: ProtocolConstants,
    pf: ProtocolConstants,
    st: SlowTerms,
    ft: FastTerms,
    app: Appendix,
    lam_s: float,
    lam_f: float,
    T_star: float,
    theta_frac: float = 0.1,
) -> ChainCertificate:
    """The repaired chain of theory.md A15 for one design point.

    Parameters
    ----------
    plant, em, ps, pf
        Plant, error matrices and protocol constants of the design.
    st, ft : SlowTerms, FastTerms
        Conditions 2 and 1 and the terms fixed by them (appendix.py).
    app : Appendix
        The paper chain's constants at the same point; its eta splits and noise
        coefficients (sigma_s of `eqn: U_s dot`) are reused unchanged.
    lam_s, lam_f : float
        lambda_s* and lambda_f* of the point.
    T_star : float
        T(L_f, gamma_f, lambda_f*); the fast MATI is eps T*.
    theta_frac : float
        Budget of the noise completion of squares, as in theory.md A7.
    """
    ch = Chain(plant, em, ps, pf, st, ft, lam_s, lam_f)
    m0 = 1e-9 * min(ch.rates[0], ch.rates[1])
    eps_star, d, kappa, k2 = ch.best(m0, theta_frac)
    eps = plant.epsilon
    certified = bool(eps_star > 0.0 and eps <= eps_star)
    diss = None
    use = (d, kappa, k2, 0.0)
    if certified:
        for frac in MU_FRACS:
            mu = frac * min(ch.rates[0], ch.rates[1])
            e_mu, d_mu, k_mu, k2_mu = ch.best(mu, theta_frac)
            if e_mu >= eps:
                use = (d_mu, k_mu, k2_mu, mu)
                break
    d_u, kap_u, k2_u, mu_u = use
    rho = math.log1p(kap_u) / ch.tau_m if math.isfinite(kap_u) and kap_u > 0 else 0.0
    a_vs, abar_vs, a_vf, abar_vf, q_lo, q_hi, s_lo, s_hi = ch.sandwich
    a_us, abar_us = min(a_vs, q_lo), max(abar_vs, q_hi)
    a_uf, abar_uf = min(a_vf, s_lo), max(abar_vf, s_hi)
    d_hi = d_u * math.exp(rho * ch.tau_M) if math.isfinite(d_u) else math.nan
    a_u, abar_u = min(a_us, d_u * a_uf), max(abar_us, d_hi * abar_uf)
    k2f = k2_u if math.isfinite(k2_u) else math.inf
    a_v = (
        d_u * (1.0 + 1.0 / kap_u) * (1.0 + 1.0 / k2f) * ch.g_v**2
        if ch.g_v > 0.0 and math.isfinite(d_u)
        else 0.0
    )
    if certified and mu_u > 0.0:
        diss = _diss(ch, em, app, ps, d_u, kap_u, mu_u, a_u, abar_u, a_v, theta_frac)
    return ChainCertificate(
        method=METHOD, eps=eps, eps_star=eps_star, certified=certified,
        tau_mati_s=plant.tau_mati_s, tau_mati_f=eps * T_star, T_star=T_star,
        d=d_u, kappa=kap_u, rho=rho, kappa2=k2_u, d_cap=ch.d_cap(kap_u) if kap_u > 0 else math.inf,
        rates=ch.rates, B1=ch.B1, B2=ch.B2, B3=ch.B3, g_e=ch.g_e, g_v=ch.g_v,
        kappa_s=ch.kappa_s, theta_frac=theta_frac, a_v=a_v, a_U=a_u, abar_U=abar_u, diss=diss,
    )  # fmt: skip


def _diss(
    ch: Chain,
    em: ErrorMatrices,
    app: Appendix,
    ps: ProtocolConstants,
    d: float,
    kappa: float,
    mu: float,
    a_u: float,
    abar_u: float,
    a_v: float,
    theta_frac: float,
) -> ChainDiss:
    """DISS constants of theory.md A15: comparison system with flow rate mu and a_d = 1."""
    rho = math.log1p(kappa) / ch.tau_m
    d_hi = d * math.exp(rho * ch.tau_M)
    # the noise budget theta on each row of z_f, as in the eps* of this (d, kappa, mu)
    theta = theta_frac * ch.inv_eps(d, kappa, mu) * min(ch.rates[2], ch.rates[3])
    deltas = [0.0, 0.0, 0.0]
    for row in (ch.beta_r, ch.beta_s):
        tot = sum(row)
        if tot > 0.0:
            for j, b in enumerate(row):
                deltas[j] += b * tot / (4.0 * theta)
    # sigma_s of `eqn: U_s dot` (theory.md A5) with the paper chain's eta splits
    g1 = em.a_w_s_v1**2 / app.eta_s1 + app.a_Vs_v1 + d_hi * deltas[0]
    g2 = em.a_w_s_v2**2 / app.eta_s2 + app.a_Vs_v2 + d_hi * deltas[1]
    g3 = ps.m**2 / app.eta_s3 + d_hi * deltas[2]
    # slow jumps tau_miati_s apart, each adding a_v |nu|^2 <= 4 a_v ||v1||^2
    jump = 2.0 * math.sqrt(a_v / ((1.0 - math.exp(-mu * ch.tau_m)) * a_u)) if a_v > 0 else 0.0
    return ChainDiss(
        mu=mu,
        eps_star_mu=1.0 / ((1.0 + theta_frac) * ch.inv_eps(d, kappa, mu)),
        a_Delta=(deltas[0], deltas[1], deltas[2]),
        g=(g1, g2, g3),
        k=math.sqrt(abar_u / a_u),
        rate=0.5 * mu,
        gamma_v1=math.sqrt(g1 / (mu * a_u)) + jump,
        gamma_v2=math.sqrt(g2 / (mu * a_u)),
        gamma_udot=math.sqrt(g3 / (mu * a_u)),
    )
