"""Falsification of a direct certificate over aperiodic transmission sequences (theory.md A18).

A direct certificate claims, for the noise-free plain error system and every
transmission sequence whose intervals on channel i do not exceed tau_mati^i,

    U(t) <= exp(-rate_U (t - s)) U(s)          (flow and jumps),

with U of theory.md A12 (P, gamma_i, the clocks phi_i, the protocol's W_i).
This module attacks that claim along sequences inside the certified box:

* ``random``: independent intervals on each channel, uniform in (0, tau_mati^i];
* ``adversarial``: a greedy adversary that, at every step, picks which channel
  transmits next and when (soonest, midway, or at the latest instant that keeps
  both channels within their MATIs) so as to make U, or |x|, as large as it can;
* ``periodic``: the exact monodromy (monodromy.py) on a grid of periods inside
  the box, whose spectral radius must not exceed exp(-rate_U T / 2).

Any excess is a counterexample to the certificate (the certificate is then
wrong: the theory must be fixed, never the check).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from host_design.analysis.monodromy import growths
from host_design.certificates.direct import DirectCertificate
from host_design.certificates.plain import PlainSystem
from host_design.certificates.protocol import ProtocolConstants

GAP_FLOOR = 1e-3  # intervals at least this fraction of the channel's MATI (no Zeno)


@dataclass(frozen=True)
class Falsification:
    """Result of :func:`falsify`.

    Attributes
    ----------
    flow_excess : float
        Largest relative excess of U at the end of a flow interval over its certified
        decay exp(-rate_U dt) U, over every interval of every sequence (<= 0: held).
    jump_excess : float
        Largest relative increase of U at a transmission (<= 0: held).
    growth_margin : float
        Largest ln(rho)/T + rate_U/2 of the periodic schedules (<= 0: held).
    worst_growth : float
        Largest per-second growth rate of |x| met: over a sequence, ln(|x(end)|/|x(0)|)
        / duration, which a transient can make positive on a short sequence while U
        decreases; for the periodic schedules, ln(rho)/T (information only).
    steps : int
        Transmissions simulated in all.
    where : str
        The sequence kind and step of the largest excess.
    """

    flow_excess: float
    jump_excess: float
    growth_margin: float
    worst_growth: float
    steps: int
    where: str

    @property
    def holds(self) -> bool:
        """True when no attack found an excess beyond rounding."""
        return max(self.flow_excess, self.jump_excess, self.growth_margin) <= 1e-9


class Lyapunov:
    """U of theory.md A12 for one direct certificate."""

    def __init__(
        self,
        s: PlainSystem,
        cert: DirectCertificate,
        prot_s: ProtocolConstants,
        prot_f: ProtocolConstants,
    ) -> None:
        self.s, self.cert = s, cert
        self.kinds = (prot_s.kind, prot_f.kind)
        self.phi = (
            _phi(cert.L_s, cert.gamma_s, cert.eta_s, cert.lambda_s_star, cert.tau_mati_s),
            _phi(cert.L_f, cert.gamma_f, cert.eta_f, cert.lambda_f_star, cert.tau_mati_f),
        )
        self.weights = (cert.gamma_s, cert.c_f2 * cert.gamma_f)

    def W2(self, ch: int, e: np.ndarray, kappa: int) -> float:
        """W_i^2 of the channel's protocol (theory.md A1)."""
        rows = self.s.slow_rows if ch == 0 else self.s.fast_rows
        if self.kinds[ch] != "round_robin":
            return float(e @ e)
        ell = len(rows)
        out = 0.0
        for i, (a, b) in enumerate(rows):
            out += (((i - kappa) % ell) + 1) * float(e[a:b] @ e[a:b])
        return out

    def __call__(self, x: np.ndarray, tau: tuple[float, float], kappa: tuple[int, int]) -> float:
        s = self.s
        zeta, es, ef = x[: s.n], x[s.n : s.n + s.k_s], x[s.n + s.k_s :]
        out = float(zeta @ self.cert.P @ zeta)
        for ch, e in ((0, es), (1, ef)):
            out += self.weights[ch] * float(self.phi[ch](tau[ch])) * self.W2(ch, e, kappa[ch])
        return out


def _phi(L: float, gamma: float, eta: float, lam: float, t_end: float) -> Callable[[float], float]:
    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        return -2.0 * L * y - gamma * ((1.0 + eta) * y * y + 1.0)

    sol = solve_ivp(rhs, (0.0, t_end), [1.0 / lam], rtol=1e-12, atol=1e-14, dense_output=True)
    dense = sol.sol
    # the simulations evaluate phi only at whole numbers of ticks up to the MATI, the same
    # few hundred clock values over and over; the dense output is the costly part of U
    memo: dict[float, float] = {}

    def phi(t: float) -> float:
        t = min(max(t, 0.0), t_end)
        hit = memo.get(t)
        if hit is None:
            hit = float(dense(t)[0])
            if len(memo) < 1 << 16:
                memo[t] = hit
        return hit

    return phi


class _Prop:
    """exp(F k unit) for integer k, from cached powers of two (exact lattice times)."""

    def __init__(self, f: np.ndarray, unit: float) -> None:
        self.pow2 = [expm(f * unit)]
        self.eye = np.eye(f.shape[0])
        self.cache: dict[int, np.ndarray] = {0: self.eye}

    def __call__(self, k: int) -> np.ndarray:
        if k < 0:
            raise ValueError(f"falsify: time step of {k} ticks (events out of order)")
        hit = self.cache.get(k)
        if hit is not None:
            return hit
        out, bit, j = self.eye, k, 0
        while bit:
            while j >= len(self.pow2):
                self.pow2.append(self.pow2[-1] @ self.pow2[-1])
            if bit & 1:
                out = self.pow2[j] @ out
            bit >>= 1
            j += 1
        if len(self.cache) < 4096:
            self.cache[k] = out
        return out


class _Sim:
    """Event-by-event exact simulation of the noise-free plain error system.

    Times are integer ticks of ``unit`` = min MATI / TICKS; each channel's MATI is
    its largest whole number of ticks, so every interval is admissible.
    """

    TICKS = 64

    def __init__(self, lyap: Lyapunov, x0: np.ndarray, prop: _Prop | None = None) -> None:
        self.ly = lyap
        self.s = lyap.s
        c = lyap.cert
        self.unit = min(c.tau_mati_s, c.tau_mati_f) / self.TICKS
        # the same unit for every sequence attacking one certificate: ``prop`` may be shared
        self.prop = prop if prop is not None else _Prop(self.s.flow_matrix(), self.unit)
        self.resets = {
            (ch, j): self.s.reset("slow" if ch == 0 else "fast", j)
            for ch, rows in ((0, self.s.slow_rows), (1, self.s.fast_rows))
            for j in range(len(rows))
        }
        self.x = x0.copy()
        self.t = 0
        self.last = [0, 0]
        self.kappa = [0, 0]
        self.mati = (
            max(1, math.floor(c.tau_mati_s / self.unit * (1 - 1e-12))),
            max(1, math.floor(c.tau_mati_f / self.unit * (1 - 1e-12))),
        )
        self.r = c.rate_U

    def U(self, x: np.ndarray | None = None, t: int | None = None) -> float:
        x = self.x if x is None else x
        t = self.t if t is None else t
        u = self.unit
        tau = ((t - self.last[0]) * u, (t - self.last[1]) * u)
        return self.ly(x, tau, (self.kappa[0], self.kappa[1]))

    def node(self, ch: int, x: np.ndarray) -> int:
        s = self.s
        rows = s.slow_rows if ch == 0 else s.fast_rows
        if self.ly.kinds[ch] == "tod":
            off = s.n + (0 if ch == 0 else s.k_s)
            return int(np.argmax([float(x[off + a : off + b] @ x[off + a : off + b])
                                  for a, b in rows]))  # fmt: skip
        return self.kappa[ch] % len(rows)

    def deadline(self) -> int:
        return min(self.last[0] + self.mati[0], self.last[1] + self.mati[1])

    def preview(self, ch: int, t_next: int) -> tuple[np.ndarray, np.ndarray]:
        """(x before the jump, x after) if channel ``ch`` transmits at tick ``t_next``."""
        pre = self.prop(t_next - self.t) @ self.x
        return pre, self.resets[(ch, self.node(ch, pre))] @ pre

    def step(self, ch: int, t_next: int) -> tuple[float, float, float]:
        """Transmit on ``ch`` at ``t_next``; return (U before flow, U before jump, U after)."""
        u0 = self.U()
        pre, post = self.preview(ch, t_next)
        u_pre = self.U(pre, t_next)
        self.x, self.t = post, t_next
        self.last[ch] = t_next
        self.kappa[ch] += 1
        return u0, u_pre, self.U()


def _run(
    sim: _Sim, choose: Callable[[_Sim], tuple[int, int]], steps: int
) -> tuple[float, int, float, float]:
    """(largest flow excess, its step, largest jump excess, growth rate of |x|)."""
    worst, at, worst_j = -math.inf, -1, -math.inf
    n0 = float(np.linalg.norm(sim.x))
    log_n = 0.0
    for k in range(steps):
        ch, t_next = choose(sim)
        t0 = sim.t
        u0, u_pre, u_post = sim.step(ch, t_next)
        worst_j = max(worst_j, (u_post - u_pre) / max(u_pre, 1e-300))
        if t_next > t0:  # a simultaneous jump has no flow to check
            flow = (u_pre - math.exp(-sim.r * (t_next - t0) * sim.unit) * u0) / max(u0, 1e-300)
            if flow > worst:
                worst, at = flow, k
        nrm = float(np.linalg.norm(sim.x))
        if nrm > 0.0 and math.isfinite(nrm):
            # keep the numbers O(1); U and the checks are homogeneous of degree 2
            log_n += math.log(nrm / n0)
            sim.x = sim.x / nrm * n0
    rate = log_n / (sim.t * sim.unit) if sim.t > 0 else 0.0
    return worst, at, worst_j, rate


def _random_chooser(rng: np.random.Generator) -> Callable[[_Sim], tuple[int, int]]:
    nxt: list[int] = [-1, -1]

    def choose(sim: _Sim) -> tuple[int, int]:
        for ch in (0, 1):
            if nxt[ch] < 0:  # drawn once per interval, from that channel's last instant
                lo = max(1, math.ceil(GAP_FLOOR * sim.mati[ch]))
                nxt[ch] = sim.last[ch] + int(rng.integers(lo, sim.mati[ch] + 1))
        ch = 0 if nxt[0] <= nxt[1] else 1
        t = nxt[ch]
        nxt[ch] = -1
        return ch, t

    return choose


def _adversary(target: str) -> Callable[[_Sim], tuple[int, int]]:
    def choose(sim: _Sim) -> tuple[int, int]:
        best: tuple[float, int, int] | None = None
        dl = sim.deadline()
        for ch in (0, 1):
            lo = max(sim.t + 1, sim.last[ch] + max(1, math.ceil(GAP_FLOOR * sim.mati[ch])))
            cands = {dl, (lo + dl) // 2, lo} if lo <= dl else set()
            if dl == sim.t and sim.last[ch] + sim.mati[ch] == dl:
                cands = {dl}  # due right now: a simultaneous jump, in either order
            for t_next in sorted(cands):
                _pre, post = sim.preview(ch, t_next)
                if target == "U":
                    # the flow then the jump: what the certificate must bound
                    saved = (sim.last[ch], sim.kappa[ch])
                    sim.last[ch], sim.kappa[ch] = t_next, sim.kappa[ch] + 1
                    val = sim.U(post, t_next) * math.exp(sim.r * (t_next - sim.t) * sim.unit)
                    sim.last[ch], sim.kappa[ch] = saved
                else:
                    val = float(np.linalg.norm(post))
                if best is None or val > best[0]:
                    best = (val, ch, t_next)
        assert best is not None  # the channel due at the deadline is always admissible
        return best[1], best[2]

    return choose


def falsify(
    s: PlainSystem,
    cert: DirectCertificate,
    prot_s: ProtocolConstants,
    prot_f: ProtocolConstants,
    seed: int = 0,
    steps: int = 400,
    starts: int = 3,
    grid: int = 4,
) -> Falsification:
    """Attack ``cert`` (theory.md A18); see the module docstring.

    Parameters
    ----------
    s : PlainSystem
        The error system the certificate is for.
    cert : DirectCertificate
        The certificate under attack (its box, P, gammas, clocks and rate).
    prot_s, prot_f : ProtocolConstants
        Protocols of the channels.
    seed : int
        Seed of the random sequences and initial states.
    steps, starts : int
        Transmissions per sequence, and initial states per kind of sequence.
    grid : int
        Periods per channel of the periodic check (log-spaced up to the MATIs).
    """
    ly = Lyapunov(s, cert, prot_s, prot_f)
    rng = np.random.default_rng(seed)
    dim = s.n + s.k_s + s.k_f
    worst, where, total, worst_growth, worst_j = -math.inf, "", 0, -math.inf, -math.inf
    kinds: list[tuple[str, Callable[[], Callable[[_Sim], tuple[int, int]]]]] = [
        ("random", lambda: _random_chooser(rng)),
        ("adversarial U", lambda: _adversary("U")),
        ("adversarial |x|", lambda: _adversary("norm")),
    ]
    prop: _Prop | None = None
    for name, make in kinds:
        for k in range(starts):
            x0 = rng.standard_normal(dim)
            sim = _Sim(ly, x0 / np.linalg.norm(x0), prop)
            prop = sim.prop
            ex, at, ex_j, rate = _run(sim, make(), steps)
            total += steps
            worst_growth = max(worst_growth, rate)
            worst_j = max(worst_j, ex_j)
            if ex > worst:
                worst, where = ex, f"{name} sequence {k}, transmission {at}"
    margin = -math.inf
    pairs = [(float(hs), float(hf))
             for hs in np.geomspace(cert.tau_mati_s / 50.0, cert.tau_mati_s, grid)
             for hf in np.geomspace(cert.tau_mati_f / 50.0, cert.tau_mati_f, grid)]  # fmt: skip
    for per in growths(s, pairs, (prot_s.kind, prot_f.kind)):
        if per.h_s > cert.tau_mati_s * (1 + 1e-12) or per.h_f > cert.tau_mati_f * (1 + 1e-12):
            continue  # rounding of the shorter period can only shorten it; never longer
        margin = max(margin, per.growth + 0.5 * cert.rate_U)
        worst_growth = max(worst_growth, per.growth)
    return Falsification(worst, worst_j, margin, worst_growth, total, where)
