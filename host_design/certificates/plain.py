"""The error system in plain coordinates, at the plant's epsilon (docs/theory.md A12).

zeta = (delta_x, delta_z) = (x_o - x_p, z_o - z_p) obeys, between transmissions,
from `eqn: plant` and `eqn: observer` with the innovations written through the
ideal errors of `eqn: ideal errors`,

    zeta' = A_c zeta + B_s e_s + B_f e_f + B_w w,   w = (e_us, v1_hat, v2_hat),
    e_s'  = C_s zeta',   e_f' = C_f zeta',

and at a transmission of node j of a channel only that node's rows of the
channel's error are reset (`eqn: Update rules - Observer`); zeta never jumps.
This is the model the direct certificate (direct.py), the periodic analysis
(monodromy.py) and the falsification search (falsify.py) share.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from host_design.plant.plant import Plant


@dataclass(frozen=True)
class PlainSystem:
    """Matrices of the error system in plain coordinates (theory.md A12).

    Attributes
    ----------
    eps : float
        The epsilon the matrices are built for.
    A_c : ndarray, shape (n, n)
        Flow matrix of zeta = (delta_x, delta_z), fast rows divided by eps.
    B_s, B_f : ndarray
        Input matrices of the slow and fast network errors e_s = e_ys, e_f.
    B_u : ndarray
        Input matrix of the held input error e_us (exogenous).
    C_s, C_f : ndarray
        e_s' = C_s zeta', e_f' = C_f zeta'.
    slow_rows, fast_rows : tuple of (first, stop)
        Row blocks of e_s and e_f owned by each node, in node order.
    """

    eps: float
    nx: int
    nz: int
    A_c: np.ndarray
    B_s: np.ndarray
    B_f: np.ndarray
    B_u: np.ndarray
    C_s: np.ndarray
    C_f: np.ndarray
    slow_rows: tuple[tuple[int, int], ...]
    fast_rows: tuple[tuple[int, int], ...]

    @property
    def n(self) -> int:
        """Dimension of zeta."""
        return self.nx + self.nz

    @property
    def k_s(self) -> int:
        """Dimension of e_s."""
        return int(self.C_s.shape[0])

    @property
    def k_f(self) -> int:
        """Dimension of e_f."""
        return int(self.C_f.shape[0])

    @property
    def n_u(self) -> int:
        """Dimension of e_us."""
        return int(self.B_u.shape[1])

    @property
    def B_w(self) -> np.ndarray:
        """Input matrix of w = (e_us, v1_hat, v2_hat): the noise enters with the errors."""
        return np.hstack([self.B_u, self.B_s, self.B_f])

    def flow_matrix(self) -> np.ndarray:
        """F of x' = F x for x = (zeta, e_s, e_f) with w = 0."""
        b = np.hstack([self.B_s, self.B_f])
        top = np.hstack([self.A_c, b])
        return np.vstack([top, self.C_s @ top, self.C_f @ top])

    def reset(self, channel: str, node: int) -> np.ndarray:
        """Jump matrix of x = (zeta, e_s, e_f) when ``node`` of ``channel`` transmits."""
        dim = self.n + self.k_s + self.k_f
        j = np.eye(dim)
        rows = (self.slow_rows if channel == "slow" else self.fast_rows)[node]
        off = self.n + (0 if channel == "slow" else self.k_s)
        for r in range(rows[0], rows[1]):
            j[off + r, off + r] = 0.0
        return j


def plain_system(
    plant: Plant, gains: dict[str, np.ndarray], eps: float | None = None
) -> PlainSystem:
    """The plain-coordinate error system of ``plant`` with observer ``gains``.

    Parameters
    ----------
    plant : Plant
        Validated plant file.
    gains : dict of ndarray
        ``L1s``, ``L1f``, ``L2s``, ``L2f``.
    eps : float, optional
        Epsilon to build for (default: the plant's).
    """
    m = plant.mats
    e = plant.epsilon if eps is None else float(eps)
    l1s, l1f, l2s, l2f = gains["L1s"], gains["L1f"], gains["L2s"], gains["L2f"]
    a_c = np.block(
        [
            [m["A11"] - l1s @ m["C1s"] - l1f @ m["C2s"], m["A12"] - l1f @ m["C2f"]],
            [
                (m["A21"] - l2s @ m["C1s"] - l2f @ m["C2s"]) / e,
                (m["A22"] - l2f @ m["C2f"]) / e,
            ],
        ]
    )
    rows = {
        ch: tuple((nd.first, nd.first + nd.count) for nd in plant.channel_nodes(ch))
        for ch in ("slow", "fast")
    }
    return PlainSystem(
        eps=e,
        nx=plant.n_x,
        nz=plant.n_z,
        A_c=a_c,
        B_s=np.vstack([l1s, l2s / e]),
        B_f=np.vstack([l1f, l2f / e]),
        B_u=np.vstack([m["B1"], m["B2"] / e]),
        C_s=np.hstack([m["C1s"], np.zeros((plant.n_ys, plant.n_z))]),
        C_f=np.hstack([m["C2s"], m["C2f"]]),
        slow_rows=rows["slow"],
        fast_rows=rows["fast"],
    )
