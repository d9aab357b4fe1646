"""Objectives other than eps*·T*, and a failing re-verification reaching the CLI."""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

import host_design.certificates.lmi as lmi
from host_design.certificates.design import A_RHO_GRID, Designer
from host_design.cli import main
from host_design.plant.plant import parse_plant

ROOT = Path(__file__).resolve().parents[2]
PAPER = tomllib.loads((ROOT / "host_design/examples/paper.toml").read_text())


def _free_rho(objective: str) -> Designer:
    doc = copy.deepcopy(PAPER)
    del doc["design"]["a_rho_s"], doc["design"]["a_rho_f"]
    doc["design"]["objective"] = objective
    return Designer(parse_plant(doc))


@pytest.mark.parametrize("objective", ["gamma", "tau_mati_s"])
def test_small_gamma_objectives_pick_the_smallest_a_rho(objective):
    # gamma_f = sqrt(a_rho_f) when L2f = 0 and gamma_s grows with a_rho_s (by the LMI's
    # bottom-right block), so both objectives prefer the smallest grid value
    pt = _free_rho(objective).run()
    assert pt.slow.a_rho == min(A_RHO_GRID)
    if objective == "gamma":
        assert pt.fast.a_rho == min(A_RHO_GRID)
        assert pt.fast.gamma == pytest.approx(math.sqrt(min(A_RHO_GRID)), rel=1e-6)
    assert pt.score == pytest.approx(
        -(pt.slow.gamma + pt.fast.gamma) if objective == "gamma" else pt.T_s
    )


def test_a_solver_result_failing_reverification_is_an_error(monkeypatch, tmp_path, capsys):
    original = lmi._solve

    def corrupt(prob, condition):
        name = original(prob, condition)
        for v in prob.variables():
            if v.shape and v.shape[0] == v.shape[-1] and len(v.shape) == 2:
                v.value = -np.eye(v.shape[0])  # an indefinite "P"
        return name

    monkeypatch.setattr(lmi, "_solve", corrupt)
    rc = main(["design", str(ROOT / "host_design/examples/paper.toml"), "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert "failed re-verification" in err
    assert not (tmp_path / "design.json").exists()


@pytest.mark.slow
@pytest.mark.parametrize("objective", ["mati", "noise"])
def test_the_search_on_the_direct_certificate(objective):
    """Objective ``mati`` maximises the common factor t of the certified MATIs over the
    reference pair, ``noise`` minimises the sum of the DISS gains at the required pair
    (theory.md A16); the winner scores at least as well as the paper's gains."""
    doc = tomllib.loads((ROOT / "host_design/examples/paper_synth.toml").read_text())
    doc["design"].update(grid=2, refine=2, objective=objective, required_mati=[0.15, 0.0072])
    plant = parse_plant(doc)
    dz = Designer(plant)
    best = dz.run()
    start = dz.evaluate({"n1": 0.02, "n2": 0.01, "n3": 0.18}, coarse=True)
    assert best.score >= start.score
    d = best.direct
    if objective == "mati":
        assert best.score == pytest.approx(d.t_factor) and d.t_factor > 1.0
        assert d.tau_mati_s >= 0.15 * d.t_factor * 0.94
    else:
        assert d.tau_mati_s == pytest.approx(0.15) and d.tau_mati_f == pytest.approx(0.0072)
        assert best.score == pytest.approx(-(d.diss.gamma_v1 + d.diss.gamma_v2 + d.diss.gamma_udot))
