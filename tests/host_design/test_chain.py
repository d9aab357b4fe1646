"""The repaired singular-perturbation chain (docs/theory.md A15).

The composite U = U_s + d exp(rho tau_s) U_f of theory.md A15 is evaluated with
the independent model of hybrid.py (paper coordinates, U_s and U_f with their
clocks integrated by solve_ivp), and each inequality the chain relies on is
sampled on random states: the flow U' <= -mu U + Gamma at eps = eps*(mu) and
at the plant's eps, the slow jump U+ <= U + a_v |nu|^2 for tau_s in
[tau_miati_s, tau_mati_s], fast jumps, and the sandwich a_U |xi|^2 <= U <=
abar_U |xi|^2. The same pieces are then checked along simulated runs of plant,
network and observer at eps = eps*(mu). Also: the paper's own arithmetic
(its eps* does not follow from its printed constants, theory.md A15).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hybrid import Model, Scenario, simulate

SAMPLES = 800


@pytest.fixture(scope="module")
def designs(paper, multinode, random_cases) -> dict[str, dict[str, Any]]:
    return {"paper": paper, "multinode": multinode, "rand1c": random_cases["rand1c"],
            "rand0n": random_cases["rand0n"]}  # fmt: skip


def _vec(rng: np.random.Generator, n: int) -> np.ndarray:
    if n == 0 or rng.random() < 0.15:
        return np.zeros(n)
    return rng.normal(size=n) * 10.0 ** rng.uniform(-3.0, 1.0)


def _n(*vs: np.ndarray) -> float:
    return float(np.linalg.norm(np.concatenate([np.atleast_1d(v) for v in vs])))


class ChainU:
    """U = U_s + d exp(rho tau_s) U_f with the chain's constants, on the independent model."""

    def __init__(self, case: dict[str, Any], **override: float) -> None:
        self.m = Model(case["doc"])
        ch = case["point"].chain
        assert ch is not None and ch.certified and ch.diss is not None, case["point"].refusals
        self.ch, self.dd = ch, ch.diss
        self.d = override.get("d", ch.d)
        self.rho = override.get("rho", ch.rho)
        self.mu = override.get("mu", self.dd.mu)
        self.a_v = override.get("a_v", ch.a_v)

    def U(self, xi: dict[str, np.ndarray], tau_s: float, sigma_f: float, ks: int, kf: int) -> float:
        m = self.m
        w = self.d * math.exp(self.rho * tau_s)
        return m.U_s(xi, tau_s, ks) + w * m.U_f(xi, sigma_f, kf)

    def dU(self, xi, tau_s, sigma_f, ks, kf, eps) -> float:
        m = self.m
        f = m.flow(xi, eps)
        w = self.d * math.exp(self.rho * tau_s)
        duf = m.dU_f(xi, f["dy"], f["ef"], sigma_f, kf, 1.0 / eps)
        return m.dU_s(xi, f, tau_s, ks) + w * (duf + self.rho * m.U_f(xi, sigma_f, kf))

    def gamma(self, xi: dict[str, np.ndarray]) -> float:
        """Gamma = sigma_s + D Delta at the held noise and u_dot of ``xi`` (theory.md A15)."""
        m, ap, ps = self.m, self.m.ap, self.m.doc["protocol"]["slow"]
        mats = self.m.doc["matrices"]
        c1s = m.pl["C1s"]
        a1 = ps["M"] * np.linalg.norm(c1s @ np.array(mats["A12r"]), 2)
        a2 = ps["M"] * np.linalg.norm(c1s @ np.array(mats["A15r"]), 2)
        n1, n2, nu = _n(xi["v1h"]), _n(xi["v2h"]), _n(xi["udot"])
        sig = (a1**2 / ap["eta_s1"] * n1**2 + a2**2 / ap["eta_s2"] * n2**2
               + ps["M"] ** 2 / ap["eta_s3"] * nu**2 + ap["a_Vs_v1"] * n1**2
               + ap["a_Vs_v2"] * n2**2)  # fmt: skip
        d_hi = self.d * math.exp(self.rho * m.tau_M)
        a = self.dd.a_Delta
        return sig + d_hi * (a[0] * n1**2 + a[1] * n2**2 + a[2] * nu**2)


def chain_excess(
    cu: ChainU, rng: np.random.Generator, samples: int, noise: bool = True
) -> dict[str, float]:
    """Largest relative excess of each inequality of the chain over the samples."""
    m = cu.m
    eps_hi, eps_lo = cu.dd.eps_star_mu, cu.m.doc["plant"]["epsilon"]
    worst: dict[str, float] = {}

    def note(key: str, lhs: float, rhs: float, scale: float) -> None:
        worst[key] = max(worst.get(key, -math.inf), (lhs - rhs) / max(scale, 1e-300))

    for _ in range(samples):
        xi = {
            "dx": _vec(rng, m.nx), "eys": _vec(rng, m.nys), "eus": _vec(rng, m.nu),
            "dy": _vec(rng, m.nz), "ef": _vec(rng, m.nyf), "v1h": _vec(rng, m.nys),
            "v2h": _vec(rng, m.nyf), "udot": _vec(rng, m.nu),
        }  # fmt: skip
        if not noise:
            xi.update(v1h=0.0 * xi["v1h"], v2h=0.0 * xi["v2h"], udot=0.0 * xi["udot"])
        ts = float(rng.uniform(0.0, m.tau_M))
        sf = float(rng.uniform(0.0, m.T_star))
        ks, kf = int(rng.integers(0, 7)), int(rng.integers(0, 7))
        u = cu.U(xi, ts, sf, ks, kf)
        g = cu.gamma(xi)
        for label, eps in (("flow at eps*(mu)", eps_hi), ("flow at the plant's eps", eps_lo)):
            du = cu.dU(xi, ts, sf, ks, kf, eps)
            note(label, du + cu.mu * u, g, abs(du) + cu.mu * u + g)
        # slow jump, tau_s in the jump set [tau_miati_s, tau_mati_s]
        tj = float(rng.uniform(m.tau_m, m.tau_M))
        u_pre = cu.U(xi, tj, sf, ks, kf)
        jumped, _j, nu = m.slow_jump(xi, ks, _vec(rng, m.nys))
        u_post = cu.U(jumped, 0.0, sf, ks + 1, kf)
        rhs = u_pre + cu.a_v * _n(nu) ** 2
        note("slow jump", u_post, rhs, u_pre + u_post)
        # fast jump
        jf = m.sender_f(kf, xi["ef"])
        ef2 = xi["ef"].copy()
        ef2[m.fast[jf]] = 0.0
        note("fast jump", cu.U({**xi, "ef": ef2}, ts, 0.0, ks, kf + 1), u, u)
        nxi = _n(xi["dx"], xi["eys"], xi["eus"], xi["dy"], xi["ef"])
        note("U >= a_U |xi|^2", cu.ch.a_U * nxi**2, u, u)
        note("U <= abar_U |xi|^2", u, cu.ch.abar_U * nxi**2, u)
    return worst


@pytest.mark.parametrize("name", ["paper", "multinode", "rand1c", "rand0n"])
def test_every_inequality_of_the_repaired_chain_holds(designs, name):
    worst = chain_excess(ChainU(designs[name]), np.random.default_rng(3), SAMPLES)
    assert all(v <= 1e-8 for v in worst.values()), worst


def test_the_sampled_chain_checks_can_fail(designs):
    """A weight d ten times the cap the slow-jump decrease pays for, or no clock weighting
    (rho = 0), breaks the slow-jump inequality on the same samples; a decay mu ten times
    the reduced system's (noise-free samples) breaks the flow."""
    case = designs["paper"]
    ch = case["point"].chain
    mu_bad = 10.0 * max(ch.rates[0], ch.rates[1])
    for over, key in (({"d": 10.0 * ch.d_cap}, "slow jump"), ({"rho": 0.0}, "slow jump"),
                      ({"mu": mu_bad}, "flow at eps*(mu)")):  # fmt: skip
        worst = chain_excess(ChainU(case, **over), np.random.default_rng(3), 300, noise=False)
        assert worst[key] > 1e-6, (over, worst[key])
    good = chain_excess(ChainU(case), np.random.default_rng(3), 300, noise=False)
    assert all(v <= 1e-8 for v in good.values()), good


def test_the_repaired_chain_certifies_the_paper_design(designs):
    """Target of the issue: eps* >= 1e-3 on the paper's gains (the paper's own chain, sound,
    gives 5e-12); the repaired chain reaches the paper's eps = 0.016 itself."""
    pt = designs["paper"]["point"]
    assert pt.app.eps_star < 1e-10  # the paper's chain (appendix.py), kept for comparison
    assert pt.chain.eps_star >= 1e-3
    assert pt.chain.certified and pt.chain.eps_star >= 0.016
    assert pt.chain.diss.eps_star_mu >= 0.016
    # the slow jumps couple delta_y (L2s != 0): the cap on d is finite and d is below it
    assert 0.0 < pt.chain.d < pt.chain.d_cap < math.inf and pt.chain.rho > 0.0


@pytest.mark.parametrize("name", ["multinode", "rand1c", "rand0n"])
def test_the_repaired_chain_never_certifies_less_than_the_paper_chain(designs, name):
    pt = designs[name]["point"]
    assert pt.chain.eps_star >= pt.app.eps_star


def paper_timing(m: Model, eps: float, t_end: float, ticks: int = 640) -> tuple[list, float]:
    """Events (tick, kind) obeying `eqn: Stefan timer - Observer` with a narrow slow window:
    slow every tau_miati_s + (tau_mati_s - tau_miati_s)/2, each in the middle of a fast
    interval of exactly tau_mati_f, the other fast intervals equal and >= a tau_mati_f."""
    tf = eps * m.T_star
    unit = tf / ticks
    hs = round(0.5 * (m.tau_m + m.tau_M) / unit)
    half = ticks // 2
    a = m.doc["timing"]["a"]
    gap = hs - ticks  # between the fast instants around two slow ones
    k = math.ceil(gap / ticks)
    assert gap / k >= a * ticks and m.tau_m / unit <= hs <= m.tau_M / unit
    ev: list[tuple[int, str]] = []
    t0 = 0
    while (t0 + hs) * unit < t_end:
        ts = t0 + hs
        start = t0 + half if t0 else 0
        stop = ts - half
        pts = [round(start + (stop - start) * i / k) for i in range(1, k + 1)]
        if t0 == 0:
            pts = [
                round(stop * i / math.ceil(stop / ticks))
                for i in range(1, math.ceil(stop / ticks) + 1)
            ]
        ev += [(p, "fast") for p in pts]
        ev += [(ts, "slow"), (ts + half, "fast")]
        t0 = ts
    ev.sort()
    return ev, unit


@pytest.mark.parametrize("name", ["paper", "rand1c"])
def test_the_chain_along_simulated_runs(designs, name):
    """Along plant, network and observer runs at eps = eps*(mu) (timing of `eqn: Stefan
    timer - Observer`, noise at the vertices of the box, a moving input), each piece of the
    comparison argument holds: U(t1) <= e^{-mu dt} U(t0) + Gamma (1 - e^{-mu dt})/mu in
    flow, U+ <= U + a_v |nu|^2 at slow jumps, U+ <= U at fast ones."""
    case = designs[name]
    cu = ChainU(case)
    m = cu.m
    # eps*(mu), or less when a fast interval would not fit the slow window (the chain
    # holds for every eps <= eps*(mu))
    eps = min(cu.dd.eps_star_mu, m.tau_m / (3.0 * m.T_star))
    sc = Scenario(eps, 1.6, "random", 0.02, 0.02, 0.3, 0.2, 3.0, seed=4)
    rng = np.random.default_rng(4)
    ev, unit = paper_timing(m, eps, sc.t_end)
    run = simulate(m, sc, rng.uniform(-1, 1, m.nx), rng.uniform(-1, 1, m.nz), ev, unit)
    tr = run["trace"]
    slow_t = [r["t"] for r in tr if r["event"] == "slow"]
    fast_t = [r["t"] for r in tr if r["event"] == "fast"]
    every = sorted(slow_t + fast_t)
    tf, a = eps * m.T_star, m.doc["timing"]["a"]
    assert np.all(np.diff(slow_t) <= m.tau_M + 1e-12) and np.all(np.diff(slow_t) >= m.tau_m - 1e-12)
    assert np.all(np.diff(fast_t) <= tf * (1 + 1e-9)) and np.min(np.diff(every)) >= a * tf * (
        1 - 1e-9
    )
    udot = abs(sc.ramp) + abs(sc.amp * sc.omega)
    us = [cu.U(r["xi"], r["tau_s"], r["sigma_f"], r["ks"], r["kf"]) for r in tr]
    worst = {"flow": -math.inf, "slow": -math.inf, "fast": -math.inf}
    for i in range(1, len(tr)):
        a_, b = tr[i - 1], tr[i]
        if b["event"] == "slow":
            bound, key = us[i - 1] + cu.a_v * _n(b["nu"]) ** 2, "slow"
        elif b["event"] == "fast":
            bound, key = us[i - 1], "fast"
        else:
            dt = b["t"] - a_["t"]
            g = cu.gamma({**a_["xi"], "udot": np.full(m.nu, udot / math.sqrt(m.nu))})
            bound = math.exp(-cu.mu * dt) * us[i - 1] + g * (-math.expm1(-cu.mu * dt)) / cu.mu
            key = "flow"
        worst[key] = max(worst[key], (us[i] - bound) / max(bound, 1e-300))
    assert all(v <= 1e-9 for v in worst.values()), worst
    assert len(slow_t) >= 5


def test_the_papers_printed_constants_do_not_give_its_eps_star():
    """theory.md A15: with the paper's printed b1, b2, b3, lambda's, P_s and P_f, its
    `eqn: d - Observer` allows d <= 2.1e-5 and its eps* formula gives about 6e-8; its
    eps* = 0.016 needs d of about 7, i.e. a_d of about 1.94, where
    `eqn: tilde lambda - Observer` allows a_d < e^{mu1 tau_miati} of about 1.0003."""
    b1, b2, b3 = 14.0, 0.21, 2.8
    l1, l2, _l3, l4, l5 = 0.0025, 0.11, 0.01, 0.23, 0.01
    gs, lam_s, gf, lam_f = 3.4, 0.33, 1.6, 0.456
    a_s, a_f = 0.14, 2.5  # a_rho min(1, a_W^2) with a_W = 1
    a_us = min(np.linalg.eigvalsh([[0.14, -0.55], [-0.55, 2.8]])[0], gs * lam_s)
    a_uf = min(np.linalg.eigvalsh([[3.5, 0.15], [0.15, 2.7]])[0], gf * lam_f)
    mu, mu1, tau = 0.6 * a_s * a_us, 0.4 * a_s * a_us, 0.149
    qa = max((l1 + l5 / 2) / (gs * lam_s), l4 / 2)
    qb = l2 / 2 * max(l1 / (gs * lam_s), 1.0)
    qc = 1.0 - math.exp(mu1 * tau)  # the most negative c the interval for lambda-tilde allows
    d = ((-qb + math.sqrt(qb * qb - 4 * qa * qc)) / (2 * qa)) ** 2

    def eps_star(d: float) -> float:
        inner = (b1 + d * b2) ** 2 * a_us * a_uf / (4 * (a_s * a_us - mu)) + mu * d
        return 1.0 / (inner / (d * a_f * a_uf) + b3 / a_f)

    assert a_us == pytest.approx(0.0308, abs=5e-4)
    assert math.exp(mu1 * tau) == pytest.approx(1.00026, abs=2e-5)
    assert d == pytest.approx(2.1e-5, rel=0.03)
    assert eps_star(d) == pytest.approx(6.1e-8, rel=0.03)
    # the d that would give 0.016, and the a_d it needs
    lo, hi = 1e-3, 1e3
    for _ in range(200):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if eps_star(mid) < 0.016 else (lo, mid)
    assert lo == pytest.approx(6.95, rel=0.02)
    assert 1.0 + qa * lo + qb * math.sqrt(lo) == pytest.approx(1.94, abs=0.01)
