"""The designs only the harness tests use, each derived from an example plant file here
and nowhere else, designed and built into the campaign cache (build/campaign-cache)
once per content: `make test` builds them beside the other parts
(`python tests/harness/built_designs.py`), and a test that needs one finds it made
(or makes it, when run on its own).

* ``paper_exact``: the paper plant with the exact flow (`[firmware] flow = "exact"`).
* ``paper_unstable``: the paper plant with a slow gain L1s = (1, 40), certified for
  tau_mati_s = 5 ms, whose observer diverges beyond that MATI.
* ``paper_uncertified``: the paper plant at eps = 0.02 with the singular-perturbation
  chain forced, which does not certify it (method none).
* ``paper_chain``: the paper plant with the singular-perturbation chain forced, which
  certifies it at its eps = 0.016 (below the repaired chain's eps* = 0.0167): a
  certificate that rests on the paper's timer model (it needs the MIATIs).
* ``paper_eps03``: the paper plant at eps = 0.3, certified by the direct certificate
  with a fast MATI above the slow one (no fast instant fits between two slow ones
  under the paper's timer model, which that certificate does not need).
"""

from __future__ import annotations

import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from spo_harness.campaign.designs import DEFAULT_CACHE, design_and_build

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "host_design" / "examples" / "paper.toml"


def _paper_text(*replace: tuple[str, str]) -> str:
    text = PAPER.read_text()
    for old, new in replace:
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    return text


def _paper_exact() -> dict[str, Any]:
    return tomllib.loads(_paper_text() + '\n[firmware]\nflow = "exact"\n')


def _paper_unstable() -> dict[str, Any]:
    # At the scenario's 0.15 s slow interval (beyond_certificate) each slow jump
    # multiplies the error by about 1 - 0.15 * 40 * 1.9 = -10; A11^r stays Hurwitz,
    # so the design tool accepts the gain.
    return tomllib.loads(
        _paper_text(
            ("L1s = [[0.02], [0.0]]", "L1s = [[1.0], [40.0]]"),
            ("tau_mati_s = 0.15\n", "tau_mati_s = 0.005\n"),
            ("tau_miati_s = 0.149 ", "tau_miati_s = 0.004 "),
        )
    )


def _paper_uncertified() -> dict[str, Any]:
    doc = tomllib.loads(_paper_text())
    doc["epsilon"] = 0.02
    doc["design"]["method"] = "singular_perturbation"
    return doc


def _paper_chain() -> dict[str, Any]:
    doc = tomllib.loads(_paper_text())
    doc["design"]["method"] = "singular_perturbation"
    return doc


def _paper_eps03() -> dict[str, Any]:
    doc = tomllib.loads(_paper_text())
    doc["epsilon"] = 0.3
    return doc


PLANTS = {
    "paper_exact": (_paper_exact, ["f32", "q"]),
    "paper_unstable": (_paper_unstable, ["f32"]),
    "paper_uncertified": (_paper_uncertified, ["f32"]),
    "paper_chain": (_paper_chain, ["f32"]),
    "paper_eps03": (_paper_eps03, ["f32"]),
}


@dataclass(frozen=True)
class Built:
    """A test design: its folder (design.json, firmware/, harness/) and its binaries."""

    folder: Path
    binaries: dict[str, Path]

    @property
    def design_json(self) -> Path:
        return self.folder / "design.json"


def built(name: str, cache: Path = DEFAULT_CACHE) -> Built:
    """The test design `name` of PLANTS, made if it is not in the cache yet."""
    plant, builds = PLANTS[name]
    folder, binaries = design_and_build(plant(), builds, cache)
    return Built(folder, binaries)


if __name__ == "__main__":
    for n in sys.argv[1:] or PLANTS:
        built(n)
