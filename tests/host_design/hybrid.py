"""An independent model of the paper's hybrid error system, for tests.

Everything here is rebuilt from the plant matrices and gains of a design.json
(never from host_design.certificates.matrices or host_design.certificates.appendix), so the
tests that use it check the design tool against the paper's definitions:

* error coordinates (section "Change of coordinates"): H-bar as the solution
  of g_delta_z(..., H-bar, e_f = 0) = 0, delta_y = delta_z - H-bar, and the
  flow of (delta_x, e_ys, e_us, delta_y, e_f) from `eqn: Functions`;
* the protocol Lyapunov functions W of `Assumption UGES protocol` (single,
  round robin with the input block served every slow transmission,
  try-once-discard);
* U_s = V_s + gamma_s phi_s(tau_s) W_s^2 and U_f = V_f + gamma_f phi_f W_f^2
  with phi_s, phi_f integrated numerically from `eqn: phi_s`;
* a simulation of plant, network and observer (`eqn: plant`,
  `eqn: observer`, `eqn: Update rules - Observer`) in the physical
  coordinates, with timing that respects `eqn: Stefan timer - Observer`.

It also generates small random plants (seeded) for the design tool.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from scipy.signal import place_poles


def _rows(m: np.ndarray) -> list[list[float]]:
    return [[float(v) for v in r] for r in np.atleast_2d(m)]


def random_plant_doc(seed: int, couple: bool, split: bool = False) -> dict[str, Any]:
    """A small random plant with pole-placed slow gains (a parsed-TOML dict).

    ``couple``: B2 and L2s nonzero, so slow transmissions move the quasi-steady
    state (lambda1..lambda5 > 0). ``split``: two slow outputs sent by two nodes
    (round robin) and two fast outputs by two nodes (try-once-discard).
    """
    rng = np.random.default_rng(seed)
    nx = 2 if split else int(rng.integers(1, 3))
    nz = 2 if split else int(rng.integers(1, 3))
    nys = 2 if split else (nx if nx > 1 and rng.random() < 0.5 else 1)
    nyf = 2 if split else 1
    a11 = rng.normal(0.0, 0.5, (nx, nx)) - 0.3 * np.eye(nx)
    a12 = rng.normal(0.0, 0.2, (nx, nz))
    a21 = rng.normal(0.0, 0.2, (nz, nx))
    a22 = -np.diag(rng.uniform(1.0, 3.0, nz)) + np.triu(rng.normal(0.0, 0.3, (nz, nz)), 1)
    b1 = rng.normal(0.0, 0.5, (nx, 1))
    b2 = rng.normal(0.0, 0.1, (nz, 1)) if couple else np.zeros((nz, 1))
    c1s = rng.normal(0.0, 1.0, (nys, nx))
    c2s = rng.normal(0.0, 0.1, (nyf, nx))
    c2f = rng.normal(0.0, 1.0, (nyf, nz))
    l1s = place_poles(a11.T, c1s.T, -np.linspace(0.8, 1.6, nx)).gain_matrix.T
    l1f = rng.normal(0.0, 0.05, (nx, nyf))
    l2s = rng.normal(0.0, 0.01, (nz, nys)) if couple else np.zeros((nz, nys))
    doc: dict[str, Any] = {
        "name": f"rand{seed}{'c' if couple else ''}{'n' if split else ''}",
        "epsilon": 1e-3,
        "A11": _rows(a11), "A12": _rows(a12), "A21": _rows(a21), "A22": _rows(a22),
        "B1": _rows(b1), "B2": _rows(b2), "C1s": _rows(c1s), "C2s": _rows(c2s),
        "C2f": _rows(c2f),
        "timing": {"tau_mati_s": 0.05, "tau_miati_s": 0.03, "a": 0.25}
        if not split
        else {"tau_mati_s": 0.02, "tau_miati_s": 0.01, "a": 0.25},
        "gains": {"mode": "given", "L1s": _rows(l1s), "L1f": _rows(l1f), "L2s": _rows(l2s),
                  "L2f": _rows(np.zeros((nz, nyf)))},
    }  # fmt: skip
    if split:
        doc["node"] = [
            {"name": "s0", "channel": "slow", "first": 0, "count": 1},
            {"name": "s1", "channel": "slow", "first": 1, "count": 1},
            {"name": "f0", "channel": "fast", "first": 0, "count": 1},
            {"name": "f1", "channel": "fast", "first": 1, "count": 1},
            {"name": "u", "channel": "input", "first": 0, "count": 1},
        ]
        doc["protocol"] = {"slow": "round_robin", "fast": "tod"}
    return doc


def design_doc(doc: dict[str, Any], out: Path) -> dict[str, Any]:
    """Run the design tool on a plant dict; return the parsed design.json."""
    from host_design import Plant, design

    design(Plant.from_dict(doc)).write(out)
    return json.loads((out / "design.json").read_text())


def _phi(L: float, gamma: float, eta: float, lam: float, t_end: float):
    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        return -2.0 * L * y - gamma * ((1.0 + eta) * y * y + 1.0)

    sol = solve_ivp(rhs, (0.0, t_end), [1.0 / lam], rtol=1e-12, atol=1e-14, dense_output=True)
    return sol.sol, rhs


@dataclass
class Node:
    channel: str
    rows: slice


class Model:
    """The hybrid error system of one design.json, rebuilt from its plant and gains."""

    def __init__(self, doc: dict[str, Any]) -> None:
        self.doc = doc
        pl = {k: np.array(v, dtype=float) for k, v in doc["plant"].items() if k != "epsilon"}
        g = {k: np.array(doc["gains"][k], dtype=float) for k in ("L1s", "L1f", "L2s", "L2f")}
        self.pl, self.g = pl, g
        self.nx, self.nz = pl["A11"].shape[0], pl["A22"].shape[0]
        self.nys, self.nyf, self.nu = pl["C1s"].shape[0], pl["C2f"].shape[0], pl["B1"].shape[1]
        self.slow = [slice(n["first"], n["first"] + n["count"]) for n in doc["nodes"]
                     if n["channel"] == "slow"]  # fmt: skip
        self.fast = [slice(n["first"], n["first"] + n["count"]) for n in doc["nodes"]
                     if n["channel"] == "fast"]  # fmt: skip
        self.kind_s = doc["protocol"]["slow"]["kind"]
        self.kind_f = doc["protocol"]["fast"]["kind"]
        lmi, mt, ap = doc["lmi"], doc["mati"], doc["appendix"]
        self.P_s, self.P_f = np.array(lmi["P_s"]), np.array(lmi["P_f"])
        self.gs, self.gf = lmi["gamma_s"], lmi["gamma_f"]
        self.ap = ap
        self.tau_M, self.tau_m = doc["timing"]["tau_mati_s"], doc["timing"]["tau_miati_s"]
        self.T_star = mt["T_star"]
        self.lam_s, self.lam_f = mt["lambda_s_star"], mt["lambda_f_star"]
        self.phi_s, self.dphi_s = _phi(mt["L_s"], self.gs, mt["eta_s"], self.lam_s, self.tau_M)
        self.phi_f, self.dphi_f = _phi(mt["L_f"], self.gf, 0.0, self.lam_f, self.T_star)
        a = pl
        self.F = a["A22"] - g["L2f"] @ a["C2f"]  # A11^f
        self.Gx = a["A21"] - g["L2s"] @ a["C1s"] - g["L2f"] @ a["C2s"]
        self.Fx = a["A11"] - g["L1s"] @ a["C1s"] - g["L1f"] @ a["C2s"]

    # ---- protocol Lyapunov functions (Assumption UGES protocol) -------------
    def _blocks(self, e: np.ndarray, nodes: list[slice]) -> list[np.ndarray]:
        return [e[s] for s in nodes]

    def _r(self, kappa: int, ell: int) -> np.ndarray:
        return np.array([((i - kappa) % ell) + 1 for i in range(ell)], dtype=float)

    def weights_s(self, kappa: int) -> np.ndarray:
        """Diagonal of R with W_s^2 = e_s^T R e_s."""
        w = np.ones(self.nys + self.nu)
        if self.kind_s == "round_robin":
            r = self._r(kappa, len(self.slow))
            for i, s in enumerate(self.slow):
                w[s] = r[i]
        return w

    def weights_f(self, kappa: int) -> np.ndarray:
        w = np.ones(self.nyf)
        if self.kind_f == "round_robin":
            r = self._r(kappa, len(self.fast))
            for i, s in enumerate(self.fast):
                w[s] = r[i]
        return w

    def W_s(self, kappa: int, es: np.ndarray) -> float:
        return math.sqrt(float(es @ (self.weights_s(kappa) * es)))

    def W_f(self, kappa: int, ef: np.ndarray) -> float:
        return math.sqrt(float(ef @ (self.weights_f(kappa) * ef)))

    def gradW_s(self, kappa: int, es: np.ndarray) -> np.ndarray:
        w = self.W_s(kappa, es)
        return self.weights_s(kappa) * es / w if w > 0 else np.zeros_like(es)

    def gradW_f(self, kappa: int, ef: np.ndarray) -> np.ndarray:
        w = self.W_f(kappa, ef)
        return self.weights_f(kappa) * ef / w if w > 0 else np.zeros_like(ef)

    def sender_s(self, kappa: int, eys: np.ndarray) -> int:
        if self.kind_s == "tod":
            return int(np.argmax([np.linalg.norm(eys[s]) for s in self.slow]))
        return kappa % len(self.slow)

    def sender_f(self, kappa: int, ef: np.ndarray) -> int:
        if self.kind_f == "tod":
            return int(np.argmax([np.linalg.norm(ef[s]) for s in self.fast]))
        return kappa % len(self.fast)

    # ---- error coordinates (eqn: Functions) ----------------------------------
    def hbar(self, dx, eys, eus, v1h, v2h) -> np.ndarray:
        """Quasi-steady state: the delta_z with g_delta_z(..., delta_z, e_f = 0) = 0."""
        g, p = self.g, self.pl
        rhs = self.Gx @ dx + g["L2s"] @ (eys + v1h) + g["L2f"] @ v2h + p["B2"] @ eus
        return -np.linalg.solve(self.F, rhs)

    def flow(self, xi: dict[str, np.ndarray], eps: float) -> dict[str, np.ndarray]:
        """d/dt of (dx, eys, eus, dy, ef), and the boundary-layer (bl_) and
        O(1) perturbation (pert_) parts of the fast rows: d/dt = bl/eps + pert."""
        g, p = self.g, self.pl
        dx, eys, eus, dy, ef = xi["dx"], xi["eys"], xi["eus"], xi["dy"], xi["ef"]
        v1h, v2h, udot = xi["v1h"], xi["v2h"], xi["udot"]
        dz = dy + self.hbar(dx, eys, eus, v1h, v2h)
        fdx = (self.Fx @ dx + (p["A12"] - g["L1f"] @ p["C2f"]) @ dz + p["B1"] @ eus
               + g["L1s"] @ (eys + v1h) + g["L1f"] @ (ef + v2h))  # fmt: skip
        gdz = (self.Gx @ dx + self.F @ dz + p["B2"] @ eus + g["L2s"] @ (eys + v1h)
               + g["L2f"] @ (ef + v2h))  # fmt: skip
        deys, deus = p["C1s"] @ fdx, -udot
        # H-bar is linear and v-hat is held: dH-bar/dt is H-bar of the derivatives
        dhbar = self.hbar(fdx, deys, deus, np.zeros(self.nys), np.zeros(self.nyf))
        bl_dy, bl_ef = gdz, p["C2f"] @ gdz
        pert_dy, pert_ef = -dhbar, p["C2s"] @ fdx
        return {"dx": fdx, "eys": deys, "eus": deus,
                "dy": bl_dy / eps + pert_dy, "ef": bl_ef / eps + pert_ef,
                "bl_dy": bl_dy, "bl_ef": bl_ef, "pert_dy": pert_dy, "pert_ef": pert_ef}  # fmt: skip

    def slow_jump(self, xi: dict[str, np.ndarray], kappa: int, v1_new: np.ndarray) -> tuple:
        """xi after a slow transmission (eqn: Update rules - Observer, input sent too):
        the sender's rows of e_ys reset, e_us reset, its rows of v-hat_1 take the
        current noise, delta_x and delta_z unchanged. Returns (xi+, sender, nu)."""
        j = self.sender_s(kappa, xi["eys"])
        rows = self.slow[j]
        new = dict(xi)
        new["eys"] = xi["eys"].copy()
        new["eys"][rows] = 0.0
        new["eus"] = np.zeros(self.nu)
        new["v1h"] = xi["v1h"].copy()
        new["v1h"][rows] = v1_new[rows]
        dz = xi["dy"] + self.hbar(xi["dx"], xi["eys"], xi["eus"], xi["v1h"], xi["v2h"])
        new["dy"] = dz - self.hbar(new["dx"], new["eys"], new["eus"], new["v1h"], new["v2h"])
        return new, j, xi["v1h"] - new["v1h"]

    # ---- Lyapunov functions of the appendix -----------------------------------
    def U_s(self, xi: dict[str, np.ndarray], tau_s: float, kappa: int) -> float:
        es = np.concatenate([xi["eys"], xi["eus"]])
        phi = float(self.phi_s(tau_s)[0])
        return float(xi["dx"] @ self.P_s @ xi["dx"]) + self.gs * phi * self.W_s(kappa, es) ** 2

    def U_f(self, xi: dict[str, np.ndarray], sigma_f: float, kappa: int) -> float:
        phi = float(self.phi_f(sigma_f)[0])
        return (
            float(xi["dy"] @ self.P_f @ xi["dy"]) + self.gf * phi * self.W_f(kappa, xi["ef"]) ** 2
        )

    def dU_s(self, xi, dxi, tau_s: float, kappa: int) -> float:
        """d U_s/dt for the derivative dxi (tau_s advances at rate 1)."""
        es = np.concatenate([xi["eys"], xi["eus"]])
        des = np.concatenate([dxi["eys"], dxi["eus"]])
        phi = float(self.phi_s(tau_s)[0])
        dphi = float(self.dphi_s(0.0, np.array([phi]))[0])
        w = self.W_s(kappa, es)
        return (2.0 * float(xi["dx"] @ self.P_s @ dxi["dx"]) + self.gs * dphi * w * w
                + 2.0 * self.gs * phi * w * float(self.gradW_s(kappa, es) @ des))  # fmt: skip

    def dU_f(self, xi, ddy, def_, sigma_f: float, kappa: int, rate: float) -> float:
        """d U_f/dt along (ddy, def_); sigma_f advances at ``rate`` (1/eps in t)."""
        phi = float(self.phi_f(sigma_f)[0])
        dphi = float(self.dphi_f(0.0, np.array([phi]))[0])
        w, grad = self.W_f(kappa, xi["ef"]), self.gradW_f(kappa, xi["ef"])
        return (2.0 * float(xi["dy"] @ self.P_f @ ddy) + self.gf * dphi * rate * w * w
                + 2.0 * self.gf * phi * w * float(grad @ def_))  # fmt: skip


def xi_norm(xi: dict[str, np.ndarray]) -> float:
    """|xi|_E = |(delta_x, e_ys, e_us, delta_y, e_f)|."""
    return float(np.linalg.norm(np.concatenate([xi[k] for k in ("dx", "eys", "eus", "dy", "ef")])))


# ---- simulation of plant, network and observer -----------------------------------------


@dataclass
class Scenario:
    eps: float
    t_end: float
    timing: str  # "mati": every interval at its MATI; "random": uniform in [MIATI, MATI]
    v1: float  # noise amplitude per component (vertices of the box, random signs)
    v2: float
    ramp: float  # u = c (ramp t + amp sin(omega t)), |udot| largest at t = 0
    amp: float
    omega: float
    seed: int = 0


UNITS = 64  # time lattice: tau_mati_f / UNITS (so a few matrix exponentials serve a run)


def schedule(m: Model, sc: Scenario, rng: np.random.Generator) -> list[tuple[int, str]]:
    """Transmission instants, in units of tau_mati_f / UNITS, obeying `eqn: Stefan timer -
    Observer` and the jump sets: fast intervals in [a tau_f, tau_f], slow ones in
    [tau_miati_s, tau_mati_s], any two transmissions at least a tau_f apart, so every slow
    one sits inside a fast interval at least a tau_f from both ends."""
    tf = sc.eps * m.T_star
    unit = tf / UNITS
    f_hi, f_lo = UNITS, math.ceil(m.doc["timing"]["a"] * UNITS - 1e-9)
    s_lo, s_hi = math.ceil(m.tau_m / unit - 1e-9), math.floor(m.tau_M / unit + 1e-9)
    assert s_hi - s_lo >= 2 * UNITS, "slow window too narrow for this generator"
    end = int(sc.t_end / unit)

    def slow_target() -> int:
        return s_hi if sc.timing == "mati" else int(rng.integers(s_lo, s_hi + 1))

    out: list[tuple[int, str]] = []
    t_f = t_s = 0
    target = slow_target()
    while t_f < end:
        nxt = t_f + (f_hi if sc.timing == "mati" else int(rng.integers(f_lo, f_hi + 1)))
        deadline, earliest = t_s + s_hi, t_s + s_lo
        if deadline < nxt + f_lo or t_s + target <= nxt - f_lo:
            lo, hi = max(earliest, t_f + f_lo), min(deadline, t_f + f_hi - f_lo)
            assert lo <= hi
            s = min(max(t_s + target, lo), hi)
            out.append((s, "slow"))
            nxt = max(nxt, s + f_lo)
            t_s = s
            target = slow_target()
        out.append((nxt, "fast"))
        t_f = nxt
    return out


def simulate(
    m: Model,
    sc: Scenario,
    x0: np.ndarray,
    z0: np.ndarray,
    events: list[tuple[int, str]] | None = None,
    unit: float | None = None,
) -> dict[str, Any]:
    """Plant + observer in physical coordinates; returns t, |xi|_E and the sups of
    |v1|, |v2|, |udot| over [0, t] at every recorded instant (before and after each
    transmission and midway through every interval).

    ``events`` (ticks of ``unit`` seconds, kind "slow"/"fast", increasing) replaces the
    schedule of :func:`schedule`; the protocols still choose the node."""
    rng = np.random.default_rng(sc.seed)
    p, g, eps = m.pl, m.g, sc.eps
    nx, nz, nys, nyf, nu = m.nx, m.nz, m.nys, m.nyf, m.nu
    c = np.ones(nu) / math.sqrt(nu)
    # u = H q, q = (t, sin wt, cos wt), dq/dt = S q + e1
    hq = np.outer(c, [sc.ramp, sc.amp, 0.0])
    sq = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, sc.omega], [0.0, -sc.omega, 0.0]])
    n = 2 * (nx + nz) + 3 + (nx + nz) + 1
    ixp, izp = slice(0, nx), slice(nx, nx + nz)
    ixo, izo = slice(nx + nz, 2 * nx + nz), slice(2 * nx + nz, 2 * (nx + nz))
    iq = slice(2 * (nx + nz), 2 * (nx + nz) + 3)
    iw = slice(iq.stop, iq.stop + nx + nz)
    mat = np.zeros((n, n))
    mat[ixp, ixp], mat[ixp, izp], mat[ixp, iq] = p["A11"], p["A12"], p["B1"] @ hq
    mat[izp, ixp], mat[izp, izp], mat[izp, iq] = p["A21"] / eps, p["A22"] / eps, p["B2"] @ hq / eps
    mat[ixo, ixo], mat[ixo, izo] = p["A11"], p["A12"]
    mat[izo, ixo], mat[izo, izo] = p["A21"] / eps, p["A22"] / eps
    mat[ixo.start : izo.stop, iw] = np.eye(nx + nz)
    mat[iq, iq] = sq
    mat[iq.start, -1] = 1.0
    s = np.zeros(n)
    s[ixp], s[izp], s[-1] = x0, z0, 1.0
    s[iq.start + 2] = 1.0  # cos(0)
    hold = {"ps": np.zeros(nys), "os": np.zeros(nys), "pf": np.zeros(nyf), "of": np.zeros(nyf),
            "v1": np.zeros(nys), "v2": np.zeros(nyf), "u": np.zeros(nu)}  # fmt: skip
    kappa = {"s": 0, "f": 0}
    sup = {"v1": 0.0, "v2": 0.0, "ud": abs(sc.ramp) + abs(sc.amp * sc.omega)}

    def u_now() -> np.ndarray:
        return hq @ s[iq]

    def forcing() -> np.ndarray:
        rs = hold["ps"] + hold["v1"] - hold["os"]
        rf = hold["pf"] + hold["v2"] - hold["of"]
        wx = p["B1"] @ hold["u"] + g["L1s"] @ rs + g["L1f"] @ rf
        wz = (p["B2"] @ hold["u"] + g["L2s"] @ rs + g["L2f"] @ rf) / eps
        return np.concatenate([wx, wz])

    def xi() -> dict[str, np.ndarray]:
        xp, zp, xo, zo = s[ixp], s[izp], s[ixo], s[izo]
        eys = (hold["ps"] - p["C1s"] @ xp) - (hold["os"] - p["C1s"] @ xo)
        yfp, yfo = p["C2s"] @ xp + p["C2f"] @ zp, p["C2s"] @ xo + p["C2f"] @ zo
        ef = (hold["pf"] - yfp) - (hold["of"] - yfo)
        eus = hold["u"] - u_now()
        dx = xo - xp
        dy = zo - zp - m.hbar(dx, eys, eus, hold["v1"], hold["v2"])
        return {"dx": dx, "eys": eys, "eus": eus, "dy": dy, "ef": ef, "dz": zo - zp}

    if unit is None:
        unit = eps * m.T_star / UNITS
    cache: dict[int, np.ndarray] = {}

    def advance(k: int) -> None:
        nonlocal s
        if k not in cache:
            cache[k] = expm(mat * (k * unit))
        s = cache[k] @ s

    rec_t, rec_xi, rec_v1, rec_v2 = [], [], [], []
    trace: list[dict[str, Any]] = []
    last = {"s": 0, "f": 0}

    def record(t: float, event: str = "flow", nu: np.ndarray | None = None) -> None:
        e = xi()
        rec_t.append(t)
        rec_xi.append(xi_norm(e))
        rec_v1.append(sup["v1"])
        rec_v2.append(sup["v2"])
        e.update(v1h=hold["v1"].copy(), v2h=hold["v2"].copy())
        tick = round(t / unit)
        trace.append({"t": t, "xi": e, "event": event, "nu": nu, "ks": kappa["s"],
                      "kf": kappa["f"], "tau_s": (tick - last["s"]) * unit,
                      "sigma_f": (tick - last["f"]) * unit / eps})  # fmt: skip

    def noise(k: int, amp: float) -> np.ndarray:
        return amp * rng.choice([-1.0, 1.0], size=k)

    s[iw] = forcing()
    t = 0
    record(0.0)
    for when, kind in schedule(m, sc, rng) if events is None else events:
        if when * unit > sc.t_end:
            break
        half = (when - t) // 2
        advance(half)
        record((t + half) * unit)
        advance(when - t - half)
        t = when
        record(t * unit)
        xp, zp, xo, zo = s[ixp], s[izp], s[ixo], s[izo]
        nu = None
        if kind == "slow":
            e = xi()
            v1_before = hold["v1"].copy()
            j = m.sender_s(kappa["s"], e["eys"])
            rows = m.slow[j]
            v1 = noise(nys, sc.v1)
            sup["v1"] = max(sup["v1"], float(np.linalg.norm(v1)))
            hold["ps"][rows] = (p["C1s"] @ xp)[rows]
            hold["v1"][rows] = v1[rows]
            hold["os"][rows] = (p["C1s"] @ xo)[rows]
            hold["u"][:] = u_now()  # the input travels with every slow packet
            kappa["s"] += 1
            last["s"] = t
            nu = v1_before - hold["v1"]
        else:
            e = xi()
            j = m.sender_f(kappa["f"], e["ef"])
            rows = m.fast[j]
            v2 = noise(nyf, sc.v2)
            sup["v2"] = max(sup["v2"], float(np.linalg.norm(v2)))
            hold["pf"][rows] = (p["C2s"] @ xp + p["C2f"] @ zp)[rows]
            hold["v2"][rows] = v2[rows]
            hold["of"][rows] = (p["C2s"] @ xo + p["C2f"] @ zo)[rows]
            kappa["f"] += 1
            last["f"] = t
        s[iw] = forcing()
        record(t * unit, kind, nu)
    return {"t": np.array(rec_t), "xi": np.array(rec_xi), "v1": np.array(rec_v1),
            "v2": np.array(rec_v2), "udot": np.full(len(rec_t), sup["ud"]),
            "trace": trace, "unit": unit}  # fmt: skip


def diss_rhs(doc: dict[str, Any], run: dict[str, np.ndarray], sharp: bool) -> np.ndarray:
    """Right-hand side of `eqn: DISS` with the design's k, rate and gains."""
    d = doc["certificates"]["paper_chain"]  # the DISS bound of the paper's chain (A10)
    k, r = (d["k_sharp"], d["rate_sharp"]) if sharp else (d["k"], d["rate"])
    return (k * run["xi"][0] * np.exp(-r * run["t"]) + d["gamma_v1"] * run["v1"]
            + d["gamma_v2"] * run["v2"] + d["gamma_udot"] * run["udot"])  # fmt: skip


# ---- plain coordinates (docs/theory.md A12), from the plant and observer equations -----------


def plain_derivative(
    m: Model,
    eps: float,
    zeta: np.ndarray,
    es: np.ndarray,
    ef: np.ndarray,
    eus: np.ndarray,
    v1h: np.ndarray,
    v2h: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(zeta', e_s', e_f') of zeta = (x_o - x_p, z_o - z_p) between transmissions.

    Written from `eqn: plant` and `eqn: observer`: the observer's innovations are
    (held output + held noise) - (held observer output) = e_y + v_hat - C zeta, the
    held input is u + e_us; the held values do not move, so e_s' = C1s delta_x' and
    e_f' = C2s delta_x' + C2f delta_z'.
    """
    p, g = m.pl, m.g
    dx, dz = zeta[: m.nx], zeta[m.nx :]
    inn_s = es + v1h - p["C1s"] @ dx
    inn_f = ef + v2h - p["C2s"] @ dx - p["C2f"] @ dz
    ddx = p["A11"] @ dx + p["A12"] @ dz + p["B1"] @ eus + g["L1s"] @ inn_s + g["L1f"] @ inn_f
    ddz = (p["A21"] @ dx + p["A22"] @ dz + p["B2"] @ eus + g["L2s"] @ inn_s
           + g["L2f"] @ inn_f) / eps  # fmt: skip
    return np.concatenate([ddx, ddz]), p["C1s"] @ ddx, p["C2s"] @ ddx + p["C2f"] @ ddz


def design_full(doc: dict[str, Any], out: Path) -> dict[str, Any]:
    """Like :func:`design_doc`, but also the plant, designer and (certified) point."""
    from host_design import Plant
    from host_design.certificates.design import Designer
    from host_design.outputs.result import assemble

    plant = Plant.from_dict(doc)
    dz = Designer(plant)
    point = dz.run()
    assemble(plant, dz.ps, dz.pf, point).write(out)
    return {"plant": plant, "designer": dz, "point": point,
            "doc": json.loads((out / "design.json").read_text())}  # fmt: skip
