"""Exact analysis of periodic sampling: the monodromy of the plain error system (theory.md A17).

With slow transmissions every h_s and fast ones every h_f, the noise-free error
x = (zeta, e_s, e_f) of plain.py is a linear periodic hybrid system: between
transmissions x' = F x, at a transmission of node j the reset J_j. The
schedule is made periodic by taking h_f = h_s / N (N = ceil(h_s / h_f) >= 1)
and putting each slow transmission a fraction ``phase`` into a fast interval,
so that slow and fast never coincide. Round robin (and a single node) serve
nodes in a fixed cyclic order, so over ell_s ell_f slow periods the schedule
repeats and the product of the flow and jump matrices over that period, the
monodromy matrix Phi, decides stability exactly: the error converges for
every initial state iff the spectral radius of Phi is below 1.

Try-once-discard picks the node with the largest error, which makes the
sampled map piecewise linear; for it :func:`growth` iterates the exact map
from several initial states and reports the largest observed growth rate
(an empirical estimate, not a proof).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from host_design.plain import PlainSystem


@dataclass(frozen=True)
class Periodic:
    """Result of one periodic schedule.

    Attributes
    ----------
    h_s, h_f : float
        Slow period and the fast period actually used (h_s / N).
    rho : float
        Spectral radius of the monodromy matrix (inf when it overflows).
    growth : float
        ln(rho) / period: the exponential rate of the error per second (< 0: stable);
        NaN when try-once-discard would need more than the budget of transmissions.
    exact : bool
        True for round robin / single node (spectral radius), False when a channel
        uses try-once-discard (empirical growth of the piecewise-linear map).
    """

    h_s: float
    h_f: float
    rho: float
    growth: float
    exact: bool

    @property
    def stable(self) -> bool:
        """Whether the error converges under this schedule (False when not evaluated)."""
        return self.growth < 0.0


def _base(h_s: float, h_f: float) -> tuple[float, float, str, int]:
    """(h_s, h_f used, the more frequent channel, N): N transmissions of the frequent
    channel per transmission of the other; the longer period is kept exact and the
    shorter one rounded down (never above the period asked for)."""
    if h_f <= h_s:
        n = max(1, math.ceil(h_s / h_f - 1e-9))
        return h_s, h_s / n, "fast", n
    n = max(1, math.ceil(h_f / h_s - 1e-9))
    return h_f / n, h_f, "slow", n


def monodromy(
    s: PlainSystem, h_s: float, h_f: float, phase: float = 0.5
) -> tuple[np.ndarray, float, float, float]:
    """(Phi, period, h_s used, h_f used) for periodic sampling with cyclic node orders.

    Parameters
    ----------
    s : PlainSystem
        The error system.
    h_s, h_f : float
        Slow and fast periods; the shorter one is rounded so that the longer is an
        integer multiple N of it.
    phase : float
        Position of each transmission of the less frequent channel inside an interval
        of the frequent one, in (0, 1).
    """
    if not (h_s > 0.0 and h_f > 0.0 and 0.0 < phase < 1.0):
        raise ValueError(
            f"monodromy: need h_s, h_f > 0 and phase in (0, 1), got {h_s}, {h_f}, {phase}"
        )
    hs, hf, freq, n = _base(h_s, h_f)
    rare = "slow" if freq == "fast" else "fast"
    h = hf if freq == "fast" else hs
    rows = {"slow": s.slow_rows, "fast": s.fast_rows}
    f = s.flow_matrix()
    e_full = expm(f * h)
    e_a, e_b = expm(f * (phase * h)), expm(f * ((1.0 - phase) * h))
    cycle = [s.reset(freq, k) @ e_full for k in range(len(rows[freq]))]
    ell_r, ell_q = len(rows[rare]), len(rows[freq])
    phi = np.eye(s.n + s.k_s + s.k_f)
    count = 0
    for m in range(ell_r * ell_q):
        first = s.reset(freq, count % ell_q) @ e_b @ s.reset(rare, m % ell_r) @ e_a
        phi = _run(cycle, count + 1, n - 1) @ first @ phi
        count += n
        if not np.all(np.isfinite(phi)):
            break
    return phi, ell_r * ell_q * n * h, hs, hf


def _run(cycle: list[np.ndarray], start: int, count: int) -> np.ndarray:
    """Product of ``count`` consecutive cyclic steps from index ``start`` (later on the left)."""
    ell = len(cycle)
    dim = cycle[0].shape[0]
    out = np.eye(dim)
    k = start % ell
    head = min(count, (ell - k) % ell)
    for i in range(head):
        out = cycle[(k + i) % ell] @ out
    count -= head
    if count >= ell:
        full = np.eye(dim)
        for i in range(ell):
            full = cycle[i] @ full
        out = np.linalg.matrix_power(full, count // ell) @ out
        count %= ell
    for i in range(count):
        out = cycle[i] @ out
    return out


def propagate(
    s: PlainSystem,
    events: list[tuple[float, str, int]],
    x0: np.ndarray,
    times: np.ndarray,
) -> np.ndarray:
    """Noise-free x(t) at ``times`` along an explicit list of transmissions.

    ``events`` are (t, channel, node) in increasing t; at a time of ``times`` equal to an
    event's, the state after that event is returned. This is the map the monodromy is
    a product of, for a schedule of any shape (for instance one read from a harness log).
    """
    f = s.flow_matrix()
    cache: dict[int, np.ndarray] = {}

    def flow(dt: float) -> np.ndarray:
        key = round(dt * 1e9)
        if key not in cache:
            cache[key] = expm(f * (key * 1e-9))
        return cache[key]

    resets = {(ch, j): s.reset(ch, j) for ch, rows in (("slow", s.slow_rows),
              ("fast", s.fast_rows)) for j in range(len(rows))}  # fmt: skip
    out = np.zeros((len(times), x0.size))
    x, t, k = x0.astype(float).copy(), 0.0, 0
    for i, tq in enumerate(times):
        while k < len(events) and events[k][0] <= tq:
            te, ch, j = events[k]
            x = resets[(ch, j)] @ (flow(te - t) @ x)
            t, k = te, k + 1
        out[i] = flow(tq - t) @ x
        x, t = out[i], tq
    return out


def _tod_node(e: np.ndarray, rows: tuple[tuple[int, int], ...]) -> int:
    """Try-once-discard: the node with the largest error (ties: the lowest index)."""
    return int(np.argmax([float(e[a:b] @ e[a:b]) for a, b in rows]))


def growth(
    s: PlainSystem,
    h_s: float,
    h_f: float,
    protocol: tuple[str, str] = ("round_robin", "round_robin"),
    phase: float = 0.5,
    periods: int = 40,
    starts: int = 4,
    seed: int = 0,
    budget: int = 20000,
) -> Periodic:
    """Growth of the error under periodic sampling (exact for cyclic orders, see module doc).

    Parameters
    ----------
    s : PlainSystem
        The error system.
    h_s, h_f, phase
        As for :func:`monodromy`.
    protocol : (str, str)
        Slow and fast protocol kinds (``single``, ``round_robin`` or ``tod``).
    periods, starts, seed, budget
        Try-once-discard only: base periods iterated (at most ``budget`` transmissions
        per initial state), random initial states, their seed.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        # an unstable schedule overflows: that is an answer (rho = inf), not a warning
        return _growth(s, h_s, h_f, protocol, phase, periods, starts, seed, budget)


def _growth(
    s: PlainSystem,
    h_s: float,
    h_f: float,
    protocol: tuple[str, str],
    phase: float,
    periods: int,
    starts: int,
    seed: int,
    budget: int,
) -> Periodic:
    if "tod" not in protocol:
        phi, period, hs, hf = monodromy(s, h_s, h_f, phase)
        if not np.all(np.isfinite(phi)):
            return Periodic(hs, hf, math.inf, math.inf, True)
        rho = float(np.max(np.abs(np.linalg.eigvals(phi))))
        g = math.log(rho) / period if rho > 0.0 else -math.inf
        return Periodic(hs, hf, rho, g, True)
    hs, hf, freq, n = _base(h_s, h_f)
    rare = "slow" if freq == "fast" else "fast"
    h = hf if freq == "fast" else hs
    f = s.flow_matrix()
    e_full, e_a, e_b = expm(f * h), expm(f * (phase * h)), expm(f * ((1.0 - phase) * h))
    rows = {"slow": s.slow_rows, "fast": s.fast_rows}
    offs = {"slow": (s.n, s.n + s.k_s), "fast": (s.n + s.k_s, s.n + s.k_s + s.k_f)}
    kinds = {"slow": protocol[0], "fast": protocol[1]}
    counters = {"slow": 0, "fast": 0}
    resets = {(ch, j): s.reset(ch, j) for ch in rows for j in range(len(rows[ch]))}

    def jump(ch: str, x: np.ndarray) -> np.ndarray:
        a, b = offs[ch]
        if kinds[ch] == "tod":
            j = _tod_node(x[a:b], rows[ch])
        else:
            j = counters[ch] % len(rows[ch])
        counters[ch] += 1
        return resets[(ch, j)] @ x

    cycle = [resets[(freq, k)] @ e_full for k in range(len(rows[freq]))]
    tod_freq = kinds[freq] == "tod"
    if tod_freq and n > budget:
        # one period alone exceeds the budget: not evaluated (callers treat NaN as unknown)
        return Periodic(hs, hf, math.nan, math.nan, False)
    rng = np.random.default_rng(seed)
    dim = s.n + s.k_s + s.k_f
    periods = max(2, min(periods, budget // n)) if tod_freq else periods
    worst = -math.inf
    for _ in range(starts):
        x = rng.standard_normal(dim)
        x /= np.linalg.norm(x)
        log_norm = 0.0
        for _m in range(periods):
            x = jump(freq, e_b @ jump(rare, e_a @ x))
            if tod_freq:
                for _k in range(n - 1):
                    x = jump(freq, e_full @ x)
            else:  # a cyclic frequent channel between two state-dependent rare jumps
                x = _run(cycle, counters[freq], n - 1) @ x
                counters[freq] += n - 1
            nrm = float(np.linalg.norm(x))
            if not (math.isfinite(nrm) and nrm > 0.0):
                log_norm = math.inf if not math.isfinite(nrm) else -math.inf
                break
            log_norm += math.log(nrm)
            x /= nrm
        worst = max(worst, log_norm / (periods * n * h))
    rho = math.exp(worst * n * h) if math.isfinite(worst) else (math.inf if worst > 0 else 0.0)
    return Periodic(hs, hf, rho, worst, False)
