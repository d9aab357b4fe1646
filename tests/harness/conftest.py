"""Fixtures for the harness integration tests: the built binaries and a
session-wide cache of deterministic runs (each scenario is run once)."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from built_designs import built
from spo_harness import paths
from spo_harness.design import Design, load_design
from spo_harness.lcmlog import read_log
from spo_harness.trace import Run, load_run

ROOT = Path(__file__).resolve().parents[2]

SCENARIOS = ROOT / "harness" / "scenarios"
DESIGNS = ROOT / "build" / "design"


class Harness:
    def __init__(self, out: Path) -> None:
        self.out = out
        self._done: set[tuple[str, str, str]] = set()
        self._test_designs: dict[str, dict[str, Path]] = {}

    def use(self, name: str) -> str:
        """Make the test design `name` of built_designs.py available as `design=name`."""
        if name not in self._test_designs:
            self._test_designs[name] = built(name).binaries
        return name

    def exe(self, design: str, build: str = "f32") -> Path:
        if design in self._test_designs:
            return self._test_designs[design][build]
        exe = paths.BIN_DIR / f"spo-harness-{design}-{build}"
        if not exe.exists():
            pytest.fail(f"{exe} is missing: run `make designs` and `make -C harness all` first")
        return exe

    def design(self, name: str) -> Design:
        return load_design(DESIGNS / name / "design.json")

    def cmd(
        self, *args: str, design: str = "paper", build: str = "f32", cwd: Path | None = None
    ) -> subprocess.CompletedProcess[str]:
        """Run the harness binary of a design and build with these arguments (no check)."""
        return subprocess.run(
            [str(self.exe(design, build)), *args],
            capture_output=True,
            text=True,
            check=False,
            cwd=cwd,
        )

    def run_case(
        self,
        scenario: Path,
        case: str,
        out: Path,
        *extra: str,
        design: str = "paper",
        build: str = "f32",
    ) -> Path:
        """`run` one case of a scenario file into out/<case>; fails the test on an error."""
        args = ["run", "--scenario", str(scenario), "--case", case, "--out", str(out), *extra]
        proc = self.cmd(*args, design=design, build=build)
        assert proc.returncode == 0, proc.stderr
        return out / case

    def run(self, scenario: str, case: str, build: str = "f32", design: str | None = None) -> Run:
        """Run (once per session) one case of harness/scenarios/<scenario>.toml."""
        design = design or ("multinode" if scenario == "multinode" else "paper")
        folder = self.out / build / scenario
        key = (scenario, build, case)
        if key not in self._done:
            path = SCENARIOS / f"{scenario}.toml"
            self.run_case(path, case, folder, design=design, build=build)
            self._done.add(key)
        return load_run(folder / case)

    def log(self, run: Run) -> dict[str, list[object]]:
        return read_log(run.folder / "run.lcmlog")


def one_line_error(proc: subprocess.CompletedProcess[str]) -> str:
    """The one stderr line of a run refused with exit status 2."""
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr and "terminate" not in proc.stderr
    return lines[0]


@pytest.fixture(scope="session")
def harness(tmp_path_factory: pytest.TempPathFactory) -> Harness:
    return Harness(tmp_path_factory.mktemp("harness_runs"))


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    # Under pytest-xdist (`--dist loadgroup`) the tests of a module run on one
    # worker, which computes the module's fixtures (a demo run, a set of runs)
    # once, and the campaign tests on the session's cluster on one worker, which
    # starts it once.
    for item in items:
        if "dask_scheduler" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.xdist_group("dask_scheduler"))
        else:
            item.add_marker(pytest.mark.xdist_group(item.path.stem))


@pytest.fixture(scope="session")
def dask_scheduler():
    """The address of one Dask LocalCluster (2 workers) that the campaign tests of a
    session share; a campaign given it as `scheduler` runs there as on any external
    scheduler (the tests of the LocalCluster a campaign starts itself do not use it)."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=":0") as cluster:
        yield cluster.scheduler_address
