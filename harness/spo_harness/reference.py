"""Independent reference solutions of the observer between the packets of a run.

`exact_observer` integrates `eqn: observer` exactly between jumps: with the
held values constant, the flow w' = A w + c is affine, so
[w; 1](t + h) = expm([[A, c], [0, 0]] h) [w; 1]. `euler_observer` replays the
firmware's own scheme (explicit Euler, full steps of max_step_us then the
remainder, advancing to every packet arrival and recording instant) in double
precision, to size the Euler error the firmware is allowed. Both start from
x_o(0) = z_o(0) = 0 and zero held values, as spo_init does with x0 = z0 = NULL.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import expm

from .design import Design


@dataclass
class Estimates:
    t_us: np.ndarray  # recording instants
    w: np.ndarray  # (rows, n_x + n_z): x_o then z_o
    held: dict[str, np.ndarray]  # ys, yos, yf, yof, u at the recording instants


class _Observer:
    def __init__(self, d: Design) -> None:
        self.d = d
        self.A, self.B, self.Ls, self.Lf = d.flow_matrices()
        n = d.n_x + d.n_z
        self.w = np.zeros(n)
        self.ys = np.zeros(d.C1s.shape[0])
        self.yos = np.zeros_like(self.ys)
        self.yf = np.zeros(d.C2s.shape[0])
        self.yof = np.zeros_like(self.yf)
        self.u = np.zeros(d.B1.shape[1])
        self.C_s = np.hstack([d.C1s, np.zeros((d.C1s.shape[0], d.n_z))])
        self.C_f = np.hstack([d.C2s, d.C2f])

    def forcing(self) -> np.ndarray:
        return self.B @ self.u + self.Ls @ (self.ys - self.yos) + self.Lf @ (self.yf - self.yof)

    def jump(self, node: int, values: list[float]) -> None:
        """eqn: Update rules - Observer: reset only this node's block."""
        nd = self.d.nodes[node]
        rows = slice(nd.first, nd.first + nd.count)
        if nd.channel == 0:
            self.ys[rows] = values
            self.yos[rows] = (self.C_s @ self.w)[rows]
        elif nd.channel == 1:
            self.yf[rows] = values
            self.yof[rows] = (self.C_f @ self.w)[rows]
        else:
            self.u[rows] = values

    def held(self) -> dict[str, np.ndarray]:
        return {
            "ys": self.ys.copy(),
            "yos": self.yos.copy(),
            "yf": self.yf.copy(),
            "yof": self.yof.copy(),
            "u": self.u.copy(),
        }


def _events(log: dict[str, list[Any]]) -> list[tuple[int, int, Any]]:
    """Packets (kind 0) and recording instants (kind 1) in the order the observer saw them."""
    ev = [(p.arrival_utime, 0, p) for p in log.get("SPO_PACKET", [])]
    ev += [(t.utime, 1, t) for t in log.get("SPO_TRUTH", [])]
    ev.sort(key=lambda e: (e[0], e[1]))  # a packet at a recording instant is applied first
    return ev


def _run(d: Design, log: dict[str, list[Any]], flow: Any) -> Estimates:
    obs = _Observer(d)
    t_now = 0
    ts, ws, held = [], [], []
    for t_us, kind, msg in _events(log):
        if t_us > t_now:
            flow(obs, t_us - t_now)
            t_now = t_us
        if kind == 0:
            obs.jump(msg.node, list(msg.values))
        else:
            ts.append(t_us)
            ws.append(obs.w.copy())
            held.append(obs.held())
    return Estimates(
        t_us=np.array(ts),
        w=np.array(ws),
        held={k: np.array([h[k] for h in held]) for k in held[0]} if held else {},
    )


def exact_observer(d: Design, log: dict[str, list[Any]]) -> Estimates:
    """The observer of eqn: observer solved exactly between the logged packets."""
    n = d.n_x + d.n_z
    cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def flow(obs: _Observer, dt_us: int) -> None:
        # expm([[A, I], [0, 0]] h) = [[Phi, Gamma], [0, I]] with Phi = e^{Ah},
        # Gamma = int_0^h e^{As} ds, so w(t + h) = Phi w + Gamma c.
        pg = cache.get(dt_us)
        if pg is None:
            M = np.zeros((2 * n, 2 * n))
            M[:n, :n] = obs.A
            M[:n, n:] = np.eye(n)
            E = expm(M * (dt_us * 1e-6))
            pg = cache.setdefault(dt_us, (E[:n, :n], E[:n, n:]))
        obs.w = pg[0] @ obs.w + pg[1] @ obs.forcing()

    return _run(d, log, flow)


def euler_observer(d: Design, log: dict[str, list[Any]], max_step_us: int) -> Estimates:
    """The firmware's Euler scheme in double precision (same sub-steps)."""

    def flow(obs: _Observer, dt_us: int) -> None:
        left = dt_us
        c = obs.forcing()
        while left > 0:
            h = min(left, max_step_us)
            obs.w = obs.w + (h * 1e-6) * (obs.A @ obs.w + c)
            left -= h

    return _run(d, log, flow)


def estimate_arrays(est: list[Any]) -> dict[str, np.ndarray]:
    """x_o, z_o and the held values of logged SPO_ESTIMATE records, as arrays."""
    return {
        "x": np.array([m.x_o for m in est]),
        "z": np.array([m.z_o for m in est]),
        "ys": np.array([m.ys_held for m in est]),
        "yos": np.array([m.yos_held for m in est]),
        "yf": np.array([m.yf_held for m in est]),
        "yof": np.array([m.yof_held for m in est]),
        "u": np.array([m.u_held for m in est]),
    }


def reference_arrays(d: Design, ref: Estimates) -> dict[str, np.ndarray]:
    """The same arrays for a reference solution."""
    out = {"x": ref.w[:, : d.n_x], "z": ref.w[:, d.n_x :]}
    out.update(ref.held)
    return out


def error_coordinates(
    d: Design, truth: list[Any], est: dict[str, np.ndarray]
) -> dict[str, np.ndarray]:
    """delta_x, e_ys, e_us, delta_y, e_f and |xi|_E (section "Change of coordinates")
    from logged truth records and estimates, independently of the harness's C++."""
    xp = np.array([m.x_p for m in truth])
    zp = np.array([m.z_p for m in truth])
    us = np.array([m.u_s for m in truth])
    v1h = np.array([m.v1_held for m in truth])
    v2h = np.array([m.v2_held for m in truth])
    xo, zo = est["x"], est["z"]
    dx, dz = xo - xp, zo - zp
    e_ys = ((est["ys"] - v1h) - xp @ d.C1s.T) - (est["yos"] - xo @ d.C1s.T)  # eqn: ideal errors
    e_us = est["u"] - us
    y_pf = xp @ d.C2s.T + zp @ d.C2f.T
    y_of = xo @ d.C2s.T + zo @ d.C2f.T
    e_f = ((est["yf"] - v2h) - y_pf) - (est["yof"] - y_of)
    dy = dz - d.hbar(dx, e_ys, e_us, v1h, v2h)
    parts = (dx, e_ys, e_us, dy, e_f)
    xi = np.sqrt(sum((p**2).sum(axis=1) for p in parts))
    return {"delta_x": dx, "e_ys": e_ys, "e_us": e_us, "delta_y": dy, "e_f": e_f, "xi_norm": xi}
