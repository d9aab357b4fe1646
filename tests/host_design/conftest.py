"""Shared fixtures: designs of the example plants, computed once per session.

A design takes seconds (the multinode search most of a minute), so every test that needs
the design of one of these plants takes it from here rather than computing it again;
each case is computed on first use, so a pytest-xdist worker computes only the ones its
tests need.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from host_design import Plant
from host_design.api import _design_and_search

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "host_design" / "examples"
PAPER = EXAMPLES / "paper.toml"

HERE = Path(__file__).resolve().parent
# (seed, couple, split) of the seeded random plants of hybrid.random_plant_doc
RANDOM_PLANTS = {"rand1c": (1, True, False), "rand5": (5, False, False), "rand0n": (0, False, True)}

# Designs that take more than 3 s to compute (the multinode search most of a minute, each
# random plant a few seconds): a test that needs one is slow, like a test that takes more
# than 3 s itself (marked where it is defined). `pytest -m "not slow"` leaves them out;
# the paper's designs, seconds in all and used by most tests, are not among these.
SLOW_FIXTURES = frozenset({"multinode", "random_cases", "random_designs"})
# Under pytest-xdist (`--dist loadgroup`) the tests that need one of these designs run
# on one worker, which computes each once (a session fixture is per worker; about a
# third of the suite's CPU time); every other test runs on the worker of its module.


@pytest.hookimpl(tryfirst=True)  # before -m deselects by marker
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if not item.path.is_relative_to(HERE):
            continue
        names = set(getattr(item, "fixturenames", ()))
        if SLOW_FIXTURES & names:
            item.add_marker(pytest.mark.slow)
        group = "slow_designs" if SLOW_FIXTURES & names else item.path.stem
        item.add_marker(pytest.mark.xdist_group(group))


def design_case(plant: Plant, out: Path, conservatism: bool = False) -> dict[str, Any]:
    """The design of ``plant`` (public API: ``design(plant, conservatism=...)``) written to
    ``out``, with the search's Designer and winning point it was assembled from."""
    result, dz, point = _design_and_search(plant, conservatism=conservatism)
    result.write(out)
    return {"plant": plant, "design": result, "out": out, "designer": dz, "point": point,
            "doc": json.loads((out / "design.json").read_text())}  # fmt: skip


def assembled_case(plant: Plant, searched: dict[str, Any], out: Path) -> dict[str, Any]:
    """:func:`design_case` of ``plant``, a variant of the plant of ``searched`` (a
    :func:`design_case`) in its ``[firmware]`` table only, without a second search: the
    search reads no ``[firmware]`` (test_codegen checks that it finds the same point), so
    ``design(plant)`` is the assembly of the searched point for ``plant``, as
    host_design.api assembles it (not for the paper's plant, which design() also compares
    with the paper)."""
    from host_design.analysis.paper import is_paper_plant
    from host_design.numerics import named, strict
    from host_design.outputs.result import assemble

    base = searched["plant"]
    assert not is_paper_plant(plant) and plant.firmware != base.firmware
    assert same_plant(dataclasses.replace(plant, firmware=base.firmware), base)
    dz, point = searched["designer"], searched["point"]
    with strict(), named("design (derived quantities)"):
        result = assemble(plant, dz.ps, dz.pf, point)
    result.write(out)
    return {"plant": plant, "design": result, "out": out, "designer": dz, "point": point,
            "doc": json.loads((out / "design.json").read_text())}  # fmt: skip


def exact_flow(name_or_text: str, tmp: Path) -> Plant:
    """An example plant (by name) or a plant file's text, with `[firmware] flow = "exact"`."""
    text = name_or_text
    if "\n" not in text:
        text = (EXAMPLES / f"{name_or_text}.toml").read_text()
    tmp.mkdir(parents=True, exist_ok=True)
    plant_file = tmp / "exact.toml"
    plant_file.write_text(text + '\n[firmware]\nflow = "exact"\n')
    return Plant.from_toml(plant_file)


@pytest.fixture(scope="session")
def paper(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    # with the measured conservatism, as the command line writes it (about 1 s here)
    plant = Plant.from_toml(PAPER)
    return design_case(plant, tmp_path_factory.mktemp("paper") / "out", conservatism=True)


@pytest.fixture(scope="session")
def paper_plain(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The paper plant's design as ``design(Plant.from_toml(paper.toml))`` makes it: the
    library's default, without the measured conservatism."""
    plant = Plant.from_toml(PAPER)
    return design_case(plant, tmp_path_factory.mktemp("paper_plain") / "out")


@pytest.fixture(scope="session")
def paper_exact(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The paper plant with `[firmware] flow = "exact"` (a plant file of its own)."""
    tmp = tmp_path_factory.mktemp("paper_exact")
    plant_file = tmp / "paper_exact.toml"
    plant_file.write_text(PAPER.read_text() + '\n[firmware]\nflow = "exact"\n')
    return design_case(Plant.from_toml(plant_file), tmp / "design")


@pytest.fixture(scope="session")
def multinode(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    plant = Plant.from_toml(EXAMPLES / "multinode.toml")
    return design_case(plant, tmp_path_factory.mktemp("multinode") / "out")


class _Lazy(dict):
    """name -> case, each computed on first use."""

    def __init__(self, make: Any) -> None:
        super().__init__()
        self._make = make

    def __missing__(self, key: str) -> Any:
        self[key] = value = self._make(key)
        return value


@pytest.fixture(scope="session")
def random_cases(tmp_path_factory: pytest.TempPathFactory) -> Mapping[str, dict[str, Any]]:
    """Designs of three seeded random plants (tests/host_design/hybrid.py), as
    :func:`design_case`: rand1c with slow-jump coupling (B2, L2s != 0), rand5 plain,
    rand0n with 2 + 2 nodes (RR / TOD)."""
    from hybrid import random_plant_doc

    def make(name: str) -> dict[str, Any]:
        raw = random_plant_doc(*RANDOM_PLANTS[name])
        assert raw["name"] == name
        return design_case(Plant.from_dict(raw), tmp_path_factory.mktemp(name) / "out")

    return _Lazy(make)


@pytest.fixture(scope="session")
def random_designs(random_cases: Mapping[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """design.json (parsed) of each of the three random plants of :func:`random_cases`."""
    return {name: random_cases[name]["doc"] for name in RANDOM_PLANTS}


def same_plant(a: Any, b: Any) -> bool:
    """Whether two plants (or any of their fields) are equal, arrays by value."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        return type(a) is type(b) and all(
            same_plant(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a)
        )
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return bool(np.array_equal(a, b))
    if isinstance(a, Mapping):
        return (
            isinstance(b, Mapping)
            and a.keys() == b.keys()
            and all(same_plant(a[k], b[k]) for k in a)
        )
    if isinstance(a, list | tuple):
        return (
            isinstance(b, list | tuple)
            and len(a) == len(b)
            and all(same_plant(x, y) for x, y in zip(a, b, strict=True))
        )
    return bool(a == b)


@pytest.fixture
def cli_paper_design(paper: dict[str, Any], monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """The command line as it is, except that the design it computes for paper.toml with
    the measured conservatism (its default) is the session's: for the tests of what it
    does with --out, which is the same whichever process computed that design. Any other
    plant or option is designed as usual."""
    import host_design.cli as cli

    real = cli.design

    def design(plant: Plant, options: Any = None, *, conservatism: bool = False) -> Any:
        if options is None and conservatism and same_plant(plant, paper["plant"]):
            return paper["design"]
        return real(plant, options, conservatism=conservatism)

    monkeypatch.setattr(cli, "design", design)
    yield
