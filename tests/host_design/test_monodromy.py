"""The periodic-sampling analysis (docs/theory.md A17) against the independent simulation.

hybrid.simulate runs plant, network and observer in physical coordinates
(its own matrices, built from the plant file and gains, its own protocol
logic); monodromy.py multiplies the flow and reset matrices of plain.py.
With the same periodic schedule the two must give the same error states, the
spectral radius must predict the simulated growth, and the empirical edges
of the stability region must separate converging from diverging runs.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hybrid import Model, Scenario, design_full, random_plant_doc, simulate

from host_design.analysis.conservatism import Box, conservatism, write_figure
from host_design.analysis.monodromy import growth, monodromy
from host_design.certificates.plain import plain_system


@pytest.fixture(scope="module")
def designs(paper, random_cases, tmp_path_factory) -> dict[str, dict[str, Any]]:
    out = {"paper": paper, "rand0n": random_cases["rand0n"]}
    raw_rr = random_plant_doc(0, False, True)  # rand0n with round robin on both channels
    raw_rr["protocol"] = {"slow": "round_robin", "fast": "round_robin"}
    raw_rr["name"] = "rand0rr"
    out["rand0rr"] = design_full(raw_rr, tmp_path_factory.mktemp("rand0rr"))
    return out


def periodic_events(n: int, bases: int) -> list[tuple[int, str]]:
    """Ticks of h_f / 2: in each base period of n fast intervals the slow transmission
    sits in the middle of the first one (monodromy's phase 0.5)."""
    ev = []
    for b in range(bases):
        t0 = 2 * n * b
        ev.append((t0 + 1, "slow"))
        ev += [(t0 + 2 * k, "fast") for k in range(1, n + 1)]
    return ev


def plain_state(rec: dict[str, Any]) -> np.ndarray:
    xi = rec["xi"]
    return np.concatenate([xi["dx"], xi["dz"], xi["eys"], xi["ef"]])


def run_periodic(case: dict[str, Any], h_s: float, n: int, bases: int, seed: int = 0):
    m = Model(case["doc"])
    eps = case["plant"].epsilon
    h_f = h_s / n
    sc = Scenario(eps, bases * h_s + 1e-9, "periodic", 0.0, 0.0, 0.0, 0.0, 0.0, seed=seed)
    rng = np.random.default_rng(seed)
    x0, z0 = rng.uniform(-1, 1, m.nx), rng.uniform(-1, 1, m.nz)
    run = simulate(m, sc, x0, z0, periodic_events(n, bases), h_f / 2.0)
    ends = [plain_state(r) for r in run["trace"] if r["event"] == "fast"][n - 1 :: n]
    return m, plain_state(run["trace"][0]), ends


@pytest.mark.parametrize("name, h_s, n", [("paper", 0.15, 21), ("paper", 40.0, 6),
                                          ("rand0rr", 0.02, 8), ("rand0rr", 0.05, 3)])  # fmt: skip
def test_monodromy_matches_the_independent_simulation(designs, name, h_s, n):
    case = designs[name]
    s = plain_system(case["plant"], case["point"].gains)
    ell = len(s.slow_rows) * len(s.fast_rows)
    phi, period, hs, hf = monodromy(s, h_s, h_s / n)
    assert hs == pytest.approx(h_s) and hf == pytest.approx(h_s / n)
    assert period == pytest.approx(ell * h_s)
    _m, x0, ends = run_periodic(case, h_s, n, 3 * ell)
    for k in (1, 2, 3):
        pred = np.linalg.matrix_power(phi, k) @ x0
        sim = ends[k * ell - 1]
        assert np.linalg.norm(sim - pred) <= 1e-8 * (1.0 + np.linalg.norm(x0)), k


@pytest.mark.parametrize("name, h_s, n", [("paper", 40.0, 6), ("rand0rr", 0.05, 3)])
def test_spectral_radius_predicts_the_simulated_growth(designs, name, h_s, n):
    case = designs[name]
    s = plain_system(case["plant"], case["point"].gains)
    kinds = (case["designer"].ps.kind, case["designer"].pf.kind)
    per = growth(s, h_s, h_s / n, kinds)
    assert per.exact
    ell = len(s.slow_rows) * len(s.fast_rows)
    bases = 60 * ell
    _m, _x0, ends = run_periodic(case, h_s, n, bases, seed=2)
    # after the transient the norm follows rho^k: compare rates over the second half
    a, b = ends[bases // 2 - 1], ends[-1]
    rate = math.log(np.linalg.norm(b) / np.linalg.norm(a)) / ((bases - bases // 2) * h_s)
    assert rate == pytest.approx(per.growth, rel=0.05, abs=1e-4)


def test_try_once_discard_growth_estimate_agrees_with_the_simulation(designs):
    case = designs["rand0n"]
    s = plain_system(case["plant"], case["point"].gains)
    assert case["designer"].pf.kind == "tod"
    h_s, n = 0.05, 3
    per = growth(s, h_s, h_s / n, ("round_robin", "tod"), periods=80)
    assert not per.exact
    bases = 80
    _m, _x0, ends = run_periodic(case, h_s, n, bases, seed=3)
    a, b = ends[bases // 2 - 1], ends[-1]
    rate = math.log(np.linalg.norm(b) / np.linalg.norm(a)) / ((bases - bases // 2) * h_s)
    assert rate == pytest.approx(per.growth, rel=0.25, abs=0.05)


def test_the_edges_separate_converging_from_diverging_runs(designs):
    """The paper design: periodic sampling stays stable far beyond the certified slow MATI
    (the slow error mode is -0.0022/s); below the measured edge the independent simulation
    converges, at twice the edge it diverges."""
    case = designs["paper"]
    pt = case["point"]
    s = plain_system(case["plant"], pt.gains)
    kinds = (case["designer"].ps.kind, case["designer"].pf.kind)
    cons = conservatism(s, kinds, [Box("direct", pt.direct_max.tau_mati_s,
                                       pt.direct_max.tau_mati_f)], points=6)  # fmt: skip
    edge = cons.edges[0]
    assert edge.box_stable and not edge.s_open and edge.ratio_s > 1.0 and edge.ratio_f > 1.0
    assert edge.h_s_max > 100.0  # hundreds of seconds; the certified box is 15 s
    tau_f = pt.direct_max.tau_mati_f
    for factor, converges in ((0.5, True), (2.0, False)):
        h_s = factor * edge.h_s_max
        n = math.ceil(h_s / tau_f)
        _m, _x0, ends = run_periodic(case, h_s, n, 6, seed=5)
        grow = np.linalg.norm(ends[-1]) / np.linalg.norm(ends[1])
        assert (grow < 1.0) == converges, (factor, grow)


def test_figure_is_written_atomically_and_replaces_a_symlink(designs, tmp_path):
    case = designs["paper"]
    pt = case["point"]
    s = plain_system(case["plant"], pt.gains)
    cons = conservatism(s, ("single", "single"), [Box("d", pt.direct.tau_mati_s,
                                                      pt.direct.tau_mati_f)], points=5)  # fmt: skip
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    link = tmp_path / "fig.png"
    link.symlink_to(victim)
    out = write_figure(cons, link, "paper")
    assert out == link and not link.is_symlink()
    assert link.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert victim.read_text() == "keep me"
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
