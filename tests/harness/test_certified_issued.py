"""spo_harness.certified reads the issued certificate (design.json `certificate`, `timing`):
a case is covered inside the MATIs that certificate issued and not beyond them, whatever the
plant file's own tau_mati_s."""

from __future__ import annotations

import dataclasses
import json

import pytest
from built_designs import built
from conftest import DESIGNS, ROOT
from spo_harness.certified import case_coverage, read_certificate
from spo_harness.demo import read_scenario
from spo_harness.paths import SCENARIOS

from host_design import Plant, design

PAPER = ROOT / "host_design" / "examples" / "paper.toml"
SPEC = {"network": {"timing": "worst_case"}, "defaults": {"v2": {"kind": "none"}}}


def _write(tmp_path, **changes):
    plant = Plant.from_toml(PAPER)
    plant = dataclasses.replace(plant, options=dataclasses.replace(plant.options, **changes))
    d = design(plant)
    d.write(tmp_path / "out")
    return plant, d, read_certificate(tmp_path / "out" / "design.json")


@pytest.fixture(scope="module")
def mati_design(tmp_path_factory):
    return _write(tmp_path_factory.mktemp("mati"), objective="mati")


def test_the_certificate_is_the_issued_one(mati_design):
    plant, d, cert = mati_design
    assert cert.method == "direct" == d.method and cert.certified
    s_hi, f_hi = cert.box("slow")[1], cert.box("fast")[1]
    assert (s_hi, f_hi) == (d.issued.tau_mati_s, d.issued.tau_mati_f)
    assert s_hi > 10 * plant.tau_mati_s  # objective mati: the largest box, not the plant's
    assert cert.eps_star == d.certificates["singular_perturbation"].eps_star
    assert cert.paper_eps_star == d.appendix.eps_star
    assert cert.verdict().startswith(f"certified by direct at eps = {plant.epsilon:.3g}")


def test_a_run_inside_the_issued_box_is_covered_and_one_beyond_it_is_not(mati_design):
    plant, _, cert = mati_design
    s_hi, f_hi = cert.timing["tau_mati_s"], cert.timing["tau_mati_f"]
    inside = {"slug": "in", "network": {"tau_mati_s": 0.5 * s_hi, "tau_mati_f": f_hi}}
    # far above the plant's own tau_mati_s, still inside what was issued
    assert inside["network"]["tau_mati_s"] > plant.tau_mati_s
    assert case_coverage(SPEC, inside, cert) == ""
    beyond = {"slug": "out", "network": {"tau_mati_s": 1.01 * s_hi}}
    why = case_coverage(SPEC, beyond, cert)
    assert why.startswith("tau_mati_s = ") and "above the MATI certified by direct" in why
    fast = {"slug": "fast", "network": {"tau_mati_f": 1.01 * f_hi}}
    assert "tau_mati_f" in case_coverage(SPEC, fast, cert)
    flagged = {"slug": "b", "network": {"beyond_certificate": True}}
    assert "beyond_certificate" in case_coverage(SPEC, flagged, cert)
    # the direct certificate needs no MIATI: a shorter one stays covered
    short = {"slug": "s", "network": {"tau_miati_s": 0.1 * cert.timing["tau_miati_s"]}}
    assert case_coverage(SPEC, short, cert) == ""


def test_a_chain_issued_certificate_keeps_its_miati(tmp_path):
    _, _, cert = _write(tmp_path, method="singular_perturbation")
    assert cert.method == "singular_perturbation" and cert.certified
    short = {"slug": "s", "network": {"tau_miati_s": 0.5 * cert.timing["tau_miati_s"]}}
    assert "below the design's" in case_coverage(SPEC, short, cert)
    assert case_coverage(SPEC, {"slug": "ok"}, cert) == ""


def test_nothing_certified_is_never_covered(tmp_path):
    plant = Plant.from_toml(PAPER)
    plant = dataclasses.replace(
        plant,
        epsilon=0.02,
        options=dataclasses.replace(plant.options, method="singular_perturbation"),
    )
    design(plant).write(tmp_path / "out")
    cert = read_certificate(tmp_path / "out" / "design.json")
    assert cert.method == "none" and not cert.certified
    why = case_coverage(SPEC, {"slug": "any"}, cert)
    assert why.startswith("design paper NOT certified at eps = 0.02: method singular_perturbation")


DEMO_SCENARIOS = [
    ("paper", "paper_inputs.toml"),
    ("paper", "paper_noise.toml"),
    ("multinode", "multinode.toml"),
]


@pytest.mark.parametrize(("design_name", "scenario"), DEMO_SCENARIOS)
def test_the_harness_and_the_python_coverage_agree(harness, design_name, scenario):
    """The C++ run's diss_covered (records.cpp, from spo_model.h) and spo_harness.certified's
    case_coverage (from design.json) decide the same for every case of the scenarios the demo
    runs, MIATI rule included (the direct certificate needs none)."""
    path = SCENARIOS / scenario
    spec = read_scenario(path)
    cert = read_certificate(DESIGNS / design_name / "design.json")
    proc = harness.cmd(
        "run", "--scenario", str(path), "--summary", "--duration", "0.5", design=design_name
    )
    assert proc.returncode == 0, proc.stderr
    lines = {x["case"]: x for x in map(json.loads, proc.stdout.splitlines())}
    cases = {str(c["slug"]): c for c in spec["cases"]}
    assert sorted(lines) == sorted(cases)
    for slug, case in cases.items():
        why = case_coverage(spec, case, cert)
        assert lines[slug]["diss_covered"] is (why == ""), (slug, why, lines[slug])
    assert any(line["diss_covered"] for line in lines.values())


def test_a_harness_built_for_an_uncertified_design_runs_and_claims_no_bound(
    harness, tmp_path_factory
):
    """The C++ side of "nothing certified": spo_model.h of a design with method none carries
    NaN DISS constants; the harness built from it runs, marks no case covered, and writes
    no ratio, no held bound and no NaN into run.json or the summary line (strict JSON)."""
    name = harness.use("paper_uncertified")
    assert not read_certificate(built(name).design_json).certified

    def strict(text: str) -> dict:
        return json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in {text[:80]}"))

    path = SCENARIOS / "paper_inputs.toml"
    out = tmp_path_factory.mktemp("runs")
    proc = harness.cmd("run", "--scenario", str(path), "--case", "u_100", "--duration", "2",
                       "--out", str(out), design=name)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    summary = harness.cmd("run", "--scenario", str(path), "--case", "u_100", "--duration", "2",
                          "--summary", design=name)  # fmt: skip
    assert summary.returncode == 0, summary.stderr
    for fig in (
        strict((out / "u_100" / "run.json").read_text())["figures"],
        strict(summary.stdout),
    ):
        assert fig["design_certified"] is False and fig["diss_covered"] is False
        assert "not certified" in fig["diss_not_covered_because"]
        assert fig["max_ratio_diss"] is None and fig["diss_bound_held"] is None
        assert 0 < fig["max_xi"] < 10  # the observer itself runs as it does when certified
