"""Adversarial timing search: it finds a known-bad schedule on a design made fragile here,
and inside the certified box of the certified multinode design it finds no run above the
bound of eqn: DISS (the certificate, attacked).

The fragile design is the paper plant with a slow gain ten times the paper's on the
second slow state (L1s = (0.2, 2.0)) and a certified slow box [0.04, 0.05] s. Its slow
loop under a zero-order hold is unstable for long slow intervals: the test first shows
with a full-record run at a constant 1 s interval (20x the certified MATI) that the error
grows, computed from trace.csv, then lets the search look for a failing schedule itself.
"""

from __future__ import annotations

import json
import re
import subprocess

import numpy as np
import pytest
from conftest import ROOT, SCENARIOS
from spo_harness.campaign.adversarial import DIVERGED, blew_up, objective
from spo_harness.campaign.cli import run_campaign
from spo_harness.campaign.designs import prepare
from spo_harness.campaign.file import load_campaign
from spo_harness.trace import load_run

PAPER = (ROOT / "host_design" / "examples" / "paper.toml").read_text()


def fragile_plant(tmp):
    text = re.sub(r"(?m)^L1s = .*$", "L1s = [[0.2], [2.0]]", PAPER)
    text = re.sub(r"(?m)^tau_mati_s = 0\.15.*$", "tau_mati_s = 0.05", text)
    text = re.sub(r"(?m)^tau_miati_s = 0\.149.*$", "tau_miati_s = 0.04", text)
    text = text.replace('name = "paper"', 'name = "fragile"')
    p = tmp / "fragile.toml"
    p.write_text(text)
    return p


def scenario(tmp):
    p = tmp / "fragile_scenario.toml"
    p.write_text(
        'name = "fragile"\ndesign = "fragile"\nduration_s = 40.0\nseed = 1\n'
        "[initial]\nx_p = [0.1, 0.1]\nz_p = [-0.2, -0.2]\n"
        '[network]\ntiming = "worst_case"\n'
        '[[cases]]\nname = "u_s = 0"\nslug = "u_0"\nu = { kind = "constant", value = 0.0 }\n'
    )
    return p


def adversarial(tmp, box, extra=""):
    p = tmp / f"adv_{box}.toml"
    p.write_text(
        f'name = "adv"\nplants = ["{fragile_plant(tmp)}"]\nbatch = 8\n'
        f'[scenario]\nfile = "{scenario(tmp)}"\n'
        f'[adversarial]\nbox = "{box}"\nchannels = ["slow"]\nintervals = 3\n'
        f'objective = "ub_last_fifth"\ngenerations = 4\npopulation = 9\nseed = 3\n{extra}'
    )
    return p


@pytest.mark.slow
def test_search_outside_the_box_finds_a_known_bad_schedule_on_a_fragile_design(
    tmp_path, dask_scheduler
):
    path = adversarial(tmp_path, "outside", "scale = 40.0\n")
    o = run_campaign(path, tmp_path / "out", scheduler=dask_scheduler, quiet=True)
    [res] = json.loads((o.out / "adversarial.json").read_text())
    [variant] = prepare(load_campaign(path)).values()  # designed and built: from the cache
    binary = variant.binaries["f32"]
    # The known-bad schedule, checked on its own: a constant 1 s slow interval.
    scen = tmp_path / "bad.toml"
    scen.write_text(
        scenario(tmp_path)
        .read_text()
        .replace(
            'timing = "worst_case"\n',
            'timing = "worst_case"\ntau_mati_s = 1.0\ntau_miati_s = 0.8\n'
            "beyond_certificate = true\n",
        )
    )
    proc = subprocess.run(
        [str(binary), "run", "--scenario", str(scen), "--out", str(tmp_path / "bad")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    bad = load_run(tmp_path / "bad" / "u_0")
    ref = res["reference_row"]  # the run at the certified MATIs
    assert res["fail_bound"] == ref["max_xi"]
    assert bad.ultimate_bound() > ref["max_xi"], "the 1 s schedule is not bad: no fragile design"
    # ... and the search finds a failing schedule by itself, in its box
    assert res["failing_schedules"] > 0
    assert res["worst_value"] > ref["max_xi"]
    lo, hi = res["bounds_s"]["slow"]
    assert (lo, hi) == pytest.approx((0.04, 40 * 0.05))
    worst = res["worst_schedule_s"]["slow"]
    assert len(worst) == 3 and all(lo <= w <= hi for w in worst)
    assert max(worst) > 0.05  # it left the certified box, where the observer holds
    nearest = res["closest_failing_schedule_s"]["slow"]
    assert res["closest_failing_factor"] == pytest.approx(max(nearest) / 0.05)
    assert 1 < res["closest_failing_factor"] <= 40
    # replayed in full-record mode, the worst schedule gives the summary's figures
    replay = res["replay"]
    assert replay["matches_summary"] and replay["ub_last_fifth"] > ref["max_xi"]
    full = load_run(o.out / "worst" / "0")
    assert full.ultimate_bound() == pytest.approx(res["worst_row"]["ub_last_fifth"], rel=1e-7)
    assert np.all(np.diff(full.t) > 0)
    # every evaluation is a row, tagged with its generation
    tags = set(o.table.column("axis_search").to_pylist())
    assert "reference" in tags and "generation 0" in tags
    assert o.table.num_rows == res["evaluations"]


def test_search_inside_the_certified_box_never_breaks_the_bound(tmp_path, dask_scheduler):
    path = tmp_path / "adv.toml"
    path.write_text(
        'name = "adv_cert"\ndesign = "multinode"\nbatch = 8\n'
        f'[scenario]\nfile = "{SCENARIOS / "multinode.toml"}"\ncases = ["design_ramp_noise"]\n'
        '[adversarial]\nbox = "certified"\nchannels = ["slow", "fast"]\nintervals = 2\n'
        'objective = "ub_last_fifth"\ngenerations = 3\npopulation = 8\nseed = 2\n'
    )
    o = run_campaign(path, tmp_path / "out", scheduler=dask_scheduler, quiet=True)
    assert o.violations == 0
    [res] = json.loads((o.out / "adversarial.json").read_text())
    rows = o.table.to_pylist()
    assert all(r["diss_covered"] and r["status"] == "ok" for r in rows), rows[0]
    assert max(r["max_ratio_diss"] for r in rows) < 1
    assert res["worst_value"] == max(r["ub_last_fifth"] for r in rows)
    assert res["worst_value"] >= res["reference_row"]["ub_last_fifth"]
    for ch in ("slow", "fast"):
        lo, hi = res["bounds_s"][ch]
        assert all(lo - 1e-6 <= w <= hi + 1e-6 for w in res["worst_schedule_s"][ch])
    assert res["replay"]["diss_bound_held"] and res["replay"]["matches_summary"]


def test_a_run_the_firmware_flags_beyond_its_ranges_is_a_failure_of_the_schedule():
    ok = {"status": "ok", "records_written": 100, "max_xi": 0.5, "ub_last_fifth": 0.25}
    assert not blew_up(ok) and objective(ok, "ub_last_fifth") == 0.25
    for bad in (
        {**ok, "diverged": True},
        {**ok, "fw_diverged": True},  # finite, but the firmware says it is meaningless
        {**ok, "max_xi": None},
    ):
        assert blew_up(bad) and objective(bad, "ub_last_fifth") == DIVERGED
    assert not blew_up({**ok, "diverged": False, "fw_diverged": False})
