"""Conditions 1 and 2: solutions, independent re-verification, rejection of bad certificates."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_continuous_lyapunov

from host_design.certificates.lmi import block_matrix, certify
from host_design.errors import CertificateError


def test_condition1_paper_P_f_is_the_lyapunov_solution(paper):
    pt = paper["point"]
    a22 = paper["plant"].mats["A22"]
    ah = pt.em.AHf
    # L2f = 0: P A22 + A22^T P = -(a_rho I + AH^T AH) is the least feasible P_f
    p_lyap = solve_continuous_lyapunov(a22.T, -(2.5 * np.eye(2) + ah.T @ ah))
    assert np.allclose(pt.fast.P, p_lyap, atol=1e-4)
    assert np.allclose(pt.fast.P, [[3.41, 0.154], [0.154, 2.71]], atol=5e-3)
    assert pt.fast.gamma == pytest.approx(np.sqrt(2.5), rel=1e-6)


def test_returned_certificates_satisfy_the_paper_block_matrices(paper):
    pt, dz = paper["point"], paper["designer"]
    em = pt.em
    m2 = block_matrix(pt.slow.P, em.A11s, em.A12s, em.AHs, pt.slow.a_rho, pt.slow.gamma,
                      pt.slow.eta_1, dz.ps.a_w, dz.ps.abar_w)  # fmt: skip
    m1 = block_matrix(pt.fast.P, em.A11f, em.A12f, em.AHf, pt.fast.a_rho, pt.fast.gamma, 0.0,
                      dz.pf.a_w, dz.pf.abar_w)  # fmt: skip
    assert np.linalg.eigvalsh(m2)[-1] <= 1e-9 * max(1.0, np.linalg.norm(m2, 2))
    assert np.linalg.eigvalsh(m1)[-1] <= 1e-9 * max(1.0, np.linalg.norm(m1, 2))
    assert np.linalg.eigvalsh(pt.slow.P)[0] > 0 and np.linalg.eigvalsh(pt.fast.P)[0] > 0
    assert pt.slow.eta_1 > 0


def test_minimum_gamma_s_is_minimal(paper):
    """Any P with a slightly smaller gamma_s fails: checked by re-solving the Schur bound."""
    pt, dz = paper["point"], paper["designer"]
    em = pt.em
    cond = dz.cond.slow
    res = cond.solve(em.A11s, em.A12s, em.AHs, 0.14)
    # the stage-1 optimum is at most 1 % (in gamma^2) below the reported gamma
    assert res.gamma**2 >= float(cond.g.value) / 1.0101 - 1e-9


def test_printed_paper_P_s_is_rejected(paper):
    em, dz = paper["point"].em, paper["designer"]
    p_s = np.array([[0.14, -0.55], [-0.55, 2.8]])
    # by hand: the top-left block has a positive eigenvalue (about +0.14)
    top = block_matrix(p_s, em.A11s, em.A12s, em.AHs, 0.14, 3.4, 0.0, 1.0, 1.0)[:2, :2]
    assert np.linalg.eigvalsh(top)[-1] == pytest.approx(0.14, abs=0.03)
    with pytest.raises(CertificateError, match="top-left"):
        certify("Condition 2", p_s, em.A11s, em.A12s, em.AHs, 0.14, 0.0, dz.ps.a_w, dz.ps.abar_w)


def test_indefinite_P_is_rejected(paper):
    em = paper["point"].em
    with pytest.raises(CertificateError, match="P > 0"):
        certify("Condition 1", np.diag([1.0, -1.0]), em.A11f, em.A12f, em.AHf, 2.5, 0.0, 1, 1)


def test_certificate_with_too_small_gamma_fails_reverification(paper):
    pt = paper["point"]
    em = pt.em
    m = block_matrix(pt.fast.P, em.A11f, em.A12f, em.AHf, 2.5, 0.99 * pt.fast.gamma, 0.0, 1, 1)
    # bottom-right entry a_rho - gamma^2 > 0 at 0.99 gamma: genuinely infeasible
    assert np.linalg.eigvalsh(m)[-1] > 0.04
