"""The direct certificate at the plant's epsilon (docs/theory.md A12-A14).

Its claims are checked against an independent model (hybrid.py: the plant and
observer equations, the protocols' W, the clocks integrated by solve_ivp):

* the dissipation inequality U' <= -rate_U U + g |w|^2 on random states, clock
  values and protocol counters, with U' formed from the plant and observer
  equations (not from host_design.certificates.plain);
* U+ <= U at transmissions of either channel, any node, any clock value in
  [0, tau_mati];
* the clocks: phi_i falls from 1/lambda_i* to lambda_i* in exactly tau_mati^i
  (quadrature of its ODE) and T(L_i, gamma_i, lambda_i) > tau_mati^i;
* the DISS bound along simulated runs with noise and input, with intervals
  drawn inside the certified box (no paper timing constraints);
* the eps sweep 1e-4 ... 0.5 on the paper's gains; refusals name the reason.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
from hybrid import Model, Scenario, plain_derivative, simulate
from scipy.integrate import quad

from host_design.certificates.certify import issued_certificate
from host_design.certificates.direct import DirectProblem, direct_certificate
from host_design.certificates.plain import plain_system
from host_design.errors import CertificateError, DesignError, InfeasibleError, SolverError

SAMPLES = 600


@pytest.fixture(scope="module")
def designs(paper, multinode, random_cases) -> dict[str, dict[str, Any]]:
    return {"paper": paper, "multinode": multinode, "rand0n": random_cases["rand0n"],
            "rand1c": random_cases["rand1c"]}  # fmt: skip


def _vec(rng: np.random.Generator, n: int) -> np.ndarray:
    if n == 0 or rng.random() < 0.15:
        return np.zeros(n)
    return rng.normal(size=n) * 10.0 ** rng.uniform(-3.0, 1.0)


def _weights(m: Model, ch: str, kappa: int) -> np.ndarray:
    """Diagonal R of W^2 = e^T R e for e_ys (slow, the input is not a channel here) or e_f."""
    return m.weights_s(kappa)[: m.nys] if ch == "s" else m.weights_f(kappa)


class Claim:
    """U of theory.md A12 for a certificate, evaluated with the independent model."""

    def __init__(self, case: dict[str, Any], cert: Any) -> None:
        self.m = Model(case["doc"])
        self.c = cert
        self.eps = case["plant"].epsilon
        ps, pf = case["designer"].ps, case["designer"].pf
        self.M = {"s": ps.m, "f": pf.m}
        self.a_w = {"s": ps.a_w, "f": pf.a_w}
        self.gam = {"s": cert.gamma_s, "f": cert.gamma_f}
        self.wt = {"s": 1.0, "f": cert.c_f2}
        self.L = {"s": cert.L_s, "f": cert.L_f}
        self.eta = {"s": cert.eta_s, "f": cert.eta_f}
        self.tau = {"s": cert.tau_mati_s, "f": cert.tau_mati_f}
        self.phi = {}
        from scipy.integrate import solve_ivp

        for ch, lam in (("s", cert.lambda_s_star), ("f", cert.lambda_f_star)):
            L, g, e = self.L[ch], self.gam[ch], self.eta[ch]

            def rhs(_t, y, L=L, g=g, e=e):
                return -2.0 * L * y - g * ((1.0 + e) * y * y + 1.0)

            sol = solve_ivp(rhs, (0.0, self.tau[ch]), [1.0 / lam], rtol=1e-12, atol=1e-14,
                            dense_output=True)  # fmt: skip
            self.phi[ch] = (sol.sol, rhs)

    def U(self, zeta, e, tau, kappa) -> float:
        out = float(zeta @ self.c.P @ zeta)
        for ch in ("s", "f"):
            w2 = float(e[ch] @ (_weights(self.m, ch, kappa[ch]) * e[ch]))
            out += self.wt[ch] * self.gam[ch] * float(self.phi[ch][0](tau[ch])[0]) * w2
        return out

    def dU(self, zeta, e, w, tau, kappa) -> float:
        m = self.m
        dz, des, def_ = plain_derivative(m, self.eps, zeta, e["s"], e["f"], *w)
        out = 2.0 * float(zeta @ self.c.P @ dz)
        for ch, de in (("s", des), ("f", def_)):
            r = _weights(m, ch, kappa[ch])
            w2 = float(e[ch] @ (r * e[ch]))
            phi = float(self.phi[ch][0](tau[ch])[0])
            dphi = float(self.phi[ch][1](0.0, np.array([phi]))[0])
            # d/dt (W^2) = 2 e^T R e'
            out += self.wt[ch] * self.gam[ch] * (dphi * w2 + phi * 2.0 * float(e[ch] @ (r * de)))
        return out


def _sample(cl: Claim, rng: np.random.Generator) -> dict[str, Any]:
    m = cl.m
    return {
        "zeta": np.concatenate([_vec(rng, m.nx), _vec(rng, m.nz)]),
        "e": {"s": _vec(rng, m.nys), "f": _vec(rng, m.nyf)},
        "w": (_vec(rng, m.nu), _vec(rng, m.nys), _vec(rng, m.nyf)),
        "tau": {"s": float(rng.uniform(0, cl.tau["s"])), "f": float(rng.uniform(0, cl.tau["f"]))},
        "kappa": {"s": int(rng.integers(0, 7)), "f": int(rng.integers(0, 7))},
    }


def dissipation_excess(cl: Claim, rng: np.random.Generator, samples: int) -> dict[str, float]:
    """Largest relative excess of U' <= -rate U + g|w|^2 and of U+ <= U over the samples."""
    c, m = cl.c, cl.m
    worst = {"flow": -math.inf, "slow jump": -math.inf, "fast jump": -math.inf}
    for _ in range(samples):
        smp = _sample(cl, rng)
        zeta, e, w, tau, kap = smp["zeta"], smp["e"], smp["w"], smp["tau"], smp["kappa"]
        u = cl.U(zeta, e, tau, kap)
        du = cl.dU(zeta, e, w, tau, kap)
        gw = c.g_u * float(w[0] @ w[0]) + c.g_v1 * float(w[1] @ w[1]) + c.g_v2 * float(w[2] @ w[2])
        scale = abs(du) + c.rate_U * u + gw + 1e-300
        worst["flow"] = max(worst["flow"], (du + c.rate_U * u - gw) / scale)
        for ch, nodes, key in (("s", m.slow, "slow jump"), ("f", m.fast, "fast jump")):
            j = (m.sender_s if ch == "s" else m.sender_f)(kap[ch], e[ch])
            e2 = {k: v.copy() for k, v in e.items()}
            e2[ch][nodes[j]] = 0.0
            tau2, kap2 = dict(tau), dict(kap)
            tau2[ch], kap2[ch] = 0.0, kap[ch] + 1
            u2 = cl.U(zeta, e2, tau2, kap2)
            worst[key] = max(worst[key], (u2 - u) / (u + 1e-300))
    return worst


@pytest.mark.parametrize("name", ["paper", "multinode", "rand0n", "rand1c"])
@pytest.mark.parametrize("which", ["direct", "direct_max"])
def test_the_dissipation_and_jump_inequalities_hold(designs, name, which):
    case = designs[name]
    cert = getattr(case["point"], which)
    assert cert is not None, case["point"].refusals
    worst = dissipation_excess(Claim(case, cert), np.random.default_rng(7), SAMPLES)
    assert all(v <= 1e-8 for v in worst.values()), worst


def test_the_sampled_check_catches_a_wrong_rate(designs):
    """The check is not vacuous: a decay rate 50 times the certified one fails it."""
    case = designs["multinode"]
    bad = dataclasses.replace(case["point"].direct, rate_U=50.0 * case["point"].direct.rate_U)
    worst = dissipation_excess(Claim(case, bad), np.random.default_rng(8), 300)
    assert worst["flow"] > 1e-3


def _fall(L: float, g: float, eta: float, lo: float, hi: float) -> float:
    """Time phi' = -2 L phi - g ((1 + eta) phi^2 + 1) takes from hi down to lo."""
    val, _ = quad(lambda p: 1.0 / (2 * L * p + g * ((1 + eta) * p * p + 1)), lo, hi,
                  epsabs=1e-14, epsrel=1e-11, limit=400)  # fmt: skip
    return float(val)


@pytest.mark.parametrize("name", ["paper", "multinode", "rand0n", "rand1c"])
def test_the_clocks_and_T(designs, name):
    pt, dz = designs[name]["point"], designs[name]["designer"]
    for cert in (pt.direct, pt.direct_max):
        for L, g, lam, ls, eta, tau in (
            (cert.L_s, cert.gamma_s, dz.ps.lam, cert.lambda_s_star, cert.eta_s, cert.tau_mati_s),
            (cert.L_f, cert.gamma_f, dz.pf.lam, cert.lambda_f_star, cert.eta_f, cert.tau_mati_f),
        ):
            fall = _fall(L, g, eta, ls, 1.0 / ls)
            assert fall == pytest.approx(tau, rel=1e-7)
            t_full = _fall(L, g, 0.0, lam, math.inf if lam == 0.0 else 1.0 / lam)
            assert tau < t_full and eta > 0.0 and lam < ls < 1.0
        # the re-verification of theory.md A13 happened and is reported
        assert cert.lam_max <= 1e-9 * max(1.0, abs(cert.lam_max)) and cert.sigma <= 1.0 + 1e-6
        assert np.linalg.eigvalsh(cert.P)[0] > 0.0 and cert.c_f2 > 0.0


def test_the_paper_design_is_certified_by_the_direct_method(designs):
    """Targets of the issue: the paper's design at eps = 0.016 with tau_mati^s = 0.15 s
    and tau_mati^f >= 7.2 ms; the largest box is far larger."""
    case = designs["paper"]
    pt, plant = case["point"], case["plant"]
    d, dmax = pt.direct, pt.direct_max
    assert d.tau_mati_s == pytest.approx(plant.tau_mati_s) and d.tau_mati_f >= 7.2e-3
    assert dmax.tau_mati_s > 10.0 * plant.tau_mati_s and dmax.tau_mati_f > 10.0 * 7.2e-3
    issued = issued_certificate(plant, pt)
    assert issued.method == "direct" and issued.certified
    assert issued.tau_mati_s == d.tau_mati_s and issued.gamma_v1 == d.diss.gamma_v1


def test_diss_bound_along_simulated_runs(designs):
    """|xi(t)|_E stays below the direct certificate's DISS bound (paper norm) and the plain
    error below its plain bound, with intervals drawn anywhere inside the certified box,
    bounded noise and a moving input."""
    rng = np.random.default_rng(11)
    for name in ("rand0n", "rand1c", "multinode"):
        case = designs[name]
        m, cert = Model(case["doc"]), case["point"].direct
        eps = case["plant"].epsilon
        unit = min(cert.tau_mati_s, cert.tau_mati_f) / 32.0
        t_end = min(40.0 * cert.tau_mati_s, 3.0)
        ev = []
        for kind, top in (
            ("slow", int(cert.tau_mati_s / unit)),
            ("fast", int(cert.tau_mati_f / unit)),
        ):
            t = 0
            while t * unit < t_end:
                t += int(rng.integers(max(1, top // 20), top + 1))
                ev.append((t, kind))
        ev.sort()
        sc = Scenario(eps, t_end, "events", 0.02, 0.01, 0.3, 0.2, 3.0, seed=5)
        run = simulate(m, sc, rng.uniform(-1, 1, m.nx), rng.uniform(-1, 1, m.nz), ev, unit)
        for diss, norm in ((cert.diss, "paper"), (cert.diss_plain, "plain")):
            keys = ("dx", "dz", "eys", "ef", "eus")
            plain = [np.linalg.norm(np.concatenate([r["xi"][k] for k in keys]))
                     for r in run["trace"]]  # fmt: skip
            xs = run["xi"] if norm == "paper" else np.array(plain)
            bound = (diss.k * xs[0] * np.exp(-diss.rate * run["t"]) + diss.gamma_v1 * run["v1"]
                     + diss.gamma_v2 * run["v2"] + diss.gamma_udot * run["udot"])  # fmt: skip
            assert np.all(xs <= bound), (name, norm, float(np.max(xs / bound)))


@pytest.mark.slow
@pytest.mark.parametrize("eps", [1e-4, 3e-4, 1e-3, 3e-3, 0.016, 0.05, 0.1, 0.3, 0.5])
def test_eps_sweep_of_the_paper_gains(paper, eps):
    """The SDPs solve and re-verify from eps = 1e-4 to 0.5 (fast coordinates scaled by
    sqrt(eps), the fast weight by eps^2: theory.md A13); the paper's pair (0.15 s, eps T*)
    is certified at every eps and the largest box is more than ten times larger."""
    plant = dataclasses.replace(paper["plant"], epsilon=eps)
    dz, gains = paper["designer"], paper["point"].gains
    ref = (0.15, eps * paper["point"].T_star)
    prob = DirectProblem(plain_system(plant, gains), dz.ps, dz.pf)
    req = direct_certificate(plant, gains, dz.ps, dz.pf, ref, "gamma", prob)
    big = direct_certificate(plant, gains, dz.ps, dz.pf, ref, "mati", prob)
    assert req.tau_mati_s == pytest.approx(0.15) and req.tau_mati_f == pytest.approx(ref[1])
    assert big.t_factor > 10.0
    for c in (req, big):
        assert c.sigma <= 1.0 + 1e-6 and c.margin >= -1e-9 and c.eps == eps
        assert c.solver == "CLARABEL"


def test_a_plant_that_cannot_be_certified_says_why(paper):
    plant, dz = paper["plant"], paper["designer"]
    gains = {**paper["point"].gains, "L1s": np.array([[-2.0], [0.0]])}
    with pytest.raises(InfeasibleError, match=r"direct certificate.*A_c.*real part \+"):
        direct_certificate(plant, gains, dz.ps, dz.pf, (0.15, 0.007))
    big = paper["point"].direct_max
    req = (10.0 * big.tau_mati_s, 10.0 * big.tau_mati_f)
    with pytest.raises(InfeasibleError, match="largest feasible common factor is t\\* = "):
        direct_certificate(plant, paper["point"].gains, dz.ps, dz.pf, req, "gamma")


def test_an_inaccurate_or_wrong_solver_result_is_an_error(paper, monkeypatch):
    plant, dz, gains = paper["plant"], paper["designer"], paper["point"].gains
    ref = (0.15, 0.0072)
    original = DirectProblem.noise_gains

    def too_small(self, *a):
        P, cf2, g, solver = original(self, *a)
        return P, cf2, 0.5 * g, solver

    monkeypatch.setattr(DirectProblem, "noise_gains", too_small)
    with pytest.raises(SolverError, match=r"direct certificate.*inaccurate"):
        direct_certificate(plant, gains, dz.ps, dz.pf, ref, "gamma")

    def indefinite(self, *a):
        P, cf2, g, solver = original(self, *a)
        return -P, cf2, g, solver

    monkeypatch.setattr(DirectProblem, "noise_gains", indefinite)
    with pytest.raises(CertificateError, match=r"direct certificate.*P > 0"):
        direct_certificate(plant, gains, dz.ps, dz.pf, ref, "gamma")


@pytest.mark.slow
@pytest.mark.parametrize("n, seed", [(2, 3), (3, 4), (4, 5)])
def test_random_plants_are_certified_or_refused_with_a_reason(n, seed):
    from host_design.bench import random_plant
    from host_design.certificates.design import Designer
    from host_design.plant.plant import parse_plant

    raw = random_plant(n, seed)
    raw["protocol"] = {"slow": "tod", "fast": "round_robin"} if seed % 2 else raw["protocol"]
    plant = parse_plant(raw)
    dz = Designer(plant)
    try:
        pt = dz.run()
    except DesignError as exc:  # the paper's conditions themselves may refuse the plant
        assert str(exc)
        return
    for key in ("direct", "direct_max"):
        cert = getattr(pt, key)
        if cert is None:
            assert "theory.md" in pt.refusals[key] or "numerical" in pt.refusals[key]
        else:
            assert cert.lam_max <= 1e-9 * max(1.0, abs(cert.lam_max)) and cert.sigma <= 1 + 1e-6
