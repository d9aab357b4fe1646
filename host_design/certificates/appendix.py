"""Constants of the appendix (proof of `Theorem H - Observer`).

Each "it can be shown" constant is computed as an explicit upper bound from
the matrices; docs/theory.md derives every formula used here. Where the
paper's own algebra is loose or inconsistent, the sound version is used and
the difference is stated in docs/theory.md (section "Deviations").
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy.linalg import sqrtm

from host_design.certificates.lmi import LMIResult
from host_design.certificates.matrices import ErrorMatrices, norm2
from host_design.certificates.protocol import ProtocolConstants
from host_design.plant.plant import Options, Plant

LT_FRAC = (
    0.1  # lambda-tilde = exp(-LT_FRAC mu1 tau_miati_s): a_d may reach exp(0.9 mu1 tau_miati_s)
)


@dataclass
class Appendix:
    """Every constant of the appendix for one design point."""

    eta_s1: float
    eta_s2: float
    eta_s3: float
    eta_11: float
    eta_12: float
    a_Vs_v1: float
    a_Vs_v2: float
    a_s: float
    a_f: float
    a_Vs: float
    abar_Vs: float
    a_Vf: float
    abar_Vf: float
    a_Us: float
    abar_Us: float
    a_Uf: float
    abar_Uf: float
    b1: float
    b2: float
    b3: float
    b3_0: float
    a_Delta1: float
    a_Delta2: float
    a_Delta3: float
    lambda1: float
    lambda2: float
    lambda3: float
    lambda4: float
    lambda5: float
    Lambda11: float
    mu: float
    mu1: float
    lambda_tilde: float
    lam: float
    quad_a: float
    quad_b: float
    quad_c: float
    d_max: float
    d: float
    a_d: float
    a_v: float
    a_U: float
    abar_U: float
    eps_star: float
    r_U: float
    k: float
    rate: float
    k_sharp: float
    rate_sharp: float
    gamma_v1: float
    gamma_v2: float
    gamma_udot: float
    gamma_v1_paper_formula: float
    gamma_v2_paper_formula: float
    gamma_udot_paper_formula: float

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}


def _split(total: float, weights: list[float], floor: float = 1e-3) -> list[float]:
    """Split ``total`` in proportion to ``weights`` (each share at least ``floor`` of the max)."""
    top = max(max(weights), 1e-300)
    w = [max(x, floor * top) if top > 1e-300 else 1.0 for x in weights]
    s = sum(w)
    return [total * x / s for x in w]


def _projections(plant: Plant) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per slow node j: projection Psi_j on e_s = (e_ys, e_us) (node j rows and the
    whole input, which is sent with every slow transmission) and on e_ys alone."""
    nys, nu = plant.n_ys, plant.n_u
    on_es, on_ys = [], []
    for node in plant.channel_nodes("slow"):
        p = np.zeros((nys + nu, nys + nu))
        q = np.zeros((nys, nys))
        for r in range(node.first, node.first + node.count):
            p[r, r] = 1.0
            q[r, r] = 1.0
        p[nys:, nys:] = np.eye(nu)
        on_es.append(p)
        on_ys.append(q)
    return on_es, on_ys


@dataclass(frozen=True)
class SlowTerms:
    """The part of the appendix fixed by Condition 2's solution (no lambda_s*, eta_s)."""

    lmi: LMIResult
    eta_11: float
    eta_12: float
    a_vs_v1: float
    a_vs_v2: float
    a_s: float
    a_vs: float
    abar_vs: float
    norm_pe: float  # |P_s E|
    norm_ce: float  # |C1s E|


@dataclass(frozen=True)
class FastTerms:
    """The part of the appendix fixed by Condition 1's solution (no lambda_f*)."""

    lmi: LMIResult
    a_f: float
    a_vf: float
    abar_vf: float
    # (|P_f K M|, |C2s M|) for M = S, E, A14r, A15r (b2, b3_0, beta_1, beta_2 of A4)
    pairs: tuple[tuple[float, float], ...]
    beta3: float
    lam: tuple[float, float, float, float, float]  # lambda1..lambda5


def slow_terms(
    plant: Plant, em: ErrorMatrices, ps: ProtocolConstants, slow: LMIResult
) -> SlowTerms:
    """A1-A3 for one solution of Condition 2: computed once, shared by every lambda_s*."""
    # A1. Split of eta_1 (eqn: completion of squares 1).
    l14 = norm2(em.A14r) ** 2
    l15 = norm2(em.A15r) ** 2
    eta_11, eta_12 = _split(slow.eta_1, [math.sqrt(l14), math.sqrt(l15)])
    # A2. Sandwich bounds of V_s.
    ev_s = np.linalg.eigvalsh(slow.P)
    return SlowTerms(
        lmi=slow, eta_11=eta_11, eta_12=eta_12, a_vs_v1=l14 / eta_11, a_vs_v2=l15 / eta_12,
        a_s=slow.a_rho * min(1.0, ps.a_w**2), a_vs=float(ev_s[0]), abar_vs=float(ev_s[-1]),
        norm_pe=norm2(slow.P @ em.E), norm_ce=norm2(plant.mats["C1s"] @ em.E),
    )  # fmt: skip


def fast_terms(
    plant: Plant,
    em: ErrorMatrices,
    ps: ProtocolConstants,
    pf: ProtocolConstants,
    fast: LMIResult,
) -> FastTerms:
    """A2, A4, A5 for one solution of Condition 1: computed once, shared by every lambda_f*."""
    c2s = plant.mats["C2s"]
    ev_f = np.linalg.eigvalsh(fast.P)
    # A4. b2, b3, a_Delta: fast Lyapunov function against (1/eps)(F_xif(eps) - F_xif(0)).
    kmat = em.Hx + em.Hys @ plant.mats["C1s"]
    pk = fast.P @ kmat
    mats = (em.S, em.E, em.A14r, em.A15r)
    pairs = tuple((norm2(pk @ mat), norm2(c2s @ mat)) for mat in mats)
    # A5. lambda1..lambda5 (eqn: Vf at slow jumps - Observer).
    proj_es, proj_ys = _projections(plant)
    root = np.real(sqrtm(fast.P))
    hes = np.hstack([em.Hys, em.Hus])
    g_e = max(norm2(root @ hes @ p) for p in proj_es)
    g_v = max(norm2(root @ em.Hys @ q) for q in proj_ys)
    lam = ((g_e / ps.a_w) ** 2, 2.0 * g_e / ps.a_w, g_v**2, 2.0 * g_v, 2.0 * g_e * g_v / ps.a_w)
    return FastTerms(
        lmi=fast, a_f=fast.a_rho * min(1.0, pf.a_w**2), a_vf=float(ev_f[0]),
        abar_vf=float(ev_f[-1]), pairs=pairs, beta3=2.0 * norm2(fast.P @ em.Hus), lam=lam,
    )  # fmt: skip


def appendix_constants(
    plant: Plant,
    em: ErrorMatrices,
    ps: ProtocolConstants,
    pf: ProtocolConstants,
    st: SlowTerms,
    ft: FastTerms,
    lam_s_star: float,
    eta_s: float,
    lam_f_star: float,
    opts: Options,
) -> Appendix:
    """Compute the appendix chain (docs/theory.md, sections A1-A9)."""
    gs, gf = st.lmi.gamma, ft.lmi.gamma
    tau_m, tau_M = plant.tau_miati_s, plant.tau_mati_s

    # A1. Splits of eta_s (Lemma phi_s); eta_1's is in slow_terms.
    c_v1, c_v2, c_u = em.a_w_s_v1**2, em.a_w_s_v2**2, ps.m**2
    if opts.eta_split_s is not None:
        eta_s1, eta_s2, eta_s3 = _split(eta_s, list(opts.eta_split_s), floor=0.0)
    else:
        eta_s1, eta_s2, eta_s3 = _split(eta_s, [math.sqrt(c_v1), math.sqrt(c_v2), math.sqrt(c_u)])
    eta_11, eta_12 = st.eta_11, st.eta_12
    a_vs_v1, a_vs_v2 = st.a_vs_v1, st.a_vs_v2

    # A2. Sandwich bounds of U_s and U_f.
    a_s, a_f = st.a_s, ft.a_f
    a_vs, abar_vs = st.a_vs, st.abar_vs
    a_vf, abar_vf = ft.a_vf, ft.abar_vf
    a_us = min(a_vs, gs * lam_s_star * ps.a_w**2)
    abar_us = max(abar_vs, gs * ps.abar_w**2 / lam_s_star)
    a_uf = min(a_vf, gf * lam_f_star * pf.a_w**2)
    abar_uf = max(abar_vf, gf * pf.abar_w**2 / lam_f_star)

    # A3. b1: slow Lyapunov function against the fast coupling E (delta_y, e_f).
    b1 = math.hypot(2.0 * st.norm_pe, 2.0 * gs * ps.abar_w * ps.m * st.norm_ce / lam_s_star)

    # A4. b2, b3, a_Delta: fast Lyapunov function against (1/eps)(F_xif(eps) - F_xif(0)).
    c2 = 2.0 * gf * pf.abar_w * pf.m / lam_f_star
    b2, b3_0, beta1, beta2 = (math.hypot(2.0 * npk, c2 * nc) for npk, nc in ft.pairs)
    betas = [beta1, beta2, ft.beta3]

    # A5. lambda1..lambda5 (eqn: Vf at slow jumps - Observer), in fast_terms.
    lam1, lam2, lam3, lam4, lam5 = ft.lam

    # A6. mu, mu1, lambda-tilde, lambda, d (eqn: d - Observer), a_d (eqn: a_d - Observer).
    lam11 = a_s / abar_us
    mu = opts.mu_frac * lam11
    mu1 = opts.mu1_frac * lam11
    # lambda-tilde in (exp(-mu1 tau_miati), 1) (eqn: tilde lambda - Observer): first
    # the budget LT_FRAC fixes how far a_d may grow (the quadratic for d), then,
    # once d is chosen, lambda-tilde is lowered to a_d exp(-mu1 tau_miati) when
    # the budget was not used up (faster certified rate; docs/theory.md A6).
    lam_tilde_budget = math.exp(-LT_FRAC * mu1 * tau_m)
    qa = max((lam1 + 0.5 * lam5) / (gs * lam_s_star), 0.5 * lam4)
    qb = lam2 / (2.0 * math.sqrt(gs * lam_s_star))
    qc = 1.0 - lam_tilde_budget * math.exp(mu1 * tau_m)  # < 0
    if qa > 0.0:
        root_d = (-qb + math.sqrt(qb * qb - 4.0 * qa * qc)) / (2.0 * qa)
        d_max = root_d * root_d
    elif qb > 0.0:
        d_max = (-qc / qb) ** 2
    else:
        d_max = math.inf
    if b2 > 0.0:
        d_opt = b1 / b2
    else:
        d_opt = math.inf
    d = min(d_max, d_opt)
    if not math.isfinite(d):
        d = abar_us / abar_uf
    if d <= 0.0:  # b1 = 0: any small d is optimal; keep the U_f weight meaningful
        d = min(d_max, abar_us / abar_uf)
    a_d = 1.0 + qa * d + qb * math.sqrt(d)
    a_v = d * (lam3 + 0.5 * lam5) + 0.5 * lam4
    lam_tilde = max(a_d, 1.0 + 1e-12) * math.exp(-mu1 * tau_m)
    lam = math.sqrt(lam_tilde)
    a_u = min(a_us, d * a_uf)
    abar_u = max(abar_us, d * abar_uf)

    # A7. eps* with the completion-of-squares budget theta for the noise terms.
    c_l = (b1 + d * b2) / math.sqrt(a_us * a_uf)
    x_term = abar_uf * (mu + c_l * c_l / (4.0 * d * (lam11 - mu)))
    sum_beta = sum(betas)
    if sum_beta > 0.0:
        theta = opts.theta_frac * (b3_0 + x_term)
        b3 = b3_0 + theta
        a_delta = [bj * sum_beta / (4.0 * theta) for bj in betas]
    else:
        b3 = b3_0
        a_delta = [0.0, 0.0, 0.0]
    eps_star = a_f / (b3 + x_term)

    # A8. Decay and gains (docs/theory.md A8: linear comparison system).
    r_u = mu - math.log(a_d) / tau_m
    k = math.sqrt(a_d * abar_u / (lam * a_u))
    rate = math.log(1.0 / lam) / (2.0 * tau_M)
    g1 = c_v1 / eta_s1 + a_vs_v1 + d * a_delta[0]
    g2 = c_v2 / eta_s2 + a_vs_v2 + d * a_delta[1]
    g3 = c_u / eta_s3 + d * a_delta[2]
    base = a_d / (r_u * a_u)
    jump = 2.0 * math.sqrt(a_v / ((1.0 - math.exp(-r_u * tau_m)) * a_u))
    gamma_v1 = math.sqrt(base * g1) + jump
    gamma_v2 = math.sqrt(base * g2)
    gamma_u = math.sqrt(base * g3)
    # The paper's printed formulas (for comparison only; see docs/theory.md).
    pf_base = a_d / a_u
    gv1_p = math.sqrt(pf_base * max(a_v / (lam - lam_tilde), g1 / (mu - mu1)))
    gv2_p = math.sqrt(pf_base * g2 / (mu - mu1))
    gu_p = math.sqrt(pf_base * g3)

    return Appendix(
        eta_s1=eta_s1, eta_s2=eta_s2, eta_s3=eta_s3, eta_11=eta_11, eta_12=eta_12,
        a_Vs_v1=a_vs_v1, a_Vs_v2=a_vs_v2, a_s=a_s, a_f=a_f,
        a_Vs=a_vs, abar_Vs=abar_vs, a_Vf=a_vf, abar_Vf=abar_vf,
        a_Us=a_us, abar_Us=abar_us, a_Uf=a_uf, abar_Uf=abar_uf,
        b1=b1, b2=b2, b3=b3, b3_0=b3_0,
        a_Delta1=a_delta[0], a_Delta2=a_delta[1], a_Delta3=a_delta[2],
        lambda1=lam1, lambda2=lam2, lambda3=lam3, lambda4=lam4, lambda5=lam5,
        Lambda11=lam11, mu=mu, mu1=mu1, lambda_tilde=lam_tilde, lam=lam,
        quad_a=qa, quad_b=qb, quad_c=qc, d_max=d_max, d=d, a_d=a_d, a_v=a_v,
        a_U=a_u, abar_U=abar_u, eps_star=eps_star, r_U=r_u,
        k=k, rate=rate, k_sharp=math.sqrt(a_d * abar_u / a_u), rate_sharp=0.5 * r_u,
        gamma_v1=gamma_v1, gamma_v2=gamma_v2, gamma_udot=gamma_u,
        gamma_v1_paper_formula=gv1_p, gamma_v2_paper_formula=gv2_p,
        gamma_udot_paper_formula=gu_p,
    )  # fmt: skip
