"""Every validation error path: one message naming the field; CLI one line, exit 2."""

from __future__ import annotations

import copy
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import pytest

from host_design.cli import main
from host_design.errors import PlantFileError
from host_design.plant.plant import parse_plant

ROOT = Path(__file__).resolve().parents[2]
BASE: dict[str, Any] = tomllib.loads((ROOT / "host_design/examples/paper.toml").read_text())
MULTI: dict[str, Any] = tomllib.loads((ROOT / "host_design/examples/multinode.toml").read_text())


def _with(base: dict[str, Any], path: str, value: Any) -> dict[str, Any]:
    doc = copy.deepcopy(base)
    keys = path.split(".")
    cur = doc
    for k in keys[:-1]:
        cur = cur[int(k)] if isinstance(cur, list) else cur.setdefault(k, {})
    last = keys[-1]
    if value is _DELETE:
        del cur[last]
    elif isinstance(cur, list):
        cur[int(last)] = value
    else:
        cur[last] = value
    return doc


_DELETE = object()

CASES = [
    ("epsilon", _DELETE, "epsilon", "missing"),
    ("epsilon", 0.0, "epsilon", "> 0"),
    ("epsilon", 1.5, "epsilon", "< 1"),
    ("epsilon", "x", "epsilon", "finite number"),
    ("A11", [[1.0, 0.0]], "A11", "square"),
    ("A11", [[1.0, 0.0], [0.0]], "A11", "different"),
    ("A11", [[float("nan"), 0.0], [0.0, 1.0]], "A11", "non-finite"),
    ("A11", [[1.0, "a"], [0.0, 1.0]], "A11", "not a number"),
    ("A12", [[0.37, 0.0, 1.0], [0.0, 0.0, 1.0]], "A12", "expected 2x2"),
    ("A21", [[0.0, 0.0]], "A21", "expected 2x2"),
    ("B1", [[0.0], [1.0], [2.0]], "B1", "expected 2x?"),
    ("B2", [[0.0, 1.0], [0.0, 1.0]], "B2", "expected 2x1"),
    ("C1s", [[-0.03, 1.9, 1.0]], "C1s", "expected ?x2"),
    ("C2s", [[1.0, 0.0], [0.0, 1.0]], "C2s", "expected 1x2"),
    ("C2f", [[0.0, 0.0]], "C2f", "not observable"),
    ("C1s", [[1.0, 0.0]], "C1s", "not observable"),
    ("A22", [[-1.0, 0.0], [0.0, 0.0]], "A22", "invertible"),
    ("A22", "nope", "A22", "list of rows"),
    ("bogus", 1, "bogus", "unknown key"),
    ("name", "a b", "name", "characters"),
    ("timing.tau_mati_s", _DELETE, "timing.tau_mati_s", "missing"),
    ("timing.tau_mati_s", -1.0, "timing.tau_mati_s", ">= 1e-06"),
    ("timing.tau_miati_s", 0.2, "timing.tau_miati_s", "exceeds"),
    ("timing.a", 0.7, "timing.a", "<= 0.5"),
    ("timing.extra", 1, "timing.extra", "unknown key"),
    ("protocol.slow", "fifo", "protocol.slow", "must be one of"),
    ("gains.mode", "guess", "gains.mode", "given"),
    ("gains.L1s", [[0.02]], "gains.L1s", "expected 2x1"),
    ("gains.L2f", _DELETE, "gains.L2f", "missing"),
    ("gains.L1f", [[0.0], ["n9"]], "gains.L1f", "not declared"),
    ("gains.L1f", [[0.0], [True]], "gains.L1f", "not a number"),
    ("gains.params", {"n1": [0, 1]}, "gains.params", "only allowed"),
    ("design.objective", "fast", "design.objective", "must be one of"),
    ("design.lambda_s_star", 1.0, "design.lambda_s_star", "< 1"),
    ("design.mu1_frac", 0.9, "design.mu1_frac", "< mu_frac"),
    ("design.eta_split_s", [1, 2], "design.eta_split_s", "three positive"),
    ("design.grid", 1, "design.grid", "integer"),
    ("ranges.u", -1.0, "ranges.u", "> 0"),
    ("ranges.w", 1.0, "ranges.w", "unknown key"),
    ("node.0.channel", "radio", "node[0].channel", "must be one of"),
    ("node.0.count", 2, "node (channel slow)", "cover 2 rows"),
    ("node.1.first", 1, "node 'yf'", "leaves rows"),
    ("node.2.name", "ys", "node[2].name", "unique"),
    ("node.2.name", "u */ x", "node[2].name", "characters"),
    ("node.0.count", 0, "node[0].count", "1..8"),
    ("x0", [1.0], "x0", "expected 1x2"),
]


@pytest.mark.parametrize(("path", "value", "fieldname", "fragment"), CASES)
def test_each_bad_field_is_named(path, value, fieldname, fragment):
    doc = _with(BASE, path, value)
    with pytest.raises(PlantFileError) as info:
        parse_plant(doc)
    assert info.value.field == fieldname
    assert fragment in info.value.problem


MULTI_CASES = [
    ("protocol.slow", "single", "protocol.slow", "needs one node"),
    ("node.1.first", 1, "node 'ys_b'", "overlaps"),
    ("gains.params", {"k1": [1.0, 0.5], "k2": [0.0, 1.0]}, "gains.params.k1", "lo < hi"),
    ("gains.initial", {"k3": 1.0}, "gains.initial.k3", "not a declared"),
    ("gains.L1f", [[0, 0], [0, 0], [0, 0]], "gains.params.k2", "used by no gain"),
]


@pytest.mark.parametrize(("path", "value", "fieldname", "fragment"), MULTI_CASES)
def test_multinode_bad_fields_are_named(path, value, fieldname, fragment):
    with pytest.raises(PlantFileError) as info:
        parse_plant(_with(MULTI, path, value))
    assert info.value.field == fieldname
    assert fragment in info.value.problem


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "plant.toml"
    p.write_text(text)
    return p


def test_cli_bad_toml_one_line_exit_2(tmp_path, capsys):
    rc = main(["design", str(_write(tmp_path, "epsilon = [")), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and "not valid TOML" in err
    assert not (tmp_path / "o").exists()


def test_cli_missing_file_exit_2(tmp_path, capsys):
    rc = main(["design", str(tmp_path / "none.toml"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "cannot read" in err


def test_cli_infeasible_tau_is_a_named_error(tmp_path, capsys):
    text = (ROOT / "host_design/examples/paper.toml").read_text()
    text = text.replace("tau_mati_s = 0.15", "tau_mati_s = 0.9").replace(
        "tau_miati_s = 0.149", "tau_miati_s = 0.8"
    )
    rc = main(["design", str(_write(tmp_path, text)), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert "infeasible" in err and "tau_mati_s" in err


def test_cli_out_is_a_file_exit_2(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    rc = main(["design", str(ROOT / "host_design/examples/paper.toml"), "--out", str(f)])
    assert rc == 2 and "not a directory" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv",
    [
        ["design"],
        ["design", "x.toml"],
        ["frobnicate"],
        ["design", "x.toml", "--out", "o", "--bogus"],
    ],
)
def test_cli_usage_errors_exit_2_one_line(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_subprocess_bad_field_no_traceback(tmp_path):
    text = (
        (ROOT / "host_design/examples/paper.toml")
        .read_text()
        .replace("C2f = [[0.0, -1.0]]", "C2f = [[0.0, 0.0]]")
    )
    p = _write(tmp_path, text)
    r = subprocess.run(
        [sys.executable, "-m", "host_design", "design", str(p), "--out", str(tmp_path / "o")],
        capture_output=True, text=True, cwd=ROOT, check=False,
    )  # fmt: skip
    assert r.returncode == 2
    assert (
        r.stderr == "host_design: error: plant file: C2f: the pair (A22, C2f) is not observable\n"
    )
    assert "Traceback" not in r.stderr


def test_subprocess_help_exits_0():
    r = subprocess.run(
        [sys.executable, "-m", "host_design", "design", "--help"],
        capture_output=True, text=True, cwd=ROOT, check=False,
    )  # fmt: skip
    assert r.returncode == 0 and "--out" in r.stdout


@pytest.mark.parametrize(("path", "value", "fieldname", "fragment"), CASES)
def test_each_bad_field_through_the_cli_is_one_line_exit_2(
    path, value, fieldname, fragment, monkeypatch, tmp_path, capsys
):
    import host_design.cli as cli

    doc = _with(BASE, path, value)
    monkeypatch.setattr(cli, "load_plant", lambda _p: parse_plant(doc))
    rc = main(["design", "plant.toml", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith(f"host_design: error: plant file: {fieldname}: ")
    assert err.count("\n") == 1 and fragment in err
    assert not (tmp_path / "o").exists()
