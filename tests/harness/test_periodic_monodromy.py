"""The periodic-sampling analysis of host_design (docs/theory.md A17) against the harness.

A harness run of the paper design (the real firmware against the exact plant
simulation) with periodic timing: fast every 6 ms, slow every 147 ms (24.5 fast
periods; the one fast instant that would coincide with a slow one is moved by
the harness once, 1 ms, and the pattern repeats from there), no noise,
u_s = 0. The error
coordinates the monitor records must follow host_design's plain error model
(plain.py, propagated by monodromy.propagate along the packets the plant
actually sent) within the firmware's Euler error, and the decay over the run
must be the one the monodromy's spectral radius predicts.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]

SCENARIO = """
name = "periodic_monodromy"
title = "periodic timing for the monodromy check"
design = "paper"
duration_s = 60.0
record_dt_s = 0.25
seed = 1

[initial]
x_p = [0.1, 0.1]
z_p = [-0.2, -0.2]

[network]
timing = "periodic"
slow_period_s = 0.147
fast_period_s = 0.006
tau_miati_s = 0.1
tau_miati_f = 0.001

[defaults]
u = { kind = "constant", value = 0.0 }
v1 = { kind = "none" }
v2 = { kind = "none" }

[[cases]]
name = "periodic"
slug = "periodic"
"""


@pytest.fixture(scope="module")
def periodic_run(harness, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("periodic")
    scen = tmp / "periodic.toml"
    scen.write_text(SCENARIO)
    folder = harness.run_case(scen, "periodic", tmp / "out")
    from spo_harness.lcmlog import read_log
    from spo_harness.trace import load_run

    return load_run(folder), read_log(folder / "run.lcmlog")


def _system():
    from host_design.certificates.plain import plain_system
    from host_design.plant.plant import load_plant

    plant = load_plant(ROOT / "host_design" / "examples" / "paper.toml")
    return plant, plain_system(plant, plant.gains.evaluate({}))


def test_the_schedule_is_the_periodic_one(periodic_run):
    _run, log = periodic_run
    pk = [p for p in log["SPO_PACKET"] if p.seq > 0]
    slow = np.array([p.sample_utime for p in pk if p.channel == 0])
    fast = np.array([p.sample_utime for p in pk if p.channel == 1])
    assert np.all(np.diff(slow) == 147_000) and slow[0] == 147_000
    gaps = np.diff(fast)
    assert fast[0] == 6_000 and np.sum(gaps != 6_000) == 1 and gaps.max() <= 7_236


def test_the_harness_follows_the_plain_error_model(periodic_run):
    run, log = periodic_run
    _plant, s = _system()
    from host_design.analysis.monodromy import propagate

    pk = sorted((p for p in log["SPO_PACKET"] if p.seq > 0 and p.channel in (0, 1)),
                key=lambda p: (p.sample_utime, p.channel))  # fmt: skip
    events = [(p.sample_utime * 1e-6, "slow" if p.channel == 0 else "fast", 0) for p in pk]
    t = run.t
    got = np.hstack([run.block("delta_x"), run.block("delta_z"), run.block("e_ys"),
                     run.block("e_f")])  # fmt: skip
    x0 = got[0]
    # t = 0: every node synchronised, the observer at 0: zeta(0) = -(x_p, z_p), e = 0
    assert np.allclose(x0, [-0.1, -0.1, 0.2, 0.2, 0.0, 0.0], atol=1e-7)
    pred = propagate(s, events, x0, t)
    err = np.max(np.abs(pred - got))
    assert err <= 1e-3 * np.max(np.abs(x0)), err
    # negative control: a model that misses the slow channel for one second is far off
    holes = [e for e in events if not (e[1] == "slow" and 10.0 <= e[0] <= 11.0)]
    off = np.max(np.abs(propagate(s, holes, x0, t) - got))
    assert off > 10.0 * err


def test_the_decay_is_the_one_the_monodromy_predicts(periodic_run):
    run, _log = periodic_run
    _plant, s = _system()
    from host_design.analysis.monodromy import propagate

    # the schedule repeats every 294 ms (2 slow, 49 fast transmissions): its monodromy
    period = 0.294
    ev = [(0.006 * k, "fast", 0) for k in range(1, 50)] + [(0.147, "slow", 0), (0.294, "slow", 0)]
    ev.sort()
    dim = s.n + s.k_s + s.k_f
    phi = np.column_stack([propagate(s, ev, e, np.array([period]))[0] for e in np.eye(dim)])
    rate = math.log(float(np.max(np.abs(np.linalg.eigvals(phi))))) / period
    assert -0.0023 < rate < -0.0021  # the slow error mode of the paper design
    t, xi = run.t, run.xi
    late = t >= 20.0
    fit = np.polyfit(t[late], np.log(xi[late]), 1)[0]
    assert fit == pytest.approx(rate, rel=0.05)
