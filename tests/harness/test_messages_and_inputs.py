"""Corrupt LCM messages are rejected; bad files and arguments give one clear
line on stderr and exit status 2."""

from __future__ import annotations

import struct
import subprocess
import sys

import lcm
import pytest
from conftest import ROOT, SCENARIOS, one_line_error
from spo_harness.lcmlog import decode_checked, read_log
from spo_harness.paths import HarnessToolError, import_types

# Byte offset of num_values in an encoded spo_packet_t: fingerprint (8),
# utime (8), channel (1), node (2), seq (4), sample_utime (8), arrival_utime (8).
NUM_VALUES_OFFSET = 39


def rewrite_log(src, dst, index, mutate):
    """Copy an LCM log, passing event `index` through `mutate(bytes) -> bytes`."""
    out = lcm.EventLog(str(dst), "w", overwrite=True)
    for i, ev in enumerate(lcm.EventLog(str(src), "r")):
        data = mutate(ev.data) if i == index else ev.data
        out.write_event(ev.timestamp, ev.channel, data)
    out.close()


def check_log(harness, path):
    return subprocess.run(
        [str(harness.exe("paper")), "check-log", str(path)],
        capture_output=True,
        text=True,
        check=False,
    )


@pytest.mark.parametrize(
    ("name", "mutate", "expect"),
    [
        ("truncated", lambda b: b[:-8], "bytes"),
        ("trailing bytes", lambda b: b + b"\0\0\0\0", "bytes"),
        ("wrong fingerprint", lambda b: bytes([b[0] ^ 0xFF]) + b[1:], "not a valid"),
        (
            "negative count",
            lambda b: b[:NUM_VALUES_OFFSET] + struct.pack(">h", -1) + b[NUM_VALUES_OFFSET + 2 :],
            "not a valid",
        ),
        (
            "count larger than payload",
            lambda b: b[:NUM_VALUES_OFFSET] + struct.pack(">h", 500) + b[NUM_VALUES_OFFSET + 2 :],
            "not a valid",
        ),
    ],
)
def test_corrupt_packet_in_a_log_is_rejected(harness, tmp_path, name, mutate, expect):
    src = harness.run("profiles", "step_uniform").folder / "run.lcmlog"
    ok = check_log(harness, src)
    assert ok.returncode == 0, ok.stderr
    counts = dict(line.split() for line in ok.stdout.splitlines())
    assert int(counts["SPO_PACKET"]) > 1000 and int(counts["SPO_RUN"]) == 2
    events = list(lcm.EventLog(str(src), "r"))
    index = next(i for i, e in enumerate(events) if e.channel == "SPO_PACKET" and i > 10)
    bad = tmp_path / "bad.lcmlog"
    rewrite_log(src, bad, index, mutate)
    line = one_line_error(check_log(harness, bad))
    assert f"event {index}" in line and "SPO_PACKET" in line and expect in line
    # The Python types generated from the same .lcm files reject it too.
    import_types()
    from spo_lcm import spo_packet_t

    with pytest.raises(HarnessToolError):
        decode_checked(spo_packet_t, mutate(events[index].data))
    with pytest.raises(HarnessToolError, match=f"event {index} on SPO_PACKET"):
        read_log(bad)


def test_bad_scenario_files_are_rejected_with_one_line(harness, tmp_path):
    good = (SCENARIOS / "profiles.toml").read_text()
    cases = {
        "typo.toml": (
            good.replace("duration_s = 6.0", "duraton_s = 6.0"),
            "unknown key 'duraton_s'",
        ),
        "kind.toml": (good.replace('kind = "uniform"', 'kind = "triangle"'), "'triangle'"),
        "syntax.toml": (good.replace("[initial]", "[initial"), "not valid TOML"),
        "dims.toml": (
            good.replace("x_p = [0.1, 0.1]", "x_p = [0.1, 0.1, 0.3]"),
            "initial.x_p has 3 entries",
        ),
        "mati.toml": (
            good.replace("tau_mati_f = 0.007", "tau_mati_f = 0.5"),
            "exceeds the design's certified",
        ),
    }
    for name, (text, expect) in cases.items():
        path = tmp_path / name
        path.write_text(text)
        line = one_line_error(
            harness.cmd("run", "--scenario", str(path), "--out", str(tmp_path / "o"))
        )
        assert expect in line, (name, line)
    line = one_line_error(harness.cmd("run", "--scenario", str(SCENARIOS / "multinode.toml")))
    assert "written for design 'multinode'" in line
    line = one_line_error(harness.cmd("run", "--scenario", str(tmp_path / "missing.toml")))
    assert "missing.toml" in line
    line = one_line_error(
        harness.cmd("run", "--scenario", str(SCENARIOS / "profiles.toml"), "--case", "nope")
    )
    assert "no case 'nope'" in line
    one_line_error(harness.cmd("run", "--bogus", "1"))


def test_design_json_must_match_the_compiled_configuration(harness, tmp_path):
    src = ROOT / "build" / "design" / "paper" / "design.json"
    changed = tmp_path / "design.json"
    changed.write_text(src.read_text().replace('"epsilon": 0.016', '"epsilon": 0.017'))
    line = one_line_error(
        harness.cmd("run", "--scenario", str(SCENARIOS / "profiles.toml"), "--design", str(changed))
    )
    assert "is not the design.json this binary's configuration was generated from" in line


def test_python_tools_report_bad_input_in_one_line(tmp_path):
    env_cmd = [
        sys.executable,
        "-m",
        "spo_harness.demo",
        "--out",
        str(tmp_path),
        str(tmp_path / "none.toml"),
    ]
    proc = subprocess.run(
        env_cmd, capture_output=True, text=True, check=False, cwd=ROOT / "harness"
    )
    line = one_line_error(proc)
    assert "none.toml" in line
