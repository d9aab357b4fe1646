"""Which packets the firmware applied, as the harness records it: from the firmware
(spo_node_applied), never a packet the firmware refused. A recorded run is replayed with
two packets added that the firmware must refuse, a stale one and one beyond range,
and the replay (`replay --log-out`) is checked against the log and against the
packets' own stamps."""

from __future__ import annotations

import shutil

import lcm
import pytest
from conftest import ROOT, one_line_error
from spo_harness.lcmlog import read_log
from spo_harness.paths import import_types

BASE = ROOT / "tests" / "harness" / "corpus" / "base.toml"
# SPO_ESTIMATE.fate values (harness/lcmtypes/spo_estimate_t.lcm)
APPLIED, RANGE, STALE = 0, 3, 5
# the paper design's nodes: slow, fast, input
SLOW, INPUT = 0, 2
STALE_SEQ, RANGE_SEQ = 1_000_000, 2_000_000


@pytest.fixture(scope="module")
def recorded(harness, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("applied")
    shutil.copy(BASE, tmp / "base.toml")
    folder = harness.run_case(tmp / "base.toml", "base", tmp / "o")
    return folder / "run.lcmlog"


def last_arrived(packets, node, t_us):
    """The seq of the node's packet with the latest arrival stamp up to t_us (-1: none)."""
    mine = [(p.arrival_utime, k, p.seq) for k, p in enumerate(packets)
            if p.node == node and p.arrival_utime <= t_us]  # fmt: skip
    # the latest stamp; of equal stamps the one delivered last
    return max(mine)[2] if mine else -1


def test_applied_seq_of_a_run_is_the_last_packet_stamped_up_to_each_record(recorded):
    # Deterministic runs deliver in arrival order and drain on arrival: nothing is
    # stale, so the firmware's last applied packet of a node is its last arrival.
    log = read_log(recorded)
    packets = log["SPO_PACKET"]
    assert len(log["SPO_ESTIMATE"]) == 21
    for e in log["SPO_ESTIMATE"]:
        want = [last_arrived(packets, j, e.utime) for j in range(e.n_nodes)]
        assert list(e.applied_seq) == want, e.utime
        assert all(f == APPLIED for f in e.fate)
    assert log["SPO_ESTIMATE"][-1].accepted == len(packets)


def test_refused_packets_are_never_recorded_as_applied(harness, recorded, tmp_path):
    spo_lcm = import_types()
    events = list(lcm.EventLog(str(recorded), "r"))
    log = read_log(recorded)
    packets = log["SPO_PACKET"]
    dt = log["SPO_TRUTH"][1].utime - log["SPO_TRUTH"][0].utime

    # A recording instant after which no slow or input packet arrives before the next.
    def quiet(t):
        return not any(p.node in (SLOW, INPUT) and t < p.arrival_utime <= t + dt for p in packets)

    t_inj = next(tr.utime for tr in log["SPO_TRUTH"][1:] if quiet(tr.utime))
    template = {p.node: p for p in packets}

    def packet(node, seq, stamp, values):
        p = spo_lcm.spo_packet_t.decode(template[node].encode())
        p.seq, p.utime, p.arrival_utime, p.sample_utime = seq, stamp, stamp, stamp
        p.values = values
        return p.encode()

    stale = packet(INPUT, STALE_SEQ, t_inj - 5000, list(template[INPUT].values))
    beyond = packet(SLOW, RANGE_SEQ, t_inj, [1000.0] * template[SLOW].num_values)  # range y_s = 256
    crafted = tmp_path / "crafted.lcmlog"
    out = lcm.EventLog(str(crafted), "w", overwrite=True)
    for ev in events:
        out.write_event(ev.timestamp, ev.channel, ev.data)
        if ev.channel == "SPO_TRUTH" and spo_lcm.spo_truth_t.decode(ev.data).utime == t_inj:
            out.write_event(t_inj, "SPO_PACKET", stale)
            out.write_event(t_inj, "SPO_PACKET", beyond)
    out.close()

    replayed_path = tmp_path / "replayed.lcmlog"
    proc = harness.cmd("replay", str(crafted), "--log-out", str(replayed_path))
    # the refused packets change nothing: the estimates are bit-identical
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "21 estimates compared, max |estimate - logged| = 0.000e+00" in proc.stdout
    replayed = read_log(replayed_path)["SPO_ESTIMATE"]
    logged = log["SPO_ESTIMATE"]
    assert [e.utime for e in replayed] == [e.utime for e in logged]
    for r, g in zip(replayed, logged, strict=True):
        assert list(r.applied_seq) == list(g.applied_seq), r.utime
        assert STALE_SEQ not in r.applied_seq and RANGE_SEQ not in r.applied_seq
        assert r.accepted == g.accepted
        after = r.utime > t_inj
        assert r.rejected_stale == g.rejected_stale + after
        assert r.rejected_range == g.rejected_range + after
    nxt = next(r for r in replayed if r.utime == t_inj + dt)
    assert (nxt.received_seq[INPUT], nxt.fate[INPUT]) == (STALE_SEQ, STALE)
    assert (nxt.received_seq[SLOW], nxt.fate[SLOW]) == (RANGE_SEQ, RANGE)


def test_replay_log_out_is_written_safely(harness, recorded, tmp_path):
    target = tmp_path / "target.txt"
    target.write_text("keep")
    link = tmp_path / "link.lcmlog"
    link.symlink_to(target)
    proc = harness.cmd("replay", str(recorded), "--log-out", str(link))
    assert proc.returncode == 0, proc.stderr
    assert target.read_text() == "keep" and not link.is_symlink()
    assert len(read_log(link)["SPO_ESTIMATE"]) == 21
    folder = tmp_path / "folder"
    folder.mkdir()
    proc = harness.cmd("replay", str(recorded), "--log-out", str(folder))
    assert proc.returncode == 2
    assert one_line_error(proc) == f"spo-harness: error: output {folder} is a folder"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder", "link.lcmlog", "target.txt"]
    assert list(folder.iterdir()) == []
