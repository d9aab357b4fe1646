"""Shared fixtures: designs of the example plants, computed once per session."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from host_design.design import Designer
from host_design.output import write_outputs
from host_design.plant import load_plant

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "host_design" / "examples"


def _design(name: str, out: Path) -> dict[str, Any]:
    plant = load_plant(EXAMPLES / f"{name}.toml")
    dz = Designer(plant)
    point = dz.run()
    write_outputs(plant, dz, point, out)
    return {"plant": plant, "designer": dz, "point": point, "out": out,
            "doc": json.loads((out / "design.json").read_text())}  # fmt: skip


@pytest.fixture(scope="session")
def paper(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return _design("paper", tmp_path_factory.mktemp("paper"))


@pytest.fixture(scope="session")
def multinode(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return _design("multinode", tmp_path_factory.mktemp("multinode"))
