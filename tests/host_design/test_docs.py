"""Every key of design.json is documented in docs/design.md (python-control style)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOC = (ROOT / "docs" / "design.md").read_text()
WORDS = set(re.findall(r"[A-Za-z_][A-Za-z0-9_]*", DOC))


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


def test_every_plant_file_key_is_documented():
    from host_design.plant import _TOP_KEYS

    assert not sorted(k for k in _TOP_KEYS if k not in WORDS)
