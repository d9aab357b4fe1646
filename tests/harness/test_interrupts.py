"""Ctrl-C in the harness's Python tools: one line on stderr, exit status 130, no
traceback, whichever step the tool is in (here: while a harness run is going)."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import ROOT, SCENARIOS
from spo_harness.tool import EXIT_INTERRUPTED


def _children(pid: int) -> list[int]:
    """The processes whose parent is `pid` (Linux /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _interrupted(args: list[str]) -> subprocess.CompletedProcess[str]:
    """Start a tool, send SIGINT once it runs a harness binary, and wait for it."""
    proc = subprocess.Popen(
        [sys.executable, "-m", *args],
        cwd=ROOT / "harness",
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # as from a terminal, also when the tests run as a shell's background
        # job, which inherits SIGINT ignored
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 60
    while not _children(proc.pid):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the tool never started a run"
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


@pytest.mark.slow
@pytest.mark.parametrize(
    "tool, args",
    [
        ("spo_harness.demo", [str(SCENARIOS / "paper_inputs.toml"), "--diss", "none"]),
        ("spo_harness.soak", ["--duration", "4400", "--jobs", "paper-f32"]),
    ],
)
def test_ctrl_c_is_one_line_and_exit_130(tool, args, tmp_path):
    r = _interrupted([tool, *args, "--out", str(tmp_path / "out")])
    assert r.returncode == EXIT_INTERRUPTED, (r.returncode, r.stderr)
    assert r.stderr.strip().splitlines()[-1] == f"{tool}: interrupted", r.stderr
    assert "Traceback" not in r.stderr


def test_the_exit_status_table_in_the_docs_is_the_code():
    """docs/harness.md's table of exit statuses lists exactly spo_harness.tool's."""
    from spo_harness import tool

    text = (ROOT / "docs" / "harness.md").read_text()
    section = text.split("## Exit statuses of the Python tools", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| (\d+) \| `(EXIT_\w+)` \|", section, re.M)
    code = {n: getattr(tool, n) for n in dir(tool) if n.startswith("EXIT_")}
    assert {name: int(v) for v, name in rows} == code
