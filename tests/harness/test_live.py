"""A live run: roles as separate processes over UDP multicast, inside a
network namespace this test creates (loopback only, ttl=0)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time

import lcm
import numpy as np
import pytest
from conftest import ROOT, SCENARIOS
from spo_harness.lcmlog import CHANNEL_TYPES, decode_checked
from spo_harness.paths import GEN_PY, HarnessToolError, import_types
from spo_harness.trace import read_trace

URL = "udpm://239.255.76.67:7667?ttl=0"


@pytest.fixture
def netns():
    if os.geteuid() != 0:
        pytest.skip("live run needs root to create a network namespace (ip netns add)")
    if shutil.which("ip") is None:
        pytest.skip("live run needs iproute2 (`ip netns`)")
    name = f"spo_harness_test_{os.getpid()}"
    add = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True, check=False)
    if add.returncode != 0:
        pytest.skip(f"ip netns unavailable here: {add.stderr.strip()}")
    try:
        for cmd in (
            ["ip", "link", "set", "lo", "up"],
            ["ip", "link", "set", "lo", "multicast", "on"],
            ["ip", "route", "add", "239.0.0.0/8", "dev", "lo"],
        ):
            subprocess.run(["ip", "netns", "exec", name, *cmd], check=True, capture_output=True)
        yield name
    finally:
        subprocess.run(["ip", "netns", "del", name], check=False, capture_output=True)


def test_live_run_over_udp_multicast(harness, netns, tmp_path):
    exe = harness.exe("paper")
    env = dict(os.environ, PYTHONPATH=f"{GEN_PY}:{ROOT / 'harness'}")
    duration, speed = 5.0, 10.0
    live = subprocess.Popen(
        ["ip", "netns", "exec", netns, sys.executable, "-m", "spo_harness.live", "--bin", str(exe),
         "--scenario", str(SCENARIOS / "live.toml"), "--case", "u_ramp", "--url", URL,
         "--speed", str(speed), "--duration", str(duration), "--out", str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    # While it runs, a foreign process publishes corrupt packets on the bus.
    inject = (
        f"import lcm, time; l = lcm.LCM({URL!r}); time.sleep(0.75); "
        + "[l.publish('SPO_PACKET', b'\\x00not a packet') or time.sleep(0.01) for _ in range(3)]"
    )
    t0 = time.monotonic()
    subprocess.run(
        ["ip", "netns", "exec", netns, sys.executable, "-c", inject], check=True, timeout=30
    )
    out, err = live.communicate(timeout=60)
    wall = time.monotonic() - t0
    assert live.returncode == 0, out + err
    assert "observer: done, rejected 3 messages" in out
    # Paced to the wall clock: 5 s simulated at x10 take about half a second.
    assert wall > duration / speed
    folder = tmp_path / "u_ramp"
    tr = read_trace(folder / "trace.csv")
    expected_rows = int(duration / 0.02) + 1
    assert len(tr["t"]) >= 0.9 * expected_rows
    assert np.all(np.isfinite(tr["xi_norm"])) and np.all(tr["xi_norm"] <= tr["diss_bound"])
    assert tr["xi_norm"][-1] < tr["xi_norm"][0]
    # The monitor logged what was on the wire, the three corrupt packets included.
    import_types()
    import spo_lcm

    bad, seen = 0, set()
    for ev in lcm.EventLog(str(folder / "run.lcmlog"), "r"):
        try:
            msg = decode_checked(getattr(spo_lcm, CHANNEL_TYPES[ev.channel]), ev.data)
        except HarnessToolError:
            bad += 1
            continue
        seen.add(ev.channel)
        if ev.channel == "SPO_ESTIMATE":
            last_estimate = msg
    assert bad == 3
    assert seen == set(CHANNEL_TYPES)
    assert last_estimate.rejected_messages == 3 and last_estimate.accepted > 500
