"""design.json has one schema (host_design.outputs.schema): the writer follows it in both directions
and the reader checks every key against it."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from host_design import DesignJsonError, read_design_json
from host_design.outputs.schema import SCHEMA, parse_design_json, schema_keys


def _paths(doc: dict, prefix: str = "") -> list[str]:
    out = []
    for k, v in doc.items():
        out.append(prefix + k)
        if isinstance(v, dict) and k not in ("params",):
            out += _paths(v, prefix + k + ".")
    return out


def test_the_writer_writes_exactly_the_schema(paper, multinode, random_designs):
    docs = [paper["doc"], multinode["doc"], *random_designs.values()]
    for doc in docs:
        assert _paths(doc) == schema_keys(), doc["name"]  # same keys, same order


def test_every_written_design_reads_back(paper, multinode, random_designs):
    for case in (paper, multinode):
        doc = read_design_json(case["out"] / "design.json")
        d = case["design"]
        assert doc.name == d.plant.name and doc.epsilon == d.plant.epsilon
        assert doc.sha256 == d.json_sha256()
        for k, m in d.plant.mats.items():
            assert np.array_equal(doc.mats[k], m)
        for k, g in d.gains.items():
            assert np.array_equal(doc.gains[k], g)
        assert np.array_equal(doc.coords["Hx"], d.matrices.Hx)
        assert [(n.name, n.channel, n.first, n.count) for n in doc.nodes] == [
            (n.name, n.channel, n.first, n.count) for n in d.plant.nodes
        ]
        assert doc.protocols == {"slow": d.slow_protocol.kind, "fast": d.fast_protocol.kind}
        assert doc.eps_certified == d.eps_certified and doc.q_sig == d.fixed.q_sig
        assert doc.timing["tau_mati_f"] == d.timing.tau_mati_f
    for raw in random_designs.values():
        parse_design_json(json.dumps(raw).encode())


def _bad(doc: dict, path: list, value: object) -> bytes:
    d = json.loads(json.dumps(doc))
    cur = d
    for k in path[:-1]:
        cur = cur[k]
    if value is KeyError:
        del cur[path[-1]]
    else:
        cur[path[-1]] = value
    return json.dumps(d).encode()


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        (["appendix", "b1"], KeyError, "missing key appendix.b1"),
        (["appendix", "b9"], 1.0, "unknown key appendix.b9 (not in the schema)"),
        (["lmi", "P_f"], [[1.0]], "lmi.P_f is 1x1, expected 2x2"),
        (["matrices", "A22s"], [[1.0]], "matrices.A22s is 1x1, expected 2x2"),
        (["coords", "Hx"], [[1.0, float("nan")], [0.0, 0.0]], "coords.Hx must hold finite"),
        (["eps_certified"], "yes", "eps_certified must be true or false"),
        (["gains", "mode"], "guess", "gains.mode is 'guess', expected given or search"),
        (["gains", "params", "n1"], "x", "gains.params.n1 must be a number or null"),
        (["timing", "tau_mati_f"], None, "timing.tau_mati_f must be a finite number > 0"),
        (["fixed", "q_coef"], 1.5, "fixed.q_coef must be an integer in [0, 31]"),
        (["nodes", 1, "extra"], 1, "unknown key nodes[1].extra"),
        (["nodes", 2, "channel"], "slow", "nodes must list all slow, then fast, then input"),
        (["tool"], [], "tool must be an object"),
    ],
)
def test_each_violation_is_named(paper, path, value, message):
    with pytest.raises(DesignJsonError) as info:
        parse_design_json(_bad(paper["doc"], path, value))
    assert str(info.value).startswith("design.json: ") and message in str(info.value)


def test_nulls_where_the_writer_writes_non_finite_numbers(paper):
    parse_design_json(_bad(paper["doc"], ["appendix", "d_max"], None))
    parse_design_json(_bad(paper["doc"], ["search", "score"], None))


def test_duplicate_keys_and_non_files_are_refused(paper, tmp_path):
    text = (paper["out"] / "design.json").read_text()
    dup = text.replace('"name": "paper",', '"name": "paper",\n  "name": "other",', 1)
    with pytest.raises(DesignJsonError, match="key 'name' appears twice"):
        parse_design_json(dup.encode())
    fifo = tmp_path / "design.json"
    os.mkfifo(fifo)
    with pytest.raises(DesignJsonError, match="is a FIFO, not a regular file"):
        read_design_json(fifo)
    with pytest.raises(DesignJsonError, match=r"not valid JSON \(nested too deeply\)"):
        parse_design_json(b"[" * 100000 + b"]" * 100000)


def test_schema_sections_are_the_documented_ones():
    assert list(SCHEMA)[:4] == ["name", "tool", "note", "plant"]
    assert "coords" in SCHEMA and set(SCHEMA["coords"]) == {"Hx", "Hys", "Hus", "Hv2"}


def test_the_cpp_harness_parses_no_design_json():
    """Its design is compiled in (harness/spo_model.h): no JSON parser reads design.json."""
    from pathlib import Path

    src = Path(__file__).resolve().parents[2] / "harness" / "src"
    for path in sorted(src.glob("*.[ch]pp")):
        text = path.read_text()
        assert "json::parse" not in text and "json.parse" not in text, path.name
    design_model = (src / "design_model.cpp").read_text()
    assert '#include "spo_model.h"' in design_model and "nlohmann" not in design_model
    assert "nlohmann" not in (src / "errors.cpp").read_text()
