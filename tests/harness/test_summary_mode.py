"""The summary record mode (`run --summary`): the same plant, network and
firmware as a full-record run, one JSON line per case, no files; cases that
override any scenario setting; and the "schedule" timing model."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import SCENARIOS, one_line_error
from spo_harness.lcmlog import read_log
from spo_harness.trace import load_run

# The keys docs/harness.md promises for every summary line.
KEYS = {
    "scenario", "case", "case_name", "seed", "build", "design", "design_sha256", "t0_us",
    "duration_s", "record_dt_s", "record_mode", "ub_last_fifth", "ub_whole", "max_xi",
    "max_xi_t_s", "xi0", "xi_final", "design_certified", "diss_covered",
    "diss_not_covered_because", "max_ratio_diss", "max_ratio_diss_t_s", "diss_bound_held",
    "packets", "delivered", "lost", "duplicated", "accepted", "rejected_node",
    "rejected_length", "rejected_nonfinite", "rejected_stale", "queue_overflows", "saturations",
    "harness_saturations", "rejected_messages", "mati_flag_time_s", "fw_wraps", "records",
    "records_written", "unwritten", "unpaired", "diverged", "diverged_at_s", "status", "wall_s",
    "cpu_s", "rejected_range", "divergences", "mati_node_flag_time_s", "fw_diverged",
    "fw_diverged_at_s",
}  # fmt: skip


def summary(harness, scenario, *args, design="paper", build="f32", cwd=None):
    proc = harness.cmd("run", "--scenario", str(scenario), "--summary", *args,
                       design=design, build=build, cwd=cwd)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    return [json.loads(line) for line in proc.stdout.splitlines()]


def same_figures(line, figures):
    drop = {"record_mode", "wall_s", "cpu_s"}
    return {k: v for k, v in line.items() if k not in drop} == {
        k: v for k, v in figures.items() if k not in drop
    }


@pytest.mark.parametrize(
    ("scenario", "case", "design", "build"),
    [
        ("paper_inputs", "u_t", "paper", "f32"),  # worst-case timing
        ("profiles", "sine_gauss", "paper", "q"),  # uniform timing, Gaussian noise, fixed point
        ("multinode", "round_robin_lossy", "multinode", "f32"),  # loss, duplicates, jitter
        ("multinode", "design_ramp_noise", "multinode", "f32"),  # certified: the DISS ratio
    ],
)
def test_summary_and_full_record_give_identical_figures(
    harness, tmp_path, scenario, case, design, build
):
    path = SCENARIOS / f"{scenario}.toml"
    args = ["--case", case, "--seed", "5", "--duration", "4"]
    (line,) = summary(harness, path, *args, design=design, build=build)
    assert KEYS <= set(line), KEYS - set(line)
    assert line["record_mode"] == "summary" and line["status"] == "ok"
    folder = harness.run_case(path, case, tmp_path, "--seed", "5", "--duration", "4",
                              design=design, build=build)  # fmt: skip
    run = load_run(folder)
    assert same_figures(line, run.meta["figures"])
    # ... and the figures are what trace.csv and the log say, recomputed here.
    t, xi = run.t, run.xi
    assert line["records"] == line["records_written"] == len(t) == run.meta["rows"]
    assert line["ub_whole"] == pytest.approx(xi.max(), rel=1e-9)
    assert line["max_xi"] == line["ub_whole"]
    assert line["ub_last_fifth"] == pytest.approx(xi[t >= 0.8 * 4].max(), rel=1e-9)
    assert line["xi0"] == pytest.approx(xi[0], rel=1e-9)
    assert line["xi_final"] == pytest.approx(xi[-1], rel=1e-9)
    for ch in ("slow", "fast", "input"):
        assert line["packets"][ch] == run.columns[f"sent_{ch}"][-1] == run.meta["sent"][ch]
    log = read_log(folder / "run.lcmlog")
    last = log["SPO_ESTIMATE"][-1]
    for k in ("accepted", "rejected_nonfinite", "rejected_stale", "queue_overflows", "saturations",
              "rejected_range", "divergences"):  # fmt: skip
        assert line[k] == getattr(last, k), k
    assert line["fw_diverged"] is False and line["fw_diverged_at_s"] is None
    stamps = np.array([e.utime for e in log["SPO_ESTIMATE"]]) * 1e-6
    # mati_flag_time_s: the channel flag (the certificate's); the per-node one on its own key.
    for key, field in (("mati_flag_time_s", "mati_channel_mask"),
                       ("mati_node_flag_time_s", "mati_exceeded_mask")):  # fmt: skip
        flagged = np.array([getattr(e, field) != 0 for e in log["SPO_ESTIMATE"]])
        assert line[key] == pytest.approx(np.sum(np.diff(stamps)[flagged[1:]]), abs=1e-9), key
    assert np.array_equal(run.columns["mati_channel_mask"],
                          [e.mati_channel_mask for e in log["SPO_ESTIMATE"]])  # fmt: skip
    if case == "design_ramp_noise":
        # Inside the certified box every channel gets a packet within its MATI:
        # never flagged, although each node, one slot in l, is silent longer.
        assert line["mati_flag_time_s"] == 0.0
        assert line["mati_node_flag_time_s"] > 0.5 * line["duration_s"]
    if case == "round_robin_lossy":  # lost packets leave a channel past its MATI
        assert line["mati_flag_time_s"] > 0
    # both designs are certified (by the direct method, design.json `certificate`), so
    # the ratio to the bound of eqn: DISS is computed and held on every run
    assert line["design_certified"] is True
    assert harness.design(design).raw["certificate"]["method"] == "direct"
    ratio = xi / run.columns["diss_bound"]
    assert line["max_ratio_diss"] == pytest.approx(ratio.max(), rel=1e-8)
    assert line["diss_bound_held"] is True
    if design == "multinode":
        covered = case == "design_ramp_noise"
        assert line["diss_covered"] is covered
        assert (line["diss_not_covered_because"] is None) == covered


def test_summary_writes_no_file(harness, tmp_path):
    lines = summary(harness, SCENARIOS / "paper_noise.toml", "--duration", "1", cwd=tmp_path)
    assert sorted(x["case"] for x in lines) == ["v1_0", "v1_002_sin50", "v1_004_sin25"]
    assert list(tmp_path.iterdir()) == []


def test_summary_of_the_same_seed_repeats_and_another_seed_differs(harness):
    path = SCENARIOS / "multinode.toml"
    args = ["--case", "round_robin_lossy", "--duration", "2"]
    a = summary(harness, path, *args, design="multinode")[0]
    b = summary(harness, path, *args, design="multinode")[0]
    c = summary(harness, path, *args, "--seed", "99", design="multinode")[0]
    assert same_figures(a, b)
    assert a["ub_last_fifth"] != c["ub_last_fifth"] and a["packets"] != c["packets"]


BATCH = """
name = "batch"
design = "paper"
duration_s = 2.0
record_dt_s = 0.01
seed = 3
[initial]
x_p = [0.1, 0.1]
z_p = [-0.2, -0.2]
[network]
timing = "uniform"
tau_mati_f = 0.007
tau_miati_f = 0.0035
[defaults]
u = { kind = "ramp", a = 1.0 }
[[cases]]
name = "base"
slug = "base"
[[cases]]
name = "other seed"
slug = "seed9"
seed = 9
[[cases]]
name = "other start, longer, sparser records"
slug = "init"
initial = { x_p = [0.5, -0.5] }
duration_s = 3.0
record_dt_s = 0.02
[[cases]]
name = "worst case, lossy"
slug = "net"
network = { timing = "worst_case", loss = 0.2 }
[[cases]]
name = "noise"
slug = "noise"
v1 = { kind = "uniform", bound = 0.05 }
"""


def test_cases_override_every_scenario_setting(harness, tmp_path):
    path = tmp_path / "batch.toml"
    path.write_text(BATCH)
    runs = {x["case"]: x for x in summary(harness, path)}
    base = runs["base"]
    # A case's seed is the same as --seed on the base case.
    (seeded,) = summary(harness, path, "--case", "base", "--seed", "9")
    assert runs["seed9"]["seed"] == 9 and same_figures(
        {**runs["seed9"], "case": "x", "case_name": "x"}, {**seeded, "case": "x", "case_name": "x"}
    )
    assert runs["seed9"]["ub_last_fifth"] != base["ub_last_fifth"]
    init = runs["init"]
    assert init["duration_s"] == 3.0 and init["record_dt_s"] == 0.02 and init["records"] == 151
    assert init["xi0"] != base["xi0"]
    net = runs["net"]
    assert net["lost"] > 0 and base["lost"] == 0
    # Worst case: every slow interval is the MATI (0.15 s): 13 slow instants in 2 s.
    assert net["packets"]["slow"] == 1 + 13
    assert runs["noise"]["ub_last_fifth"] != base["ub_last_fifth"]
    # The full-record run of a case sees the same overrides.
    tr = load_run(harness.run_case(path, "init", tmp_path / "o"))
    assert tr.columns["x_p_0"][0] == 0.5 and tr.columns["x_p_1"][0] == -0.5
    assert len(tr.t) == 151 and tr.t[-1] == 3.0
    v1 = load_run(harness.run_case(path, "noise", tmp_path / "o")).columns["v1_0"]
    assert np.abs(v1).max() <= 0.05 and np.abs(v1).max() > 0.04


SCHEDULE = (
    BATCH.split("[[cases]]")[0].replace('timing = "uniform"', 'timing = "schedule"')
    + """
[[cases]]
name = "prescribed intervals"
slug = "sched"
network = { slow_intervals_s = [0.15, 0.149, 0.1495], \
fast_intervals_s = [0.007, 0.0035, 0.005, 0.006] }
"""
)


def test_schedule_timing_follows_the_prescribed_intervals(harness, tmp_path):
    path = tmp_path / "schedule.toml"
    path.write_text(SCHEDULE)
    run = load_run(harness.run_case(path, "sched", tmp_path / "o"))
    log = read_log(run.folder / "run.lcmlog")
    ts = np.unique([p.sample_utime for p in log["SPO_PACKET"] if p.channel == 0 and p.seq > 0])
    tf = np.unique([p.sample_utime for p in log["SPO_PACKET"] if p.channel == 1 and p.seq > 0])
    # Slow instants follow their list exactly, cyclically.
    ds = np.diff(np.r_[0, ts])
    assert np.array_equal(ds, np.resize([150000, 149000, 149500], len(ds)))
    # Fast intervals follow theirs, except where eqn: timer eqn3 - Observer
    # makes the network move an instant next to a slow one.
    df = np.diff(np.r_[0, tf])
    wanted = np.resize([7000, 3500, 5000, 6000], len(df))
    near_slow = np.min(np.abs(tf[:, None] - np.r_[ts, ts[-1] + 150000][None, :]), axis=1) < 14000
    assert np.array_equal(df[~near_slow], wanted[~near_slow])
    assert np.mean(df == wanted) > 0.8
    assert df.min() >= 3500 and df.max() <= 7000
    assert np.diff(np.sort(np.r_[0, ts, tf])).min() >= 3500


OUTSIDE = "s is outside [tau_mi"
BAD_SCHEDULES = {
    "slow interval above its MATI": (
        "slow_intervals_s = [0.15, 0.2], fast_intervals_s = [0.005]",
        "network: slow_intervals_s[1] = 0.200000 "
        + OUTSIDE
        + "ati_s, tau_mati_s] = [0.149000, 0.150000] s",
    ),
    "fast interval below its MIATI": (
        "slow_intervals_s = [0.15], fast_intervals_s = [0.005, 0.001]",
        "network: fast_intervals_s[1] = 0.001000 "
        + OUTSIDE
        + "ati_f, tau_mati_f] = [0.003500, 0.007000] s",
    ),
    "one list only": (
        "slow_intervals_s = [0.15]",
        'timing = "schedule" needs slow_intervals_s and fast_intervals_s',
    ),
    "empty list": (
        "slow_intervals_s = [], fast_intervals_s = [0.005]",
        "'cases[0].network.slow_intervals_s' is an empty list",
    ),
    "negative interval": (
        "slow_intervals_s = [0.15, -1.0], fast_intervals_s = [0.005]",
        "slow_intervals_s[1]' = -1 s must be > 0",
    ),
    "lists without schedule timing": (
        'timing = "uniform", fast_intervals_s = [0.005]',
        'apply only to timing = "schedule"',
    ),
}


@pytest.mark.parametrize("name", sorted(BAD_SCHEDULES))
def test_schedule_intervals_are_checked_against_the_bounds(harness, tmp_path, name):
    network, expect = BAD_SCHEDULES[name]
    text = SCHEDULE.split("[[cases]]")[0] + (
        f'[[cases]]\nname = "s"\nslug = "s"\nnetwork = {{ {network} }}\n'
    )
    path = tmp_path / "bad.toml"
    path.write_text(text)
    line = one_line_error(harness.cmd("run", "--scenario", str(path), "--summary"))
    assert expect in line, line
