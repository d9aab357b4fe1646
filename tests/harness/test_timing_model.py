"""The paper's timer model (a fast instant between two slow ones, eqn: Stefan timer -
Observer) is a limit of the simulated network only where the issued certificate rests
on it: a design certified by the direct certificate, which holds for every interleaving
of the two channels, runs every timing it was certified for, even MATIs that model
cannot schedule; a design whose certificate needs it (the repaired singular-perturbation
chain) is still refused such timings, with a message that says why."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from built_designs import built
from conftest import one_line_error

SCENARIO = """\
name = "timing"
title = "timing model"
design = "paper"
duration_s = 30.0
record_dt_s = 0.01
seed = 3

[initial]
x_p = [0.1, 0.1]
z_p = [-0.2, -0.2]

[network]
timing = "uniform"
{network}

[defaults]
v1 = {{ kind = "none" }}
v2 = {{ kind = "none" }}

[[cases]]
name = "u = 100"
slug = "u_100"
u = {{ kind = "constant", value = 100.0 }}
"""


def _run(harness, design: str, tmp_path: Path, network: str = ""):
    scenario = tmp_path / "timing.toml"
    scenario.write_text(SCENARIO.format(network=network))
    return harness.cmd(
        "run", "--scenario", str(scenario), "--out", str(tmp_path / "out"), design=design
    )


def _figures(tmp_path: Path) -> dict[str, object]:
    return json.loads((tmp_path / "out" / "u_100" / "run.json").read_text())["figures"]


@pytest.mark.slow
def test_a_direct_certificate_whose_fast_mati_exceeds_the_slow_one_runs_covered(harness, tmp_path):
    b = built("paper_eps03")
    doc = json.loads(b.design_json.read_text())
    cert, tm = doc["certificate"], doc["timing"]
    assert cert["method"] == "direct" and not cert["needs_miati"]
    # what the paper's timer model cannot schedule (and the harness once refused)
    assert tm["tau_mati_s"] < tm["tau_mati_f"] + 2 * tm["tau_miati_f"]
    proc = _run(harness, harness.use("paper_eps03"), tmp_path)
    assert proc.returncode == 0, proc.stderr
    fig = _figures(tmp_path)
    assert fig["diss_covered"] and fig["diss_bound_held"], fig
    assert fig["packets"]["slow"] >= 30.0 / tm["tau_mati_s"]
    assert fig["packets"]["fast"] >= 30.0 / tm["tau_mati_f"]


def test_a_slow_mati_below_the_timer_models_limit_on_the_paper_design_is_covered(harness, tmp_path):
    # the paper design's certificate is the direct one: a 10 ms slow MATI (below
    # tau_mati_f + 2 tau_miati_f = 14 ms) is inside what it covers
    network = "tau_mati_s = 0.01\ntau_miati_s = 0.005\ntau_mati_f = 0.007\ntau_miati_f = 0.0035"
    proc = _run(harness, "paper", tmp_path, network)
    assert proc.returncode == 0, proc.stderr
    fig = _figures(tmp_path)
    assert fig["diss_covered"] and fig["diss_bound_held"], fig
    assert fig["packets"]["slow"] >= 30.0 / 0.01


@pytest.mark.slow
def test_a_certificate_that_needs_the_timer_model_refuses_what_it_cannot_schedule(
    harness, tmp_path
):
    b = built("paper_chain")
    cert = json.loads(b.design_json.read_text())["certificate"]
    assert cert["method"] == "singular_perturbation" and cert["needs_miati"]
    network = "tau_mati_s = 0.01\ntau_miati_s = 0.005"
    proc = _run(harness, harness.use("paper_chain"), tmp_path, network)
    assert proc.returncode == 2
    assert one_line_error(proc).endswith(
        "timing.toml: case 'u_100': network: tau_mati_s = 0.010000 s is below tau_mati_f + 2 "
        "tau_miati_f = 0.014472 s: no fast instant fits between two slow ones under eqn: Stefan "
        "timer - Observer, which the design's certificate rests on"
    )
    assert not (tmp_path / "out" / "u_100").exists()
