"""The certified DISS bound (`eqn: DISS`) along simulated hybrid trajectories.

An independent simulation of plant (`eqn: plant`), network and observer
(`eqn: observer`, held values reset per node as in `eqn: Update rules -
Observer`) for the multi-node example, whose epsilon is certified: round
robin on the slow nodes (the input sent with each slow packet), try-once-
discard on the fast nodes, fast packets every tau_mati_f and slow packets
midway between two fast ones, as late as tau_mati_s allows (the jump sets of
the hybrid model with a = 1/2). |xi|_E is computed in the paper's coordinates
(delta_x, e_s, delta_y, e_f) and checked against
k |xi(0)| exp(-rate t) + gamma_v1 ||v1|| + gamma_v2 ||v2|| + gamma_udot ||udot||.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm


def simulate(case, eps, udot, v1amp, v2amp, t_end=3.0, x0=(0.5, -0.3, 0.2), z0=(0.1, 0.2, -0.1)):
    doc = case["doc"]
    pl = {k: np.array(v) for k, v in doc["plant"].items() if k != "epsilon"}
    g = {k: np.array(doc["gains"][k]) for k in ("L1s", "L1f", "L2s", "L2f")}
    co = {k: np.array(v) for k, v in doc["coords"].items()}
    nx, nz = pl["A11"].shape[0], pl["A22"].shape[0]
    nys, nyf = pl["C1s"].shape[0], pl["C2f"].shape[0]
    c1s, c2s, c2f = pl["C1s"], pl["C2s"], pl["C2f"]
    nodes = doc["nodes"]
    slow = [n for n in nodes if n["channel"] == "slow"]
    fast = [n for n in nodes if n["channel"] == "fast"]
    tau_s = doc["timing"]["tau_mati_s"]
    tau_f = eps * doc["mati"]["T_star"]
    # state: x_p, z_p, u, x_o, z_o, w, 1 with the held observer forcing w constant in
    # flow (it only jumps), so one matrix exponential per interval length serves all
    n = 3 * (nx + nz) + 2
    ip, iz, iu = slice(0, nx), slice(nx, nx + nz), nx + nz
    ox, oz = slice(nx + nz + 1, 2 * nx + nz + 1), slice(2 * nx + nz + 1, 2 * nx + 2 * nz + 1)
    base = np.zeros((n, n))
    base[ip, ip], base[ip, iz], base[ip, iu] = pl["A11"], pl["A12"], pl["B1"][:, 0]
    base[iz, ip], base[iz, iz] = pl["A21"] / eps, pl["A22"] / eps
    base[iz, iu] = pl["B2"][:, 0] / eps
    base[iu, -1] = udot
    base[ox, ox], base[ox, oz] = pl["A11"], pl["A12"]
    base[oz, ox], base[oz, oz] = pl["A21"] / eps, pl["A22"] / eps
    iw = slice(2 * (nx + nz) + 1, 3 * (nx + nz) + 1)
    base[ox.start : oz.stop, iw] = np.eye(nx + nz)
    s = np.zeros(n)
    s[ip], s[iz], s[-1] = x0, z0, 1.0
    held = {"ys": np.zeros(nys), "yos": np.zeros(nys), "yf": np.zeros(nyf),
            "yof": np.zeros(nyf), "u": np.zeros(1), "ps": np.zeros(nys),
            "pf": np.zeros(nyf), "v1": np.zeros(nys), "v2": np.zeros(nyf)}  # fmt: skip

    def v1(t: float) -> np.ndarray:
        return v1amp * np.sin(25 * t + np.arange(nys))

    def v2(t: float) -> np.ndarray:
        return v2amp * np.sin(50 * t + np.arange(nyf))

    def forcing() -> np.ndarray:
        rs, rf = held["ys"] - held["yos"], held["yf"] - held["yof"]
        wx = pl["B1"] @ held["u"] + g["L1s"] @ rs + g["L1f"] @ rf
        wz = (pl["B2"] @ held["u"] + g["L2s"] @ rs + g["L2f"] @ rf) / eps
        return np.concatenate([wx, wz])

    def xi() -> np.ndarray:
        xp, zp, u, xo, zo = s[ip], s[iz], s[iu], s[ox], s[oz]
        dx, dz = xo - xp, zo - zp
        eys = (held["ps"] - c1s @ xp) - (held["yos"] - c1s @ xo)
        eus = held["u"] - u
        ef = (held["pf"] - (c2s @ xp + c2f @ zp)) - (held["yof"] - (c2s @ xo + c2f @ zo))
        hbar = co["Hx"] @ dx + co["Hys"] @ (eys + held["v1"]) + co["Hv2"] @ held["v2"]
        hbar = hbar + co["Hus"] @ eus
        return np.concatenate([dx, eys, eus, dz - hbar, ef])

    cache: dict[float, np.ndarray] = {}

    def flow(dt: float) -> None:
        nonlocal s
        key = round(dt, 12)
        if key not in cache:
            cache[key] = expm(base * dt)
        s = cache[key] @ s

    def send(node, t: float) -> None:
        rows = slice(node["first"], node["first"] + node["count"])
        xp, zp, xo, zo = s[ip], s[iz], s[ox], s[oz]
        if node["channel"] == "slow":
            clean = c1s @ xp
            held["ps"][rows], held["v1"][rows] = clean[rows], v1(t)[rows]
            held["ys"][rows] = clean[rows] + v1(t)[rows]
            held["yos"][rows] = (c1s @ xo)[rows]
            held["u"][:] = s[iu]  # the input travels with every slow packet
        else:
            clean = c2s @ xp + c2f @ zp
            held["pf"][rows], held["v2"][rows] = clean[rows], v2(t)[rows]
            held["yf"][rows] = clean[rows] + v2(t)[rows]
            held["yof"][rows] = (c2s @ xo + c2f @ zo)[rows]

    out_t, out_xi, out_v1, out_v2 = [], [], [], []
    t, last_slow, rr = 0.0, 0.0, 0
    s[iw] = forcing()
    sup1 = sup2 = 0.0
    while t < t_end:
        out_t.append(t)
        out_xi.append(np.linalg.norm(xi()))
        sup1, sup2 = max(sup1, np.max(np.abs(v1(t)))), max(sup2, np.max(np.abs(v2(t))))
        out_v1.append(sup1)
        out_v2.append(sup2)
        # fast packet at t + tau_f; a slow one at the midpoint if the next midpoint is too late
        mid = t + 0.5 * tau_f
        if mid + tau_f - last_slow > tau_s:
            flow(0.5 * tau_f)
            t = mid
            send(slow[rr % len(slow)], t)
            rr += 1
            last_slow = t
            s[iw] = forcing()
            out_t.append(t)
            out_xi.append(np.linalg.norm(xi()))
            out_v1.append(sup1)
            out_v2.append(sup2)
            flow(0.5 * tau_f)
        else:
            flow(tau_f)
        t = t + (tau_f if t != mid else 0.5 * tau_f)
        errs = []
        for nd in fast:
            e = xi()[-nyf:][nd["first"] : nd["first"] + nd["count"]]
            errs.append(np.linalg.norm(e))
        send(fast[int(np.argmax(errs))], t)
        s[iw] = forcing()
    return np.array(out_t), np.array(out_xi), np.array(out_v1), np.array(out_v2)


def _bound(doc, t, xi0, sup1, sup2, udot, sharp=False):
    d = doc["certificates"]["paper_chain"]  # the DISS bound of the paper's chain (A10)
    k, r = (d["k_sharp"], d["rate_sharp"]) if sharp else (d["k"], d["rate"])
    return (
        k * xi0 * np.exp(-r * t)
        + d["gamma_v1"] * sup1
        + d["gamma_v2"] * sup2
        + (d["gamma_udot"] * abs(udot))
    )


@pytest.mark.parametrize("sharp", [False, True])
def test_noise_free_transient_within_bound(multinode, sharp):
    doc = multinode["doc"]
    assert doc["eps_certified"] is True
    t, xi, s1, s2 = simulate(multinode, doc["plant"]["epsilon"], 0.0, 0.0, 0.0)
    assert xi[0] > 0.3 and xi[-1] < 0.1 * xi[0]  # it converges
    assert np.all(xi <= _bound(doc, t, xi[0], s1, s2, 0.0, sharp))


def test_noise_and_input_rate_within_bound(multinode):
    doc = multinode["doc"]
    t, xi, s1, s2 = simulate(multinode, doc["plant"]["epsilon"], 1.0, 0.04, 0.02)
    assert np.all(xi <= _bound(doc, t, xi[0], s1, s2, 1.0, sharp=True))
    # the ultimate level responds to udot: larger with the ramp than without
    _, xi0, _, _ = simulate(multinode, doc["plant"]["epsilon"], 0.0, 0.04, 0.02)
    assert np.mean(xi[-200:]) > np.mean(xi0[-200:])


def test_bound_at_eps_star(multinode):
    doc = multinode["doc"]
    eps = doc["mati"]["eps_star"]
    t, xi, s1, s2 = simulate(multinode, eps, 0.5, 0.02, 0.02, t_end=2.0)
    assert np.all(xi <= _bound(doc, t, xi[0], s1, s2, 0.5, sharp=True))
