"""Network timing (eqn: Stefan timer - Observer), scheduling, robustness
options, the DISS bound, and convergence of the multinode design."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from conftest import SCENARIOS
from spo_harness.lcmlog import read_log

RUNS = [
    ("paper_inputs", "u_t"),
    ("paper_inputs", "u_half_t_100"),
    ("paper_inputs", "u_100"),
    ("paper_inputs", "u_0"),
    ("paper_noise", "v1_004_sin25"),
    ("paper_noise", "v1_002_sin50"),
    ("multinode", "round_robin"),
    ("multinode", "tod"),
    ("multinode", "round_robin_lossy"),
]


def transmissions(log, channel):
    """Sample (= transmission) instants of one channel, initial t = 0 packets excluded."""
    return np.unique(
        [p.sample_utime for p in log["SPO_PACKET"] if p.channel == channel and p.seq > 0]
    )


@pytest.mark.parametrize(
    ("scenario", "case", "design", "mati_f_us", "miati_f_us"),
    [
        ("paper_inputs", "u_t", "paper", 7000, 3500),  # worst case at the paper's 7 ms
        ("multinode", "tod", "multinode", None, None),  # uniform random, the design's bounds
        ("profiles", "sine_gauss", "paper", 7000, 3500),  # uniform random
    ],
)
def test_transmission_instants_satisfy_the_timer_conditions(
    harness, scenario, case, design, mati_f_us, miati_f_us
):
    d = harness.design(design)
    tm = d.raw["timing"]
    mati_s, miati_s = round(tm["tau_mati_s"] * 1e6), round(tm["tau_miati_s"] * 1e6)
    mati_f = mati_f_us or int(tm["tau_mati_f"] * 1e6)
    miati_f = miati_f_us or min(mati_f // 2, round(tm["tau_miati_f"] * 1e6))
    log = harness.log(harness.run(scenario, case))
    ts, tf = transmissions(log, 0), transmissions(log, 1)
    assert len(ts) > 20 and len(tf) > 500
    ds, df = np.diff(np.r_[0, ts]), np.diff(np.r_[0, tf])
    assert ds.min() >= miati_s and ds.max() <= mati_s  # eqn: timer eqn1 - Observer
    assert df.min() >= miati_f and df.max() <= mati_f  # eqn: timer eqn2 - Observer
    both = np.sort(np.r_[0, ts, tf])
    assert np.diff(both).min() >= miati_f  # eqn: timer eqn3 - Observer (never at once)
    # The input node transmits at the slow instants and only then.
    assert np.array_equal(transmissions(log, 2), ts)
    if scenario == "paper_inputs":  # worst case: every slow interval at the MATI
        assert np.all(ds == mati_s)


def test_periodic_timing_keeps_its_periods_where_the_conditions_allow(harness):
    # profiles/ramp_delay: slow every 0.1 s, fast every 5 ms, tau_miati_f = 3.5 ms.
    log = harness.log(harness.run("profiles", "ramp_delay"))
    ts, tf = transmissions(log, 0), transmissions(log, 1)
    assert np.all(np.diff(np.r_[0, ts]) == 100_000)
    df = np.diff(np.r_[0, tf])
    assert df.min() >= 3500 and df.max() <= 7000
    # Only fast intervals shortly before or after a slow instant deviate from
    # the period (with tau_miati_f = tau_mati_f / 2 the slow instant must sit
    # exactly mid-way between two fast ones, which takes a few steps to reach).
    ends = tf[df != 5000]
    assert len(ends) <= 4 * len(ts)
    upcoming = np.r_[ts, ts[-1] + 100_000]  # the slow instant after the run's end counts too
    gap = np.min(np.abs(ends[:, None] - upcoming[None, :]), axis=1)
    assert gap.max() <= 4 * 7000
    assert np.diff(np.sort(np.r_[0, ts, tf])).min() >= 3500


def test_round_robin_and_try_once_discard_schedule_differently(harness):
    d = harness.design("multinode")
    slow_nodes = [i for i, n in enumerate(d.nodes) if n.channel == 0]
    rr = [
        p.node
        for p in harness.log(harness.run("multinode", "round_robin"))["SPO_PACKET"]
        if p.channel == 0 and p.seq > 0
    ]
    tod = [
        p.node
        for p in harness.log(harness.run("multinode", "tod"))["SPO_PACKET"]
        if p.channel == 0 and p.seq > 0
    ]
    # Round robin alternates strictly; try-once-discard picks by error and repeats nodes.
    assert rr[: 2 * len(slow_nodes)] == slow_nodes * 2
    assert all(a != b for a, b in itertools.pairwise(rr))
    assert any(a == b for a, b in itertools.pairwise(tod))
    assert set(tod) == set(slow_nodes)


@pytest.mark.parametrize("case", ["round_robin", "tod", "round_robin_lossy"])
def test_multinode_design_converges(harness, case):
    run = harness.run("multinode", case)
    xi0 = run.xi[0]
    assert xi0 > 0.1
    if case == "round_robin_lossy":
        # loss, duplicates, delay and noise: converges to a noise-sized ball
        assert run.ultimate_bound() < 0.02 * xi0
    else:
        assert run.ultimate_bound() < 1e-3 * xi0
        assert run.xi[run.t >= 5.0].max() < 0.05 * xi0


def test_loss_duplication_and_delay_are_applied(harness):
    run = harness.run("multinode", "round_robin_lossy")
    log = harness.log(run)
    m = run.meta
    sent, delivered = m["sent"], m["delivered"]
    total_sent = sum(sent.values())
    # 5 % loss, 2 % duplication of the delivered ones (initial packets exempt).
    expected = total_sent * (1 - 0.05) * (1 + 0.02)
    assert abs(sum(delivered.values()) - expected) < 4 * np.sqrt(total_sent * 0.05) + 10
    assert m["lost"] > 0 and m["duplicated"] > 0
    delays = np.array([p.arrival_utime - p.sample_utime for p in log["SPO_PACKET"] if p.seq > 0])
    assert (
        delays.min() >= 100 and delays.max() <= 100 + 100 + 100 + 1
    )  # delay + jitter (+ duplicate gap)
    # The observer receives them in arrival order and rejects none as stale.
    arrivals = [p.arrival_utime for p in log["SPO_PACKET"]]
    assert arrivals == sorted(arrivals)
    assert log["SPO_ESTIMATE"][-1].rejected_stale == 0


@pytest.mark.parametrize(("scenario", "case"), RUNS)
def test_diss_bound_holds_along_every_run(harness, scenario, case):
    design = "multinode" if scenario == "multinode" else "paper"
    diss = harness.design(design).raw["diss"]
    run = harness.run(scenario, case)
    log = harness.log(run)
    truth = log["SPO_TRUTH"]
    t = np.array([m.utime for m in truth]) * 1e-6
    # eqn: DISS recomputed here from design.json's constants and the sup norms
    # of the run's signals.
    bound = (
        diss["k"] * run.xi[0] * np.exp(-diss["rate"] * t)
        + diss["gamma_v1"] * np.array([m.v1_sup for m in truth])
        + diss["gamma_v2"] * np.array([m.v2_sup for m in truth])
        + diss["gamma_udot"] * np.array([m.u_dot_sup for m in truth])
    )
    assert np.allclose(run.columns["diss_bound"], bound, rtol=1e-8)
    assert np.all(run.xi <= bound)


@pytest.mark.parametrize("miati_f", [0.0035, 0.0028, 0.001])
def test_random_timing_never_breaks_the_timer_conditions(harness, tmp_path, miati_f):
    # Uniform random slow intervals in a wide window and fast ones in
    # [miati_f, 7 ms], down to the tightest admissible miati_f = mati_f / 2,
    # over several seeds: every run is placed (no internal error) and the
    # logged instants satisfy eqn: Stefan timer - Observer.
    text = (SCENARIOS / "profiles.toml").read_text()
    text = text.replace("tau_miati_f = 0.0035", f"tau_miati_f = {miati_f}\ntau_miati_s = 0.02")
    scenario = tmp_path / "fuzz.toml"
    scenario.write_text(text)
    mati_f, mati_s = 7000, 150_000
    for seed in range(1, 9):
        out = tmp_path / f"s{seed}"
        folder = harness.run_case(
            scenario, "sine_gauss", out, "--seed", str(seed), "--duration", "3"
        )
        log = read_log(folder / "run.lcmlog")
        ts, tf = transmissions(log, 0), transmissions(log, 1)
        ds, df = np.diff(np.r_[0, ts]), np.diff(np.r_[0, tf])
        assert ds.min() >= 20_000 and ds.max() <= mati_s
        assert df.min() >= round(miati_f * 1e6) and df.max() <= mati_f
        assert np.diff(np.sort(np.r_[0, ts, tf])).min() >= round(miati_f * 1e6)
        assert len(set(ds)) > 3  # really random
