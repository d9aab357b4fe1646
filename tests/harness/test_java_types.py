"""The Java types lcm-spy decodes with (make -C harness jar)."""

from __future__ import annotations

import shutil
import subprocess
import zipfile

import pytest
from conftest import ROOT


def test_java_types_jar_builds_with_every_type():
    if shutil.which("javac") is None:
        pytest.skip("javac not installed (make -C harness spy installs default-jdk-headless)")
    proc = subprocess.run(
        ["make", "-C", str(ROOT / "harness"), "jar"], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    jar = ROOT / "build" / "harness" / "java" / "spo_lcm_types.jar"
    names = set(zipfile.ZipFile(jar).namelist())
    types = sorted(p.stem for p in (ROOT / "harness" / "lcmtypes").glob("*.lcm"))
    assert len(types) == 5
    for t in types:
        assert f"spo_lcm/{t}.class" in names
