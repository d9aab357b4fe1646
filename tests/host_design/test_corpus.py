"""The hostile plant-file corpus (tests/host_design/corpus): every case gives exactly the
exit code and the stderr line its generator specifies."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

from host_design.cli import main

CORPUS = Path(__file__).resolve().parent / "corpus"
EXPECTED: dict[str, dict[str, object]] = json.loads((CORPUS / "expected.json").read_text())


def _generator() -> ModuleType:
    spec = importlib.util.spec_from_file_location("corpus_generate", CORPUS / "generate.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_corpus_is_what_its_generator_writes():
    files = _generator().files()
    on_disk = {p.name for p in CORPUS.iterdir() if p.is_file() and p.name != "generate.py"}
    assert on_disk == set(files)
    for name, data in files.items():
        assert (CORPUS / name).read_bytes() == data, name


# the cases that are designed (accepted, or refused by the firmware's timing): seconds each
SLOW_CASES = {"brackets_in_strings.toml", "note_tab_newline.toml", "epsilon_1e-7.toml"}


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(n, marks=[pytest.mark.slow] if n in SLOW_CASES else [])
        for n in sorted(EXPECTED)
    ],
)
def test_corpus_case(name, monkeypatch, tmp_path, capsys):
    want = EXPECTED[name]
    monkeypatch.chdir(CORPUS)  # messages name the file as given on the command line
    out = tmp_path / "out"
    # a case the tool accepts is designed without the measured conservatism, which reads
    # nothing the corpus varies (strings, comments, ranges); refusals come before it
    extra = ["--no-conservatism"] if want["exit"] == 0 else []
    rc = main(["design", name, "--out", str(out), "--quiet", *extra])
    cap = capsys.readouterr()
    assert (rc, cap.err) == (want["exit"], want["stderr"])
    assert cap.out == ""
    assert out.is_dir() == (rc == 0)


def test_deepest_case_in_a_fresh_process_is_one_line_exit_2(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "host_design", "design", "nested_1000.toml", "--out",
         str(tmp_path / "out")], cwd=CORPUS, capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert (proc.returncode, proc.stderr) == (2, EXPECTED["nested_1000.toml"]["stderr"])
    assert proc.stdout == "" and not (tmp_path / "out").exists()
