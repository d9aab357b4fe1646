"""The issued certificate everywhere (theory.md A16): design.json `certificate`,
`certificates`, `timing`, `diss`, `conservatism`, the firmware's mati_us, spo_model.h and
report.md, against the library's own objects and numbers recomputed from the JSON."""

from __future__ import annotations

import dataclasses
import json
import math
import re

import numpy as np
import pytest
from conftest import EXAMPLES

from host_design import Plant, design
from host_design.certificates.certify import issued_certificate
from host_design.certificates.timing import mati_T
from host_design.outputs.schema import METHOD_CONSTANTS, parse_design_json

ISSUED_KEYS = ("tau_mati_s", "tau_mati_f", "tau_mati_u", "k", "rate", "gamma_v1", "gamma_v2",
               "gamma_udot")  # fmt: skip


def _with(plant: Plant, **changes: object) -> Plant:
    """The plant with some design options changed (the others kept)."""
    return dataclasses.replace(plant, options=dataclasses.replace(plant.options, **changes))


def _mati_us(source: str) -> tuple[int, ...]:
    m = re.search(r"\.mati_us = \{(\d+)u, (\d+)u, (\d+)u\}", source)
    assert m is not None
    return tuple(int(v) for v in m.groups())


def _model_double(header: str, name: str) -> float:
    m = re.search(rf"static const double spo_model_{name} = ([^;]+);", header)
    assert m is not None
    return math.nan if m.group(1) == "NAN" else float(m.group(1))


def _check_issued_everywhere(d, doc: dict) -> None:
    """design.json, spo_design.c and spo_model.h all carry the issued certificate."""
    iss = d.issued
    ct = doc["certificate"]
    assert (ct["method"], ct["eps"], ct["certified"]) == (iss.method, iss.eps, iss.certified)
    assert doc["eps_certified"] is iss.certified is doc["diss"]["certified"]
    for k in ISSUED_KEYS:
        v = getattr(iss, k)
        assert ct[k] == (v if math.isfinite(v) else None)
    for k in ("tau_mati_s", "tau_mati_f", "tau_mati_u"):
        assert doc["timing"][k] == getattr(d.timing, k)
    if iss.certified:
        for k in ("tau_mati_s", "tau_mati_f", "tau_mati_u"):
            assert doc["timing"][k] == ct[k]
        for k in ("k", "rate", "gamma_v1", "gamma_v2", "gamma_udot"):
            assert doc["diss"][k] == ct[k]
    want = tuple(math.floor(doc["timing"][k] * 1e6) for k in ("tau_mati_s", "tau_mati_f",
                                                                "tau_mati_u"))  # fmt: skip
    assert d.firmware.mati_us == want
    assert _mati_us(d.firmware_sources()["spo_design.c"]) == want
    header = d.harness_sources()["spo_model.h"]
    assert f'#define SPO_MODEL_CERTIFICATE_METHOD "{iss.method}"' in header
    assert _model_double(header, "tau_mati_s") == doc["timing"]["tau_mati_s"]
    assert _model_double(header, "tau_mati_f") == doc["timing"]["tau_mati_f"]
    gv1 = _model_double(header, "gamma_v1")
    assert gv1 == iss.gamma_v1 or (math.isnan(gv1) and not iss.certified)
    assert f"static const int spo_model_eps_certified = {int(iss.certified)};" in header
    # only the chain's clock needs a minimum interval (theory.md A12, A15)
    assert ct["needs_miati"] is (iss.method == "singular_perturbation")
    assert f"spo_model_certificate_needs_miati = {int(ct['needs_miati'])};" in header
    assert ct["refusals"] == {m: c.reason for m, c in d.certificates.items()}
    parse_design_json(d.to_json().encode())  # the strict reader accepts it


def test_paper_design_issues_the_direct_certificate_everywhere(paper):
    d, doc = paper["design"], paper["doc"]
    assert d.issued == issued_certificate(paper["plant"], paper["point"])
    assert d.method == "direct" and d.issued.certified
    # the targets of issue 7 on the paper's Section 6 design
    assert d.issued.tau_mati_s >= 0.15 and d.issued.tau_mati_f >= 7.2e-3
    _check_issued_everywhere(d, doc)
    assert paper["point"].direct is not None
    assert doc["diss"]["gamma_v1"] == paper["point"].direct.diss.gamma_v1
    assert doc["diss"]["assumes_v2_zero"] is False


def test_method_sections_equal_the_library_and_re_verify(paper):
    """certificates.<method> holds the library's numbers; the timing part of the direct
    certificates is recomputed from the JSON alone: T(L_i, gamma_i, lambda_i) of
    `eqn: function T - Observer` exceeds each MATI, and the LMI re-verification margin
    recorded is a strictly negative largest eigenvalue."""
    doc, pt = paper["doc"], paper["point"]
    cs = doc["certificates"]
    for key, c in (("direct", pt.direct), ("direct_max", pt.direct_max)):
        sec = cs[key]
        assert sec["certified"] is True and sec["eps_star"] is None
        assert sec["tau_mati_s"] == c.tau_mati_s and sec["tau_mati_f"] == c.tau_mati_f
        assert (sec["ref_s"], sec["ref_f"]) == tuple(c.ref)
        for k in METHOD_CONSTANTS[key]:
            if k not in ("ref_s", "ref_f"):
                assert sec[k] == float(getattr(c, k)), k
        t_s = mati_T(sec["L_s"], sec["gamma_s"], sec["lambda_s"])
        t_f = mati_T(sec["L_f"], sec["gamma_f"], sec["lambda_f"])
        assert t_s == pytest.approx(sec["T_s"], rel=1e-9) and t_s > sec["tau_mati_s"]
        assert t_f == pytest.approx(sec["T_f"], rel=1e-9) and t_f > sec["tau_mati_f"]
        assert sec["lam_max"] < 0.0 and sec["margin"] > 0.0
        assert sec["tau_mati_u"] == sec["tau_mati_s"]  # the input rides on the slow channel
    # the largest box is larger than the reference pair's on both channels
    assert cs["direct_max"]["tau_mati_s"] > cs["direct"]["tau_mati_s"]
    assert cs["direct_max"]["tau_mati_f"] > cs["direct"]["tau_mati_f"]
    sp, ch = cs["singular_perturbation"], pt.chain
    assert sp["certified"] is True and sp["eps_star"] == ch.eps_star > 0.016
    assert (sp["d"], sp["kappa"], sp["rho"]) == (ch.d, ch.kappa, ch.rho)
    assert sp["k"] == ch.diss.k and sp["gamma_udot"] == ch.diss.gamma_udot
    pc, app = cs["paper_chain"], pt.app
    assert pc["certified"] is False and pc["eps_star"] == app.eps_star < 0.016
    assert (pc["k"], pc["k_sharp"], pc["rate_sharp"]) == (app.k, app.k_sharp, app.rate_sharp)


def test_conservatism_section_and_figure(paper):
    """design.json `conservatism` is the library's measurement; the box edges are where
    periodic sampling stops converging (recomputed here with the exact monodromy), the
    falsification found nothing, and conservatism.png is the PNG the tool wrote."""
    from host_design.analysis.monodromy import growth
    from host_design.certificates.plain import plain_system

    d, doc = paper["design"], paper["doc"]
    cons = doc["conservatism"]
    assert cons["measured"] is True and cons["exact"] is True
    assert (paper["out"] / cons["figure"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    s = plain_system(paper["plant"], paper["point"].gains)
    kinds = (d.slow_protocol.kind, d.fast_protocol.kind)
    for key in ("direct", "direct_max"):
        box = cons["boxes"][key]
        cert = doc["certificates"][key]
        assert box["measured"] and box["box_stable"]
        assert (box["tau_s"], box["tau_f"]) == (cert["tau_mati_s"], cert["tau_mati_f"])
        assert box["ratio_s"] == box["h_s_max"] / box["tau_s"] > 1.0
        assert box["ratio_f"] == box["h_f_max"] / box["tau_f"] > 1.0
        if not box["s_open"]:  # converges at the edge, diverges 2 % beyond it
            assert growth(s, box["h_s_max"], box["tau_f"], kinds).growth < 0.0
            assert growth(s, 1.02 * box["h_s_max"], box["tau_f"], kinds).growth >= 0.0
        f = cons["falsification"][key]
        assert f["measured"] and f["holds"] and f["steps"] > 0
        assert max(f["flow_excess"], f["jump_excess"], f["growth_margin"]) <= 1e-9
    assert 0.0 < cons["stable_fraction"] < 1.0
    report = (paper["out"] / "report.md").read_text()
    direct = cons["boxes"]["direct"]
    assert "## Measured conservatism" in report and "![certified boxes" in report
    assert f"| direct | {direct['tau_s']:.4g} | {direct['tau_f']:.4g} |" in report
    assert f"{direct['ratio_s']:.4g} | {direct['ratio_f']:.4g} | yes |" in report


def test_report_opens_with_the_issued_certificate_and_the_method_table(paper):
    report = (paper["out"] / "report.md").read_text()
    doc = paper["doc"]
    heads = [line for line in report.splitlines() if line.startswith("## ")]
    assert heads[:3] == ["## The issued certificate", "## Certificates by method",
                         "## Measured conservatism"]  # fmt: skip
    ct = doc["certificate"]
    assert f"slow {ct['tau_mati_s']:.6g} s, fast {ct['tau_mati_f']:.6g} s" in report
    assert f"gamma_v1 = {ct['gamma_v1']:.4g}, gamma_v2 = {ct['gamma_v2']:.4g}" in report
    sp = doc["certificates"]["singular_perturbation"]
    assert f"| yes | {sp['eps_star']:.4g} |" in report
    assert "| the paper's printed numbers (Section 6) | yes (printed) | 0.016 |" in report


@pytest.mark.slow
def test_objective_mati_issues_a_box_other_than_the_plants_timing():
    """With objective `mati` the issued MATIs are the direct certificate's largest box,
    not the plant's tau_mati_s; the firmware and the harness model follow it."""
    plant = _with(Plant.from_toml(EXAMPLES / "paper.toml"), objective="mati")
    d = design(plant)
    doc = json.loads(d.to_json())
    assert d.method == "direct"
    assert d.issued.tau_mati_s > 10 * plant.tau_mati_s
    assert doc["timing"]["tau_mati_s"] == d.issued.tau_mati_s != plant.tau_mati_s
    assert doc["timing"]["tau_miati_s"] == plant.tau_miati_s  # the plant's, below the MATI
    _check_issued_everywhere(d, doc)
    assert doc["conservatism"]["measured"] is False  # the library's default


@pytest.mark.slow
def test_forcing_the_method_changes_the_issued_certificate(paper):
    plant = paper["plant"]
    forced = design(_with(plant, method="singular_perturbation"))
    assert forced.method == "singular_perturbation"
    assert forced.issued.reason == "design.method = singular_perturbation"
    ch = paper["point"].chain
    assert forced.issued.gamma_v1 == ch.diss.gamma_v1 != paper["design"].issued.gamma_v1
    doc = json.loads(forced.to_json())
    assert doc["diss"]["k"] == ch.diss.k
    _check_issued_everywhere(forced, doc)
    direct = design(_with(plant, method="direct"))
    assert direct.method == "direct" and direct.issued.reason == "design.method = direct"
    assert direct.issued.gamma_v1 == paper["point"].direct.diss.gamma_v1


@pytest.mark.slow
def test_a_plant_nothing_certifies_says_why_and_uses_the_requested_matis():
    """epsilon = 0.02 exceeds the repaired chain's eps*; with design.method =
    singular_perturbation nothing may issue: design.json says method none with the
    failing inequality, the report warns loudly, and the firmware's MATI flags are the
    requested MATIs (tau_mati_s and eps T*)."""
    base = Plant.from_toml(EXAMPLES / "paper.toml")
    plant = _with(dataclasses.replace(base, epsilon=0.02), method="singular_perturbation")
    d = design(plant)
    doc = json.loads(d.to_json())
    ct = doc["certificate"]
    assert ct["method"] == "none" and ct["certified"] is False and doc["eps_certified"] is False
    sp = doc["certificates"]["singular_perturbation"]
    assert sp["certified"] is False and sp["eps_star"] < 0.02
    assert f"exceeds the repaired chain's eps* = {sp['eps_star']:.4g}" in ct["reason"]
    assert ct["refusals"]["singular_perturbation"] == sp["reason"]
    assert all(ct[k] is None for k in ISSUED_KEYS)
    assert all(doc["diss"][k] is None for k in ("k", "rate", "gamma_v1"))
    assert doc["timing"]["tau_mati_s"] == plant.tau_mati_s
    assert doc["timing"]["tau_mati_f"] == pytest.approx(0.02 * d.T_star, rel=1e-15)
    _check_issued_everywhere(d, doc)
    report = d.report_md()
    assert "**WARNING: NOTHING CERTIFIES THIS PLANT at epsilon = 0.02.**" in report
    assert ct["reason"] in report
    reader = parse_design_json(d.to_json().encode())
    assert reader.method == "none" and math.isnan(reader.diss["k"])
    # the direct method would have certified it: the refusal is the forced method's
    assert doc["certificates"]["direct"]["certified"] is True
    assert np.isfinite(doc["certificates"]["direct"]["tau_mati_f"])
