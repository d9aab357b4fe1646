"""The generated configuration compiles with the firmware and drives the same observer.

The firmware sources are compiled directly (firmware/spo.mk: SPO_SRCS, SPO_INC)
with the full warning set and -Werror, once as float32 and once with
SPO_FIXED=1, for the example designs with the Euler flow and with the exact flow
(`[firmware] flow = "exact"`). The driver (c/design_driver.c) feeds a
deterministic packet schedule; the fixed-point trajectory must stay within
FIXED_BOUND of the float one, and the float one within EULER_BOUND (Euler) or
EXACT_BOUND (exact flow) of an exact (matrix exponential) numpy evaluation of
`eqn: observer` with the same held values.
"""

from __future__ import annotations

import dataclasses
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import assembled_case, design_case, exact_flow
from scipy.linalg import expm

from host_design import FirmwareOptions

ROOT = Path(__file__).resolve().parents[2]
FW = ROOT / "firmware"


def _spo_mk(var: str) -> list[str]:
    """Value of a variable of firmware/spo.mk (the firmware's own list of sources)."""
    if shutil.which("make") is None or not (FW / "spo.mk").exists():
        return []
    prog = f"include {FW / 'spo.mk'}\nprint:\n\t@echo $({var})\n"
    r = subprocess.run(["make", "-s", "-f", "-", "print"], input=prog, capture_output=True,
                       text=True, check=False, cwd=ROOT)  # fmt: skip
    return r.stdout.split() if r.returncode == 0 else []


SRCS = [Path(p) for p in _spo_mk("SPO_SRCS")]
INCS = _spo_mk("SPO_INC") or [str(FW / "include")]
WARN = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Wshadow", "-Werror"]
FIXED_BOUND = 1e-5  # absolute; measured 1.6e-7 (paper) and 1.5e-7 (multinode)
EULER_BOUND = 1e-3  # relative to max |state|; measured 1.6e-4 (paper), 2.8e-5 (multinode)
EXACT_BOUND = 1e-6  # relative to max |state|, exact flow; measured 5.6e-8 (paper)

pytestmark = pytest.mark.skipif(
    shutil.which("gcc") is None or not SRCS, reason="gcc or firmware/src/*.c not available"
)


def _build(design_dir: Path, fixed: bool, tmp: Path) -> Path:
    exe = tmp / ("driver_q" if fixed else "driver_f")
    cmd = ["gcc", *WARN, "-O2", *(f"-I{i}" for i in INCS), f"-I{FW / 'src'}",
           f"-I{design_dir / 'firmware'}", *map(str, SRCS),
           str(design_dir / "firmware" / "spo_design.c"),
           str(Path(__file__).parent / "c" / "design_driver.c"), "-lm", "-o", str(exe)]  # fmt: skip
    if fixed:
        cmd.insert(1, "-DSPO_FIXED=1")
    r = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    return exe


def _run(exe: Path) -> np.ndarray:
    r = subprocess.run([str(exe)], capture_output=True, text=True, check=False, timeout=60)
    assert r.returncode == 0, f"driver exit {r.returncode}: {r.stderr}"
    return np.loadtxt(r.stdout.splitlines())


@pytest.fixture(scope="module")
def multinode_exact(multinode, tmp_path_factory):
    """multinode.toml with `[firmware] flow = "exact"`: the session's multinode search
    assembled for it (conftest.assembled_case), as design() of that plant file designs it."""
    tmp = tmp_path_factory.mktemp("multinode_exact")
    return assembled_case(exact_flow("multinode", tmp), multinode, tmp / "design")


@pytest.mark.slow
def test_the_firmware_flow_does_not_change_the_searched_point(tmp_path):
    """What multinode_exact relies on: design() of a search plant with the exact flow is
    its Euler design's searched point assembled for it (a search of four candidates)."""
    from host_design import design

    text = (ROOT / "host_design" / "examples" / "multinode.toml").read_text()
    text = text.replace("grid = 5", "grid = 2").replace("refine = 8", "refine = 1")
    text = text.replace("k1 = [0.2, 3.0], k2 = [0.05, 0.5]", "k1 = [1.0, 1.2], k2 = [0.05, 0.06]")
    assert "k1 = [1.0, 1.2]" in text
    plant = exact_flow(text, tmp_path)
    euler = design_case(dataclasses.replace(plant, firmware=FirmwareOptions()), tmp_path / "e")
    assembled = assembled_case(plant, euler, tmp_path / "a")
    assert assembled["design"].flow.kind == "exact"
    assert assembled["design"].files() == design(plant).files()


# paper, multinode and paper_exact: the session's (conftest.py)
@pytest.fixture(scope="module", params=["paper", "multinode", "paper_exact", "multinode_exact"])
def trajectories(request, tmp_path_factory):
    case = request.getfixturevalue(request.param)
    tmp = tmp_path_factory.mktemp(f"c_{request.param}")
    f = _run(_build(case["out"], False, tmp))
    q = _run(_build(case["out"], True, tmp))
    return case, f, q


# two builds of the firmware with the design and a run of each: seconds per design
@pytest.mark.slow
def test_fixed_matches_float_within_bound(trajectories):
    _case, f, q = trajectories
    assert f.shape == q.shape and f.shape[0] == 201
    assert np.max(np.abs(f[:, 1:])) > 1e-2  # the observer actually moved
    assert np.max(np.abs(q[:, 1:] - f[:, 1:])) <= FIXED_BOUND


def _signal(channel: str, row: int, t: float) -> float:
    if channel == "slow":
        return 0.5 * np.sin(0.5 * t + row)
    if channel == "fast":
        return 0.3 * np.cos(0.7 * t + row) + 0.05 * np.sin(9.0 * t)
    return 0.5 + 0.1 * row


def _reference(case) -> np.ndarray:
    """`eqn: observer` with zero-order-held values, flowed exactly between packets."""
    doc = case["doc"]
    pl = {k: np.array(v) for k, v in doc["plant"].items() if k != "epsilon"}
    eps = doc["plant"]["epsilon"]
    g = {k: np.array(doc["gains"][k]) for k in ("L1s", "L1f", "L2s", "L2f")}
    nx, nz = pl["A11"].shape[0], pl["A22"].shape[0]
    nys, nyf, nu = pl["C1s"].shape[0], pl["C2f"].shape[0], pl["B1"].shape[1]
    m = np.block([[pl["A11"], pl["A12"]], [pl["A21"] / eps, pl["A22"] / eps]])
    bu = np.vstack([pl["B1"], pl["B2"] / eps])
    ls = np.vstack([g["L1s"], g["L2s"] / eps])
    lf = np.vstack([g["L1f"], g["L2f"] / eps])
    nodes = doc["nodes"]
    slow = [i for i, n in enumerate(nodes) if n["channel"] == "slow"]
    fast = [i for i, n in enumerate(nodes) if n["channel"] == "fast"]
    inp = [i for i, n in enumerate(nodes) if n["channel"] == "input"]
    mati = [int(doc["timing"]["tau_mati_s"] * 1e6), int(doc["timing"]["tau_mati_f"] * 1e6)]
    ps, pf = mati[0] // 10 * 9, max(mati[1] // 10 * 6, 4)
    state = np.zeros(nx + nz)
    ys, yos, yf, yof, u = (np.zeros(nys), np.zeros(nys), np.zeros(nyf), np.zeros(nyf),
                           np.zeros(nu))  # fmt: skip
    t_now = 0
    n = nx + nz

    # exact flow of x' = m x + w (w held): [x; w]' = [[m, I], [0, 0]] [x; w]; one matrix
    # exponential per interval length (a few distinct microsecond counts) serves the run
    aug = np.zeros((2 * n, 2 * n))
    aug[:n, :n], aug[:n, n:] = m, np.eye(n)
    phis: dict[int, np.ndarray] = {}

    def flow(t_to: int) -> None:
        nonlocal state, t_now
        k = t_to - t_now
        if k > 0:
            if k not in phis:
                phis[k] = expm(aug * (k * 1e-6))[:n]
            w = bu @ u + ls @ (ys - yos) + lf @ (yf - yof)
            state = phis[k] @ np.concatenate([state, w])
        t_now = t_to

    def receive(k: int, t_us: int) -> None:
        flow(t_us)
        nd = nodes[k]
        rows = range(nd["first"], nd["first"] + nd["count"])
        x, z = state[:nx], state[nx:]
        for r in rows:
            val = _signal(nd["channel"], r, t_us * 1e-6)
            if nd["channel"] == "slow":
                ys[r], yos[r] = val, (pl["C1s"] @ x)[r]
            elif nd["channel"] == "fast":
                yf[r], yof[r] = val, (pl["C2s"] @ x + pl["C2f"] @ z)[r]
            else:
                u[r] = val

    out = []
    next_s, next_f, t_print, rr, rf = 7, 3, 0, 0, 0
    while t_print <= 2_000_000:
        t_next = min(next_s, next_f)
        while t_print <= 2_000_000 and t_print < t_next:
            flow(t_print)
            out.append([t_print * 1e-6, *state])
            t_print += 10_000
        if t_print > 2_000_000:
            break
        if next_s <= next_f:
            receive(slow[rr % len(slow)], next_s)
            for i, k in enumerate(inp):
                receive(k, next_s + 1 + i)
            rr += 1
            next_s += ps
            if next_s in (next_f, next_f + 1):
                next_s += 2
        else:
            receive(fast[rf % len(fast)], next_f)
            rf += 1
            next_f += pf
            if next_s <= next_f <= next_s + len(inp) + 1:
                next_f = next_s + len(inp) + 2
    return np.array(out)


@pytest.mark.slow
def test_float_observer_matches_exact_reference(trajectories):
    case, f, _q = trajectories
    ref = _reference(case)
    assert ref.shape == f.shape
    scale = np.max(np.abs(ref[:, 1:]))
    # Euler: its discretisation error; exact flow: float32 rounding of tables and
    # states only (measured 5.6e-8 paper, relative to the largest state)
    bound = EXACT_BOUND if case["doc"]["flow"]["kind"] == "exact" else EULER_BOUND
    assert np.max(np.abs(f[:, 1:] - ref[:, 1:])) <= bound * scale


def test_exact_design_tables_are_the_matrix_exponential_within_the_reported_error(
    paper_exact,
):
    """The generated float tables equal e^{A h} - I and Gamma(h) M (scipy, here) up to the
    quantisation error design.json reports, which is float32 rounding (~2^-24)."""
    import re

    doc, c = paper_exact["doc"], (paper_exact["out"] / "firmware" / "spo_design.c").read_text()
    fl = doc["flow"]
    float_part = c.split("#else", 1)[1]

    def array(name: str) -> np.ndarray:
        m = re.search(rf"spo_design_{name}\[\d+\] = \{{([^}}]*)\}}", float_part)
        assert m, name
        return np.array([float(v.rstrip("f")) for v in m.group(1).split(",")])

    pl = {k: np.array(v) for k, v in doc["plant"].items() if k != "epsilon"}
    eps = doc["plant"]["epsilon"]
    g = {k: np.array(doc["gains"][k]) for k in ("L1s", "L1f", "L2s", "L2f")}
    a = np.block([[pl["A11"], pl["A12"]], [pl["A21"] / eps, pl["A22"] / eps]])
    mm = np.block(
        [[pl["B1"], g["L1s"], g["L1f"]], [pl["B2"] / eps, g["L2s"] / eps, g["L2f"] / eps]]
    )
    n, step = a.shape[0], fl["step_us"]
    assert fl["n_pow"] == (step - 1).bit_length()
    psi_pow, g_pow = array("Psi_pow").reshape(fl["n_pow"], n, n), array("G_pow")
    g_pow = g_pow.reshape(fl["n_pow"], n, mm.shape[1])
    rel = fl["quantisation"]["float32"]["max_rel_row_quant_error"]
    assert 0 < rel < 2.0**-23
    for k, h in [(k, 2**k * 1e-6) for k in range(fl["n_pow"])] + [(None, step * 1e-6)]:
        phi = expm(a * h)
        gamma = np.linalg.solve(a, phi - np.eye(n))  # A invertible for the paper plant
        want_psi, want_g = phi - np.eye(n), gamma @ mm
        got_psi = array("Psi").reshape(n, n) if k is None else psi_pow[k]
        got_g = array("G").reshape(n, -1) if k is None else g_pow[k]
        row = np.sum(np.abs(want_psi), axis=1) + np.sum(np.abs(want_g), axis=1)
        err = np.sum(np.abs(got_psi - want_psi), axis=1) + np.sum(np.abs(got_g - want_g), axis=1)
        # the reported bound, plus the (independent) double rounding of this check's
        # expm-and-solve route for the smallest steps
        assert np.all(err <= rel * row + 1e-12 * np.max(np.abs(gamma)) + 1e-15), (k, err / row)


def test_exact_design_header_and_config_fields(paper_exact):
    h = (paper_exact["out"] / "firmware" / "spo_design.h").read_text()
    c = (paper_exact["out"] / "firmware" / "spo_design.c").read_text()
    fl = paper_exact["doc"]["flow"]
    assert '#define SPO_DESIGN_FLOW "exact"' in h
    assert ".abi = SPO_ABI_INIT" in c and ".flow = (uint8_t)SPO_FLOW_EXACT" in c
    assert f".n_pow = {fl['n_pow']}u" in c and f".max_step_us = {fl['step_us']}u" in c
    # the default step: the largest power of two of microseconds not above tau_miati_f
    tmf = paper_exact["doc"]["timing"]["tau_miati_f"] * 1e6
    assert fl["step_us"] <= tmf < 2 * fl["step_us"] and fl["step_us"] & (fl["step_us"] - 1) == 0
    n, m = 4, 3
    assert fl["table_bytes"] == 4 * (fl["n_pow"] + 1) * n * (n + m)
    q = paper_exact["doc"]["fixed"]["q_sig"]
    ranges = paper_exact["doc"]["ranges"]
    assert f".range_x = SPO_DESIGN_RANGE({ranges['x']:.1f}f, {round(ranges['x'] * 2**q)})" in c


def test_generated_header_matches_contract(paper):
    h = (paper["out"] / "firmware" / "spo_design.h").read_text()
    c = (paper["out"] / "firmware" / "spo_design.c").read_text()
    assert "extern const spo_config_t spo_design;" in h
    assert "const spo_config_t spo_design = {" in c
    assert "#if defined(SPO_FIXED) && SPO_FIXED" in c
    # L2s / eps = -0.01 / 0.016 = -0.625 stored in the fast rows
    assert "spo_design_L2s_e[2] = {-0.625f, -0.625f}" in c
    q = paper["doc"]["fixed"]["q_coef"]
    assert f"spo_design_L2s_e[2] = {{{round(-0.625 * 2**q)}, {round(-0.625 * 2**q)}}}" in c


@pytest.mark.parametrize(
    ("table", "fragment"),
    [
        ('flow = "rk4"', "firmware.flow"),
        ('flow = "exact"\nstep_us = 0', "firmware.step_us"),
        ('flow = "exact"\nstep_us = 1000001', "firmware.step_us"),
        ('flow = "exact"\nstep_us = 2.5', "firmware.step_us"),
        ('flow = "exact"\nsubsteps = 3', "firmware.substeps"),
    ],
)
def test_firmware_table_is_validated_and_names_the_field(tmp_path, table, fragment):
    from host_design import Plant
    from host_design.errors import PlantFileError

    text = (ROOT / "host_design" / "examples" / "paper.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text + "\n[firmware]\n" + table + "\n")
    with pytest.raises(PlantFileError) as err:
        Plant.from_toml(bad)
    assert fragment in str(err.value)


def test_exact_step_and_report_follow_the_firmware_table(paper_exact, tmp_path):
    from host_design import Plant
    from host_design.outputs.codegen import exact_step_us

    text = (ROOT / "host_design" / "examples" / "paper.toml").read_text()
    f = tmp_path / "p.toml"
    f.write_text(text + '\n[firmware]\nflow = "exact"\nstep_us = 1000\n')
    assert exact_step_us(Plant.from_toml(f), 0.0036) == 1000
    assert exact_step_us(paper_exact["plant"], 0.0036) == 2048  # 2^11 <= 3.6 ms < 2^12
    report = (paper_exact["out"] / "report.md").read_text()
    fl = paper_exact["doc"]["flow"]
    assert f"- flow: exact, step {fl['step_us']} us, {fl['n_pow']} power-of-two tables" in report
