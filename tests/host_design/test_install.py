"""The project is an installed package of the venv: importable and runnable from any
directory through its console scripts and ``python -m``, with no path tricks."""

from __future__ import annotations

import importlib.metadata
import os
import re
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = {
    "spo-design": "host_design.__main__:main",
    "spo-harness-demo": "spo_harness.demo:main",
    "spo-harness-live": "spo_harness.live:main",
    "spo-campaign": "spo_harness.campaign:main",
}


def _clean_env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "ROOT", "BUILD")}


def test_the_project_is_installed_with_its_console_scripts():
    dist = importlib.metadata.distribution("spo")
    import host_design

    assert dist.version == host_design.__version__
    scripts = {ep.name: ep.value for ep in dist.entry_points if ep.group == "console_scripts"}
    assert scripts == SCRIPTS
    requires = {re.split(r"[<>=;\[ ]", r)[0] for r in dist.requires or []}
    assert {"numpy", "scipy", "cvxpy", "clarabel", "lcm", "matplotlib"} <= requires


def test_no_path_file_puts_the_source_tree_on_sys_path():
    site = Path(sysconfig.get_paths()["purelib"])
    assert not (site / "spo.pth").exists()
    for pth in site.glob("*.pth"):
        for line in pth.read_text().splitlines():
            assert str(ROOT) not in line, f"{pth.name} names the repository: {line}"


def test_no_sys_path_or_pythonpath_tricks_in_code_or_tests():
    files = subprocess.run(
        ["git", "ls-files", "*.py", "Makefile", "*.mk", "*/Makefile"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip
    pattern = re.compile(r"sys\.path\.(insert|append)|PYTHONPATH\s*[:=]|PYTHONPATH=")
    offenders = []
    for rel in files:
        for n, line in enumerate((ROOT / rel).read_text().splitlines(), 1):
            if pattern.search(line) and rel != "tests/host_design/test_install.py":
                offenders.append(f"{rel}:{n}: {line.strip()}")
    assert not offenders, offenders


@pytest.mark.slow
def test_design_tool_runs_outside_the_repository(tmp_path):
    # the full default design once (with the measured conservatism and its figure), and
    # the console script without it: what differs between the two is the entry point
    for cmd, extra in (
        ([sys.executable, "-m", "host_design"], []),
        ([str(Path(sys.executable).parent / "spo-design")], ["--no-conservatism"]),
    ):
        out = tmp_path / Path(cmd[-1]).name
        paper = str(ROOT / "host_design/examples/paper.toml")
        proc = subprocess.run(
            [*cmd, "design", paper, "--out", str(out), *extra],
            cwd=tmp_path, env=_clean_env(), capture_output=True, text=True, check=False,
        )  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        assert (out / "design.json").is_file()
        assert (out / "firmware" / "spo_design.c").is_file()
        assert (out / "conservatism.png").is_file() == (not extra)


@pytest.mark.slow
def test_harness_scripts_run_outside_the_repository(tmp_path):
    for name in ("spo-harness-demo", "spo-harness-live", "spo-campaign"):
        proc = subprocess.run(
            [str(Path(sys.executable).parent / name), "--help"],
            cwd=tmp_path, env=_clean_env(), capture_output=True, text=True, check=False,
        )  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        assert proc.stdout.startswith("usage:"), proc.stdout
