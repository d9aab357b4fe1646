"""Trying to falsify `Theorem H - Observer` on certified designs.

Independent simulations (tests/host_design/hybrid.py: plant, network and
observer in physical coordinates, exact flow by matrix exponentials) of
seeded random certified plants, the multinode example and random 2 + 2 node
plants (round robin / try-once-discard), at epsilon = eps* and eps*/3, with

* timing at the MATI (every fast interval tau_mati_f, every slow interval as
  close to tau_mati_s as the fast grid allows) or random in [MIATI, MATI];
* bounded noise at the vertices of the box, with random signs (largest |nu|);
* a ramp plus a sinusoid on the input (|udot| largest at t = 0, so the sup over
  [0, t] is exact).

Asserted at every recorded instant (before and after every transmission and
midway through every interval): |xi(t)|_E <= the DISS right-hand side, both
forms of design.json `diss`. Much sharper, and also asserted: along the same
trajectories the composite Lyapunov function U = U_s + d U_f obeys the
comparison system of docs/theory.md A9/A10 piece by piece — flow
U(t1) <= e^{-mu dt} U(t0) + Gamma (1 - e^{-mu dt})/mu, slow jumps
U+ <= a_d U + a_v |nu|^2, fast jumps U+ <= U. And the certified timing:
tau_mati_s < T(L_s, gamma_s, lambda_s) and T* <= T(L_f, gamma_f, lambda_f*),
with T recomputed by quadrature of its ODE, and the realised intervals.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hybrid import Model, Scenario, design_doc, diss_rhs, random_plant_doc, simulate
from scipy.integrate import quad


def T_quad(L: float, gamma: float, lam: float) -> float:
    """T(L, gamma, lambda): time for phi' = -2 L phi - gamma (phi^2 + 1) to fall from
    1/lambda to lambda (the function of `eqn: function T - Observer`), by quadrature."""
    upper = math.inf if lam == 0.0 else 1.0 / lam
    val, _ = quad(lambda p: 1.0 / (2.0 * L * p + gamma * (p * p + 1.0)), lam, upper,
                  epsabs=1e-13, epsrel=1e-11, limit=400)  # fmt: skip
    return float(val)


@pytest.fixture(scope="module")
def designs(random_designs, multinode, tmp_path_factory) -> dict[str, dict[str, Any]]:
    out = dict(random_designs)
    out["multinode"] = multinode["doc"]
    raw = random_plant_doc(4, False, True)
    out[raw["name"]] = design_doc(raw, tmp_path_factory.mktemp(raw["name"]))
    return out


CASES = [
    # design, eps / eps*, timing, v1, v2, ramp, amp, omega, t_end
    ("rand1c", 1.0, "mati", 0.02, 0.02, 0.3, 0.2, 3.0, 2.0),
    ("rand1c", 1.0 / 3.0, "random", 0.05, 0.01, 1.0, 0.0, 0.0, 1.5),
    ("rand5", 1.0, "random", 0.01, 0.03, 0.0, 0.5, 4.0, 0.5),
    ("rand0n", 1.0, "mati", 0.02, 0.02, 0.5, 0.1, 6.0, 0.8),
    ("rand4n", 1.0, "random", 0.03, 0.0, 0.2, 0.3, 2.0, 0.8),
    ("multinode", 1.0, "random", 0.04, 0.02, 1.0, 0.5, 2.0, 1.5),
    ("multinode", 1.0 / 3.0, "mati", 0.0, 0.0, 0.0, 0.0, 0.0, 1.0),
]


def _gamma(m: Model, rec: dict[str, Any], udot: float) -> float:
    """Gamma = sigma_s + d Delta of docs/theory.md A9 at the held noise of a record."""
    ap, ps = m.ap, m.doc["protocol"]["slow"]
    c1s, mats = m.pl["C1s"], m.doc["matrices"]
    a1 = ps["M"] * np.linalg.norm(c1s @ np.array(mats["A12r"]), 2)
    a2 = ps["M"] * np.linalg.norm(c1s @ np.array(mats["A15r"]), 2)
    n1, n2 = float(np.linalg.norm(rec["xi"]["v1h"])), float(np.linalg.norm(rec["xi"]["v2h"]))
    sig = (a1**2 / ap["eta_s1"] * n1**2 + a2**2 / ap["eta_s2"] * n2**2
           + ps["M"] ** 2 / ap["eta_s3"] * udot**2 + ap["a_Vs_v1"] * n1**2
           + ap["a_Vs_v2"] * n2**2)  # fmt: skip
    delta = ap["a_Delta1"] * n1**2 + ap["a_Delta2"] * n2**2 + ap["a_Delta3"] * udot**2
    return sig + ap["d"] * delta


def _U(m: Model, rec: dict[str, Any]) -> float:
    return m.U_s(rec["xi"], rec["tau_s"], rec["ks"]) + m.ap["d"] * m.U_f(
        rec["xi"], rec["sigma_f"], rec["kf"]
    )


def lyapunov_excess(m: Model, run: dict[str, Any], udot: float) -> dict[str, float]:
    """Largest relative excess of each piece of the comparison argument along a run."""
    ap, mu = m.ap, m.ap["mu"]
    tr = run["trace"]
    worst = {"flow": -math.inf, "slow jump": -math.inf, "fast jump": -math.inf}
    us = [_U(m, r) for r in tr]
    for i in range(1, len(tr)):
        a, b = tr[i - 1], tr[i]
        if b["event"] == "slow":
            bound = ap["a_d"] * us[i - 1] + ap["a_v"] * float(np.linalg.norm(b["nu"])) ** 2
            key = "slow jump"
        elif b["event"] == "fast":
            bound, key = us[i - 1], "fast jump"
        else:
            dt = b["t"] - a["t"]
            g = _gamma(m, a, udot)
            bound = math.exp(-mu * dt) * us[i - 1] + g * (-math.expm1(-mu * dt)) / mu
            key = "flow"
        worst[key] = max(worst[key], (us[i] - bound) / max(bound, 1e-300))
    return worst


@pytest.mark.parametrize("case", CASES, ids=[f"{c[0]}-{c[2]}-{i}" for i, c in enumerate(CASES)])
def test_certified_design_keeps_its_bound(designs, case):
    name, frac, timing, v1, v2, ramp, amp, omega, t_end = case
    doc = designs[name]
    assert not doc["certificates"]["paper_chain"]["assumes_v2_zero"]
    m = Model(doc)
    eps = frac * doc["mati"]["eps_star"]
    sc = Scenario(eps, t_end, timing, v1, v2, ramp, amp, omega, seed=len(name) + int(10 * frac))
    rng = np.random.default_rng(sc.seed)
    x0, z0 = rng.uniform(-1.0, 1.0, m.nx), rng.uniform(-1.0, 1.0, m.nz)
    run = simulate(m, sc, x0, z0)
    # the realised timing is the certified one
    tr = run["trace"]
    slow_t = [0.0] + [r["t"] for r in tr if r["event"] == "slow"]
    fast_t = [0.0] + [r["t"] for r in tr if r["event"] == "fast"]
    ds, df = np.diff(slow_t[1:]), np.diff(fast_t)
    assert len(ds) >= 5 and np.all(ds <= m.tau_M + 1e-12) and np.all(ds >= m.tau_m - 1e-12)
    assert np.max(df) <= eps * m.T_star * (1 + 1e-12)
    # the DISS bound, both forms, at every recorded instant
    for sharp in (False, True):
        ratio = run["xi"] / diss_rhs(doc, run, sharp)
        assert np.all(ratio <= 1.0), f"max ratio {ratio.max()}"
    # the converging part is real: the error shrinks
    assert run["xi"][-1] < run["xi"][0]
    # and the Lyapunov argument itself holds piece by piece
    worst = lyapunov_excess(m, run, abs(ramp) + abs(amp * omega))
    assert all(v <= 1e-9 for v in worst.values()), worst


@pytest.mark.parametrize("name", ["rand1c", "rand5", "rand0n", "rand4n", "multinode"])
def test_certified_timing(designs, name):
    doc = designs[name]
    mt, lmi, ps = doc["mati"], doc["lmi"], doc["protocol"]["slow"]
    t_s = T_quad(mt["L_s"], lmi["gamma_s"], ps["lambda"])
    assert doc["timing"]["tau_mati_s"] < t_s
    assert mt["T_s"] == pytest.approx(t_s, rel=1e-8)
    t_f = T_quad(mt["L_f"], lmi["gamma_f"], mt["lambda_f_star"])
    assert mt["T_star"] <= t_f * (1 + 1e-9)
    assert mt["lambda_f_star"] >= doc["protocol"]["fast"]["lambda"]
    assert mt["lambda_s_star"] > ps["lambda"]
    assert doc["timing"]["tau_mati_f"] == pytest.approx(doc["plant"]["epsilon"] * mt["T_star"])
    assert doc["mati"]["eps_star"] > 0.0


def test_a_wrong_constant_is_falsified(designs):
    """The trajectory check is not vacuous: a decay rate mu ten times the certified one
    is contradicted by the simulated flow of U (the certified mu holds, above)."""
    doc = designs["rand1c"]
    ap = doc["appendix"]
    bad = {**doc, "appendix": {**ap, "mu": 10.0 * ap["mu"]}}
    m = Model(bad)
    sc = Scenario(doc["mati"]["eps_star"], 1.0, "mati", 0.0, 0.0, 0.0, 0.0, 0.0, seed=3)
    run = simulate(m, sc, np.full(m.nx, 0.8), np.full(m.nz, -0.5))
    assert lyapunov_excess(m, run, 0.0)["flow"] > 1e-3
    good = Model(doc)
    assert lyapunov_excess(good, simulate(good, sc, np.full(m.nx, 0.8), np.full(m.nz, -0.5)),
                           0.0)["flow"] < 0.0  # fmt: skip


def _g(doc: dict[str, Any]) -> tuple[float, float, float]:
    """g1, g2, g3 of docs/theory.md A10 from the appendix constants."""
    ap, ps = doc["appendix"], doc["protocol"]["slow"]
    c1s, mats = np.array(doc["plant"]["C1s"]), doc["matrices"]
    a1 = ps["M"] * np.linalg.norm(c1s @ np.array(mats["A12r"]), 2)
    a2 = ps["M"] * np.linalg.norm(c1s @ np.array(mats["A15r"]), 2)
    d = ap["d"]
    g1 = a1**2 / ap["eta_s1"] + ap["a_Vs_v1"] + d * ap["a_Delta1"]
    g2 = a2**2 / ap["eta_s2"] + ap["a_Vs_v2"] + d * ap["a_Delta2"]
    g3 = ps["M"] ** 2 / ap["eta_s3"] + d * ap["a_Delta3"]
    return g1, g2, g3


@pytest.mark.parametrize("name", ["rand1c", "rand5", "rand0n", "multinode", "paper"])
@pytest.mark.parametrize("inputs", [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.3, 0.5, 2.0)])
def test_comparison_system_gives_the_diss_constants(designs, paper, name, inputs):
    """docs/theory.md A10: the worst comparison system (slow jumps exactly tau_miati_s
    apart, y(0) = abar_U |xi0|^2, G and N at their sups) stays below the DISS bound, in
    both forms; k, rate and the gammas therefore follow from the appendix constants."""
    doc = paper["doc"] if name == "paper" else designs[name]
    ap, d = doc["appendix"], doc["certificates"]["paper_chain"]
    v1, v2, ud = inputs
    g1, g2, g3 = _g(doc)
    G, N = g1 * v1**2 + g2 * v2**2 + g3 * ud**2, 4.0 * v1**2
    mu, a_d, a_v, tau_m = ap["mu"], ap["a_d"], ap["a_v"], doc["timing"]["tau_miati_s"]
    xi0 = 1.0
    y = ap["abar_U"] * xi0**2
    horizon = 8.0 / ap["r_U"]
    steps = int(min(horizon / tau_m, 200_000))
    ts = np.arange(1, steps + 1) * tau_m
    decay = math.exp(-mu * tau_m)
    # exact flow over one interval, then the jump: post_i = A post_{i-1} + b (affine)
    A, b = a_d * decay, a_d * G * (1.0 - decay) / mu + a_v * N
    powers = A ** np.arange(1, steps + 1)
    geo = np.arange(1, steps + 1, dtype=float) if A == 1.0 else (1.0 - powers) / (1.0 - A)
    post = powers * y + b * geo
    pre = (post - a_v * N) / a_d
    for sharp in (False, True):
        k, r = (d["k_sharp"], d["rate_sharp"]) if sharp else (d["k"], d["rate"])
        bound = k * xi0 * np.exp(-r * ts) + d["gamma_v1"] * v1 + d["gamma_v2"] * v2
        bound = bound + d["gamma_udot"] * ud
        assert np.all(np.sqrt(post / ap["a_U"]) <= bound * (1 + 1e-9))
        assert np.all(np.sqrt(pre / ap["a_U"]) <= bound * (1 + 1e-9))
    # the gammas are not vacuous: the ultimate level of the comparison system is a fair
    # fraction of gamma-terms (the bound is the sum of square roots of the parts)
    if G > 0.0:
        level = math.sqrt(post[-1] / ap["a_U"])
        total = d["gamma_v1"] * v1 + d["gamma_v2"] * v2 + d["gamma_udot"] * ud
        assert 0.05 * total < level <= total


# ---- the direct certificate (docs/theory.md A18) ---------------------------------------------


@pytest.fixture(scope="module")
def direct_cases(paper, multinode, random_cases) -> dict[str, dict[str, Any]]:
    return {"paper": paper, "multinode": multinode, "rand0n": random_cases["rand0n"]}


def _attack(case: dict[str, Any], cert: Any, steps: int = 150) -> Any:
    from host_design.analysis.falsify import falsify
    from host_design.certificates.plain import plain_system

    s = plain_system(case["plant"], case["point"].gains)
    return falsify(s, cert, case["designer"].ps, case["designer"].pf, seed=1, steps=steps)


@pytest.mark.parametrize("name", ["paper", "multinode", "rand0n"])
@pytest.mark.parametrize("which", ["direct", "direct_max"])
def test_no_sequence_inside_the_certified_box_breaks_the_direct_certificate(
    direct_cases, name, which
):
    """Random, adversarial (greedy on U and on |x|) and periodic sequences inside the box:
    U never decays slower than certified, never grows at a transmission, and no periodic
    schedule in the box grows faster than e^{-rate_U t / 2}."""
    case = direct_cases[name]
    cert = getattr(case["point"], which)
    res = _attack(case, cert)
    assert res.holds, res
    assert res.steps >= 1000


def test_the_falsification_catches_wrong_constants(direct_cases):
    """Mutation test: a certified rate twenty times too large is contradicted by a periodic
    schedule inside the box, and a slow or fast MATI ten times too large by the clock of U
    (phi leaves [lambda*, 1/lambda*], U stops decreasing) along the sequences."""
    import dataclasses

    case = direct_cases["paper"]
    cert = case["point"].direct
    assert _attack(case, dataclasses.replace(cert, rate_U=20.0 * cert.rate_U)).growth_margin > 0
    for field in ("tau_mati_s", "tau_mati_f"):
        bad = dataclasses.replace(cert, **{field: 10.0 * getattr(cert, field)})
        res = _attack(case, bad)
        assert not res.holds and max(res.flow_excess, res.jump_excess) > 1e-3, (field, res)
    mcase = direct_cases["multinode"]
    mbad = dataclasses.replace(mcase["point"].direct_max,
                               tau_mati_s=10.0 * mcase["point"].direct_max.tau_mati_s)  # fmt: skip
    # ten times the slow MATI is beyond the true periodic limit of this plant: divergence
    assert _attack(mcase, mbad).growth_margin > 0
