"""Solver fallback, solver failure and infeasibility are handled, never passed through."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import numpy as np
import pytest

import host_design.cli as cli
import host_design.lmi as lmi
from host_design.design import Designer
from host_design.errors import SolverError
from host_design.plant import parse_plant

ROOT = Path(__file__).resolve().parents[2]
PAPER = tomllib.loads((ROOT / "host_design/examples/paper.toml").read_text())


def test_scs_fallback_gives_a_certified_result(monkeypatch):
    monkeypatch.setattr(lmi, "SOLVERS", ("SCS",))
    pt = Designer(parse_plant(copy.deepcopy(PAPER))).run()
    assert pt.slow.solver == "SCS" and pt.fast.solver == "SCS"
    assert pt.slow.lam_max <= 0 and pt.fast.lam_max <= 0
    assert pt.fast.gamma == pytest.approx(np.sqrt(2.5), rel=1e-5)


def test_no_solver_is_a_solver_error(monkeypatch):
    monkeypatch.setattr(lmi, "SOLVERS", ())
    with pytest.raises(SolverError, match="no solver returned a solution"):
        Designer(parse_plant(copy.deepcopy(PAPER))).run()


def _run_cli(doc, monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(cli, "load_plant", lambda _p: parse_plant(doc))
    rc = cli.main(["design", "plant.toml", "--out", str(tmp_path / "o")])
    return rc, capsys.readouterr().err


def test_unstable_A11f_names_condition_1(monkeypatch, tmp_path, capsys):
    doc = copy.deepcopy(PAPER)
    doc["gains"]["L2f"] = [[0.0], [10.0]]  # A22 - L2f C2f has eigenvalue +5.1
    rc, err = _run_cli(doc, monkeypatch, tmp_path, capsys)
    assert rc == 2 and err.count("\n") == 1
    assert "Condition 1 (eqn: LMI BL) infeasible" in err and "Hurwitz" in err


def test_uncorrected_unstable_slow_mode_makes_condition_2_infeasible(monkeypatch, tmp_path, capsys):
    doc = copy.deepcopy(PAPER)
    doc["gains"]["L1s"] = [[0.0], [0.0]]
    doc["gains"]["L1f"] = [[0.0], [0.0]]
    doc["gains"]["L2s"] = [[0.0], [0.0]]  # A11^r keeps the plant's mode +0.001
    rc, err = _run_cli(doc, monkeypatch, tmp_path, capsys)
    assert rc == 2 and err.count("\n") == 1
    assert "Condition 2 (eqn: LMI reduced) infeasible" in err
