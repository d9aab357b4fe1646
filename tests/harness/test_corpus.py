"""The hostile-input corpus (tests/harness/corpus/): every case of cases.toml
gets its exact exit status and message, and the stored files are what the
generator writes."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib

import pytest
from conftest import ROOT

CORPUS = ROOT / "tests" / "harness" / "corpus"
CASES = tomllib.loads((CORPUS / "cases.toml").read_text())["case"]


def corpus_files() -> set[str]:
    return {
        str(p.relative_to(CORPUS))
        for sub in ("scenarios", "logs")
        for p in (CORPUS / sub).iterdir()
    }


def test_every_corpus_file_has_a_case_and_every_case_a_file():
    named = {a for c in CASES for a in c["args"] if a.startswith(("scenarios/", "logs/"))}
    assert named == corpus_files()
    assert len({c["name"] for c in CASES}) == len(CASES)


def test_the_stored_corpus_is_what_the_generator_writes(tmp_path):
    proc = subprocess.run(
        [sys.executable, str(CORPUS / "generate.py"), "--out", str(tmp_path)],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    for sub in ("scenarios", "fuzz", "logs"):
        fresh = {p.name: p.read_bytes() for p in (tmp_path / sub).iterdir()}
        stored = {p.name: p.read_bytes() for p in (CORPUS / sub).iterdir()}
        assert sorted(fresh) == sorted(stored), sub
        if sub == "scenarios":  # text only: byte for byte
            assert fresh == stored
        else:
            # Logs and seeds hold the design's numbers (another design changes
            # them); their framing and sizes do not change.
            assert {k: len(v) for k, v in fresh.items()} == {k: len(v) for k, v in stored.items()}


@pytest.fixture(scope="module")
def fresh_corpus(tmp_path_factory, harness):
    """The corpus as the generator writes it for the designs built now: the stored
    logs carry the design's SHA-256 in their run header, and any change of a design
    (its note, a certificate) makes a replay of them a design mismatch instead of
    the hostile case they are for."""
    out = tmp_path_factory.mktemp("corpus")
    proc = subprocess.run(
        [sys.executable, str(CORPUS / "generate.py"), "--out", str(out)],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.mark.parametrize("case", CASES, ids=[c["name"] for c in CASES])
def test_corpus_case(harness, fresh_corpus, case):
    exe = harness.exe(case.get("design", "paper"), case.get("build", "f32"))
    before = sorted(p.name for p in fresh_corpus.iterdir())
    proc = subprocess.run([str(exe), *case["args"]], capture_output=True, text=True,
                          check=False, cwd=fresh_corpus)  # fmt: skip
    assert proc.returncode == case["exit"], proc.stdout + proc.stderr
    if "stderr" in case:
        assert proc.stderr.strip().splitlines() == [case["stderr"]]
    if "status" in case:
        assert proc.stderr == ""
        (line,) = proc.stdout.splitlines()
        assert json.loads(line)["status"] == case["status"]
    if "stdout" in case:
        assert proc.stdout == case["stdout"] and proc.stderr == ""
    assert sorted(p.name for p in fresh_corpus.iterdir()) == before  # nothing written


def test_the_fuzz_seeds_are_replayed(harness):
    # make test runs `make -C harness fuzz-replay`; here the seeds are
    # checked to reach the decoding paths they were made for.
    seeds = sorted(p.name for p in (CORPUS / "fuzz").iterdir())
    for name in ("nan_value.bin", "node_out_of_range.bin", "arrival_beyond_wrap_span.bin",
                 "run_start.bin", "wrong_length.bin"):  # fmt: skip
        assert name in seeds
    data = (CORPUS / "fuzz" / "run_start.bin").read_bytes()
    count, i = 0, 0
    while i < len(data):
        i += 3 + int.from_bytes(data[i + 1 : i + 3], "big")
        count += 1
    assert i == len(data) and count == 60
