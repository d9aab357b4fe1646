"""host_design as a library: the public API, its example in docs/design.md, its docstrings."""

from __future__ import annotations

import contextlib
import dataclasses
import doctest
import importlib
import io
import re
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

import host_design
from host_design import (
    Design,
    FirmwareOptions,
    NumericalError,
    Options,
    Plant,
    PlantFileError,
    design,
)

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "host_design" / "examples" / "paper.toml"
DOC = (ROOT / "docs" / "design.md").read_text()


def _docs_example() -> tuple[str, str]:
    """The Python block of "Use it from Python" in docs/design.md and the output under it."""
    section = DOC[DOC.index("## Use it from Python") :]
    code = re.search(r"```python\n(.*?)```", section, re.S)
    out = re.search(r"```text\n(.*?)```", section, re.S)
    assert code and out and code.start() < out.start()
    return code.group(1), out.group(1)


@pytest.mark.slow
def test_the_example_in_the_docs_runs_and_prints_what_the_docs_say(tmp_path, monkeypatch):
    code, expected = _docs_example()
    monkeypatch.chdir(tmp_path)
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        exec(compile(code, "docs/design.md", "exec"), {})
    assert buf.getvalue() == expected
    assert (tmp_path / "build/design/tiny/harness/spo_model.h").is_file()


@pytest.mark.parametrize(
    "module",
    [
        pytest.param("host_design.api", marks=pytest.mark.slow),
        # the id from before host_design/plant.py moved into host_design/plant/
        pytest.param("host_design.plant.plant", id="host_design.plant"),
    ],
)
def test_docstring_examples(module):
    mod = importlib.import_module(module)
    result = doctest.testmod(mod, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0


def test_public_names_have_numpydoc_docstrings():
    for name in host_design.__all__:
        obj = getattr(host_design, name)
        if name.startswith("__"):
            continue
        assert obj.__doc__ and obj.__doc__.strip(), name
    for fn in (design, Plant.from_matrices, Plant.from_toml, Plant.from_dict,
               host_design.read_design_json, Design.write):  # fmt: skip
        doc = fn.__doc__ or ""
        assert "Parameters\n" in doc or "Raises\n" in doc, fn.__qualname__
        assert "Returns\n" in doc or "Raises\n" in doc, fn.__qualname__


def _paper_kwargs() -> dict:
    doc = tomllib.loads(PAPER.read_text())
    mats = {k: np.array(doc[k]) for k in ("A11", "A12", "A21", "A22", "B1", "B2", "C1s")}
    mats |= {k: np.array(doc[k]) for k in ("C2s", "C2f")}
    return dict(
        name="paper", note=doc["note"], epsilon=np.float64(doc["epsilon"]), **mats,
        gains={k: np.array(v) for k, v in doc["gains"].items() if k != "mode"},
        tau_mati_s=doc["timing"]["tau_mati_s"], tau_miati_s=doc["timing"]["tau_miati_s"],
        a=doc["timing"]["a"], nodes=doc["node"], protocol=doc["protocol"],
        options=Options(**{k: tuple(v) if isinstance(v, list) else v
                           for k, v in doc["design"].items()}),
        ranges=doc["ranges"],
    )  # fmt: skip


@pytest.mark.slow
def test_from_matrices_designs_what_the_plant_file_designs(paper_plain):
    from_file = paper_plain["design"]  # design(Plant.from_toml(PAPER))
    from_arrays = design(Plant.from_matrices(**_paper_kwargs()))
    assert from_arrays.files() == from_file.files()


def test_from_matrices_names_a_bad_argument_by_its_plant_file_key():
    kw = _paper_kwargs()
    for key, value, field in (
        ("A12", np.zeros((3, 2)), "A12"),
        ("B1", np.array([[0.0], [np.nan]]), "B1"),
        ("epsilon", 10**400, "epsilon"),
        ("tau_mati_s", "0.15", "timing.tau_mati_s"),
        ("note", "bell\a", "note"),
        ("options", {"grid": 1}, "design.grid"),
        ("protocol", {"slow": "token"}, "protocol.slow"),
        ("firmware", {"flow": "rk4"}, "firmware.flow"),
        ("firmware", {"flow": "exact", "step_us": 0}, "firmware.step_us"),
        ("firmware", {"flow": "exact", "substeps": 3}, "firmware.substeps"),
    ):
        with pytest.raises(PlantFileError) as info:
            Plant.from_matrices(**{**kw, key: value})
        assert info.value.field == field, (key, info.value)
    with pytest.raises(PlantFileError, match=r"design\.objective"):
        Options(objective="fastest")
    with pytest.raises(PlantFileError, match=r"firmware\.step_us"):
        FirmwareOptions(flow="exact", step_us=True)  # type: ignore[arg-type]


@pytest.mark.slow
def test_the_firmware_table_from_python_designs_what_the_plant_file_designs(
    paper_exact, paper_plain
):
    """[firmware] through Plant.from_matrices (a FirmwareOptions or a dict) gives the
    plant file's design, and the exact flow's step is the configuration's max_step_us."""
    from_file = paper_exact["design"]  # paper.toml with [firmware] flow = "exact"
    opts = FirmwareOptions(flow="exact")
    from_arrays = design(Plant.from_matrices(**_paper_kwargs(), firmware=opts))
    assert from_arrays.plant.firmware == opts == from_file.plant.firmware
    assert from_arrays.files() == from_file.files()
    dict_plant = Plant.from_matrices(**_paper_kwargs(), firmware={"flow": "exact"})
    assert dict_plant.firmware == opts
    with pytest.raises(dataclasses.FrozenInstanceError):
        opts.flow = "euler"  # type: ignore[misc]
    d = from_file
    # the tool's default: the largest power of two of microseconds not above tau_miati_f
    assert d.flow.kind == "exact" and d.firmware.max_step_us == d.flow.step_us
    assert d.flow.step_us <= d.timing.tau_miati_f * 1e6 < 2 * d.flow.step_us
    assert d.flow.n_pow == (d.flow.step_us - 1).bit_length()
    assert d.json_document()["flow"]["step_us"] == d.flow.step_us
    euler = paper_plain["design"]  # design(Plant.from_toml(PAPER))
    assert euler.flow.kind == "euler" and euler.flow.tables is None
    assert euler.flow.step_us == euler.firmware.max_step_us
    assert euler.firmware.max_step_us == int(euler.euler.recommended_step_s * 1e6)


def test_design_options_replace_the_plants_own(paper_plain):
    plant = Plant.from_toml(PAPER)
    base = paper_plain["design"]  # design(plant)
    other = design(plant, {"a_rho_s": 0.14, "a_rho_f": 1.0, "lambda_s_star": 0.33,
                           "lambda_f_star": 0.456})  # fmt: skip
    assert base.fast.a_rho == 2.5 and other.fast.a_rho == 1.0
    assert other.fast.gamma == pytest.approx(1.0, rel=1e-5)  # L2f = 0: gamma_f = sqrt(a_rho_f)
    assert other.plant.options.eta_split_s is None and plant.options.eta_split_s is not None
    with pytest.raises(PlantFileError, match=r"design\.bogus"):
        design(plant, {"bogus": 1})


def test_a_design_is_frozen_and_read_only(paper):
    d = paper["design"]
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.T_star = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        d.gains["L1s"][0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        d.plant.mats["A11"][0, 0] = 1.0
    # the paper design is certified by the direct method (smaller DISS gains than the chain)
    assert d.certificate is d.certificates[d.method] and d.method == "direct"
    assert d.to_json().encode() == (paper["out"] / "design.json").read_bytes()


def test_certificate_and_timing_agree_with_design_json(paper):
    d, doc = paper["design"], paper["doc"]
    c = d.certificate
    assert (c.method, c.certified) == (doc["certificate"]["method"], doc["eps_certified"])
    # the reference pair of the direct method: tau_mati_s and eps T* of Condition 1
    assert c.tau_mati_f == doc["timing"]["tau_mati_f"] == d.plant.epsilon * d.T_star
    assert d.timing.tau_miati_f == d.plant.a_fast * c.tau_mati_f
    assert d.firmware.mati_us == tuple(
        int(np.floor(doc["timing"][k] * 1e6)) for k in ("tau_mati_s", "tau_mati_f", "tau_mati_u")
    )
    assert d.appendix.as_dict() == doc["appendix"]
    assert doc["certificates"]["paper_chain"]["eps_star"] == d.appendix.eps_star


def test_numerical_warnings_are_errors_in_the_library_too(monkeypatch):
    """The policy is the library's: a warning inside the design is a NumericalError, with
    or without the command line."""
    design_mod = importlib.import_module("host_design.certificates.design")
    real = design_mod.mati_T

    def warns(*args: float) -> float:
        warnings.warn("overflow encountered (injected)", RuntimeWarning, stacklevel=1)
        return real(*args)

    monkeypatch.setattr(design_mod, "mati_T", warns)
    with pytest.raises(NumericalError) as info:
        design(Plant.from_toml(PAPER))
    assert "overflow encountered (injected)" in str(info.value)
    assert info.value.field.startswith("design (")
