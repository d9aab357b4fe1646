"""spo-campaign on a Dask LocalCluster: the table against individual runs, resuming, Ctrl-C.

The small campaign runs on 2 workers; every row is checked against the same
case run on its own in full-record mode, with the figures recomputed here from
trace.csv and run.json (spo_harness.trace, spo_harness.certified).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pyarrow.parquet as pq
import pytest
from conftest import ROOT, SCENARIOS
from spo_harness.campaign.cli import run_campaign
from spo_harness.campaign.designs import prepare
from spo_harness.campaign.file import load_campaign
from spo_harness.campaign.tasks import build_runs, build_tasks
from spo_harness.certified import check_diss
from spo_harness.trace import load_run

SMALL = """\
name = "small"
design = "multinode"
batch = 5

[scenario]
file = "{scenario}"
cases = ["design_ramp_noise"]

[axes]
seed = {seeds}
loss = [0.0, 0.05]
{builds}
"""


def small(tmp: Path, seeds: str = "[1, 2, 3]", builds: str = 'build = ["f32", "q"]') -> Path:
    p = tmp / "small.toml"
    p.write_text(SMALL.format(scenario=SCENARIOS / "multinode.toml", seeds=seeds, builds=builds))
    return p


def full_record(tmp: Path, run, binary: Path):
    """The run's case on its own, in full-record mode; its run folder."""
    scen = tmp / f"{run.slug}.toml"
    scen.write_text(build_tasks([run], 1)[0].scenario_text)
    proc = subprocess.run(
        [str(binary), "run", "--scenario", str(scen), "--out", str(tmp / "full")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    return load_run(tmp / "full" / run.slug)


@pytest.mark.slow
def test_small_campaign_on_two_workers_matches_individual_runs(tmp_path, dask_scheduler):
    path = small(tmp_path)
    o = run_campaign(path, tmp_path / "out", scheduler=dask_scheduler, quiet=True)
    assert (o.runs, o.runs_run, o.table.num_rows) == (12, 12, 12)
    assert o.tasks_run == 4  # per build 6 runs in batches of 5
    rows = o.table.to_pylist()
    assert [r["run"] for r in rows] == list(range(12))
    # campaign order: the last axis varies fastest
    assert [(r["axis_seed"], r["axis_loss"], r["build"]) for r in rows[:3]] == [
        (1, 0.0, "f32"),
        (1, 0.0, "q"),
        (1, 0.05, "f32"),
    ]
    campaign = load_campaign(path)
    variants = prepare(campaign)
    runs = build_runs(campaign, variants)
    for run, row in zip(runs, rows, strict=True):
        assert row["run_key"] == run.key and row["status"] == "ok", row
        full = full_record(tmp_path, run, run.variant.binaries[run.build])
        assert full.meta["seed"] == row["axis_seed"] and full.meta["build"] == row["build"]
        assert row["ub_last_fifth"] == pytest.approx(full.ultimate_bound(), rel=1e-7)
        assert row["max_xi"] == pytest.approx(float(full.xi.max()), rel=1e-7)
        for ch in ("slow", "fast", "input"):
            assert row[f"packets_{ch}"] == full.meta["sent"][ch]
        # multinode is certified; its design protocols without loss are covered
        assert row["diss_covered"] == (row["axis_loss"] == 0.0)
        if row["diss_covered"]:
            check = check_diss(full)
            assert check.held and row["max_ratio_diss"] == pytest.approx(check.ratio_max, rel=1e-6)
        else:
            assert "loss" in row["diss_not_covered_because"]
    # the seeds differ: random timing, noise and loss are drawn per seed
    assert len({r["ub_last_fifth"] for r in rows}) == 12
    for name in ("axis_seed.png", "axis_loss.png", "axis_build.png"):
        assert (o.out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = (o.out / "summary.md").read_text()
    assert "runs: 12; ok: 12; failed: 0" in summary and "none broke the bound" in summary
    assert pq.read_table(o.out / "results.parquet").num_rows == 12


def test_a_failing_run_is_recorded_with_its_reason_and_the_others_run(tmp_path, dask_scheduler):
    """A slow period of 0.5 s lies outside the design's [tau_miati_s, tau_mati_s]: the
    harness refuses that run; the batch it shares with two good runs is split and they
    still run."""
    path = tmp_path / "mixed.toml"
    path.write_text(
        f'name = "mixed"\ndesign = "paper"\nbatch = 3\n[scenario]\n'
        f'file = "{SCENARIOS / "paper_inputs.toml"}"\ncases = ["u_t"]\n'
        '[axes]\ntiming = ["periodic"]\nslow_period = [0.15, 0.5, 0.1495]\n'
    )
    o = run_campaign(path, tmp_path / "out", scheduler=dask_scheduler, quiet=True)
    rows = o.table.to_pylist()
    assert [r["status"] == "ok" for r in rows] == [True, False, True]
    bad = rows[1]
    assert bad["status"].startswith("failed: network: slow_period_s must lie in")
    assert "[tau_miati_s, tau_mati_s]" in bad["status"] and bad["ub_last_fifth"] is None
    assert rows[0]["ub_last_fifth"] > 0 and rows[2]["ub_last_fifth"] > 0
    summary = (o.out / "summary.md").read_text()
    assert "runs: 3; ok: 2; failed: 1" in summary
    assert "| 1 | failed: network: slow_period_s" in summary


@pytest.mark.slow
def test_an_existing_scheduler_runs_the_same_campaign(tmp_path, dask_scheduler):
    """--scheduler: the tasks go to a cluster this campaign did not start, which stays up;
    the same campaign on a LocalCluster of its own gives the same table."""
    from distributed import Client

    path = small(tmp_path, "[5]", "")
    o = run_campaign(path, tmp_path / "out", scheduler=dask_scheduler, quiet=True)
    local = run_campaign(path, tmp_path / "local", workers=1, quiet=True)
    assert o.runs_run == 2 and o.table.column("status").to_pylist() == ["ok", "ok"]
    assert o.table.select(["run_key", "ub_last_fifth", "max_xi"]).equals(
        local.table.select(["run_key", "ub_last_fifth", "max_xi"])
    )
    with Client(dask_scheduler) as client:  # still serving
        assert len(client.scheduler_info()["workers"]) == 2


@pytest.mark.slow
def test_resume_runs_only_what_changed(tmp_path, dask_scheduler):
    out, sched = tmp_path / "out", dask_scheduler
    first = run_campaign(small(tmp_path, "[1, 2]", ""), out, scheduler=sched, quiet=True)
    assert first.runs_run == 4
    parts = {p: p.stat().st_mtime_ns for p in (out / "parts").iterdir()}
    again = run_campaign(small(tmp_path, "[1, 2]", ""), out, scheduler=sched, quiet=True)
    assert (again.runs_run, again.tasks_run) == (0, 0)
    assert again.table.equals(first.table)
    more = run_campaign(small(tmp_path, "[1, 2, 3]", ""), out, scheduler=sched, quiet=True)
    assert (more.runs, more.runs_run) == (6, 2)  # seed 3 at both losses
    assert {p: p.stat().st_mtime_ns for p in parts} == parts  # old parts untouched
    old = {r["run_key"]: r for r in first.table.to_pylist()}
    for r in more.table.to_pylist():
        if r["run_key"] in old:
            assert r["ub_last_fifth"] == old[r["run_key"]]["ub_last_fifth"]
    assert more.table.column("run").to_pylist() == list(range(6))


# u_s = 100 keeps the plant inside the paper design's [ranges] for the 200 s
# (u_s = t would reach y_s = 316 > 256 there, and the firmware refuses such packets).
LONG = """\
name = "long"
design = "paper"
batch = 2

[scenario]
file = "{scenario}"
cases = ["u_100"]
set = {{ network = {{ timing = "uniform" }} }}

[axes]
seed = {{ first = 1, count = 40 }}
duration_s = [200.0]
"""


# Ctrl-C in a terminal: SIGINT to the whole process group, the campaign's
# SIGINT at its default. `kill PID` of a background job of a script: SIGTERM
# to the campaign alone, which inherited SIGINT ignored and keeps it so.
@pytest.mark.parametrize(
    ("stop", "sigint_at_start"),
    [("ctrl_c", signal.SIG_DFL), ("sigterm", signal.SIG_IGN)],
)
@pytest.mark.slow
def test_ctrl_c_stops_the_workers_and_keeps_every_finished_run(tmp_path, stop, sigint_at_start):
    path = tmp_path / "long.toml"
    path.write_text(LONG.format(scenario=SCENARIOS / "paper_inputs.toml"))
    out = tmp_path / "out"
    cmd = [
        sys.executable,
        "-m",
        "spo_harness.campaign",
        str(path),
        "--out",
        str(out),
        "--workers",
        "2",
        "--quiet",
    ]
    env = {**os.environ, "PYTHONPATH": str(ROOT / "harness")}
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,
        # Whatever runs the tests (a shell's background job inherits SIGINT ignored).
        preexec_fn=lambda: signal.signal(signal.SIGINT, sigint_at_start),
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list((out / "parts").glob("*.parquet"))) < 3:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    workers = psutil.Process(proc.pid).children(recursive=True)
    assert len(workers) >= 2
    if stop == "ctrl_c":
        os.killpg(proc.pid, signal.SIGINT)
    else:
        proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "spo-campaign: interrupted:" in err and "Traceback" not in err
    _, alive = psutil.wait_procs(workers, timeout=15)
    assert not alive, alive
    table = pq.read_table(out / "results.parquet")
    kept = table.num_rows
    assert f"{kept} finished runs kept" in err
    assert 6 <= kept < 40
    assert set(table.column("status").to_pylist()) == {"ok"}
    stored = sum(pq.read_metadata(p).num_rows for p in (out / "parts").glob("*.parquet"))
    assert stored == kept  # every finished part is in the table, and nothing else
    if stop != "ctrl_c":
        return  # what is kept is the same after either signal: resumed once, below
    proc2 = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False, timeout=300)
    assert proc2.returncode == 0, proc2.stderr
    assert f"({40 - kept} run now" in proc2.stdout and f"{kept} from stored results" in proc2.stdout
