"""Constants of `Assumption UGES protocol` for the supported protocols.

The paper cites Nesic & Teel (2004), "Input-output stability properties of
networked control systems" (IEEE TAC 49(10)), for UGES protocols. With ell
nodes on a channel, the Lyapunov functions used here are (docs/theory.md):

* single node (the paper's example): h = 0, W = |e|, a_W = abar_W = 1,
  lambda = 0, M = 1.
* round robin: W(k, e)^2 = sum_i r_i(k) |e_i|^2 where r_i(k) in 1..ell is the
  number of transmissions until node i is served, so |e| <= W <= sqrt(ell)|e|,
  W(k+1, h(k, e))^2 = W^2 - |e|^2 <= (1 - 1/ell) W^2, |dW/de| <= sqrt(ell):
  a_W = 1, abar_W = sqrt(ell), lambda = sqrt((ell-1)/ell), M = sqrt(ell).
* try-once-discard (the node with the largest |e_i| transmits): W = |e|,
  |h(e)|^2 <= (1 - 1/ell)|e|^2: a_W = abar_W = 1, lambda = sqrt((ell-1)/ell), M = 1.

On the slow side e_s = (e_ys, e_us): the input is sent with every slow
transmission (h_s resets e_us each time), which adds a block with r = 1 and
changes none of the constants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ProtocolConstants:
    """W, lambda and M of `Assumption UGES protocol` (`eqn: W sandwich bound`, `eqn: W jump`)."""

    kind: str
    nodes: int
    a_w: float  # underline a_W
    abar_w: float  # overline a_W
    lam: float  # lambda
    m: float  # M (bound on |dW/de|)

    def as_dict(self) -> dict[str, float | int | str]:
        return {
            "kind": self.kind,
            "nodes": self.nodes,
            "a_W": self.a_w,
            "abar_W": self.abar_w,
            "lambda": self.lam,
            "M": self.m,
        }


def protocol_constants(kind: str, nodes: int) -> ProtocolConstants:
    """The UGES constants of protocol ``kind`` on a channel with ``nodes`` nodes."""
    if nodes < 1:
        raise ValueError(f"protocol {kind}: needs at least one node, got {nodes}")
    if kind == "single" or nodes == 1:
        if kind == "single" and nodes != 1:
            raise ValueError(f"protocol single: needs exactly one node, got {nodes}")
        return ProtocolConstants(kind, nodes, 1.0, 1.0, 0.0, 1.0)
    lam = math.sqrt((nodes - 1) / nodes)
    if kind == "round_robin":
        root = math.sqrt(nodes)
        return ProtocolConstants(kind, nodes, 1.0, root, lam, root)
    if kind == "tod":
        return ProtocolConstants(kind, nodes, 1.0, 1.0, lam, 1.0)
    raise ValueError(f"unknown protocol {kind!r}")
