"""Runs that last: the firmware's wrapping 32-bit microsecond timer, runs of
any length, the decimated record mode's bounded memory and files, the soak
(a short version across two wraps), and the input profiles of long runs
(triangle ramps, state feedback)."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, SCENARIOS, one_line_error
from scipy.integrate import solve_ivp
from spo_harness.lcmlog import read_log
from spo_harness.trace import load_run

WRAP = 2**32
NEAR_WRAP = WRAP - 10_000_000  # the timer 10 s before it wraps


def windows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_soak_short_version_crosses_two_wraps_and_no_wrap_changes_the_run(tmp_path):
    # spo_harness.soak, as `make soak` runs it, for 4400 s instead of 24 h:
    # from 10 s before the wrap the timer wraps at 10 s and at 4304.97 s.
    out = tmp_path / "soak"
    proc = subprocess.run(
        [sys.executable, "-m", "spo_harness.soak", "--duration", "4400",
         "--jobs", "paper-f32,paper-q,multinode-f32", "--out", str(out)],
        capture_output=True, text=True, check=False, cwd=ROOT / "harness",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = {r["job"]: r for r in json.loads((out / "soak.json").read_text())}
    assert set(report) == {"paper-f32", "paper-q", "multinode-f32"}
    for job, r in report.items():
        assert r["timer_wraps"] == 2 and r["problems"] == [], job
        wraps = r["around_wraps"]
        assert [w["at_s"] for w in wraps] == [10.0, 4304.967296], job
        assert [w["holding"]["window"] for w in wraps] == [0, 71]
        assert wraps[0]["before"] is None and wraps[1]["after"]["window"] == 72
        assert len(r["per_hour"]) == 2 and r["windows"] == 74
    # Checked here from the files, not from the report: the run started at
    # t0 = 0 (one wrap, at 4294.97 s) has the very same windows, every column
    # but the timer's; the timer column is (t0 + t) mod 2^32 at each window's end.
    for job in ("paper-f32", "multinode-f32"):
        near = windows(out / job / "day" / "windows.csv")
        zero = windows(out / f"{job}-t0" / "day" / "windows.csv")
        assert len(near) == len(zero) == 74
        for a, b in zip(near, zero, strict=True):
            t_end = round(float(a["t_end"]) * 1e6)
            assert int(a["fw_tick"]) == (NEAR_WRAP + t_end) % WRAP
            assert int(b["fw_tick"]) == t_end % WRAP
            for k in ("fw_tick", "fw_wraps"):
                del a[k], b[k]
            assert a == b
        assert float(near[-1]["xi_max"]) < float(near[0]["xi_max"])
        fig = json.loads((out / job / "day" / "run.json").read_text())["figures"]
        assert fig["status"] == "ok" and fig["unwritten"] == dict.fromkeys(fig["unwritten"], 0)
        assert fig["lost"] > 0  # 1 % loss
    # The certified multinode design: its bound of eqn: DISS held in every
    # window, the windows around each wrap included (loss and jitter put the
    # run outside the theorem, so this is observed, not guaranteed).
    mn = windows(out / "multinode-f32" / "day" / "windows.csv")
    assert all(w["bound_held"] == "1" for w in mn)
    assert max(float(w["ratio_max"]) for w in mn) < 1


@pytest.mark.slow
def test_decimated_runs_keep_memory_and_files_bounded(harness, tmp_path):
    sizes, rss = {}, {}
    for duration in (600, 4400):
        folder = harness.run_case(SCENARIOS / "soak.toml", "day", tmp_path / str(duration),
                                  "--duration", str(duration))  # fmt: skip
        meta = json.loads((folder / "run.json").read_text())
        rows = windows(folder / "windows.csv")
        assert len(rows) == duration // 60 + (duration % 60 > 0)
        sizes[duration] = (folder / "windows.csv").stat().st_size / len(rows)
        rss[duration] = meta["peak_rss_kib"]
        assert sorted(p.name for p in folder.iterdir()) == ["run.json", "windows.csv"]
    # About 190 bytes per 60 s window; memory does not grow with the run.
    assert sizes[4400] == pytest.approx(sizes[600], rel=0.1) and sizes[4400] < 250
    assert 0 < rss[4400] <= rss[600] + 1024


def test_full_record_across_a_wrap_is_the_same_run_and_replays(harness, tmp_path):
    t0 = WRAP - 1_000_000  # wraps 1 s into the run
    scen = SCENARIOS / "multinode.toml"
    a = harness.run_case(scen, "round_robin_lossy", tmp_path / "a", "--duration", "3",
                         "--t0-us", str(t0), design="multinode")  # fmt: skip
    b = harness.run_case(scen, "round_robin_lossy", tmp_path / "b", "--duration", "3",
                         design="multinode")  # fmt: skip
    assert (a / "trace.csv").read_bytes() == (b / "trace.csv").read_bytes()
    la, lb = read_log(a / "run.lcmlog"), read_log(b / "run.lcmlog")
    assert la["SPO_RUN"][0].t0_us == t0 and lb["SPO_RUN"][0].t0_us == 0
    for ea, eb in zip(la["SPO_ESTIMATE"], lb["SPO_ESTIMATE"], strict=True):
        assert ea.fw_t_us == (t0 + ea.utime) % WRAP and eb.fw_t_us == eb.utime
        assert ea.x_o == eb.x_o and ea.z_o == eb.z_o and ea.accepted == eb.accepted
    assert la["SPO_ESTIMATE"][-1].fw_t_us < la["SPO_ESTIMATE"][0].fw_t_us  # it did wrap
    # Replay starts its firmware at the header's t0: identical estimates.
    same = harness.cmd("replay", str(a / "run.lcmlog"), design="multinode")
    assert same.returncode == 0 and "max |estimate - logged| = 0.000e+00" in same.stdout
    # Runs longer than the 32-bit clock's 4295 s are accepted (full record too).
    assert json.loads((a / "run.json").read_text())["t0_us"] == t0


@pytest.mark.parametrize(
    ("args", "expect"),
    [
        (["--t0-us", "4294967296"], "--t0-us must be an integer in [0, 4294967295]"),
        (["--t0-us", "-1"], "--t0-us must be an integer in [0, 4294967295]"),
        (["--window", "0"], "--window must be in (0, 1000000000]"),
        (["--record", "sometimes"], "--record must be full, decimated or summary"),
        (["--record", "decimated", "--window", "0.001"],
         "the record window (0.001 s) must be >= record_dt_s"),
        (["--duration", "2e9"], "--duration must be in (0, 1000000000]"),
        (["--summary", "--summary"], "option --summary given more than once"),
    ],
)  # fmt: skip
def test_bad_long_run_arguments(harness, tmp_path, args, expect):
    proc = harness.cmd("run", "--scenario", str(SCENARIOS / "soak.toml"),
                       "--out", str(tmp_path / "o"), *args)  # fmt: skip
    assert expect in one_line_error(proc)
    assert not (tmp_path / "o").exists()


def test_a_recording_period_beyond_the_wrap_safe_span_is_refused(harness, tmp_path):
    text = (
        (SCENARIOS / "soak.toml").read_text().replace("record_dt_s = 0.01", "record_dt_s = 2200.0")
    )
    path = tmp_path / "s.toml"
    path.write_text(text)
    line = one_line_error(harness.cmd("run", "--scenario", str(path), "--summary"))
    assert "'cases[0].record_dt_s' must be in [1e-4, duration_s] and at most 2147.483647 s" in line


def triangle(t, amplitude, period):
    p = t / period - np.floor(t / period)
    return amplitude * np.where(p < 0.5, 2 * p, 2 - 2 * p)


def closed_loop(d, K):
    e = d.eps
    A = np.block([[d.A11, d.A12], [d.A21 / e, d.A22 / e]])
    B = np.vstack([d.B1, d.B2 / e])
    return A, B, A - B @ K


def test_soak_feedback_stabilises_the_multinode_plant(harness):
    import tomllib

    K = np.array(tomllib.loads((SCENARIOS / "soak_multinode.toml").read_text())["feedback"])
    A, _, Acl = closed_loop(harness.design("multinode"), K)
    assert np.linalg.eigvals(A).real.max() > 0.25  # open loop: unstable
    assert np.linalg.eigvals(Acl).real.max() < -0.3


FEEDBACK = """
name = "fb"
design = "multinode"
duration_s = 6.0
record_dt_s = 0.01
seed = 1
feedback = [[19.0762, 13.1867, 3.6903, 0.0381, 0.0226, 0.0048]]
[initial]
x_p = [0.2, -0.2, 0.1]
z_p = [0.1, -0.1, 0.05]
[network]
timing = "uniform"
[defaults]
u = { kind = "triangle", amplitude = 2.0, period = 1.5, offset = 0.5 }
[[cases]]
name = "closed loop, triangle reference"
slug = "fb"
"""


def test_triangle_input_and_state_feedback_match_scipy(harness, tmp_path):
    path = tmp_path / "fb.toml"
    path.write_text(FEEDBACK)
    run = load_run(harness.run_case(path, "fb", tmp_path / "o", design="multinode"))
    d = harness.design("multinode")
    K = np.array([[19.0762, 13.1867, 3.6903, 0.0381, 0.0226, 0.0048]])
    _, B, Acl = closed_loop(d, K)

    def r(t):
        return 0.5 + triangle(t, 2.0, 1.5)

    def rhs(t, w):
        return Acl @ w + B[:, 0] * r(t)

    w0 = np.array([0.2, -0.2, 0.1, 0.1, -0.1, 0.05])
    # Integrate corner to corner (every 0.75 s) so the solver never steps over one.
    w, t0, ref = w0, 0.0, {}
    for t1 in np.arange(0.75, 6.0 + 1e-9, 0.75):
        grid = run.t[(run.t >= t0 - 1e-9) & (run.t <= t1 + 1e-9)]
        sol = solve_ivp(rhs, (t0, t1), w, method="Radau", t_eval=grid, rtol=1e-11, atol=1e-13)
        ref.update({round(t, 6): sol.y[:, k] for k, t in enumerate(sol.t)})
        w, t0 = sol.y[:, -1], t1
    want = np.array([ref[round(t, 6)] for t in run.t])
    got = np.hstack([run.block("x_p"), run.block("z_p")])
    assert np.max(np.abs(got - want)) < 1e-7
    # u_s = r(t) - K (x_p, z_p) at every record.
    assert np.allclose(run.columns["u_s_0"], r(run.t) - got @ K[0], atol=1e-12)
    assert np.abs(got).max() < 4  # inside the design's fixed-point range


def test_triangle_is_refused_with_a_bad_period(harness, tmp_path):
    path = tmp_path / "t.toml"
    path.write_text(FEEDBACK.replace("period = 1.5", "period = 0.0"))
    line = one_line_error(harness.cmd("run", "--scenario", str(path), design="multinode"))
    assert "'defaults.u.period' must be >= 4e-06 s" in line
    path.write_text(FEEDBACK.replace("0.0226, 0.0048]]", "0.0226]]"))
    line = one_line_error(harness.cmd("run", "--scenario", str(path), design="multinode"))
    assert "feedback is 1x5, the design needs 1x6" in line
