"""Benchmark (not a test): design time of the examples and of random plants.

``python -m host_design.bench`` prints one line per case: the paper example
(target: under 10 s on the project's 2-core machine), the paper synthesis,
the multi-node example, and seeded random plants with n_x = n_z = 2, 5, 10,
their outputs split over several slow and fast nodes (round robin / TOD),
given gains L1s = 0.5 I (analysis with the full a_rho and lambda grids).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from host_design.design import Designer
from host_design.errors import DesignError
from host_design.plant import load_plant, parse_plant

EXAMPLES = Path(__file__).resolve().parent / "examples"
PAPER_TARGET_S = 10.0


def random_plant(n: int, seed: int) -> dict[str, Any]:
    """A seeded, well-conditioned plant with n slow and n fast states and outputs."""
    rng = np.random.default_rng(seed)
    a11 = -np.eye(n) + 0.3 * rng.standard_normal((n, n)) / np.sqrt(n)
    a22 = -2.0 * np.eye(n) + 0.3 * rng.standard_normal((n, n)) / np.sqrt(n)
    rows = lambda m: [[float(v) for v in r] for r in m]  # noqa: E731
    nodes = []
    for ch in ("slow", "fast"):
        first = 0
        while first < n:
            count = min(2, n - first)
            nodes.append({"name": f"{ch}{first}", "channel": ch, "first": first, "count": count})
            first += count
    nodes.append({"name": "u", "channel": "input", "first": 0, "count": 1})
    return {
        "name": f"random_n{n}",
        "epsilon": 0.001,
        "A11": rows(a11),
        "A12": rows(0.1 * rng.standard_normal((n, n))),
        "A21": rows(0.1 * rng.standard_normal((n, n))),
        "A22": rows(a22),
        "B1": rows(0.1 * rng.standard_normal((n, 1))),
        "B2": rows(np.zeros((n, 1))),
        "C1s": rows(np.eye(n)),
        "C2s": rows(0.1 * rng.standard_normal((n, n))),
        "C2f": rows(np.eye(n)),
        "node": nodes,
        "protocol": {"slow": "round_robin", "fast": "tod"},
        "timing": {"tau_mati_s": 0.002, "tau_miati_s": 0.0015},
        "gains": {
            "mode": "given",
            "L1s": rows(0.5 * np.eye(n)),
            "L1f": rows(np.zeros((n, n))),
            "L2s": rows(np.zeros((n, n))),
            "L2f": rows(np.zeros((n, n))),
        },
    }


def _time(label: str, make: Any) -> float:
    t0 = time.perf_counter()
    try:
        plant = make()
        dz = Designer(plant)
        pt = dz.run()
        dt = time.perf_counter() - t0
        print(
            f"{label:<24} {dt:8.3f} s  evaluations={pt.evaluations:<4} "
            f"eps*={pt.app.eps_star:.3g} T_s={pt.T_s:.4g} s"
        )
    except DesignError as exc:
        dt = time.perf_counter() - t0
        print(f"{label:<24} {dt:8.3f} s  design error: {exc}")
    return dt


def main() -> int:
    print("host_design benchmark: design time (wall clock, this machine)")
    t_paper = _time("paper (analysis)", lambda: load_plant(EXAMPLES / "paper.toml"))
    _time("paper_synth (search)", lambda: load_plant(EXAMPLES / "paper_synth.toml"))
    _time("multinode (search)", lambda: load_plant(EXAMPLES / "multinode.toml"))
    for n in (2, 5, 10):
        _time(f"random n_x=n_z={n}", lambda n=n: parse_plant(random_plant(n, seed=n)))
    ok = t_paper < PAPER_TARGET_S
    verdict = "met" if ok else "MISSED"
    print(f"paper example: {t_paper:.3f} s, target < {PAPER_TARGET_S:g} s: {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
