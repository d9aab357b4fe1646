"""The firmware's limits are defined once, in spo.h: Python reads them from there, and the
generated configuration asserts them at compile time."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from host_design import Plant
from host_design.errors import DesignError, PlantFileError
from host_design.plant.limits import MACROS, SPO_H, read_limits
from host_design.plant.plant import FIRMWARE

ROOT = Path(__file__).resolve().parents[2]
CC = shutil.which("cc") or shutil.which("gcc")


def _preprocessor_values() -> dict[str, int]:
    """The macros as the C preprocessor expands spo.h (independent of the Python reader)."""
    probe = '#include "spo/spo.h"\n' + "".join(f'"{m}" = {m}\n' for m in MACROS)
    proc = subprocess.run(
        [CC, "-E", "-P", "-I", str(ROOT / "firmware" / "include"), "-x", "c", "-"],
        input=probe, capture_output=True, text=True, check=True,
    )  # fmt: skip
    return {
        name: int(re.sub(r"[^0-9]", "", expr))
        for name, expr in re.findall(r'^"(SPO_\w+)" = (.+)$', proc.stdout, re.MULTILINE)
    }


@pytest.mark.skipif(CC is None, reason="needs a C compiler")
def test_python_reads_the_limits_that_the_compiler_sees():
    values = _preprocessor_values()
    assert set(values) == set(MACROS)
    assert {MACROS[m]: v for m, v in values.items()} == vars(read_limits())
    assert FIRMWARE == read_limits(SPO_H)


def test_other_values_in_the_header_are_what_python_uses(tmp_path):
    text = SPO_H.read_text().replace("#define SPO_MAX_NX 10u", "#define SPO_MAX_NX 3u")
    (tmp_path / "spo.h").write_text(text)
    assert read_limits(tmp_path / "spo.h").max_nx == 3
    (tmp_path / "bad.h").write_text(text.replace("SPO_MAX_NU", "SPO_MAX_NUX"))
    with pytest.raises(DesignError, match="no integer #define of SPO_MAX_NU"):
        read_limits(tmp_path / "bad.h")
    with pytest.raises(DesignError, match="cannot read"):
        read_limits(tmp_path / "none.h")


def test_a_plant_beyond_the_header_capacity_names_it():
    eye = [[1.0 if i == j else 0.0 for j in range(FIRMWARE.max_nx + 1)] for i in range(11)]
    n = FIRMWARE.max_nx + 1
    with pytest.raises(PlantFileError) as info:
        Plant.from_matrices(
            epsilon=0.01, A11=eye[:n], A12=[[0.0]] * n, A21=[[0.0] * n], A22=[[-1.0]],
            B1=[[1.0]] * n, B2=[[0.0]], C1s=eye[:n], C2s=[[0.0] * n], C2f=[[1.0]],
            gains={}, tau_mati_s=0.05,
        )  # fmt: skip
    assert info.value.field == "A11"
    assert f"capacity {FIRMWARE.max_nx}" in info.value.problem


@pytest.mark.skipif(CC is None, reason="needs a C compiler")
def test_generated_configuration_fails_to_compile_against_smaller_capacities(multinode, tmp_path):
    for name, text in multinode["design"].firmware_sources().items():
        (tmp_path / name).write_text(text)
    src = tmp_path / "spo_design.c"
    assert "typedef char spo_design_fits_n_x[(3u <= SPO_MAX_NX) ? 1 : -1];" in src.read_text()
    base = [CC, "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-c", str(src),
            "-I", str(ROOT / "firmware" / "include"), "-I", str(tmp_path),
            "-o", str(tmp_path / "x.o")]  # fmt: skip
    assert subprocess.run(base, capture_output=True, check=False).returncode == 0
    for define, check in (
        ("SPO_MAX_NX=2u", "spo_design_fits_n_x"),
        ("SPO_MAX_NY=2u", "spo_design_fits_n_y"),
        ("SPO_MAX_NODES=4u", "spo_design_fits_nodes"),
        ("SPO_MAX_NODE_LEN=1u", "spo_design_fits_node_len"),
    ):
        proc = subprocess.run([*base, f"-D{define}"], capture_output=True, text=True, check=False)
        assert proc.returncode != 0 and check in proc.stderr, (define, proc.stderr)


@pytest.mark.skipif(CC is None, reason="needs a C compiler")
def test_an_exact_flow_configuration_fails_to_compile_against_smaller_table_limits(
    paper_exact, tmp_path
):
    """The exact flow's tables are checked too: their number (n_pow <= SPO_MAX_POW) and
    the formats of their rows (q_rows <= SPO_MAX_Q_TABLE), against the spo.h compiled with."""
    d = paper_exact["design"]  # paper.toml with [firmware] flow = "exact"
    assert d.flow.tables is not None
    n_pow, q_max = d.flow.n_pow, int(d.flow.tables.q_rows.max())
    for name, src in d.firmware_sources().items():
        (tmp_path / name).write_text(src)
    c = (tmp_path / "spo_design.c").read_text()
    assert f"typedef char spo_design_fits_n_pow[({n_pow}u <= SPO_MAX_POW) ? 1 : -1];" in c
    assert f"typedef char spo_design_fits_q_rows[({q_max}u <= SPO_MAX_Q_TABLE) ? 1 : -1];" in c

    def compiles(header_text: str, where: Path) -> subprocess.CompletedProcess[str]:
        (where / "spo").mkdir(parents=True)
        (where / "spo" / "spo.h").write_text(header_text)
        (where / "spo" / "spo_scalar.h").write_text(
            (ROOT / "firmware" / "include" / "spo" / "spo_scalar.h").read_text()
        )
        cmd = [CC, "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-c",
               str(tmp_path / "spo_design.c"), "-I", str(where), "-I", str(tmp_path),
               "-o", str(where / "x.o")]  # fmt: skip
        return subprocess.run(cmd, capture_output=True, text=True, check=False)

    header = SPO_H.read_text()
    assert compiles(header, tmp_path / "same").returncode == 0
    for macro, value, check in (
        ("SPO_MAX_POW", n_pow - 1, "spo_design_fits_n_pow"),
        ("SPO_MAX_Q_TABLE", q_max - 1, "spo_design_fits_q_rows"),
    ):
        smaller, count = re.subn(rf"#define {macro} \d+u", f"#define {macro} {value}u", header)
        assert count == 1, macro
        proc = compiles(smaller, tmp_path / macro)
        assert proc.returncode != 0 and check in proc.stderr, (macro, proc.stderr)
