"""Boundary robustness of the design tool: malformed plant files, degenerate numbers,
firmware-unrepresentable timing, unwritable outputs, determinism.

Every failure is one line on stderr starting with ``host_design: error:``, exit
code 2, no traceback, and nothing written into --out (an existing --out keeps its
previous contents byte for byte).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from host_design.certificates.timing import fall_time, mati_T
from host_design.cli import main
from host_design.errors import PlantFileError
from host_design.plant.plant import parse_plant

ROOT = Path(__file__).resolve().parents[2]
PAPER_TEXT = (ROOT / "host_design/examples/paper.toml").read_text()
MULTI_TEXT = (ROOT / "host_design/examples/multinode.toml").read_text()


def _run(
    tmp_path: Path, text: str, capsys: pytest.CaptureFixture[str], *extra: str
) -> tuple[int, str, Path]:
    plant = tmp_path / "plant.toml"
    plant.write_text(text)
    out = tmp_path / "out"
    rc = main(["design", str(plant), "--out", str(out), "--quiet", *extra])
    cap = capsys.readouterr()
    assert cap.out == ""
    return rc, cap.err, out


def _one_line_error(rc: int, err: str, *fragments: str) -> None:
    assert rc == 2, err
    assert err.startswith("host_design: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err and "Warning" not in err, err
    for f in fragments:
        assert f in err, (f, err)


# (description, text substitution on paper.toml or a full replacement, expected fragments)
TEXT_CASES = [
    ("nan literal", ("A11 = [[0.001, 0.0]", "A11 = [[nan, 0.0]"), ["A11", "non-finite"]),
    ("inf literal", ("C1s = [[-0.03, 1.9]]", "C1s = [[-0.03, inf]]"), ["C1s", "non-finite"]),
    ("nan as string", ("C2s = [[-1.0, 0.0]]", 'C2s = [["nan", 0.0]]'), ["C2s", "not a number"]),
    ("inf as string", ("C2f = [[0.0, -1.0]]", 'C2f = [[0.0, "-inf"]]'), ["C2f", "not a number"]),
    ("ragged rows", ("A21 = [[0.0, 0.0], [1.1, 0.0]]", "A21 = [[0.0, 0.0], [1.1]]"),
     ["A21", "different"]),
    ("empty matrix", ("B2 = [[0.0], [0.0]]", "B2 = []"), ["B2", "non-empty"]),
    ("empty rows", ("B2 = [[0.0], [0.0]]", "B2 = [[], []]"), ["B2", "zero lengths"]),
    ("matrix as number", ("A12 = [[0.37, 0.0], [0.0, 0.0]]", "A12 = 0.37"), ["A12", "rows"]),
    ("vector, not rows", ("B1 = [[0.0], [1.0]]", "B1 = [0.0, 1.0]"), ["B1", "list of rows"]),
    ("epsilon as string", ("epsilon = 0.016", 'epsilon = "0.016"'), ["epsilon", "finite number"]),
    ("epsilon as bool", ("epsilon = 0.016", "epsilon = true"), ["epsilon", "finite number"]),
    ("huge entry", ("A12 = [[0.37, 0.0]", "A12 = [[1e12, 0.0]"), ["A12", "exceeds 1e+09"]),
    ("unknown top key", ("epsilon = 0.016", "epsilon = 0.016\nepsilom = 0.1"),
     ["epsilom", "unknown key"]),
    ("unknown timing key", ("a = 0.5 ", "tau_mati_f = 0.1\na = 0.5 "),
     ["timing.tau_mati_f", "unknown key"]),
    ("unknown design key", ("objective = \"eps_T\"", "objective = \"eps_T\"\nsolver = \"x\""),
     ["design.solver", "unknown key"]),
    ("unknown node key", ('name = "yf"', 'name = "yf"\nrate = 3'), ["node[1].rate", "unknown"]),
    ("duplicate key (TOML)", ("epsilon = 0.016", "epsilon = 0.016\nepsilon = 0.02"),
     ["not valid TOML"]),
    ("negative range", ("z = 4.0", "z = -4.0"), ["ranges.z", "> 0.0"]),
    ("zero MIATI", ("tau_miati_s = 0.149", "tau_miati_s = 0.0"), ["timing.tau_miati_s", "1e-06"]),
    ("MATI beyond the uint32 us counter", ("tau_mati_s = 0.15", "tau_mati_s = 5000.0"),
     ["timing.tau_mati_s", "<= 4000"]),
    ("gain of the wrong shape", ("L1s = [[0.02], [0.0]]", "L1s = [[0.02, 0.0]]"),
     ["gains.L1s", "expected 2x1"]),
    ("gain too few rows", ("L2f = [[0.0], [0.0]]", "L2f = [[0.0]]"), ["gains.L2f", "expected 2x1"]),
    ("gain not a matrix", ("L2s = [[-0.01], [-0.01]]", 'L2s = "auto"'), ["gains.L2s", "rows"]),
    ("a_rho_s zero", ("a_rho_s = 0.14", "a_rho_s = 0.0"), ["design.a_rho_s", "1e-09"]),
    ("mu1_frac zero", ("eta_split_s", "mu1_frac = 0.0\neta_split_s"), ["design.mu1_frac", "1e-06"]),
    ("theta_frac zero", ("eta_split_s", "theta_frac = 0.0\neta_split_s"),
     ["design.theta_frac", "1e-06"]),
    ("slow node overlaps", ('name = "u"\nchannel = "input"',
                            'name = "u"\nchannel = "input"\nfirst = 0\ncount = 1\n\n[[node]]\n'
                            'name = "ys2"\nchannel = "slow"'),
     ["node", "overlaps"]),
    ("tables as arrays", ("[timing]", "timing = [1]\n[timing2]"), ["unknown key"]),
    ("requested MATI above T(L_s, gamma_s, lambda_s)",
     ("tau_mati_s = 0.15\ntau_miati_s = 0.149", "tau_mati_s = 0.4\ntau_miati_s = 0.3"),
     ["infeasible", "tau_mati_s", "T(L_s, gamma_s, lambda_s)"]),
    ("Condition 2: A11^r not Hurwitz", ("L1s = [[0.02], [0.0]]", "L1s = [[0.0], [0.0]]"),
     ["Condition 2 (eqn: LMI reduced) infeasible", "Hurwitz"]),
    ("Condition 2: LMI infeasible", ("L2f = [[0.0], [0.0]]", "L2f = [[100.0], [0.0]]"),
     ["Condition 2 (eqn: LMI reduced) infeasible"]),
    ("Condition 1: A11^f not Hurwitz", ("L2f = [[0.0], [0.0]]", "L2f = [[-1e6], [0.0]]"),
     ["Condition 1 (eqn: LMI BL) infeasible", "not Hurwitz"]),
    ("A22 nearly singular", ("A22 = [[-0.37, 0.0]", "A22 = [[-1e-9, 0.0]"), ["infeasible"]),
    ("fast MATI below 1 us", ("epsilon = 0.016", "epsilon = 1e-6"),
     ["timing.tau_mati_f", "1 us"]),
    ("Euler step below 1 us", ("a = 0.5 ", "a = 1e-300 "), ["recommended_step_s", "1 us"]),
    ("fast rows overflow the Q format", ("epsilon = 0.016", "epsilon = 1e-300"),
     ["does not fit a Q format"]),
]  # fmt: skip


# the cases refused only once the design is computed, in the firmware's timing (seconds)
SLOW_TEXT_CASES = {"fast MATI below 1 us", "Euler step below 1 us"}


@pytest.mark.parametrize(
    ("what", "sub", "fragments"),
    [pytest.param(*c, id=c[0], marks=[pytest.mark.slow] if c[0] in SLOW_TEXT_CASES else [])
     for c in TEXT_CASES],
)  # fmt: skip
def test_malformed_plant_file_is_one_line_exit_2(tmp_path, capsys, what, sub, fragments):
    old, new = sub
    assert old in PAPER_TEXT, what
    rc, err, out = _run(tmp_path, PAPER_TEXT.replace(old, new, 1), capsys)
    _one_line_error(rc, err, *fragments)
    assert not out.exists()


MULTI_TEXT_CASES = [
    ("node gap", ('name = "ys_b"\nchannel = "slow"\nfirst = 2', 'name = "ys_b"\nchannel = "slow"\n'
                  "first = 3"), ["node 'ys_b'", "leaves rows 2"]),
    ("node overlap", ('name = "yf_b"\nchannel = "fast"\nfirst = 1', 'name = "yf_b"\n'
                      'channel = "fast"\nfirst = 0'), ["overlaps"]),
    ("node past the end", ('name = "u"\nchannel = "input"\nfirst = 0\ncount = 1',
                           'name = "u"\nchannel = "input"\nfirst = 0\ncount = 2'),
     ["node (channel input)", "cover 2 rows"]),
    ("negative first", ('first = 2\ncount = 1', 'first = -2\ncount = 1'), ["node[1].first"]),
    ("coefficient not a number", ('["k1", 0, 0], [0, "k1", 0]', '["1.2.3*k1", 0, 0], [0, "k1", 0]'),
     ["gains.L1s", "'1.2.3' is not a number"]),
    ("coefficient overflows", ('["k1", 0, 0], [0, "k1", 0]', '["1e999*k1", 0, 0], [0, "k1", 0]'),
     ["gains.L1s", "coefficient must be finite"]),
    ("parameter box too large", ("k1 = [0.2, 3.0]", "k1 = [0.2, 3e12]"),
     ["gains.params.k1", "exceed"]),
    ("'single' with two nodes", ('slow = "round_robin"', 'slow = "single"'),
     ["protocol.slow", "round_robin"]),
    ("too many grid points", ("grid = 5", "grid = 50"), ["2000"]),
]  # fmt: skip


@pytest.mark.parametrize(
    ("what", "sub", "fragments"), MULTI_TEXT_CASES, ids=[c[0] for c in MULTI_TEXT_CASES]
)
def test_malformed_multinode_file_is_one_line_exit_2(tmp_path, capsys, what, sub, fragments):
    old, new = sub
    assert old in MULTI_TEXT, what
    rc, err, out = _run(tmp_path, MULTI_TEXT.replace(old, new, 1), capsys)
    _one_line_error(rc, err, *fragments)
    assert not out.exists()


def test_huge_dimensions_are_refused_before_any_work():
    doc = tomllib.loads(PAPER_TEXT)
    n = 400
    doc["A11"] = [[0.0] * n for _ in range(n)]
    with pytest.raises(PlantFileError) as info:
        parse_plant(doc)
    assert info.value.field == "B1"  # the first inconsistent shape is named
    doc = tomllib.loads(PAPER_TEXT)
    eye = [[1.0 if i == j else 0.0 for j in range(11)] for i in range(11)]
    col = [[1.0] for _ in range(11)]
    doc.update(A11=eye, A12=[[0.0, 0.0]] * 11, A21=[[0.0] * 11] * 2, B1=col, C1s=eye,
               C2s=[[0.0] * 11], gains={})  # fmt: skip
    with pytest.raises(PlantFileError) as info:
        parse_plant(doc)
    assert info.value.field == "A11" and "capacity 10" in info.value.problem


@pytest.mark.slow
def test_existing_out_is_untouched_by_a_failing_run(tmp_path, capsys, cli_paper_design):
    out = tmp_path / "out"
    ok = tmp_path / "ok.toml"
    ok.write_text(PAPER_TEXT)
    assert main(["design", str(ok), "--out", str(out), "--quiet"]) == 0
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    # the command line measures the conservatism: conservatism.png beside the other files
    assert len(before) == 6 and out / "conservatism.png" in before
    bad = tmp_path / "bad.toml"
    bad.write_text(PAPER_TEXT.replace("epsilon = 0.016", "epsilon = 1e-6"))  # fails in codegen
    assert main(["design", str(bad), "--out", str(out), "--quiet"]) == 2
    assert "tau_mati_f" in capsys.readouterr().err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


@pytest.mark.parametrize("where", ["under_a_file", "proc"])
def test_unwritable_out_is_one_line_exit_2(tmp_path, capsys, where):
    plant = tmp_path / "plant.toml"
    plant.write_text(PAPER_TEXT)
    if where == "under_a_file":
        (tmp_path / "f").write_text("x")
        out = tmp_path / "f" / "sub"
    else:  # procfs: no directory can be created there, even by root
        out = Path("/proc/spo-host-design-test/out")
    rc = main(["design", str(plant), "--out", str(out), "--quiet"])
    _one_line_error(rc, capsys.readouterr().err, "--out")
    assert not out.exists()


def test_tiny_lambda_star_fall_time_matches_T():
    # lambda* = 1e-9: the range [lambda*, 1/lambda*] spans 18 decades (quad on phi warned
    # and was inaccurate before the change of variable phi = exp(s))
    for L, g in ((0.0, 1.6), (1.9, 3.4), (2.0, 0.5)):
        assert fall_time(L, g, 1e-9, 0.0) == pytest.approx(mati_T(L, g, 1e-9), rel=1e-9)


@pytest.mark.slow
def test_design_json_is_deterministic_across_processes(tmp_path):
    """A search-mode design run by the command line in a fresh process gives identical
    bytes in every output file to the library's design in this process (no randomness,
    no dependence on process state: this process has run other designs and tests, and
    the fresh one hashes strings with another seed)."""
    text = MULTI_TEXT.replace("grid = 5", "grid = 2").replace("refine = 8", "refine = 1")
    text = text.replace("k1 = [0.2, 3.0], k2 = [0.05, 0.5]", "k1 = [1.0, 1.2], k2 = [0.05, 0.06]")
    assert "k1 = [1.0, 1.2]" in text
    plant = tmp_path / "plant.toml"
    plant.write_text(text)
    out = tmp_path / "o"
    # a hash seed other than this process's (PYTHONHASHSEED=0 turns randomisation off)
    seed = "1" if os.environ.get("PYTHONHASHSEED") == "0" else "0"
    # the fresh process runs while this one designs (a second core, when there is one)
    proc = subprocess.Popen(
        [sys.executable, "-m", "host_design", "design", str(plant), "--out", str(out),
         "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
        env={**os.environ, "PYTHONHASHSEED": seed},
    )  # fmt: skip
    try:
        # the numerical policy, warnings are errors, is the library's, the same for both
        from host_design import design

        lib = design(parse_plant(tomllib.loads(text), default_name="plant"), conservatism=True)
    finally:
        stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0 and stderr == "" and stdout == ""
    cli = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert len(cli) == 6 and Path("conservatism.png") in cli
    assert {Path(k): v for k, v in lib.files().items()} == cli


@pytest.mark.slow
def test_subprocess_numerical_failure_has_no_traceback(tmp_path):
    plant = tmp_path / "plant.toml"
    plant.write_text(PAPER_TEXT.replace("epsilon = 0.016", "epsilon = 1e-300"))
    r = subprocess.run(
        [sys.executable, "-m", "host_design", "design", str(plant), "--out", str(tmp_path / "o")],
        capture_output=True, text=True, cwd=ROOT, check=False,
    )  # fmt: skip
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert "Warning" not in r.stderr and not (tmp_path / "o").exists()


@pytest.mark.slow
def test_search_skips_a_candidate_on_which_the_numerics_break(monkeypatch):
    """A LinAlgError or overflow at one grid point is a failed candidate, not a failed
    search: the best of the others wins (it used to abort the whole search)."""
    import importlib

    import numpy as np

    # the search module (host_design.design, the attribute, is the public function)
    design_mod = importlib.import_module("host_design.certificates.design")

    text = MULTI_TEXT.replace("grid = 5", "grid = 2").replace("refine = 8", "refine = 1")
    text = text.replace("k1 = [0.2, 3.0], k2 = [0.05, 0.5]", "k1 = [1.0, 1.2], k2 = [0.05, 0.06]")
    plant = parse_plant(tomllib.loads(text))
    real = design_mod.error_matrices
    broken: list[float] = []

    def flaky(pl, gains, ps, pf):
        k1 = float(gains["L1s"][0, 0])
        if k1 > 1.1:
            broken.append(k1)
            raise np.linalg.LinAlgError("singular matrix (injected)")
        return real(pl, gains, ps, pf)

    monkeypatch.setattr(design_mod, "error_matrices", flaky)
    point = design_mod.Designer(plant).run()
    assert broken and point.params["k1"] <= 1.1
    assert point.app.eps_star > 0.0


@pytest.mark.parametrize(
    ("kind", "fragment"),
    [("directory", "Is a directory"), ("bom", "not valid TOML"), ("binary", "not UTF-8")],
)
def test_unreadable_plant_file_is_one_line_exit_2(tmp_path, capsys, kind, fragment):
    if kind == "directory":
        plant = tmp_path
    else:
        plant = tmp_path / "plant.toml"
        data = b"\xef\xbb\xbfepsilon = 0.1\n" if kind == "bom" else bytes(range(128, 256))
        plant.write_bytes(data)
    rc = main(["design", str(plant), "--out", str(tmp_path / "o"), "--quiet"])
    _one_line_error(rc, capsys.readouterr().err, "plant file", fragment)
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["other_dims", "other_values"])
def test_a_plant_named_paper_is_not_compared_with_the_paper(tmp_path, capsys, variant):
    """The report's comparison with Section 6 is for the paper's plant only: another
    plant whose name starts with "paper" used to crash the report (the paper's 2x1 gains
    applied to its matrices) or print a meaningless table."""
    if variant == "other_dims":
        text = MULTI_TEXT.replace('name = "multinode"', 'name = "paper_like"')
        text = text.replace("grid = 5", "grid = 2").replace("refine = 8", "refine = 1")
        text = text.replace(
            "k1 = [0.2, 3.0], k2 = [0.05, 0.5]", "k1 = [1.0, 1.2], k2 = [0.05, 0.06]"
        )
    else:
        text = PAPER_TEXT.replace(
            "A11 = [[0.001, 0.0], [0.0, -1.2]]", "A11 = [[-0.5, 0.0], [0.0, -1.2]]"
        )
        assert "A11 = [[-0.5" in text
    # the comparison with the paper does not depend on the measured conservatism
    rc, err, out = _run(tmp_path, text, capsys, "--no-conservatism")
    assert rc == 0, err
    report = (out / "report.md").read_text()
    assert "Against the paper" not in report and "## Appendix constants" in report


def test_the_paper_plant_is_compared_with_the_paper(paper):
    assert "## Against the paper (Section 6)" in (paper["out"] / "report.md").read_text()


def test_firmware_timing_limits():
    from host_design.errors import DesignError
    from host_design.outputs.result import EulerStep, Timing, firmware_timing

    def args(ts: float, tf: float, step: float) -> tuple[Timing, EulerStep]:
        return (Timing(tau_mati_s=ts, tau_miati_s=ts, tau_mati_f=tf, tau_miati_f=tf / 2,
                       tau_mati_u=ts, a=0.5), EulerStep(10 * step, step))  # fmt: skip

    def timing(ts: float, tf: float, step: float) -> tuple[int, tuple[int, int, int]]:
        fw = firmware_timing(*args(ts, tf, step))
        return fw.max_step_us, fw.mati_us

    assert timing(0.15, 0.0072366, 2.3e-4) == (230, (150000, 7236, 150000))
    assert timing(0.15, 0.0072, 3.0)[0] == 1_000_000  # lowered to the limit
    assert timing(4294.967295, 1e-6, 1e-6)[1] == (4294967295, 1, 4294967295)
    for bad, key in ((args(0.15, 9.9e-7, 1e-6), "tau_mati_f"), (args(4295.0, 0.01, 1e-3),
                     "tau_mati_s"), (args(0.15, 0.01, 9.9e-7), "recommended_step_s")):  # fmt: skip
        with pytest.raises(DesignError, match=key):
            firmware_timing(*bad)
