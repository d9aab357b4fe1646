"""A live run: roles as separate processes over UDP multicast, inside a
network namespace this test creates (loopback only, ttl=0)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import lcm
import numpy as np
import pytest
from conftest import SCENARIOS
from spo_harness.lcmlog import CHANNEL_TYPES, decode_checked
from spo_harness.paths import HarnessToolError, import_types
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
    duration, speed = 5.0, 10.0
    live = subprocess.Popen(
        ["ip", "netns", "exec", netns, sys.executable, "-m", "spo_harness.live", "--bin", str(exe),
         "--scenario", str(SCENARIOS / "live.toml"), "--case", "u_ramp", "--url", URL,
         "--speed", str(speed), "--duration", str(duration), "--out", str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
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
    assert f"live: run.lcmlog and trace.csv in {folder}\n" in out
    tr = read_trace(folder / "trace.csv")
    expected_rows = int(duration / 0.02) + 1
    assert len(tr["t"]) >= 0.9 * expected_rows
    meta = json.loads((folder / "monitor.json").read_text())
    assert meta["completed"] is True and meta["records"] == len(tr["t"])
    assert meta["records"] + meta["incomplete_records"] <= expected_rows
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


def live_role(netns, exe, role, tmp_path, url=URL, speed=5.0, peer_timeout=1.0):
    """Start one live role of live.toml/u_ramp inside the namespace (`ip netns exec`
    execs the binary, so the Popen pid is the role's own)."""
    cmd = ["ip", "netns", "exec", netns, str(exe), "live", "--role", role, "--scenario",
           str(SCENARIOS / "live.toml"), "--case", "u_ramp", "--url", url, "--speed", str(speed),
           "--peer-timeout", str(peer_timeout)]  # fmt: skip
    if role == "monitor":
        cmd += ["--out", str(tmp_path / "u_ramp")]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


ROLES_FIRST = ("monitor", "observer")


def start_roles(netns, exe, tmp_path, urls=None):
    urls = urls or {}
    procs = {r: live_role(netns, exe, r, tmp_path, urls.get(r, URL)) for r in ROLES_FIRST}
    time.sleep(0.3)
    procs["plant"] = live_role(netns, exe, "plant", tmp_path, urls.get("plant", URL))
    return procs


@pytest.mark.parametrize(
    ("victim", "expect"),
    [
        ("plant", {"observer": ["the plant for 1.0 s"], "monitor": ["the plant for 1.0 s"]}),
        (
            "observer",
            {
                "plant": ["nothing on SPO_ESTIMATE from the observer for 1.0 s"],
                "monitor": ["the plant aborted the run", "SPO_ESTIMATE from the observer"],
            },
        ),
        (
            "monitor",
            {
                "plant": ["nothing on SPO_ERROR from the monitor for 1.0 s"],
                "observer": ["the plant aborted the run"],
            },
        ),
    ],
)
@pytest.mark.slow
def test_killing_one_live_role_stops_the_others_with_a_clear_message(
    harness, netns, tmp_path, victim, expect
):
    # live.toml runs 30 s; at x5 the roles would run 6 s. One is killed after
    # 1.5 s; the others must notice within the 1 s peer timeout and exit 3.
    procs = start_roles(netns, harness.exe("paper"), tmp_path)
    try:
        time.sleep(1.5)
        assert all(p.poll() is None for p in procs.values()), "a role ended before the kill"
        procs[victim].kill()
        killed = time.monotonic()
        for name, accepted in expect.items():
            out, err = procs[name].communicate(timeout=15)
            waited = time.monotonic() - killed
            # The peer timeout (1 s) plus polling, far before the run's end.
            assert waited < 3.0, (name, waited)
            assert procs[name].returncode == 3, (name, out, err)
            lines = err.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith("spo-harness: error: "), (name, err)
            assert any(a in lines[0] for a in accepted), (name, lines[0])
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
            p.communicate()
    if victim != "monitor":
        # The monitor's trace so far is complete rows, and it says what it saw.
        meta = json.loads((tmp_path / "u_ramp" / "monitor.json").read_text())
        assert meta["completed"] is False and meta["records"] > 10
        tr = read_trace(tmp_path / "u_ramp" / "trace.csv")
        assert len(tr["t"]) == meta["records"] and np.all(np.isfinite(tr["xi_norm"]))


# A lossy link between the plant and the other roles: the plant publishes on
# its own group; this relay forwards its messages to the observer's group,
# dropping every 4th slow and every 40th fast SPO_PACKET, and carries the
# estimates and error records back (the plant listens for its peers).
RELAY = r"""
import select, sys, time
import lcm
a, b = lcm.LCM(sys.argv[1]), lcm.LCM(sys.argv[2])
state = {"slow": 0, "fast": 0, "dropped": 0, "runs": 0}
def down(ch, data):
    if ch == "SPO_PACKET" and data[16] in (0, 1):
        key, every = ("slow", 4) if data[16] == 0 else ("fast", 40)
        state[key] += 1
        if state[key] % every == 0:
            state["dropped"] += 1
            return
    if ch == "SPO_RUN":
        state["runs"] += 1
    b.publish(ch, data)
a.subscribe("SPO_PACKET|SPO_TRUTH|SPO_RUN", down)
b.subscribe("SPO_ESTIMATE|SPO_ERROR", lambda ch, data: a.publish(ch, data))
end = time.monotonic() + 60
while state["runs"] < 2 and time.monotonic() < end:
    ready, _, _ = select.select([a.fileno(), b.fileno()], [], [], 0.1)
    for fd in ready:
        (a if fd == a.fileno() else b).handle()
print(state["dropped"])
"""


@pytest.mark.slow
def test_lost_datagrams_are_detected_and_their_records_skipped(harness, netns, tmp_path):
    plant_url = "udpm://239.255.76.68:7668?ttl=0"
    relay = subprocess.Popen(
        ["ip", "netns", "exec", netns, sys.executable, "-c", RELAY, plant_url, URL],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    time.sleep(0.3)
    procs = start_roles(netns, harness.exe("paper"), tmp_path, {"plant": plant_url})
    results = {n: p.communicate(timeout=60) for n, p in procs.items()}
    dropped = int(relay.communicate(timeout=30)[0])
    for n, p in procs.items():
        assert p.returncode == 0, (n, results[n])
    assert dropped > 5
    folder = tmp_path / "u_ramp"
    meta = json.loads((folder / "monitor.json").read_text())
    tr = read_trace(folder / "trace.csv")
    assert meta["completed"] is True and meta["records"] == len(tr["t"])
    # What the observer really held: the noise of the last packet of each node
    # that arrived (the monitor's log holds what was on the observer's bus).
    import_types()
    import spo_lcm

    d = harness.design("paper")
    n_ys = d.C1s.shape[0]
    held = np.zeros(n_ys)
    truths, estimates = {}, set()
    for ev in lcm.EventLog(str(folder / "run.lcmlog"), "r"):
        if ev.channel == "SPO_PACKET":
            p = spo_lcm.spo_packet_t.decode(ev.data)
            node = d.nodes[p.node]
            if node.channel == 0:
                held[node.first : node.first + node.count] = p.noise
        elif ev.channel == "SPO_TRUTH":
            m = spo_lcm.spo_truth_t.decode(ev.data)
            truths[m.utime] = np.array(m.v1_held) - held
        elif ev.channel == "SPO_ESTIMATE":
            estimates.add(spo_lcm.spo_estimate_t.decode(ev.data).utime)
    wrong = {u for u, diff in truths.items() if np.abs(diff).max() > 0}
    assert len(wrong) > 5  # without the check these records would carry the wrong held noise
    written = {round(t * 1e6) for t in tr["t"]}
    assert not (written & wrong)  # every written record used the noise the observer held
    paired = set(truths) & estimates
    assert meta["records"] + meta["incomplete_records"] == len(paired)
    assert meta["incomplete_records"] >= len(wrong & paired)
    # Their true cause: datagrams that never reached the observer (or, on a
    # loaded machine, one that reached it after the truth of its instant).
    un = meta["unwritten_records"]
    assert un["lost_datagram"] > 0
    assert un["lost_datagram"] + un["not_yet_applied"] == meta["incomplete_records"]
    assert np.all(tr["xi_norm"] <= tr["diss_bound"])
