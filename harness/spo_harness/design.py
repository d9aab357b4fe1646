"""design.json (written by host_design) as numpy matrices."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .paths import HarnessToolError


@dataclass
class Node:
    name: str
    channel: int  # 0 slow, 1 fast, 2 input
    first: int
    count: int


@dataclass
class Design:
    name: str
    eps: float
    A11: np.ndarray
    A12: np.ndarray
    A21: np.ndarray
    A22: np.ndarray
    B1: np.ndarray
    B2: np.ndarray
    C1s: np.ndarray
    C2s: np.ndarray
    C2f: np.ndarray
    L1s: np.ndarray
    L1f: np.ndarray
    L2s: np.ndarray
    L2f: np.ndarray
    nodes: list[Node]
    raw: dict[str, object]

    @property
    def n_x(self) -> int:
        return self.A11.shape[0]

    @property
    def n_z(self) -> int:
        return self.A22.shape[0]

    def flow_matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """A, B, Ls, Lf of eqn: observer written as w' = A w + B u + Ls r_s + Lf r_f, w = (x, z)."""
        e = self.eps
        A = np.block([[self.A11, self.A12], [self.A21 / e, self.A22 / e]])
        B = np.vstack([self.B1, self.B2 / e])
        Ls = np.vstack([self.L1s, self.L2s / e])
        Lf = np.vstack([self.L1f, self.L2f / e])
        return A, B, Ls, Lf

    def hbar(
        self, dx: np.ndarray, e_ys: np.ndarray, e_us: np.ndarray, v1h: np.ndarray, v2h: np.ndarray
    ) -> np.ndarray:
        """Hbar(delta_x, e_ys, e_us, v-hat) ("Change of coordinates"), one row per sample."""
        A11f = self.A22 - self.L2f @ self.C2f  # eqn: A11f - Observer
        Kx = self.A21 - self.L2s @ self.C1s - self.L2f @ self.C2s
        rhs = dx @ Kx.T + (e_ys + v1h) @ self.L2s.T + v2h @ self.L2f.T + e_us @ self.B2.T
        return -np.linalg.solve(A11f, rhs.T).T


CHANNELS = {"slow": 0, "fast": 1, "input": 2}


def _key(obj: object, key: str, where: str) -> Any:
    if not isinstance(obj, dict):
        raise HarnessToolError(f"{where.rstrip('.') or 'the top level'} must be an object")
    if key not in obj:
        raise HarnessToolError(f"missing key {where}{key}")
    return obj[key]


def _matrix(obj: object, key: str, where: str, rows: int | None, cols: int | None) -> np.ndarray:
    """A matrix given as a non-empty list of equal-length rows of numbers."""
    v = _key(obj, key, where)
    name = where + key
    if (
        not isinstance(v, list)
        or not v
        or not all(isinstance(r, list) and r and len(r) == len(v[0]) for r in v)
        or not all(isinstance(x, int | float) and not isinstance(x, bool) for r in v for x in r)
    ):
        raise HarnessToolError(f"{name} must be a non-empty list of equal-length rows of numbers")
    m = np.array(v, dtype=float)
    if not np.all(np.isfinite(m)):
        raise HarnessToolError(f"{name} must hold finite numbers")
    if (rows is not None and m.shape[0] != rows) or (cols is not None and m.shape[1] != cols):
        want = f"{rows if rows is not None else 'n'}x{cols if cols is not None else 'm'}"
        raise HarnessToolError(f"{name} is {m.shape[0]}x{m.shape[1]}, expected {want}")
    return m


def _integer(obj: object, key: str, where: str, lo: int, hi: int) -> int:
    v = _key(obj, key, where)
    if isinstance(v, bool) or not isinstance(v, int | float) or v != int(v) or not lo <= v <= hi:
        raise HarnessToolError(f"{where}{key} must be an integer in [{lo}, {hi}]")
    return int(v)


def _parse(raw: object) -> Design:
    """The checks of harness/src/design.cpp (keys, shapes, node layout), in Python."""
    name = _key(raw, "name", "")
    if not isinstance(name, str):
        raise HarnessToolError("name must be a string")
    p, g = _key(raw, "plant", ""), _key(raw, "gains", "")
    eps = _key(p, "epsilon", "plant.")
    if isinstance(eps, bool) or not isinstance(eps, int | float) or not 0 < eps < math.inf:
        raise HarnessToolError("plant.epsilon must be a number > 0")
    A11 = _matrix(p, "A11", "plant.", None, None)
    nx = A11.shape[0]
    A22 = _matrix(p, "A22", "plant.", None, None)
    nz = A22.shape[0]
    if A11.shape[1] != nx or A22.shape[1] != nz:
        raise HarnessToolError("plant.A11 and plant.A22 must be square")
    B1 = _matrix(p, "B1", "plant.", nx, None)
    nu = B1.shape[1]
    C1s = _matrix(p, "C1s", "plant.", None, nx)
    C2s = _matrix(p, "C2s", "plant.", None, nx)
    nys, nyf = C1s.shape[0], C2s.shape[0]
    mats = {
        "A11": A11,
        "A12": _matrix(p, "A12", "plant.", nx, nz),
        "A21": _matrix(p, "A21", "plant.", nz, nx),
        "A22": A22,
        "B1": B1,
        "B2": _matrix(p, "B2", "plant.", nz, nu),
        "C1s": C1s,
        "C2s": C2s,
        "C2f": _matrix(p, "C2f", "plant.", nyf, nz),
        "L1s": _matrix(g, "L1s", "gains.", nx, nys),
        "L1f": _matrix(g, "L1f", "gains.", nx, nyf),
        "L2s": _matrix(g, "L2s", "gains.", nz, nys),
        "L2f": _matrix(g, "L2f", "gains.", nz, nyf),
    }
    raw_nodes = _key(raw, "nodes", "")
    if not isinstance(raw_nodes, list) or not raw_nodes:
        raise HarnessToolError("nodes must be a non-empty list")
    sizes = {0: nys, 1: nyf, 2: nu}
    covered = {ch: [0] * n for ch, n in sizes.items()}
    nodes = []
    for i, n in enumerate(raw_nodes):
        w = f"nodes[{i}]."
        ch_name = _key(n, "channel", w)
        if ch_name not in CHANNELS:
            raise HarnessToolError(f"{w}channel is {ch_name!r}, expected slow, fast or input")
        node = Node(
            str(_key(n, "name", w)),
            CHANNELS[ch_name],
            _integer(n, "first", w, 0, 255),
            _integer(n, "count", w, 1, 255),
        )
        if nodes and node.channel < nodes[-1].channel:
            raise HarnessToolError("nodes must list all slow, then fast, then input nodes")
        if node.first + node.count > sizes[node.channel]:
            raise HarnessToolError(f"{w}rows outside the channel's {sizes[node.channel]} rows")
        for r in range(node.first, node.first + node.count):
            covered[node.channel][r] += 1
        nodes.append(node)
    if any(c != 1 for rows in covered.values() for c in rows):
        raise HarnessToolError("the nodes must cover every row of every channel exactly once")
    for section, keys in (
        ("timing", ("tau_mati_s", "tau_miati_s", "tau_mati_f", "tau_miati_f", "tau_mati_u")),
        ("diss", ("k", "rate", "gamma_v1", "gamma_v2", "gamma_udot")),
        ("fixed", ("q_sig", "q_coef")),
    ):
        for k in keys:
            v = _key(_key(raw, section, ""), k, f"{section}.")
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise HarnessToolError(f"{section}.{k} must be a number")
    assert isinstance(raw, dict)
    return Design(name=name, eps=float(eps), nodes=nodes, raw=raw, **mats)


def load_design(path: Path) -> Design:
    """design.json, checked key by key; HarnessToolError names the file and what is wrong."""
    try:
        raw = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise HarnessToolError(f"design.json {path}: cannot read it as JSON: {e}") from e
    try:
        return _parse(raw)
    except HarnessToolError as e:
        raise HarnessToolError(f"design.json {path}: {e}") from None
