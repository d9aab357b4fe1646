"""Every inequality of the appendix, sampled on many random states (docs/theory.md A1-A10).

For each design (paper example, multinode example, three random certified
plants) and each inequality that a derived constant is meant to satisfy, both
sides are evaluated on seeded random states of the hybrid error system —
rebuilt independently in hybrid.py from the plant matrices and gains, not
from host_design.certificates.matrices — and the inequality must hold on every sample.
The largest observed ratio lhs/rhs is kept (docs/theory.md "Checked
numerically" lists it; ``python tests/host_design/test_appendix_bounds.py``
prints the table).

Block magnitudes are drawn log-uniformly over four decades and blocks are
zeroed at random, so the samples also probe the directions where one term
dominates; tau_s, sigma_f and the protocol counters are random too.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hybrid import Model

SAMPLES = 1500
RTOL = 1e-8

Check = tuple[float, float, float]  # lhs, rhs, scale of the terms (for rounding)


def _vec(rng: np.random.Generator, n: int) -> np.ndarray:
    if n == 0 or rng.random() < 0.15:
        return np.zeros(n)
    return rng.normal(size=n) * 10.0 ** rng.uniform(-3.0, 1.0)


def _sample(m: Model, rng: np.random.Generator) -> dict[str, Any]:
    xi = {
        "dx": _vec(rng, m.nx), "eys": _vec(rng, m.nys), "eus": _vec(rng, m.nu),
        "dy": _vec(rng, m.nz), "ef": _vec(rng, m.nyf), "v1h": _vec(rng, m.nys),
        "v2h": _vec(rng, m.nyf), "udot": _vec(rng, m.nu),
    }  # fmt: skip
    return {
        "xi": xi,
        "tau_s": float(rng.uniform(0.0, m.tau_M)),
        "sigma_f": float(rng.uniform(0.0, m.T_star)),
        "ks": int(rng.integers(0, 7)),
        "kf": int(rng.integers(0, 7)),
        "v1": _vec(rng, m.nys),
    }


def _n(*vs: np.ndarray) -> float:
    return float(np.linalg.norm(np.concatenate([np.atleast_1d(v) for v in vs])))


def checks(m: Model, smp: dict[str, Any], eps: float) -> dict[str, Check]:
    """(lhs, rhs, scale) of every inequality at one sample."""
    doc, ap = m.doc, m.ap
    ps, pf = doc["protocol"]["slow"], doc["protocol"]["fast"]
    mats, mt, lmi = doc["matrices"], doc["mati"], doc["lmi"]
    xi, ts, sf, ks, kf = smp["xi"], smp["tau_s"], smp["sigma_f"], smp["ks"], smp["kf"]
    dx, dy, ef = xi["dx"], xi["dy"], xi["ef"]
    es = np.concatenate([xi["eys"], xi["eus"]])
    zero_w = {**xi, "dy": np.zeros(m.nz), "ef": np.zeros(m.nyf)}
    nxs, nw = _n(dx, es), _n(dy, ef)
    nv1, nv2, nud = _n(xi["v1h"]), _n(xi["v2h"]), _n(xi["udot"])
    out: dict[str, Check] = {}

    # A1. Assumption UGES protocol: sandwich, jump, |dW/de| <= M (slow with the input block).
    ws, wf = m.W_s(ks, es), m.W_f(kf, ef)
    out["W_s >= a_W |e_s|"] = (ps["a_W"] * _n(es), ws, ws)
    out["W_s <= abar_W |e_s|"] = (ws, ps["abar_W"] * _n(es), ws)
    out["W_f <= abar_W |e_f|"] = (wf, pf["abar_W"] * _n(ef), wf)
    out["W_f >= a_W |e_f|"] = (pf["a_W"] * _n(ef), wf, wf)
    jumped, _j, nu = m.slow_jump(xi, ks, smp["v1"])
    es_plus = np.concatenate([jumped["eys"], jumped["eus"]])
    out["W_s jump <= lambda_s W_s"] = (m.W_s(ks + 1, es_plus), ps["lambda"] * ws, ws)
    jf = m.sender_f(kf, ef)
    ef_plus = ef.copy()
    ef_plus[m.fast[jf]] = 0.0
    out["W_f jump <= lambda_f W_f"] = (m.W_f(kf + 1, ef_plus), pf["lambda"] * wf, wf)
    out["|dW_s/de| <= M_s"] = (_n(m.gradW_s(ks, es)), ps["M"], ps["M"])
    out["|dW_f/de| <= M_f"] = (_n(m.gradW_f(kf, ef)), pf["M"], pf["M"])

    # A2. eqn: reduced system Ws dot and eqn: boundary-layer system Wf dot.
    f0 = m.flow(zero_w, eps)
    c1s = m.pl["C1s"]
    a_ws_v1 = ps["M"] * np.linalg.norm(c1s @ np.array(mats["A12r"]), 2)
    a_ws_v2 = ps["M"] * np.linalg.norm(c1s @ np.array(mats["A15r"]), 2)
    ahs, ahf = np.array(mats["AHs"]), np.array(mats["AHf"])
    des0 = np.concatenate([f0["eys"], f0["eus"]])
    lhs = float(m.gradW_s(ks, es) @ des0)
    rhs = mt["L_s"] * ws + _n(ahs @ dx) + a_ws_v1 * nv1 + a_ws_v2 * nv2 + ps["M"] * nud
    out["eqn: reduced system Ws dot"] = (lhs, rhs, abs(lhs) + rhs)
    full = m.flow(xi, eps)
    lhs = float(m.gradW_f(kf, ef) @ full["bl_ef"])
    rhs = mt["L_f"] * wf + _n(ahf @ dy)
    out["eqn: boundary-layer system Wf dot"] = (lhs, rhs, abs(lhs) + rhs)

    # A3/A5. eqn: reduced system Vs dot (Condition 2 + completion of squares 1), and the
    # boundary-layer analogue (Condition 1).
    P_s, P_f = m.P_s, m.P_f
    sig_vs = ap["a_Vs_v1"] * nv1**2 + ap["a_Vs_v2"] * nv2**2
    vsd = 2.0 * float(dx @ P_s @ f0["dx"])
    lhs = vsd + lmi["a_rho_s"] * (_n(dx) ** 2 + ws**2) + _n(ahs @ dx) ** 2
    rhs = m.gs**2 * ws**2 + sig_vs
    out["eqn: reduced system Vs dot"] = (lhs, rhs, abs(vsd) + abs(lhs) + rhs)
    vfd = 2.0 * float(dy @ P_f @ full["bl_dy"])
    lhs = vfd + lmi["a_rho_f"] * (_n(dy) ** 2 + wf**2) + _n(ahf @ dy) ** 2
    rhs = m.gf**2 * wf**2
    out["Vf dot (eqn: LMI BL)"] = (lhs, rhs, abs(vfd) + abs(lhs) + rhs)

    # A5. U_s, U_f sandwiches; eqn: U_s dot; U_s, U_f at their own jumps.
    us, uf = m.U_s(xi, ts, ks), m.U_f(xi, sf, kf)
    out["U_s >= a_Us |xi_s|^2"] = (ap["a_Us"] * nxs**2, us, us)
    out["U_s <= abar_Us |xi_s|^2"] = (us, ap["abar_Us"] * nxs**2, us)
    out["U_f >= a_Uf |w|^2"] = (ap["a_Uf"] * nw**2, uf, uf)
    out["U_f <= abar_Uf |w|^2"] = (uf, ap["abar_Uf"] * nw**2, uf)
    coef = ((a_ws_v1**2, ap["eta_s1"]), (a_ws_v2**2, ap["eta_s2"]), (ps["M"] ** 2, ap["eta_s3"]))
    sig_s = sum(c / e * x**2 for (c, e), x in zip(coef, (nv1, nv2, nud), strict=True)) + sig_vs
    dus = m.dU_s(xi, f0, ts, ks)
    out["eqn: U_s dot"] = (dus + ap["a_s"] * nxs**2, sig_s, abs(dus) + sig_s + ap["a_s"] * nxs**2)
    us_plus = m.U_s(jumped, 0.0, ks + 1) - float(jumped["dx"] @ P_s @ jumped["dx"])
    out["U_s at slow jumps"] = (us_plus, us - float(dx @ P_s @ dx), us)
    duf = m.dU_f(xi, full["bl_dy"], full["bl_ef"], sf, kf, 1.0)
    out["U_f dot (boundary layer)"] = (ap["a_f"] * nw**2, -duf, abs(duf) + ap["a_f"] * nw**2)
    uf_plus = m.U_f({**xi, "ef": ef_plus}, 0.0, kf + 1)
    out["U_f at fast jumps"] = (uf_plus, uf, uf)

    # A6. b1.
    # dU_s is linear in the derivative apart from the phi-dot term, which the difference
    # of the two vector fields does not contain: subtract it.
    dfull_s = {k: full[k] - f0[k] for k in ("dx", "eys", "eus")}
    phi = float(m.phi_s(ts)[0])
    dphi = float(m.dphi_s(0.0, np.array([phi]))[0])
    lhs = m.dU_s(xi, dfull_s, ts, ks) - m.gs * dphi * ws**2
    rhs = ap["b1"] * nxs * nw
    # rounding scale: the two evaluations whose difference lhs is
    b1_scale = abs(m.dU_s(xi, full, ts, ks)) + abs(dus) + abs(lhs) + rhs
    out["b1"] = (lhs, rhs, b1_scale)

    # A7. b2, b3, a_Delta: (1/eps)(F_xif(eps) - F_xif(0)) against U_f.
    pert = m.dU_f(xi, full["pert_dy"], full["pert_ef"], sf, kf, 0.0)
    delta = ap["a_Delta1"] * nv1**2 + ap["a_Delta2"] * nv2**2 + ap["a_Delta3"] * nud**2
    rhs = ap["b2"] * nxs * nw + ap["b3"] * nw**2 + delta
    out["b2, b3, a_Delta"] = (pert, rhs, abs(pert) + rhs)
    rhs0 = ap["b2"] * nxs * nw + ap["b3_0"] * nw**2
    if nv1 == nv2 == nud == 0.0:  # without inputs the theta budget is not needed
        out["b2, b3_0 (no noise, no udot)"] = (pert, rhs0, abs(pert) + rhs0)

    # A8. lambda1..lambda5 (eqn: Vf at slow jumps - Observer), nu = v1hat - v1hat+.
    vf, vf_plus = float(dy @ P_f @ dy), float(jumped["dy"] @ P_f @ jumped["dy"])
    nnu, rv = _n(nu), math.sqrt(vf)
    rhs = (ap["lambda1"] * ws**2 + ap["lambda2"] * ws * rv + ap["lambda3"] * nnu**2
           + ap["lambda4"] * rv * nnu + ap["lambda5"] * ws * nnu)  # fmt: skip
    out["eqn: Vf at slow jumps - Observer"] = (vf_plus - vf, rhs, vf + vf_plus + rhs)

    # A9. U = U_s + d U_f: slow jumps, flow at eps, sandwich.
    d = ap["d"]
    u = us + d * uf
    u_plus = m.U_s(jumped, 0.0, ks + 1) + d * m.U_f(jumped, sf, kf)
    out["U+ <= a_d U + a_v |nu|^2"] = (u_plus, ap["a_d"] * u + ap["a_v"] * nnu**2, u + u_plus)
    du = m.dU_s(xi, full, ts, ks) + d * m.dU_f(xi, full["dy"], full["ef"], sf, kf, 1.0 / eps)
    gam = sig_s + d * delta
    scale = abs(du) + abs(m.dU_f(xi, full["dy"], full["ef"], sf, kf, 1.0 / eps)) * d + gam + u
    out["dU/dt <= -mu U + Gamma (eps = eps*)"] = (du + ap["mu"] * u, gam, scale)
    # and for a smaller epsilon (the bound is claimed for all eps in (0, eps*])
    e10 = eps / 10.0
    f10 = m.flow(xi, e10)
    du10 = m.dU_s(xi, f10, ts, ks) + d * m.dU_f(xi, f10["dy"], f10["ef"], sf, kf, 1.0 / e10)
    scale10 = abs(du10) + abs(m.dU_f(xi, f10["dy"], f10["ef"], sf, kf, 1.0 / e10)) * d + gam + u
    out["dU/dt <= -mu U + Gamma (eps = eps*/10)"] = (du10 + ap["mu"] * u, gam, scale10)
    nxi = _n(dx, es, dy, ef)
    out["U >= a_U |xi|_E^2"] = (ap["a_U"] * nxi**2, u, u)
    out["U <= abar_U |xi|_E^2"] = (u, ap["abar_U"] * nxi**2, u)
    return out


def run_checks(doc: dict[str, Any], seed: int, samples: int = SAMPLES) -> dict[str, dict]:
    """Evaluate every check on ``samples`` random states; worst ratio and violation."""
    m = Model(doc)
    rng = np.random.default_rng(seed)
    eps = doc["mati"]["eps_star"]
    res: dict[str, dict] = {}
    kmat = 1.0 + max(np.linalg.norm(v, 2) for v in [*m.pl.values(), *m.g.values()])
    kmat *= 1.0 + np.linalg.norm(m.P_s, 2) + np.linalg.norm(m.P_f, 2) + m.gs + m.gf
    for _ in range(samples):
        smp = _sample(m, rng)
        # rounding floor: the error coordinates are formed by cancellation (delta_y =
        # delta_z - H-bar), so a check whose sides vanish can see ~1e-16 of the state
        floor = 1e-11 * kmat * (1.0 + _n(*smp["xi"].values(), smp["v1"])) ** 2
        for name, (lhs, rhs, scale) in checks(m, smp, eps).items():
            r = res.setdefault(name, {"ratio": -math.inf, "excess": -math.inf, "n": 0})
            r["n"] += 1
            if rhs > 0.0:
                r["ratio"] = max(r["ratio"], lhs / rhs)
            r["excess"] = max(r["excess"], (lhs - rhs) / max(scale, floor))
    return res


def _assert_all_hold(res: dict[str, dict]) -> None:
    bad = {k: v for k, v in res.items() if v["excess"] > RTOL}
    assert not bad, f"violated: {bad}"


@pytest.mark.slow
def test_paper_example_constants(paper):
    res = run_checks(paper["doc"], seed=1)
    _assert_all_hold(res)
    # the slow-jump constants are active here (L2s != 0): the inequality is exercised
    assert res["eqn: Vf at slow jumps - Observer"]["ratio"] > 0.05


def test_multinode_constants(multinode):
    res = run_checks(multinode["doc"], seed=2)
    _assert_all_hold(res)
    # round robin: the jump bound of W_s is attained when only one node has an error
    assert res["W_s jump <= lambda_s W_s"]["ratio"] > 0.5


@pytest.mark.parametrize("name", ["rand1c", "rand5", "rand0n"])
def test_random_certified_plant_constants(random_designs, name):
    doc = random_designs[name]
    # the plant's epsilon = 1e-3 is below the paper's chain eps*
    assert doc["certificates"]["paper_chain"]["certified"]
    _assert_all_hold(run_checks(doc, seed=3))


def test_the_checks_can_fail(multinode):
    """A constant lowered below the largest observed ratio is caught on the same samples
    (the sampled inequalities are evaluated, not vacuous)."""
    doc = multinode["doc"]
    good = run_checks(doc, seed=4, samples=200)
    for key, check in (("b1", "b1"), ("a_d", "U+ <= a_d U + a_v |nu|^2"),
                       ("abar_Us", "U_s <= abar_Us |xi_s|^2")):  # fmt: skip
        factor = 0.9 * good[check]["ratio"]
        bad = {**doc, "appendix": {**doc["appendix"], key: factor * doc["appendix"][key]}}
        assert run_checks(bad, seed=4, samples=200)[check]["excess"] > RTOL, key


def test_coupled_random_plant_exercises_slow_jump_constants(random_designs):
    res = run_checks(random_designs["rand1c"], seed=5, samples=300)
    assert res["eqn: Vf at slow jumps - Observer"]["ratio"] > 0.05
    assert res["U+ <= a_d U + a_v |nu|^2"]["ratio"] > 0.5


if __name__ == "__main__":  # print the table of largest ratios
    import tempfile

    from hybrid import design_doc, random_plant_doc

    root = Path(__file__).resolve().parents[2]
    import tomllib

    docs = {}
    for ex in ("paper", "multinode"):
        raw = tomllib.loads((root / f"host_design/examples/{ex}.toml").read_text())
        docs[ex] = design_doc(raw, Path(tempfile.mkdtemp()))
    for name, args in (("rand1c", (1, True, False)), ("rand5", (5, False, False)),
                       ("rand0n", (0, False, True))):  # fmt: skip
        docs[name] = design_doc(random_plant_doc(*args), Path(tempfile.mkdtemp()))
    table = {n: run_checks(d, seed=1, samples=2000) for n, d in docs.items()}
    names = list(next(iter(table.values())))
    print("| inequality | " + " | ".join(table) + " |")
    print("|---|" + "---|" * len(table))
    for k in names:
        cells = []
        for n in table:
            r = table[n].get(k)
            cells.append("—" if r is None or r["ratio"] == -math.inf else f"{r['ratio']:.3g}")
        print(f"| {k} | " + " | ".join(cells) + " |")


@pytest.mark.slow
def test_larger_plant_with_coupling_constants(tmp_path):
    """n_x = n_z = 4, nodes of two rows (round robin slow, try-once-discard fast), B2 and
    L2s nonzero so that every constant is active."""
    from hybrid import design_doc

    from host_design.bench import random_plant

    raw = random_plant(4, 7)
    rng = np.random.default_rng(1)
    raw["B2"] = [[float(v)] for v in 0.1 * rng.standard_normal(4)]
    raw["gains"]["L2s"] = [[float(v) for v in r] for r in 0.01 * rng.standard_normal((4, 4))]
    doc = design_doc(raw, tmp_path)
    assert doc["appendix"]["lambda1"] > 0.0 and doc["protocol"]["slow"]["kind"] == "round_robin"
    res = run_checks(doc, seed=6, samples=600)
    _assert_all_hold(res)
    assert res["eqn: Vf at slow jumps - Observer"]["ratio"] > 0.5
