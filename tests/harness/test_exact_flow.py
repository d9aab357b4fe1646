"""The paper design with the exact flow (`[firmware] flow = "exact"`) in the harness.

A third design is built here: the paper plant file with a `[firmware]` table,
designed into a temporary directory (plant name unchanged, "paper"; build/design
holds only the designs `make designs` owns), and its harness binaries made with
the harness's own rules (spo_harness.campaign_designs.build_harness: the
common objects of `make -C harness all` are reused; only this design's main,
firmware binding and configuration are compiled).

What the exact flow restores (issue "Exact flow between receptions"):

* the paper's scenario (i): u_s = 100 and u_s = 0 give the same error trajectory
  |xi|_E (the observer error does not depend on the operating point), here within
  1e-3 of its largest value in float32 (the Euler firmware needs 2 %);
* the firmware estimate equals the exact continuous-time observer between the
  logged packets (spo_harness.reference.exact_observer) to float32 precision over
  the 40 s run, and within the fixed-point resolution in the Q build.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, SCENARIOS
from spo_harness.campaign_designs import build_harness
from spo_harness.design import load_design
from spo_harness.reference import exact_observer

NAME = "paper_exact"
BIN = ROOT / "build" / "harness" / "bin"


def _make_design(designs: Path) -> Path:
    text = (ROOT / "host_design" / "examples" / "paper.toml").read_text()
    out = designs / NAME
    plant = designs / f"{NAME}.toml"
    plant.write_text(text + '\n[firmware]\nflow = "exact"\n')
    py = ROOT / ".venv" / "bin" / "python"
    r = subprocess.run(
        [str(py), "-m", "host_design", "design", str(plant), "--out", str(out)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture(scope="module")
def exact(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    designs = tmp_path_factory.mktemp("designs")
    out = _make_design(designs)
    bins = build_harness(NAME, designs, BIN, ["f32", "q"])
    assert all(p.is_file() for p in bins.values())
    return {"design": load_design(out / "design.json"), "runs": tmp_path_factory.mktemp("exact")}


def _run(exact: dict[str, object], case: str, build: str = "f32") -> Path:
    runs = exact["runs"]
    assert isinstance(runs, Path)
    exe = BIN / f"spo-harness-{NAME}-{build}"
    scenario = SCENARIOS / "paper_inputs.toml"
    out = runs / build
    if not (out / case).exists():
        r = subprocess.run(
            [str(exe), "run", "--scenario", str(scenario), "--case", case, "--out", str(out)],
            capture_output=True,
            text=True,
            check=False,
        )
        assert r.returncode == 0, r.stderr
    return out / case


def _trace(folder: Path) -> dict[str, np.ndarray]:
    from spo_harness.trace import read_trace

    return read_trace(folder / "trace.csv")


def _log(folder: Path) -> dict[str, list[object]]:
    from spo_harness.lcmlog import read_log

    return read_log(folder / "run.lcmlog")


def test_binary_runs_the_exact_flow_configuration(exact):
    exe = BIN / f"spo-harness-{NAME}-f32"
    info = subprocess.run([str(exe), "info"], capture_output=True, text=True, check=False)
    assert info.returncode == 0, info.stderr
    d = exact["design"]
    assert d.raw["flow"]["kind"] == "exact"
    assert f'"max_step_us": {d.raw["flow"]["step_us"]}' in info.stdout.replace(" ", " ")


def test_constant_inputs_100_and_0_give_the_same_error_trajectory_within_1e3(exact):
    t100, t0 = _trace(_run(exact, "u_100")), _trace(_run(exact, "u_0"))
    assert np.array_equal(t100["t"], t0["t"])
    scale = np.max(t0["xi_norm"])
    diff = np.max(np.abs(t100["xi_norm"] - t0["xi_norm"]))
    assert diff < 1e-3 * scale, diff / scale
    # the operating point really is large: states near 83 for u_s = 100
    assert np.max(np.abs(t100["x_o_1"])) > 80.0
    # negative control: an input with a derivative changes |xi|_E by far more
    tt = _trace(_run(exact, "u_t"))
    assert np.max(np.abs(tt["xi_norm"] - t0["xi_norm"])) > 100 * 1e-3 * scale


def _states(log: dict[str, list[object]]) -> np.ndarray:
    return np.array([list(m.x_o) + list(m.z_o) for m in log["SPO_ESTIMATE"]])


@pytest.mark.parametrize("case", ["u_100", "u_t"])
def test_float_firmware_equals_the_exact_observer_to_float32_precision(exact, case):
    d = exact["design"]
    log = _log(_run(exact, case))
    fw, ref = _states(log), exact_observer(d, log).w
    assert fw.shape == ref.shape and fw.shape[0] > 7000  # 40 s every 5 ms
    scale = np.max(np.abs(ref))
    # float32: a few ulps of the largest state, compensated updates (no drift over 40 s)
    assert np.max(np.abs(fw - ref)) <= 16 * np.finfo(np.float32).eps * scale, (
        np.max(np.abs(fw - ref)) / scale
    )


def test_fixed_point_firmware_equals_the_exact_observer_within_its_resolution(exact):
    d = exact["design"]
    log = _log(_run(exact, "u_100", build="q"))
    fw, ref = _states(log), exact_observer(d, log).w
    lsb = 2.0 ** -d.raw["fixed"]["q_sig"]
    # the received values are rounded to the Q format (half an LSB) and the held
    # observer outputs too; the estimate tracks the exact observer of those values
    assert np.max(np.abs(fw - ref)) <= 64 * lsb, np.max(np.abs(fw - ref)) / lsb
