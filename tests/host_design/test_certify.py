"""The issued certificate (docs/theory.md A16): which method, and what it states."""

from __future__ import annotations

import dataclasses
import math

import pytest

from host_design.certificates.certify import issued_certificate


def test_the_paper_design_issues_the_direct_certificate(paper):
    plant, pt = paper["plant"], paper["point"]
    auto = issued_certificate(plant, pt)
    assert auto.method == "direct" and auto.certified and auto.eps == plant.epsilon
    assert "both certify" in auto.reason  # the repaired chain certifies eps = 0.016 too
    sd = pt.direct.diss
    assert (auto.k, auto.rate, auto.gamma_v1, auto.gamma_v2, auto.gamma_udot) == (
        sd.k, sd.rate, sd.gamma_v1, sd.gamma_v2, sd.gamma_udot)  # fmt: skip
    assert (auto.tau_mati_s, auto.tau_mati_f, auto.tau_mati_u) == (
        pt.direct.tau_mati_s, pt.direct.tau_mati_f, pt.direct.tau_mati_u)  # fmt: skip
    chain = issued_certificate(plant, pt, "singular_perturbation")
    assert chain.method == "singular_perturbation" and chain.gamma_v1 == pt.chain.diss.gamma_v1
    assert chain.tau_mati_f == pytest.approx(plant.epsilon * pt.T_star)
    assert chain.reason == "design.method = singular_perturbation"


def test_when_neither_certifies_the_reasons_are_given(paper):
    plant, pt = paper["plant"], paper["point"]
    worse = dataclasses.replace(pt.chain, certified=False, diss=None, eps_star=1e-3)
    why = {"direct": "direct certificate (theory.md A12) infeasible: x"}
    bare = dataclasses.replace(pt, direct=None, chain=worse, refusals=why)
    out = issued_certificate(plant, bare)
    assert out.method == "none" and not out.certified and math.isnan(out.gamma_v1)
    assert "direct certificate" in out.reason and "eps* = 0.001" in out.reason
    assert dict(out.refusals).keys() == {"direct", "singular_perturbation"}
    only = issued_certificate(plant, dataclasses.replace(pt, chain=worse))
    assert only.method == "direct" and only.reason.startswith("only direct certifies")
    with pytest.raises(ValueError, match=r"design\.method"):
        issued_certificate(plant, pt, "both")
