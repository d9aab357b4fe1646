"""The documentation matches the product: every design.json key and plant-file key is
documented, every theory.md section the code cites exists, and nothing refers to files
outside the repository or to a machine path."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

from host_design.outputs.schema import schema_keys

ROOT = Path(__file__).resolve().parents[2]
DOC = (ROOT / "docs" / "design.md").read_text()
WORDS = set(re.findall(r"[A-Za-z_][A-Za-z0-9_]*", DOC))
THEORY = (ROOT / "docs" / "theory.md").read_text()
THIS = "tests/host_design/test_docs.py"


def _tracked_text_files() -> dict[str, str]:
    names = subprocess.run(
        ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True
    ).stdout.split(b"\0")
    out = {}
    for raw in names:
        if not raw:
            continue
        rel = raw.decode()
        try:
            out[rel] = (ROOT / rel).read_text(encoding="utf-8")
        except (UnicodeDecodeError, FileNotFoundError, IsADirectoryError):
            continue
    return out


def _keys(doc: dict, depth: int, prefix: str = "") -> list[str]:
    out = []
    for k, v in doc.items():
        out.append(prefix + k)
        if depth > 1 and isinstance(v, dict) and k not in ("plant", "ranges", "params"):
            out += _keys(v, depth - 1, prefix + k + ".")
    return out


def test_every_design_json_key_is_documented(paper, multinode):
    missing = set()
    for case in (paper, multinode):
        for path in _keys(case["doc"], 3):
            leaf = path.split(".")[-1]
            if leaf not in WORDS:
                missing.add(path)
    assert not missing, f"undocumented design.json keys: {sorted(missing)}"


def test_every_schema_key_is_documented():
    missing = [k for k in schema_keys() if k.split(".")[-1] not in WORDS]
    assert not missing, (
        f"keys of host_design.outputs.schema.SCHEMA not in docs/design.md: {missing}"
    )


def test_every_plant_file_key_is_documented():
    from host_design.plant.plant import _TOP_KEYS

    assert not sorted(k for k in _TOP_KEYS if k not in WORDS)


def _cited_labels(text: str) -> set[int]:
    """A<n> labels cited as `theory.md A<n>`, `theory.md, section A<n>`, ranges A1-A9 or
    A5-A10 with a hyphen or an en dash (every label in the range) and lists A9/A10."""
    cited: set[int] = set()
    dash = "-\u2013"
    pattern = rf"theory\.md,?\s+(?:sections?\s+)?(A\d+(?:\s*(?:[{dash}/]|, )\s*A?\d+)*)"
    for group in re.findall(pattern, text):
        for a, sep, b in re.findall(rf"A?(\d+)(?:\s*([{dash}])\s*A?(\d+))?", group):
            lo = int(a)
            cited |= set(range(lo, int(b) + 1)) if sep else {lo}
    return cited


def test_every_theory_section_cited_by_the_code_exists():
    headings = {int(n) for n in re.findall(r"^## A(\d+)\. \S", THEORY, re.MULTILINE)}
    assert headings, "docs/theory.md has no '## A<n>. Title' headings"
    where: dict[int, list[str]] = {}
    for rel, text in _tracked_text_files().items():
        if rel == THIS:
            continue
        for n in _cited_labels(text):
            where.setdefault(n, []).append(rel)
    missing = {f"A{n}": files for n, files in where.items() if n not in headings}
    assert where and not missing, f"cited theory.md sections that do not exist: {missing}"


def test_the_label_scanner_reads_ranges_and_lists():
    text = "see docs/theory.md A5\u2013A10 and theory.md A9/A10"
    assert _cited_labels(text) == set(range(5, 11))
    assert _cited_labels("(docs/theory.md, sections A1-A3)") == {1, 2, 3}


# A file outside the repository (the reading notes of the paper) and machine paths.
OUTSIDE = re.compile("NOTES" + r"\.md|" + "NOTES" + " decision")
MACHINE_PATH = re.compile(r"(?<![A-Za-z0-9_.~-])/(?:work|home|root|Users|mnt|srv|tmp|opt)/")


def test_nothing_refers_to_files_outside_the_repository_or_to_machine_paths():
    found = []
    for rel, text in _tracked_text_files().items():
        if rel == THIS:
            continue
        for n, line in enumerate(text.splitlines(), 1):
            if OUTSIDE.search(line) or MACHINE_PATH.search(line) or str(ROOT) in line:
                found.append(f"{rel}:{n}: {line.strip()[:100]}")
    assert not found, found
