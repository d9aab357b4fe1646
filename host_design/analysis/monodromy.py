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

from host_design.certificates.plain import PlainSystem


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
    t_a, t_b = phase * h, (1.0 - phase) * h
    e_a = expm(f * t_a)
    e_b = e_a if t_b == t_a else expm(f * t_b)  # phase 1/2: the same matrix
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


class _Channel:
    """One channel's transmissions applied to a batch of states, one state per row.

    Column j of ``sq`` sums the squared entries of node j's error (try-once-discard);
    row j of ``keep`` is the diagonal of its reset J_j, so that x J_j^T = x * keep[j].
    """

    def __init__(self, s: PlainSystem, ch: str, kind: str) -> None:
        rows = s.slow_rows if ch == "slow" else s.fast_rows
        off = s.n + (0 if ch == "slow" else s.k_s)
        dim = s.n + s.k_s + s.k_f
        self.name = ch
        self.ell = len(rows)
        self.tod = kind == "tod"
        self.sq = np.zeros((dim, self.ell))
        self.keep = np.ones((self.ell, dim))
        for j, (a, b) in enumerate(rows):
            self.sq[off + a : off + b, j] = 1.0
            self.keep[j, off + a : off + b] = 0.0

    def nodes(self, x: np.ndarray, count: np.ndarray) -> np.ndarray:
        """The node that transmits from each state: try-once-discard the largest error
        (ties: the lowest index), a cyclic order the next after ``count`` transmissions."""
        if self.tod:
            return ((x * x) @ self.sq).argmax(axis=1)
        return count % self.ell

    def jump(self, x: np.ndarray, count: np.ndarray) -> np.ndarray:
        """The states after one transmission; advances ``count`` (cyclic orders only)."""
        node = self.nodes(x, count)
        if not self.tod:
            count += 1
        return x * self.keep[node]


@dataclass
class _Schedule:
    """The periodic schedule of one (h_s, h_f) for try-once-discard (see :func:`growth`)."""

    h_s: float
    h_f: float
    freq: str  # the more frequent channel
    n: int  # its transmissions per transmission of the other
    h: float  # its period
    periods: int  # base periods iterated from each initial state
    flows: np.ndarray  # (3, dim, dim): e_a^T, e_b^T, e_full^T (states are rows)
    block: np.ndarray | None  # cyclic frequent channel: (ell, dim, dim), see _iterate


def _schedule(
    s: PlainSystem,
    h_s: float,
    h_f: float,
    kinds: dict[str, str],
    phase: float,
    periods: int,
    budget: int,
    expm_of: dict[float, np.ndarray],
) -> _Schedule | None:
    """The schedule of (h_s, h_f), or None when one period alone exceeds the budget."""
    hs, hf, freq, n = _base(h_s, h_f)
    h = hf if freq == "fast" else hs
    tod_freq = kinds[freq] == "tod"
    if tod_freq and n > budget:
        return None
    f = s.flow_matrix()

    def flow(t: float) -> np.ndarray:
        # the same interval recurs (phase 1/2, a row or column of a grid): one expm each
        if t not in expm_of:
            expm_of[t] = expm(f * t)
        return expm_of[t]

    e_full, e_a, e_b = flow(h), flow(phase * h), flow((1.0 - phase) * h)
    block = None
    if not tod_freq:
        cycle = [s.reset(freq, k) @ e_full for k in range(len(_rows(s, freq)))]
        block = np.array([_run(cycle, k, n - 1).T for k in range(len(cycle))])
    return _Schedule(
        hs, hf, freq, n, h, max(2, min(periods, budget // n)) if tod_freq else periods,
        np.array([e_a.T, e_b.T, e_full.T]), block,
    )  # fmt: skip


def _rows(s: PlainSystem, ch: str) -> tuple[tuple[int, int], ...]:
    return s.slow_rows if ch == "slow" else s.fast_rows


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
    return growths(s, [(h_s, h_f)], protocol, phase, periods, starts, seed, budget)[0]


def growths(
    s: PlainSystem,
    pairs: list[tuple[float, float]],
    protocol: tuple[str, str] = ("round_robin", "round_robin"),
    phase: float = 0.5,
    periods: int = 40,
    starts: int = 4,
    seed: int = 0,
    budget: int = 20000,
) -> list[Periodic]:
    """:func:`growth` of each (h_s, h_f) of ``pairs``; try-once-discard iterates them side
    by side (the same computation as one at a time, to rounding)."""
    with np.errstate(over="ignore", invalid="ignore"):
        # an unstable schedule overflows: that is an answer (rho = inf), not a warning
        if "tod" not in protocol:
            return [_exact(s, h_s, h_f, phase) for h_s, h_f in pairs]
        return _tod_growths(s, pairs, protocol, phase, periods, starts, seed, budget)


def _exact(s: PlainSystem, h_s: float, h_f: float, phase: float) -> Periodic:
    """Spectral radius of the monodromy (theory.md A17)."""
    phi, period, hs, hf = monodromy(s, h_s, h_f, phase)
    if not np.all(np.isfinite(phi)):
        return Periodic(hs, hf, math.inf, math.inf, True)
    rho = float(np.max(np.abs(np.linalg.eigvals(phi))))
    g = math.log(rho) / period if rho > 0.0 else -math.inf
    return Periodic(hs, hf, rho, g, True)


def _tod_growths(
    s: PlainSystem,
    pairs: list[tuple[float, float]],
    protocol: tuple[str, str],
    phase: float,
    periods: int,
    starts: int,
    seed: int,
    budget: int,
) -> list[Periodic]:
    """Largest growth rate of |x| over ``starts`` random initial states (theory.md A17).

    For each pair, start k begins where start k - 1 left every cyclic order (as if run
    one after the other), which depends on whether an earlier start stopped early (an
    overflow). The starts of all pairs run side by side assuming none stops early; the
    rows whose cyclic positions that assumption got wrong are run again until none is.
    """
    kinds = {"slow": protocol[0], "fast": protocol[1]}
    chans = {ch: _Channel(s, ch, kinds[ch]) for ch in ("slow", "fast")}
    expm_of: dict[float, np.ndarray] = {}
    scheds = [_schedule(s, h_s, h_f, kinds, phase, periods, budget, expm_of)
              for h_s, h_f in pairs]  # fmt: skip
    rng = np.random.default_rng(seed)
    dim = s.n + s.k_s + s.k_f
    x0 = np.zeros((starts, dim))
    for k in range(starts):  # the same initial states for every pair
        x = rng.standard_normal(dim)
        x0[k] = x / np.linalg.norm(x)
    log_norm = np.full((len(pairs), starts), -math.inf)
    for freq in ("slow", "fast"):
        group = [g for g, sc in enumerate(scheds) if sc is not None and sc.freq == freq]
        if not group or starts == 0:
            continue
        rare = "fast" if freq == "slow" else "slow"
        gs = [scheds[g] for g in group]
        assert all(sc is not None for sc in gs)
        per = {rare: np.ones(len(gs), dtype=np.int64),
               freq: np.array([sc.n for sc in gs], dtype=np.int64)}  # fmt: skip
        cyclic = [ch for ch in (rare, freq) if not chans[ch].tod and chans[ch].ell > 1]
        done = np.array([[sc.periods] * starts for sc in gs], dtype=np.int64)  # type: ignore[union-attr]
        used: dict[str, np.ndarray] | None = None
        out = np.zeros((len(gs), starts))
        while True:
            before = np.cumsum(done, axis=1) - done  # periods run by the earlier starts
            offs = {ch: before * per[ch][:, None] for ch in (rare, freq)}
            if used is None:
                redo = np.ones(done.shape, dtype=bool)
            else:
                redo = np.zeros(done.shape, dtype=bool)
                for ch in cyclic:
                    redo |= offs[ch] % chans[ch].ell != used[ch] % chans[ch].ell
                if not redo.any():
                    break
            gi, ki = np.nonzero(redo)
            ln, dn = _iterate(chans[freq], chans[rare], [gs[g] for g in gi], x0[ki],  # type: ignore[misc]
                              offs[rare][gi, ki], offs[freq][gi, ki])  # fmt: skip
            out[gi, ki], done[gi, ki] = ln, dn
            used = offs
            if not cyclic:
                break
        log_norm[group] = out
    result = []
    for g, sc in enumerate(scheds):
        if sc is None:
            # one period alone exceeds the budget: not evaluated (callers treat NaN as unknown)
            hs, hf, _, _ = _base(*pairs[g])
            result.append(Periodic(hs, hf, math.nan, math.nan, False))
            continue
        t = sc.periods * sc.n * sc.h
        worst = float(np.max(log_norm[g] / t, initial=-math.inf))
        rho = math.exp(worst * sc.n * sc.h) if math.isfinite(worst) else (
            math.inf if worst > 0 else 0.0)  # fmt: skip
        result.append(Periodic(sc.h_s, sc.h_f, rho, worst, False))
    return result


def _iterate(
    cf: _Channel,
    cr: _Channel,
    rows: list[_Schedule],
    x0: np.ndarray,
    count_r: np.ndarray,
    count_f: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """(sum of ln|x| at the ends of the periods, periods run) from each row of ``x0`` under
    the schedule of the same row of ``rows`` (all with the frequent channel ``cf``).

    A period: e_a and a transmission of ``cr``; e_b and one of ``cf``; then n - 1 times
    e_full and one of ``cf`` (a cyclic ``cf``: their product ``block``, one event); then
    |x| is logged and x normalised. A state whose norm overflows or vanishes stops at
    the end of that period, its sum then +inf or -inf. The rows advance one event at a
    time together; ``count_r``, ``count_f``: transmissions before, for cyclic orders.
    """
    x = x0.copy()
    count_r, count_f = count_r.copy(), count_f.copy()
    ids = np.arange(len(rows))
    length = np.array([sc.n + 1 if cf.tod else 3 for sc in rows], dtype=np.int64)
    stop_at = length * np.array([sc.periods for sc in rows], dtype=np.int64)
    n_minus = np.array([sc.n - 1 for sc in rows], dtype=np.int64)
    flows = np.array([sc.flows for sc in rows])  # (rows, 3, dim, dim)
    blocks = None if cf.tod else np.array([sc.block for sc in rows])
    log_norm = np.zeros(len(rows))
    done = np.zeros(len(rows), dtype=np.int64)
    # one schedule for every row (one pair): its matrices multiply all states at once
    shared = all(sc is rows[0] for sc in rows)

    def apply(m: np.ndarray, x: np.ndarray) -> np.ndarray:
        return x @ m[0] if shared else np.matmul(x[:, None, :], m)[:, 0, :]

    t = 0
    period = int(length[0]) if np.all(length == length[0]) else 0  # 0: lengths differ
    while len(ids):
        if period:
            p = t % period
            if p == 0:
                x = cr.jump(apply(flows[:, 0], x), count_r)
            elif p == 1:
                x = cf.jump(apply(flows[:, 1], x), count_f)
            elif blocks is None:
                x = cf.jump(apply(flows[:, 2], x), count_f)
            else:
                pick = blocks[np.arange(len(x)), count_f % cf.ell]
                x = np.matmul(x[:, None, :], pick)[:, 0, :]
                count_f += n_minus
            ends = np.arange(len(x)) if p == period - 1 else None
        else:  # try-once-discard on the frequent channel: lengths differ only then
            pos = t % length
            y = apply(flows[:, 2], x)
            first, second = np.flatnonzero(pos == 0), np.flatnonzero(pos == 1)
            if len(first):
                y[first] = apply(flows[first, 0], x[first])
            if len(second):
                y[second] = apply(flows[second, 1], x[second])
            keep = cf.keep[cf.nodes(y, count_f)]
            if len(first):
                keep[first] = cr.keep[cr.nodes(y[first], count_r[first])]
                count_r[first] += 1
            x = y * keep
            ends = np.flatnonzero(pos == length - 1)
        t += 1
        if ends is None or not len(ends):
            continue
        xe = x[ends]
        nrm = np.sqrt(np.einsum("si,si->s", xe, xe))
        ok = np.isfinite(nrm) & (nrm > 0.0)
        done[ids[ends]] += 1
        log_norm[ids[ends[ok]]] += np.log(nrm[ok])
        log_norm[ids[ends[~ok]]] = np.where(np.isfinite(nrm[~ok]), -math.inf, math.inf)
        x[ends[ok]] = xe[ok] / nrm[ok, None]
        retire = t >= stop_at
        retire[ends[~ok]] = True
        if retire.any():
            live = ~retire
            ids, x, length, stop_at, n_minus = (
                ids[live],
                x[live],
                length[live],
                stop_at[live],
                n_minus[live],
            )
            count_r, count_f, flows = count_r[live], count_f[live], flows[live]
            if blocks is not None:
                blocks = blocks[live]
            if len(ids) and not period and np.all(length == length[0]):
                period = int(length[0])
    return log_norm, done
