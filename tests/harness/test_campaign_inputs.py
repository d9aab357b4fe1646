"""spo-campaign: campaign files and what they expand to, and bad input at its boundary.

Every bad input gives one line on stderr and exit status 2 before any run
starts (no output folder is created); the expansion of axes into harness
cases is checked against values computed here from design.json.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from conftest import DESIGNS, ROOT, SCENARIOS, one_line_error
from spo_harness.campaign import main
from spo_harness.campaign.designs import prepare
from spo_harness.campaign.file import AXES, load_campaign
from spo_harness.campaign.tasks import build_runs, build_tasks

PAPER_PLANT = ROOT / "host_design" / "examples" / "paper.toml"


def write(tmp: Path, text: str, name: str = "c.toml") -> Path:
    p = tmp / name
    p.write_text(text)
    return p


def campaign(tmp: Path, axes: str, head: str = 'design = "paper"\n', extra: str = "") -> Path:
    return write(
        tmp,
        f'name = "t"\n{head}batch = 3\n'
        f'[scenario]\nfile = "{SCENARIOS / "paper_inputs.toml"}"\ncases = ["u_t", "u_0"]\n'
        f"{extra}[axes]\n{axes}",
    )


def in_process(capsys, *args: str | Path) -> str:
    """spo-campaign's main() in this process: its one stderr line (exit status 2)."""
    rc = main([str(a) for a in args])
    err = capsys.readouterr().err
    return one_line_error(subprocess.CompletedProcess([], rc, "", err))


def cli(*args: str | Path, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "spo_harness.campaign", *map(str, args)],
        capture_output=True,
        text=True,
        check=False,
        timeout=timeout,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT / "harness")},
    )


BAD = {
    "unknown axis": ("bogus = [1, 2]\n", "unknown axis 'bogus'"),
    "empty list": ("seed = []\n", "axis seed is empty"),
    "empty range": (
        "slow_mati = { start = 0.1, stop = 1.0, num = 0 }\n",
        "axis slow_mati is empty",
    ),
    "empty count": ("seed = { first = 1, count = 0 }\n", "axis seed is empty"),
    "fraction seed": ("seed = [1.5]\n", "axis seed: 1.5 is not an integer"),
    "probability 1": ("loss = [0.0, 1.0]\n", "axis loss: 1.0 is not a probability"),
    "zero MATI": ("slow_mati = [0.0]\n", "axis slow_mati: 0.0 must be > 0"),
    "unknown timing": ('timing = ["sometimes"]\n', "axis timing: 'sometimes' is not one of"),
    "relative loss": ("loss = { values = [0.1], relative = true }\n", "relative values apply only"),
    "bad build": ('build = ["f64"]\n', "axis build: 'f64' is not one of f32, q"),
    "eps without plants": (
        "eps = [0.01]\n",
        "axis eps makes one design per value: it needs plants",
    ),
    "log range from 0": ("slow_mati = { start = 0, stop = 1, num = 3, log = true }\n", "log range"),
    "range key typo": ("seed = { first = 1, cuont = 3 }\n", "axis seed: unknown key 'cuont'"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_axis_is_one_line_and_exit_2_before_any_run(tmp_path, capsys, name):
    axes, message = BAD[name]
    out = tmp_path / "out"
    line = in_process(capsys, campaign(tmp_path, axes), "--out", out)
    assert line.startswith("spo-campaign: error: campaign ") and message in line, line
    assert not out.exists()


@pytest.mark.parametrize(
    "text, message",
    [
        ('name = "t"\ndesign = "paper"\n', "needs a [scenario] table"),
        ('name = "t"\n', "give either design = NAME"),
        ('name = "T T"\ndesign = "paper"\n', "name must be"),
        ('name = "t"\ndesign = "paper"\nsurprise = 1\n', "unknown key 'surprise'"),
        ('name = "t"\nplants = []\n[scenario]\nfile = "x"\n', "plants is empty"),
        ('name = "t"\nplants = ["nowhere.toml"]\n', "does not exist"),
        ("name = ", "cannot read campaign"),
    ],
)
def test_bad_campaign_file(tmp_path, capsys, text, message):
    out = tmp_path / "out"
    line = in_process(capsys, write(tmp_path, text), "--out", out)
    assert message in line, line
    assert not out.exists()


def test_bad_base_case_and_adversarial_section(tmp_path, capsys):
    c = campaign(tmp_path, "seed = [1]\n").read_text().replace('"u_0"]', '"u_9"]')
    line = in_process(capsys, write(tmp_path, c, "b.toml"))
    assert "has no case 'u_9'" in line
    c = campaign(tmp_path, "", extra="[adversarial]\nbox = 'inside'\n")
    assert "adversarial.box must be" in in_process(capsys, c)
    c = campaign(tmp_path, "seed = [1, 2]\n", extra="[adversarial]\n")
    assert "takes only the axes eps, flow and build" in in_process(capsys, c)


@pytest.mark.slow
def test_a_design_that_fails_stops_the_campaign_before_any_run(tmp_path):
    # epsilon must be < 1 (docs/design.md): the design tool refuses the first value, and
    # the campaign stops there, before the second (valid) design and before any run.
    c = campaign(tmp_path, "eps = [1.5, 0.016]\n", head=f'plants = ["{PAPER_PLANT}"]\n')
    out = tmp_path / "out"
    line = one_line_error(cli(c, "--out", out))
    assert "the design of paper.toml (eps = 1.5) failed: host_design: error:" in line, line
    assert "epsilon" in line
    assert not out.exists()


@pytest.mark.slow
def test_a_flow_the_design_tool_does_not_know_stops_the_campaign(tmp_path):
    """The flow axis is checked by the design tool, which knows the firmware's flows."""
    c = campaign(tmp_path, 'flow = ["rk4"]\n', head=f'plants = ["{PAPER_PLANT}"]\n')
    out = tmp_path / "out"
    line = one_line_error(cli(c, "--out", out))
    assert "the design of paper.toml (flow = rk4) failed: host_design: error:" in line, line
    assert not out.exists()


@pytest.mark.slow
def test_an_unreachable_scheduler_is_one_line_before_any_run(tmp_path):
    out = tmp_path / "out"
    c = campaign(tmp_path, "seed = [1]\n")
    proc = cli(c, "--out", out, "--scheduler", "tcp://127.0.0.1:1", "--connect-timeout", "1")
    line = one_line_error(proc)
    assert "cannot reach the Dask scheduler tcp://127.0.0.1:1" in line
    assert not out.exists()
    assert "expected an address" in one_line_error(cli(c, "--scheduler", "localhost"))


@pytest.mark.slow
def test_out_through_a_symlink_is_refused(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    (tmp_path / "link").symlink_to(real)
    line = one_line_error(cli(campaign(tmp_path, "seed = [1]\n"), "--out", tmp_path / "link"))
    assert "is a symbolic link" in line
    assert list(real.iterdir()) == []


@pytest.mark.slow
def test_bad_arguments(tmp_path):
    c = campaign(tmp_path, "seed = [1]\n")
    assert "--workers must be >= 1" in one_line_error(cli(c, "--workers", "0"))
    assert "unrecognized arguments" in one_line_error(cli(c, "--bogus"))


def test_axes_expand_into_cases_with_the_certified_values(tmp_path):
    """Relative MATIs are factors of design.json's certified MATI, the MIATI keeps the
    design's ratio, a MATI above the certificate is marked beyond it;
    noise sizes and seeds land in the case."""
    design = json.loads((DESIGNS / "paper" / "design.json").read_text())["timing"]
    c = load_campaign(
        campaign(
            tmp_path,
            "slow_mati = { values = [0.5, 2.0], relative = true }\nseed = [3, 4]\n"
            "v1_amplitude = [0.01]\n",
            extra='set = { defaults = { v1 = { kind = "gaussian", sigma = 0.1, clip = 0.2 } } }\n',
        )
    )
    assert c.n_points == 4
    variants = prepare(c)
    runs = build_runs(c, variants)
    assert len(runs) == 8  # 2 base cases x 4 points
    r = runs[0]
    net = r.case["network"]
    assert net["tau_mati_s"] == pytest.approx(0.5 * design["tau_mati_s"], rel=1e-15)
    ratio = design["tau_miati_s"] / design["tau_mati_s"]
    assert net["tau_miati_s"] == pytest.approx(0.5 * design["tau_mati_s"] * ratio, rel=1e-15)
    assert "beyond_certificate" not in net
    assert (
        r.case["seed"] == 3
        and r.case["slug"] == f"r{r.key[:20]}"
        and r.case["v1"] == {"kind": "gaussian", "sigma": 0.01, "clip": 0.02}
    )
    # scenario settings reach the case: paper_inputs' fast MATI and the base case's input
    assert net["tau_mati_f"] == 0.007 and r.case["u"] == {"kind": "ramp", "a": 1.0, "b": 0.0}
    assert r.case["initial"] == {"x_p": [0.1, 0.1], "z_p": [-0.2, -0.2]}
    beyond = runs[2]
    assert beyond.case["network"]["beyond_certificate"] is True
    tasks = build_tasks(runs, c.batch)
    assert [t.size for t in tasks] == [3, 1, 3, 1]  # per base case, batches of 3
    doc = tomllib.loads(tasks[0].scenario_text)
    assert doc["design"] == "paper" and [x["slug"] for x in doc["cases"]] == [
        r.slug for r in runs[:3]
    ]
    # A run's key is its content: the same campaign gives the same keys, and another axis
    # value elsewhere leaves the keys of the unchanged runs alone.
    assert [r.key for r in runs] == [r.key for r in build_runs(c, variants)]
    more = load_campaign(
        campaign(
            tmp_path,
            "slow_mati = { values = [0.5, 1.0, 2.0], relative = true }\nseed = [3, 4]\n"
            "v1_amplitude = [0.01]\n",
            extra='set = { defaults = { v1 = { kind = "gaussian", sigma = 0.1, clip = 0.2 } } }\n',
        )
    )
    keys = {r.key for r in build_runs(more, variants)}
    assert len(keys) == 12 and {r.key for r in runs} < keys
    # identical runs are run once
    assert sum(t.size for t in build_tasks(runs + runs, c.batch)) == len(runs)


def test_every_axis_is_documented():
    doc = (ROOT / "docs" / "harness.md").read_text()
    section = doc[doc.index("## Campaigns") :]
    for name in AXES:
        assert f"`{name}`" in section, name
