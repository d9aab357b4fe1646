"""`make demo`'s driver: figures, summary.json and summary.md from real runs."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
from conftest import ROOT, SCENARIOS
from PIL import Image
from spo_harness.trace import load_run


def test_demo_writes_figures_and_summary(tmp_path):
    scenarios = [str(SCENARIOS / "paper_inputs.toml"), str(SCENARIOS / "paper_noise.toml")]
    proc = subprocess.run(
        [sys.executable, "-m", "spo_harness.demo", "--out", str(tmp_path), *scenarios],
        capture_output=True, text=True, check=False, cwd=ROOT / "harness",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert f"demo: summary {tmp_path / 'summary.json'}" in proc.stdout
    for name in ("paper_inputs.png", "paper_noise.png"):
        img = Image.open(tmp_path / name)
        assert img.size[0] > 600 and img.size[1] > 400
    rows = json.loads((tmp_path / "summary.json").read_text())
    assert [r["case"] for r in rows[:4]] == ["u_s = t", "u_s = 0.5 t + 100", "u_s = 100", "u_s = 0"]
    assert len(rows) == 7
    for r in rows:
        run = load_run(tmp_path / r["scenario"] / r["run_folder"].rsplit("/", 1)[-1])
        # The ultimate bound is the largest |xi|_E over the last fifth of the run.
        t, xi = run.t, run.xi
        assert r["ultimate_bound"] == float(xi[t >= 0.8 * t[-1]].max())
        assert r["packets_sent"] == run.meta["sent"] and r["packets_sent"]["slow"] > 0
    noise = {r["case"]: r for r in rows if r["scenario"] == "paper_noise"}
    assert (
        noise["v1 = 0.04 sin(25 t)"]["ultimate_bound_vs_baseline"]
        > 2 * noise["v1 = 0.02 sin(50 t)"]["ultimate_bound_vs_baseline"]
    )
    md = (tmp_path / "summary.md").read_text()
    assert "| paper_inputs | u_s = t |" in md and "paper_noise.png" in md
    assert np.isfinite([r["ultimate_bound"] for r in rows]).all()
