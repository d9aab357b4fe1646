"""Benchmark (not a test): design time, the certificates and their targets.

``python -m host_design.bench`` prints, for the paper example, the paper
synthesis, the multi-node example and seeded random plants (n_x = n_z = 2, 5,
10, outputs split over several slow and fast nodes, both protocol
assignments), the design time, the issued certificate (or the reason none is
issued), the direct certificate at the reference pair and its largest MATIs,
and the repaired chain's eps*. Then the targets of the certificates
(theory.md A12-A19) on the paper's Section 6 design, each with its measured
value:

* the direct certificate certifies tau_mati^s >= 0.15 s and tau_mati^f >= 7.2 ms;
* the repaired singular-perturbation chain reaches eps* >= 1e-3;
* the falsification search finds no counterexample inside the certified boxes;
* the ratio empirical / certified MATI per channel (periodic sampling), and
  the figure of the boxes against the empirical region
  (``build/bench/conservatism_paper.png``);
* the paper example designs in under 10 s (with its certificates).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from host_design.analysis.conservatism import Box, conservatism, write_figure
from host_design.analysis.falsify import falsify
from host_design.certificates.certify import issued_certificate
from host_design.certificates.design import Designer, DesignPoint
from host_design.certificates.plain import plain_system
from host_design.errors import DesignError
from host_design.plant.plant import Plant, load_plant, parse_plant

EXAMPLES = Path(__file__).resolve().parent / "examples"
FIGURE = Path("build") / "bench" / "conservatism_paper.png"
PAPER_TARGET_S = 10.0
TARGET_TAU_S, TARGET_TAU_F = 0.15, 7.2e-3
TARGET_EPS_CHAIN = 1e-3


def random_plant(
    n: int, seed: int, protocols: tuple[str, str] = ("round_robin", "tod")
) -> dict[str, Any]:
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
        "protocol": {"slow": protocols[0], "fast": protocols[1]},
        "timing": {"tau_mati_s": 0.002, "tau_miati_s": 0.0015},
        "gains": {
            "mode": "given",
            "L1s": rows(0.5 * np.eye(n)),
            "L1f": rows(np.zeros((n, n))),
            "L2s": rows(np.zeros((n, n))),
            "L2f": rows(np.zeros((n, n))),
        },
    }


def _g(v: float) -> str:
    return f"{v:.4g}" if math.isfinite(v) else str(v)


def _case(label: str, make: Any) -> tuple[float, Plant | None, Designer | None, DesignPoint | None]:
    t0 = time.perf_counter()
    try:
        plant = make()
        dz = Designer(plant)
        pt = dz.run()
    except DesignError as exc:
        dt = time.perf_counter() - t0
        print(f"{label:<30} {dt:8.3f} s  design error: {exc}")
        return dt, None, None, None
    dt = time.perf_counter() - t0
    issued = issued_certificate(plant, pt)
    print(f"{label:<30} {dt:8.3f} s  evaluations={pt.evaluations:<4} issued: {issued.method}"
          + (f" (tau_s={_g(issued.tau_mati_s)} s, tau_f={_g(issued.tau_mati_f)} s)"
             if issued.certified else ""))  # fmt: skip
    d, dm, ch = pt.direct, pt.direct_max, pt.chain
    if d is not None:
        dd = d.diss
        print(f"{'':<41}direct at the reference pair: tau_s={_g(d.tau_mati_s)} s "
              f"tau_f={_g(d.tau_mati_f)} s, DISS gains {_g(dd.gamma_v1)}, "
              f"{_g(dd.gamma_v2)}, {_g(dd.gamma_udot)}, rate {_g(dd.rate)}/s")  # fmt: skip
    if dm is not None:
        print(
            f"{'':<41}direct, largest MATIs: tau_s={_g(dm.tau_mati_s)} s "
            f"tau_f={_g(dm.tau_mati_f)} s (t = {_g(dm.t_factor)} x the reference pair)"
        )
    if ch is not None:
        print(
            f"{'':<41}repaired chain: eps*={_g(ch.eps_star)} (paper chain {_g(pt.app.eps_star)}),"
            f" {'certifies' if ch.certified else 'does not certify'} eps={_g(plant.epsilon)}"
        )
    for key, why in sorted(pt.refusals.items()):
        print(f"{'':<41}{key} refused: {why}")
    if not issued.certified:
        print(f"{'':<41}no certificate: {issued.reason}")
    return dt, plant, dz, pt


def _verdict(ok: bool) -> str:
    return "met" if ok else "MISSED"


def main() -> int:
    print("host_design benchmark: design time and certificates (wall clock, this machine)")
    t_paper, plant, dz, pt = _case("paper (analysis)", lambda: load_plant(EXAMPLES / "paper.toml"))
    _case("paper_synth (search)", lambda: load_plant(EXAMPLES / "paper_synth.toml"))
    _case("multinode (search)", lambda: load_plant(EXAMPLES / "multinode.toml"))
    for n in (2, 5, 10):
        for prot in (("round_robin", "tod"), ("tod", "round_robin")):
            make = lambda n=n, prot=prot: parse_plant(random_plant(n, n, prot))  # noqa: E731
            _case(f"random n={n} {prot[0]}/{prot[1]}", make)
    print()
    print("targets on the paper's Section 6 design (eps = 0.016):")
    if pt is None or plant is None or dz is None:
        print("paper example: no design: every target MISSED")
        return 0
    d, dm, ch = pt.direct, pt.direct_max, pt.chain
    ok = d is not None and d.tau_mati_s >= TARGET_TAU_S and d.tau_mati_f >= TARGET_TAU_F
    got = f"{_g(d.tau_mati_s)} s, {_g(d.tau_mati_f * 1e3)} ms" if d is not None else "refused"
    print(f"direct certifies tau_s >= 0.15 s and tau_f >= 7.2 ms: {_verdict(ok)} ({got})")
    if dm is not None:
        print(f"direct, largest certified MATIs: tau_s = {_g(dm.tau_mati_s)} s "
              f"({_g(dm.tau_mati_s / TARGET_TAU_S)} x 0.15 s), "
              f"tau_f = {_g(dm.tau_mati_f * 1e3)} ms "
              f"({_g(dm.tau_mati_f / TARGET_TAU_F)} x 7.2 ms)")  # fmt: skip
    okc = ch is not None and ch.eps_star >= TARGET_EPS_CHAIN
    print(
        f"repaired chain eps* >= 1e-3: {_verdict(okc)} "
        f"(eps* = {_g(ch.eps_star) if ch else 'refused'}; the paper's chain, sound: "
        f"{_g(pt.app.eps_star)})"
    )
    s = plain_system(plant, pt.gains)
    boxes = []
    for label, c in (("direct, reference pair", d), ("direct, largest", dm)):
        if c is not None:
            t0 = time.perf_counter()
            res = falsify(s, c, dz.ps, dz.pf, seed=0, steps=300)
            found = "no counterexample" if res.holds else "COUNTEREXAMPLE"
            print(f"falsification of the {label} box: {found}"
                  f" ({res.steps} transmissions; largest flow excess {res.flow_excess:.3g}, jump "
                  f"excess {res.jump_excess:.3g}, periodic margin {res.growth_margin:.3g}; "
                  f"{time.perf_counter() - t0:.1f} s)")  # fmt: skip
            boxes.append(Box(f"direct ({'reference' if c is d else 'largest'})", c.tau_mati_s,
                             c.tau_mati_f))  # fmt: skip
    if ch is not None and ch.certified:
        boxes.append(Box("repaired chain", ch.tau_mati_s, ch.tau_mati_f))
    if boxes:
        t0 = time.perf_counter()
        cons = conservatism(s, (dz.ps.kind, dz.pf.kind), boxes)
        for e in cons.edges:
            lo_s = ">= " if e.s_open else ""
            lo_f = ">= " if e.f_open else ""
            print(
                f"empirical / certified ({e.box.label}): slow {lo_s}{_g(e.ratio_s)} "
                f"(periodic sampling converges up to h_s = {_g(e.h_s_max)} s at h_f = "
                f"{_g(e.box.tau_f)} s), fast {lo_f}{_g(e.ratio_f)} (up to h_f = "
                f"{_g(e.h_f_max)} s at h_s = {_g(e.box.tau_s)} s)"
            )
        write_figure(cons, FIGURE, "paper design: certified boxes vs periodic sampling")
        print(f"figure: {FIGURE} ({time.perf_counter() - t0:.1f} s)")
    print(
        f"paper example: {t_paper:.3f} s with its certificates, target < {PAPER_TARGET_S:g} s: "
        f"{_verdict(t_paper < PAPER_TARGET_S)}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
