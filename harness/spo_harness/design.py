"""design.json (written by host_design) as numpy matrices.

design.json is read only through host_design.outputs.schema, the one Python reader of
the file (its schema checks every key, shape and the node layout); this module
gives the harness analysis its view of it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from host_design.errors import DesignJsonError
from host_design.outputs.schema import DesignDocument, read_design_json

from .paths import HarnessToolError

CHANNELS = {"slow": 0, "fast": 1, "input": 2}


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
    raw: dict[str, Any]
    # coords of design.json: the coefficients of H-bar (host_design.certificates.matrices)
    Hx: np.ndarray
    Hys: np.ndarray
    Hus: np.ndarray
    Hv2: np.ndarray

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
        """Hbar(delta_x, e_ys, e_us, v-hat) ("Change of coordinates"), one row per sample.

        Hbar = Hx delta_x + Hys (e_ys + v1hat) + Hv2 v2hat + Hus e_us with the
        coefficients of design.json ``coords``, which host_design.certificates.matrices computes
        (the one place H-bar is formed in Python).
        """
        return dx @ self.Hx.T + (e_ys + v1h) @ self.Hys.T + v2h @ self.Hv2.T + e_us @ self.Hus.T


def from_document(doc: DesignDocument) -> Design:
    """The harness's view of a design.json checked by host_design.outputs.schema."""
    nodes = [Node(n.name, CHANNELS[n.channel], n.first, n.count) for n in doc.nodes]
    return Design(
        name=doc.name, eps=doc.epsilon, nodes=nodes, raw=doc.raw,
        **dict(doc.mats), **dict(doc.gains), **dict(doc.coords),
    )  # fmt: skip


def load_design(path: Path) -> Design:
    """design.json, checked key by key; HarnessToolError names the file and what is wrong."""
    try:
        return from_document(read_design_json(path))
    except DesignJsonError as e:
        raise HarnessToolError(str(e)) from None
