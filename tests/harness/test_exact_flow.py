"""The paper design with the exact flow (`[firmware] flow = "exact"`) in the harness.

A third design: the paper plant file with a `[firmware]` table (plant name
unchanged, "paper"), designed and built once per content into the campaign
cache by built_designs.py (build/design holds only the designs `make designs`
owns; the common objects of `make -C harness all` are reused, only this
design's own objects are compiled).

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
from built_designs import built
from conftest import SCENARIOS
from spo_harness.design import load_design
from spo_harness.reference import exact_observer


@pytest.fixture(scope="module")
def exact(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    b = built("paper_exact")
    assert all(p.is_file() for p in b.binaries.values())
    return {
        "design": load_design(b.design_json),
        "bins": b.binaries,
        "runs": tmp_path_factory.mktemp("exact"),
    }


def _run(exact: dict[str, object], case: str, build: str = "f32") -> Path:
    runs = exact["runs"]
    assert isinstance(runs, Path)
    exe = exact["bins"][build]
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
    exe = exact["bins"]["f32"]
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
