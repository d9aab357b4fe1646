"""Measured conservatism: certified boxes of MATIs against periodic sampling (theory.md A19).

For periodic sampling with periods (h_s, h_f), monodromy.py decides exactly
(round robin, single nodes) whether the error converges. On a log grid of
(h_s, h_f) that gives the empirical stability region; along the edges of
each certified box it gives the largest period of one channel that still
converges with the other channel at its certified MATI, and the ratio
empirical / certified per channel. Periodic sampling is a subset of the
admissible sequences, so each ratio is an upper bound on how conservative the
certificate is (a sequence that is not periodic may diverge earlier).

:func:`write_figure` draws the region and the boxes (log axes) into a PNG.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Generator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from host_design.analysis.falsify import Falsification, falsify
from host_design.analysis.monodromy import growths
from host_design.certificates.plain import PlainSystem, plain_system
from host_design.plant.limits import TAU_LIMIT_S

if TYPE_CHECKING:
    from host_design.certificates.design import DesignPoint
    from host_design.certificates.protocol import ProtocolConstants
    from host_design.plant.plant import Plant

EDGE_RTOL = 0.01  # boundary periods located to 1 %
H_MAX = TAU_LIMIT_S  # s: scan no period beyond what the firmware's clock holds
TOD_BUDGET = 4000  # try-once-discard: transmissions per initial state and grid point
GROWTH_STARTS = 2  # try-once-discard: random initial states per grid point
SCAN_AHEAD = (4, 3)  # try-once-discard edge scans: doublings, bisection levels per batch
FIGURE_NAME = "conservatism.png"  # what the design tool writes into --out
DESIGN_POINTS = 12  # grid points per axis for a design (multinode: about 2 s)
FALSIFY_STEPS = 300  # transmissions per attacked sequence for a design


@dataclass(frozen=True)
class Box:
    """A certified box of MATIs: intervals up to (tau_s, tau_f) on (slow, fast)."""

    label: str
    tau_s: float
    tau_f: float


@dataclass(frozen=True)
class Edge:
    """Empirical limits along the edges of one certified box.

    Attributes
    ----------
    h_s_max, h_f_max : float
        Largest slow period (fast period at the box's tau_f) and largest fast period
        (slow period at the box's tau_s) for which periodic sampling converges: the
        first loss of stability scanning upwards from the box, to 1 %.
    s_open, f_open : bool
        The scan stopped without losing stability (at H_MAX, or where
        try-once-discard exceeds its budget): h_*_max is then only a lower bound.
    ratio_s, ratio_f : float
        h_s_max / tau_s and h_f_max / tau_f (lower bounds when open).
    box_stable : bool
        Whether the corner (tau_s, tau_f) itself converges (it must, if certified).
    """

    box: Box
    h_s_max: float
    h_f_max: float
    s_open: bool
    f_open: bool
    ratio_s: float
    ratio_f: float
    box_stable: bool


@dataclass(frozen=True)
class Conservatism:
    """The empirical stability region and the edges of every certified box."""

    h_s: tuple[float, ...]
    h_f: tuple[float, ...]
    growth: tuple[tuple[float, ...], ...]  # growth[i][j] at (h_s[i], h_f[j]), 1/s
    exact: bool
    edges: tuple[Edge, ...]


Pair = tuple[float, float]
Scan = Generator[list[Pair], dict[Pair, float], tuple[float, bool]]


def _scan(start: float, other: float, slow: bool, doublings: int, levels: int) -> Scan:
    """Scan one axis of a box's edge: returns (largest converging period above ``start``,
    whether the scan stayed open), the other channel's period fixed at ``other``.

    A generator: it yields the (h_s, h_f) it needs next and is sent their growth rates.
    Upwards from ``start`` the period doubles until periodic sampling stops converging,
    then bisection (geometric) locates the edge to EDGE_RTOL. It asks for ``doublings``
    doublings at once, and for every midpoint of the next ``levels`` bisection steps:
    with more than one, more periods than the scan uses, but in one batch (see
    :func:`_run_scans`). The periods it uses, and what it does with them, do not depend
    on how far ahead it asks.
    """

    def at(h: float) -> Pair:
        return (h, other) if slow else (other, h)

    lo, hi = start, min(start * 2.0, H_MAX)
    rising = True
    while rising:
        ahead = [hi]
        while len(ahead) < doublings and ahead[-1] < H_MAX:
            ahead.append(min(ahead[-1] * 2.0, H_MAX))
        got = yield [at(h) for h in ahead]
        for h in ahead:  # hi == h
            v = got[at(h)]
            if math.isnan(v):
                return lo, True
            if not v < 0.0:
                rising = False
                break
            lo = h
            if h >= H_MAX:
                return lo, True
            hi = min(h * 2.0, H_MAX)
    while hi / lo > 1.0 + EDGE_RTOL:
        got = yield [at(m) for m in _midpoints(lo, hi, levels)]
        for _ in range(levels):
            if not hi / lo > 1.0 + EDGE_RTOL:
                break
            mid = math.sqrt(lo * hi)
            v = got[at(mid)]
            if math.isnan(v):
                return lo, True
            if v < 0.0:
                lo = mid
            else:
                hi = mid
    return lo, False


def _midpoints(lo: float, hi: float, levels: int) -> list[float]:
    """Every midpoint the bisection of (lo, hi) can visit in its next ``levels`` steps."""
    if not (levels and hi / lo > 1.0 + EDGE_RTOL):
        return []
    mid = math.sqrt(lo * hi)
    # converging at mid, the bisection goes on in (mid, hi), otherwise in (lo, mid)
    return [mid, *_midpoints(mid, hi, levels - 1), *_midpoints(lo, mid, levels - 1)]


def _run_scans(
    s: PlainSystem, kinds: tuple[str, str], scans: list[Scan]
) -> list[tuple[float, bool]]:
    """Drive ``scans`` side by side: each round evaluates what all of them ask for in one
    :func:`growths` call (try-once-discard iterates a batch of periods at about the cost
    of one)."""
    done: dict[int, tuple[float, bool]] = {}
    asks = {i: next(sc) for i, sc in enumerate(scans)}
    while asks:
        pairs = list(dict.fromkeys(p for ask in asks.values() for p in ask))
        pers = growths(s, pairs, kinds, starts=GROWTH_STARTS, budget=TOD_BUDGET)
        got = {p: per.growth for p, per in zip(pairs, pers, strict=True)}
        for i in list(asks):
            try:
                asks[i] = scans[i].send({p: got[p] for p in asks[i]})
            except StopIteration as stop:
                done[i] = stop.value
                del asks[i]
    return [done[i] for i in range(len(scans))]


def _edges(s: PlainSystem, kinds: tuple[str, str], boxes: list[Box]) -> list[Edge]:
    """The edges of every box: the corner and both scans of all boxes run side by side.

    Try-once-discard asks ahead (SCAN_AHEAD: a few rounds of a few dozen periods instead
    of a few dozen rounds); the exact monodromy costs the same per period in a batch or
    alone, so there each scan asks for one period at a time.
    """
    doublings, levels = SCAN_AHEAD if "tod" in kinds else (1, 1)
    corners = [b.tau_s for b in boxes], [b.tau_f for b in boxes]
    pers = growths(s, list(zip(*corners, strict=True)), kinds, starts=GROWTH_STARTS,
                   budget=TOD_BUDGET)  # fmt: skip
    stable = [per.stable for per in pers]
    scans = []
    for b, ok in zip(boxes, stable, strict=True):
        if ok:
            scans.append(_scan(b.tau_s, b.tau_f, True, doublings, levels))
            scans.append(_scan(b.tau_f, b.tau_s, False, doublings, levels))
    limits = iter(_run_scans(s, kinds, scans))
    edges = []
    for b, ok in zip(boxes, stable, strict=True):
        hs, s_open = next(limits) if ok else (b.tau_s, False)
        hf, f_open = next(limits) if ok else (b.tau_f, False)
        edges.append(Edge(b, hs, hf, s_open, f_open, hs / b.tau_s, hf / b.tau_f, ok))
    return edges


def conservatism(
    s: PlainSystem,
    kinds: tuple[str, str],
    boxes: list[Box],
    points: int = 24,
) -> Conservatism:
    """Periodic-sampling region on a log grid around ``boxes``, and their edges.

    Parameters
    ----------
    s : PlainSystem
        The error system (noise-free).
    kinds : (str, str)
        Protocol kinds of the slow and fast channels.
    boxes : list of Box
        Certified boxes to measure.
    points : int
        Grid points per axis.
    """
    if not boxes:
        raise ValueError("conservatism: no certified box to measure")
    edges = _edges(s, kinds, boxes)
    fin_s = [e.h_s_max for e in edges]
    fin_f = [e.h_f_max for e in edges]
    lo_s, lo_f = min(b.tau_s for b in boxes) / 10.0, min(b.tau_f for b in boxes) / 10.0
    hi_s = 3.0 * max(fin_s + [b.tau_s for b in boxes])
    hi_f = 3.0 * max(fin_f + [b.tau_f for b in boxes])
    g_s, g_f = np.geomspace(lo_s, hi_s, points), np.geomspace(lo_f, hi_f, points)
    pairs = [(float(h1), float(h2)) for h1 in g_s for h2 in g_f]
    pers = growths(s, pairs, kinds, starts=GROWTH_STARTS, budget=TOD_BUDGET)
    exact = all(per.exact for per in pers)
    grid = [tuple(per.growth for per in pers[i * points : (i + 1) * points]) for i in range(points)]
    return Conservatism(
        tuple(float(v) for v in g_s), tuple(float(v) for v in g_f), tuple(grid), exact,
        tuple(edges),
    )  # fmt: skip


@dataclass(frozen=True)
class Measured:
    """The measured conservatism of one design (design.json ``conservatism``).

    Attributes
    ----------
    conservatism : Conservatism
        Region and edges; each edge's ``box.label`` is the method key of its box
        (``direct``, ``direct_max``, ``singular_perturbation``).
    falsification : Mapping[str, Falsification]
        The attack on each direct box, by method key.
    """

    conservatism: Conservatism
    falsification: dict[str, Falsification]

    def edge(self, method: str) -> Edge | None:
        """The edge of the box of ``method``, or None when it had no certified box."""
        return next((e for e in self.conservatism.edges if e.box.label == method), None)

    @property
    def stable_fraction(self) -> float:
        """Fraction of the grid's (h_s, h_f) where periodic sampling converges."""
        g = np.array(self.conservatism.growth)
        return float(np.mean(np.where(np.isnan(g), 0.0, g < 0.0)))


def measure(
    plant: Plant,
    prot_s: ProtocolConstants,
    prot_f: ProtocolConstants,
    point: DesignPoint,
    points: int = DESIGN_POINTS,
    seed: int = 0,
) -> Measured | None:
    """The conservatism of every certified box of ``point`` and the falsification of the
    direct boxes (theory.md A18, A19); None when no method certified a box."""
    s = plain_system(plant, point.gains)
    boxes: list[Box] = []
    fals: dict[str, Falsification] = {}
    for key, c in (("direct", point.direct), ("direct_max", point.direct_max)):
        if c is not None:
            boxes.append(Box(key, c.tau_mati_s, c.tau_mati_f))
            fals[key] = falsify(s, c, prot_s, prot_f, seed=seed, steps=FALSIFY_STEPS)
    ch = point.chain
    same: list[tuple[str, Box]] = []  # a box equal to one already measured is not re-scanned
    if ch is not None and ch.certified:
        box = Box("singular_perturbation", ch.tau_mati_s, ch.tau_mati_f)
        twin = next((b for b in boxes if (b.tau_s, b.tau_f) == (box.tau_s, box.tau_f)), None)
        if twin is None:
            boxes.append(box)
        else:
            same.append((twin.label, box))
    if not boxes:
        return None
    c = conservatism(s, (prot_s.kind, prot_f.kind), boxes, points)
    edges = list(c.edges)
    for label, box in same:
        e = next(e for e in c.edges if e.box.label == label)
        edges.append(replace(e, box=box))
    return Measured(replace(c, edges=tuple(edges)), fals)


def figure_png(c: Conservatism, title: str) -> bytes:
    """The PNG of :func:`write_figure`, as bytes (the design tool writes it atomically
    with its other files)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = _figure(c, title)
    try:
        buf = io.BytesIO()
        fig.savefig(buf, format="png")
    finally:
        plt.close(fig)
    return buf.getvalue()


def _figure(c: Conservatism, title: str) -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hs, hf = np.array(c.h_s), np.array(c.h_f)
    g = np.array(c.growth).T  # rows: h_f
    stable = np.where(np.isnan(g), np.nan, np.where(g < 0, 1.0, 0.0))
    fig, ax = plt.subplots(figsize=(6.4, 5.6), dpi=110)
    ax.contourf(hs, hf, stable, levels=[-0.5, 0.5, 1.5], colors=["#f4c7c3", "#d9ead3"])
    ax.contour(hs, hf, stable, levels=[0.5], colors=["#38761d"], linewidths=1.5)
    styles = ["#1155cc", "#cc0000", "#9900ff", "#e69138"]
    drawn: list[tuple[float, float]] = []
    for i, e in enumerate(c.edges):
        col = styles[i % len(styles)]
        b = e.box
        twin = (b.tau_s, b.tau_f) in drawn  # the same box as an earlier method: dashed on top
        drawn.append((b.tau_s, b.tau_f))
        ax.plot([hs[0], b.tau_s, b.tau_s], [b.tau_f, b.tau_f, hf[0]], color=col,
                lw=1.5 if twin else 2.5, ls="--" if twin else "-",
                label=f"{b.label}: ({b.tau_s:.3g} s, {b.tau_f:.3g} s)")  # fmt: skip
        ax.plot([e.h_s_max], [b.tau_f], ">" if e.s_open else "o", color=col, ms=5)
        ax.plot([b.tau_s], [e.h_f_max], "^" if e.f_open else "s", color=col, ms=5)
    if c.edges:
        ax.plot([], [], "o", color="0.35", ms=5,
                label="o / s: largest converging h_s / h_f along the box's edge")  # fmt: skip
        ax.plot([], [], ">", color="0.35", ms=5, label="> / ^: the scan ended still converging")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("slow period h_s (s)")
    ax.set_ylabel("fast period h_f (s)")
    kind = "exact monodromy" if c.exact else "empirical growth (try-once-discard)"
    ax.set_title(f"{title}\nperiodic sampling converges in green ({kind})", fontsize=9)
    # below the axes: inside, it would hide a box edge or a marker whatever its corner
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, frameon=False)
    fig.tight_layout()
    return fig


def write_figure(c: Conservatism, path: Path, title: str) -> Path:
    """Draw ``c`` into the PNG ``path`` (log axes); written to a temporary file, then renamed.

    A symlink at ``path`` is replaced, never followed.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    fig = _figure(c, title)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".conservatism-", suffix=".png", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fig.savefig(fh, format="png")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    finally:
        plt.close(fig)
    return path
