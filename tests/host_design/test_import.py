"""``import host_design`` is cheap: the public names are imported on first use (PEP 562),
so importing the package, or reading a design.json as the harness does, loads neither the
SDP solvers (cvxpy) nor the search; only design() does."""

from __future__ import annotations

import subprocess
import sys

import pytest

# modules that only the design itself needs (the solvers, the search, the figure)
HEAVY = ("cvxpy", "host_design.api", "host_design.certificates.design",
         "host_design.certificates.lmi", "host_design.certificates.direct",
         "host_design.analysis.conservatism", "matplotlib")  # fmt: skip


def _python(code: str) -> None:
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=False)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "ok\n", proc.stdout


def test_importing_the_package_loads_no_solver():
    _python(
        "import host_design, sys\n"
        f"loaded = [m for m in {HEAVY!r} if m in sys.modules]\n"
        "assert not loaded, loaded\n"
        "assert host_design.__version__\n"
        "print('ok')\n"
    )


def test_reading_a_design_json_loads_no_solver(paper):
    path = paper["out"] / "design.json"
    _python(
        "import host_design, sys\n"
        f"doc = host_design.read_design_json({str(path)!r})\n"
        "from host_design import DesignDocument, DesignJsonError, Plant\n"
        "assert isinstance(doc, DesignDocument) and doc.name == 'paper'\n"
        "assert issubclass(DesignJsonError, host_design.DesignError)\n"
        f"loaded = [m for m in {HEAVY!r} if m in sys.modules]\n"
        "assert not loaded, loaded\n"
        "print('ok')\n"
    )


@pytest.mark.slow
def test_design_is_the_function_whichever_module_is_imported_first():
    """The search (host_design/certificates/design.py) shares its name with the public
    function; the package's ``design`` stays the function when the search module is
    imported first."""
    _python(
        "import importlib, host_design\n"
        "from host_design.certificates.design import Designer\n"
        "import host_design.api\n"
        "from host_design import design\n"
        "assert design is host_design.design is host_design.api.design, design\n"
        "assert importlib.import_module('host_design.certificates.design').Designer is Designer\n"
        "print('ok')\n"
    )


def test_the_public_names_are_the_modules_own():
    import host_design.api
    import host_design.errors
    import host_design.outputs.result
    import host_design.outputs.schema
    import host_design.plant.plant

    assert host_design.design is host_design.api.design
    for name in host_design.__all__:
        value = getattr(host_design, name)
        if name != "__version__":
            assert value.__module__.startswith("host_design."), name
    assert set(host_design.__all__) <= set(dir(host_design))
    assert host_design.Plant is host_design.plant.plant.Plant
    assert host_design.read_design_json is host_design.outputs.schema.read_design_json
    assert host_design.Design is host_design.outputs.result.Design
    assert host_design.PlantFileError is host_design.errors.PlantFileError
    namespace: dict[str, object] = {}
    exec("from host_design import *", namespace)
    assert set(host_design.__all__) <= set(namespace)
    with pytest.raises(AttributeError, match="no_such_name"):
        host_design.no_such_name  # noqa: B018


def test_the_command_line_loads_the_solvers_only_to_design(tmp_path):
    """--help and a refused plant file need no solver (the design is imported when a
    design is computed)."""
    _python(
        "import contextlib, io, sys\n"
        "from host_design.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
        "    main(['--help'])\n"
        "with contextlib.redirect_stderr(io.StringIO()) as err:\n"
        f"    rc = main(['design', {str(tmp_path / 'none.toml')!r}, '--out', "
        f"{str(tmp_path / 'out')!r}])\n"
        "assert rc == 2 and 'none.toml' in err.getvalue(), err.getvalue()\n"
        f"loaded = [m for m in {HEAVY!r} if m in sys.modules]\n"
        "assert not loaded, loaded\n"
        "print('ok')\n"
    )


def test_the_design_attribute_can_be_replaced_and_restored(monkeypatch):
    import host_design.api

    def fake(*_args: object, **_kwargs: object) -> None:
        raise AssertionError("not to be called")

    monkeypatch.setattr(host_design, "design", fake)
    assert host_design.design is fake
    monkeypatch.undo()
    assert host_design.design is host_design.api.design
    host_design.design = fake
    del host_design.design
    assert host_design.design is host_design.api.design
