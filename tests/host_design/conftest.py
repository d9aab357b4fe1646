"""Shared fixtures: designs of the example plants, computed once per session."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from host_design import Plant, design
from host_design.design import Designer

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "host_design" / "examples"


class _Case(dict):
    """One example's design (public API) and its files; "designer" and "point" (the
    search module's own objects, for the tests of that module) are made on first use."""

    def __missing__(self, key: str) -> Any:
        if key not in ("designer", "point"):
            raise KeyError(key)
        dz = Designer(self["plant"])
        self["designer"], self["point"] = dz, dz.run()
        return self[key]


def _design(name: str, out: Path, conservatism: bool = False) -> _Case:
    plant = Plant.from_toml(EXAMPLES / f"{name}.toml")
    result = design(plant, conservatism=conservatism)
    result.write(out)
    return _Case(plant=plant, design=result, out=out,
                 doc=json.loads((out / "design.json").read_text()))  # fmt: skip


@pytest.fixture(scope="session")
def paper(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    # with the measured conservatism, as the command line writes it (about 1 s here)
    return _design("paper", tmp_path_factory.mktemp("paper") / "out", conservatism=True)


@pytest.fixture(scope="session")
def multinode(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return _design("multinode", tmp_path_factory.mktemp("multinode") / "out")


@pytest.fixture(scope="session")
def random_designs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    """Designs of three seeded random plants (tests/host_design/hybrid.py): one with
    slow-jump coupling (B2, L2s != 0), one plain, one with 2 + 2 nodes (RR / TOD)."""
    from hybrid import design_doc, random_plant_doc

    out = {}
    for seed, couple, split in ((1, True, False), (5, False, False), (0, False, True)):
        raw = random_plant_doc(seed, couple, split)
        out[raw["name"]] = design_doc(raw, tmp_path_factory.mktemp(raw["name"]) / "out")
    return out
