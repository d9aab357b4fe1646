"""Deterministic runs repeat exactly; the fixed-point build tracks the float build."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SCENARIOS
from spo_harness.trace import load_run, read_trace


def run_once(
    harness, out, seed=None, design="multinode", scenario="multinode", case="round_robin_lossy"
):
    extra = ["--duration", "3"] + (["--seed", str(seed)] if seed is not None else [])
    return harness.run_case(SCENARIOS / f"{scenario}.toml", case, out, *extra, design=design)


def test_deterministic_run_repeats_exactly(harness, tmp_path):
    # Uniform random timing, loss, duplication, jitter and random noise: all seeded.
    a = run_once(harness, tmp_path / "a")
    b = run_once(harness, tmp_path / "b")
    assert (a / "trace.csv").read_bytes() == (b / "trace.csv").read_bytes()
    assert (a / "run.lcmlog").read_bytes() == (b / "run.lcmlog").read_bytes()
    # Lost and duplicated packets are the network's: every record is complete.
    meta = load_run(a).meta
    assert meta["incomplete_records"] == 0 and meta["unpaired_records"] == 0
    assert meta["rows"] == 601
    c = run_once(harness, tmp_path / "c", seed=99)
    assert (a / "trace.csv").read_bytes() != (c / "trace.csv").read_bytes()


def fixed_point_bound(d, w_max):
    """The bound docs/harness.md states for |w_q - w_f| (states x_o, z_o):
    16 rounding errors per operand and per step, of the Q(q_sig) grid and of
    float32 at the largest state, not accumulated over steps (both builds use
    compensated updates)."""
    q_sig = d.raw["fixed"]["q_sig"]
    n_ops = d.n_x + d.n_z + d.C1s.shape[0] + d.C2s.shape[0] + d.B1.shape[1]
    return 16 * n_ops * (2.0**-q_sig + np.finfo(np.float32).eps * w_max)


@pytest.mark.parametrize(
    ("scenario", "case"),
    [
        ("paper_inputs", "u_t"),
        ("paper_inputs", "u_100"),
        ("paper_noise", "v1_004_sin25"),
        ("multinode", "tod"),
    ],
)
def test_fixed_point_tracks_float_within_stated_bound(harness, scenario, case):
    design = "multinode" if scenario == "multinode" else "paper"
    d = harness.design(design)
    f = harness.run(scenario, case, build="f32")
    q = harness.run(scenario, case, build="q")
    assert q.meta["build"] == "q" and f.meta["build"] == "f32"
    wf = np.hstack([f.block("x_o"), f.block("z_o")])
    wq = np.hstack([q.block("x_o"), q.block("z_o")])
    assert q.columns["saturations"][-1] == 0  # inside the design's signal range
    bound = fixed_point_bound(d, np.abs(wf).max())
    diff = np.abs(wq - wf).max()
    assert diff <= bound
    assert diff > 0  # two different arithmetics really ran
    assert np.abs(q.xi - f.xi).max() <= 4 * bound


def test_fixed_point_conversion_saturates_and_counts(harness, tmp_path):
    # u_s = 1000 is outside Q(31-q_sig).q_sig for the paper design (range 512):
    # the observer node clamps the packet value and counts it; the run goes on.
    # The clamped value is beyond the design's declared input range (256), so
    # the firmware refuses the packet (SPO_ERR_RANGE): the held input stays 0.
    d = harness.design("paper")
    assert 1000.0 * 2.0 ** d.raw["fixed"]["q_sig"] > 2**31
    text = (SCENARIOS / "profiles.toml").read_text()
    start = text.index("[[cases]]")
    scenario = tmp_path / "big_input.toml"
    scenario.write_text(
        text[:start]
        + '[[cases]]\nname = "u = 1000"\nslug = "big"\nu = { kind = "constant", value = 1000.0 }\n'
    )
    folder = harness.run_case(scenario, "big", tmp_path / "o", "--duration", "1", build="q")
    tr = read_trace(folder / "trace.csv")
    assert tr["saturations"][-1] >= 1  # the initial input packet at least
    assert 2**31 / 2.0 ** d.raw["fixed"]["q_sig"] > d.raw["ranges"]["u"]
    assert np.all(tr["u_held_0"] == 0.0)


def test_replaying_a_log_reproduces_its_estimates(harness):
    run = harness.run("paper_inputs", "u_t")
    log = str(run.folder / "run.lcmlog")
    same = harness.cmd("replay", log)
    assert same.returncode == 0, same.stdout + same.stderr
    assert "8001 estimates compared, max |estimate - logged| = 0.000e+00" in same.stdout
    # The fixed-point firmware on the float run's packets: within the stated bound, not identical.
    d = harness.design("paper")
    w_max = np.abs(np.hstack([run.block("x_o"), run.block("z_o")])).max()
    bound = fixed_point_bound(d, w_max)
    q = harness.cmd("replay", log, "--tolerance", repr(float(bound)), build="q")
    assert q.returncode == 0, q.stdout + q.stderr
    strict = harness.cmd("replay", log, build="q")
    assert strict.returncode == 1
    other = harness.cmd("replay", log, design="multinode")
    assert other.returncode == 2 and "recorded with design" in other.stderr


def test_draining_the_queue_at_arrival_or_at_records_gives_identical_runs(harness, tmp_path):
    # Packets are applied at their own stamps either way (spo_advance), as
    # long as the firmware queue holds what arrives between two records.
    runs = {}
    for drain in ("arrival", "record"):
        folder = harness.run_case(
            SCENARIOS / "multinode.toml", "round_robin_lossy", tmp_path / drain,
            "--drain", drain, design="multinode",
        )  # fmt: skip
        runs[drain] = (folder / "trace.csv").read_bytes()
    assert runs["arrival"] == runs["record"]


def test_firmware_queue_overflow_is_counted_not_fatal(harness, tmp_path):
    # 50 ms between records and ~1 ms fast MATI: more packets than
    # SPO_QUEUE_LEN wait for spo_advance, the firmware drops and counts them.
    text = (
        (SCENARIOS / "multinode.toml")
        .read_text()
        .replace("record_dt_s = 0.005", "record_dt_s = 0.05")
    )
    scenario = tmp_path / "slow_records.toml"
    scenario.write_text(text)
    folder = harness.run_case(scenario, "round_robin", tmp_path / "o", "--drain", "record",
                              "--duration", "2", design="multinode")  # fmt: skip
    run = load_run(folder)
    log = harness.log(run)
    last = log["SPO_ESTIMATE"][-1]
    assert last.queue_overflows > 0
    delivered = len(log["SPO_PACKET"])
    assert last.accepted + last.queue_overflows == delivered
    # A dropped packet leaves the firmware holding an older one than the
    # plant published: those records are counted, not written (2 s / 50 ms + 1).
    assert run.meta["incomplete_records"] > 0
    assert run.meta["rows"] + run.meta["incomplete_records"] == 41 == len(log["SPO_TRUTH"])
    outputs = [i for i, n in enumerate(harness.design("multinode").nodes) if n.channel != 2]
    for tr, es in zip(log["SPO_TRUTH"], log["SPO_ESTIMATE"], strict=True):
        complete = all(tr.delivered_seq[i] == es.applied_seq[i] for i in outputs)
        assert complete == (round(tr.utime * 1e-6, 6) in set(run.t.round(6)))
