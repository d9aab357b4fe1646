"""Solver fallback, solver failure and infeasibility are handled, never passed through."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import numpy as np
import pytest

import host_design.certificates.lmi as lmi
import host_design.cli as cli
from host_design.certificates.design import Designer
from host_design.errors import CertificateError, SolverError
from host_design.plant.plant import parse_plant

ROOT = Path(__file__).resolve().parents[2]
PAPER = tomllib.loads((ROOT / "host_design/examples/paper.toml").read_text())


@pytest.mark.slow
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


def _small_condition():
    a = np.array([[-1.0, 0.3], [0.0, -2.0]])
    b = np.array([[0.5], [0.2]])
    ah = np.array([[0.0, 1.0]])
    return lmi.Condition("test LMI", 2, 1, 1.0, 1.0, slow=False), a, b, ah


def test_a_result_failing_certification_is_retried_with_a_wider_margin(monkeypatch):
    margins = []
    real = lmi.certify

    def fails_first(name, P, *args, **kwargs):
        margins.append(cond.margin.value)
        if len(margins) == 1:
            raise CertificateError(name, 1e-3, 0.0)
        return real(name, P, *args, **kwargs)

    cond, a, b, ah = _small_condition()
    monkeypatch.setattr(lmi, "certify", fails_first)
    res = cond.solve(a, b, ah, 0.5)
    assert len(margins) == 2 and margins[1] == pytest.approx(margins[0] * 100)
    assert res.lam_max <= 0


def test_a_result_failing_every_margin_is_an_error_not_an_output(monkeypatch):
    def always_fails(name, *args, **kwargs):
        raise CertificateError(name, 1e-3, 0.0)

    cond, a, b, ah = _small_condition()
    monkeypatch.setattr(lmi, "certify", always_fails)
    with pytest.raises(CertificateError):
        cond.solve(a, b, ah, 0.5)


MULTINODE = tomllib.loads((ROOT / "host_design/examples/multinode.toml").read_text())


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("lambda_f_star", 0.5, "design.lambda_f_star = 0.5 must be >= lambda_f = 0.7071"),
        ("lambda_s_star", 0.1, "design.lambda_s_star = 0.1 must exceed lambda_s = "),
    ],
)
def test_lambda_star_below_the_protocols_lambda_is_named_before_any_search(
    key, value, message, monkeypatch, tmp_path, capsys
):
    doc = copy.deepcopy(MULTINODE)
    doc.setdefault("design", {})[key] = value
    rc, err = _run_cli(doc, monkeypatch, tmp_path, capsys)
    assert rc == 2 and err.count("\n") == 1
    assert message in err
    assert "no grid point" not in err
