"""The deterministic gain search (paper parametrisation, objective eps*·T*)."""

from __future__ import annotations

from pathlib import Path

import pytest

from host_design.certificates.design import Designer
from host_design.plant.plant import load_plant

EXAMPLES = Path(__file__).resolve().parents[2] / "host_design" / "examples"


@pytest.mark.slow
def test_synthesis_beats_the_paper_gains_and_stays_in_the_box():
    plant = load_plant(EXAMPLES / "paper_synth.toml")
    dz = Designer(plant)
    best = dz.run()
    start = dz.evaluate({"n1": 0.02, "n2": 0.01, "n3": 0.18}, coarse=True)
    assert best.score >= start.score
    assert best.score == best.app.eps_star * best.T_star
    for name, (lo, hi) in plant.gains.params.items():
        assert lo <= best.params[name] <= hi
    assert best.slow.lam_max <= 0 and best.fast.lam_max <= 0
    # the final evaluation uses grids that contain the coarse search grids, so it
    # scores at least as well as every candidate of the search
    assert max(e["score"] for e in best.search_log) <= best.score * (1 + 1e-9)
    assert best.evaluations == len(best.search_log) + 1


def test_too_large_a_grid_is_refused_before_any_solve():
    import tomllib

    import pytest

    from host_design.errors import DesignError
    from host_design.plant.plant import parse_plant

    doc = tomllib.loads((EXAMPLES / "paper_synth.toml").read_text())
    doc["design"]["grid"] = 13  # 13^3 = 2197 > 2000
    dz = Designer(parse_plant(doc))
    with pytest.raises(DesignError, match=r"13\^3 grid points exceed 2000"):
        dz.run()
    assert dz.evaluations == 0
