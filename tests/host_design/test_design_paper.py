"""The paper example end to end: reproduced numbers, outputs, honest report."""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
import pytest

from host_design.certificates.timing import mati_T


def test_L_s_includes_the_input_term(paper):
    em = paper["design"].matrices
    c1s = np.array([[-0.03, 1.9]])
    l1s = np.array([[0.02], [0.0]])
    # A22^s = [[C1s A12r, C1s B1]; 0]; A12r = L1s - D L2s, D = (A12 - L1f C2f) A22^{-1}
    a12 = np.array([[0.37, 0], [0, 0]])
    l1f = np.array([[0], [0.18]])
    c2f = np.array([[0, -1.0]])
    a22 = np.array([[-0.37, 0], [-0.37, -4.9]])
    d = (a12 - l1f @ c2f) @ np.linalg.inv(a22)
    a12r = l1s - d @ np.array([[-0.01], [-0.01]])
    hand = math.hypot(float((c1s @ a12r)[0, 0]), 1.9)
    assert em.L_s == pytest.approx(hand, rel=1e-12)
    assert em.L_s == pytest.approx(1.90, abs=5e-3)
    assert em.L_f == 0.0


def test_paper_timing_numbers(paper):
    doc = paper["doc"]
    mt = doc["mati"]
    assert mt["T_star"] == pytest.approx(mati_T(0.0, math.sqrt(2.5), 0.456), rel=1e-7)
    assert mt["T_star"] == pytest.approx(0.452, abs=1e-3)
    assert mt["T_s"] > 0.15
    assert doc["certificates"]["lemma_phi_s"]["residual"] == pytest.approx(0.0, abs=1e-9)
    assert mt["lambda_s_star"] == 0.33 and mt["lambda_f_star"] == 0.456


def test_slow_error_modes_as_in_notes(paper):
    ev = sorted(np.linalg.eigvals(paper["design"].matrices.A11r).real)
    assert ev[0] == pytest.approx(-1.20, abs=0.01)
    assert ev[1] == pytest.approx(-0.0022, abs=2e-4)


def test_lambda1_matches_the_paper(paper):
    # the derivation gives lambda1 = (sqrt(P_f) H_ys)^2 norm; the paper prints 0.0025
    assert paper["doc"]["appendix"]["lambda1"] == pytest.approx(0.0025, abs=1e-4)


def test_paper_epsilon_is_certified_by_direct_not_by_the_papers_chain(paper):
    """The direct method certifies eps = 0.016 with the paper's MATIs; the paper's own chain
    made sound (A9) does not (eps* = 5e-12), and the report says so with the reason."""
    doc = paper["doc"]
    ct, pc = doc["certificate"], doc["certificates"]["paper_chain"]
    assert doc["eps_certified"] is True and ct["method"] == "direct" and ct["eps"] == 0.016
    assert ct["tau_mati_s"] >= 0.15 and ct["tau_mati_f"] >= 7.2e-3
    assert pc["certified"] is False and pc["eps_star"] == doc["mati"]["eps_star"] < 0.016
    assert ct["refusals"]["paper_chain"] == pc["reason"] != ""
    assert f"{pc['eps_star']:.4g}" in pc["reason"]
    report = (paper["out"] / "report.md").read_text()
    assert report.index("## The issued certificate") < report.index("## Gains")
    assert "**Certified by the direct method at epsilon = 0.016**" in report
    assert f"- paper_chain: {pc['reason']}" in report
    assert "| L_s | 1.85 |" in report


def test_outputs_exist_and_hash_matches(paper):
    out = paper["out"]
    data = (out / "design.json").read_bytes()
    header = (out / "firmware" / "spo_design.h").read_text()
    assert f'#define SPO_DESIGN_JSON_SHA256 "{hashlib.sha256(data).hexdigest()}"' in header
    assert '#define SPO_DESIGN_NAME "paper"' in header
    doc = json.loads(data)
    for key in ("L1s", "L1f", "L2s", "L2f"):
        assert key in doc["gains"]
    for key in ("P_s", "P_f", "gamma_s", "gamma_f", "a_rho_s", "a_rho_f", "eta_1"):
        assert key in doc["lmi"]
    for key in ("L_s", "L_f", "T_s", "tau_mati_s", "lambda_s_star", "eta_s", "T_star",
                "lambda_f_star", "eps_star", "tau_mati_f"):  # fmt: skip
        assert key in doc["mati"]
    for key in ("gamma_v1", "gamma_v2", "gamma_udot", "k", "rate"):
        assert doc["diss"][key] is not None
    assert [n["channel"] for n in doc["nodes"]] == ["slow", "fast", "input"]
    assert doc["plant"]["B1"] == [[0.0], [1.0]]


def test_euler_steps_by_hand(paper):
    eu = paper["doc"]["euler"]
    # stiffest mode of M is A22/eps: -4.9/0.016 = -306.25 -> h = 2/306.25
    assert eu["max_stable_step_s"] == pytest.approx(2 / 306.25, rel=1e-6)
    tau_miati_f = paper["doc"]["timing"]["tau_miati_f"]
    assert eu["recommended_step_s"] == pytest.approx(min(2 / 306.25 / 10, tau_miati_f / 2))


def test_diss_formulas_are_consistent(paper):
    a = paper["doc"]["appendix"]
    assert a["k"] == pytest.approx(math.sqrt(a["a_d"] * a["abar_U"] / (a["lam"] * a["a_U"])))
    assert a["rate"] == pytest.approx(math.log(1 / a["lam"]) / (2 * 0.15))
    assert a["lambda_tilde"] < a["lam"] < 1.0
    assert a["a_d"] * math.exp(-a["mu1"] * 0.149) <= a["lambda_tilde"] * (1 + 1e-12)
    assert a["rate"] <= a["rate_sharp"]
    assert 0 < a["mu1"] < a["mu"] < a["Lambda11"]


@pytest.mark.slow
def test_design_is_reproducible_byte_for_byte(paper, tmp_path):
    from pathlib import Path

    from host_design.cli import main

    plant = Path(__file__).resolve().parents[2] / "host_design" / "examples" / "paper.toml"
    assert main(["design", str(plant), "--out", str(tmp_path), "--quiet"]) == 0
    for rel in ("design.json", "firmware/spo_design.c", "firmware/spo_design.h", "report.md"):
        assert (tmp_path / rel).read_bytes() == (paper["out"] / rel).read_bytes()
