"""design.json (written by host_design) as numpy matrices."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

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


def load_design(path: Path) -> Design:
    try:
        raw = json.loads(Path(path).read_text())
        p, g = raw["plant"], raw["gains"]
        mats = {
            k: np.array(p[k], dtype=float)
            for k in ("A11", "A12", "A21", "A22", "B1", "B2", "C1s", "C2s", "C2f")
        }
        gains = {k: np.array(g[k], dtype=float) for k in ("L1s", "L1f", "L2s", "L2f")}
        nodes = [
            Node(n["name"], CHANNELS[n["channel"]], int(n["first"]), int(n["count"]))
            for n in raw["nodes"]
        ]
        return Design(
            name=raw["name"], eps=float(p["epsilon"]), nodes=nodes, raw=raw, **mats, **gains
        )
    except (OSError, KeyError, ValueError, TypeError) as e:
        raise HarnessToolError(f"cannot read design {path}: {e}") from e
