"""Reading a run folder: trace.csv and run.json."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .paths import HarnessToolError


@dataclass
class Run:
    """One run folder as written by `spo-harness run` (trace.csv, run.json, run.lcmlog)."""

    folder: Path
    meta: dict[str, object]
    columns: dict[str, np.ndarray]

    @property
    def t(self) -> np.ndarray:
        return self.columns["t"]

    @property
    def xi(self) -> np.ndarray:
        return self.columns["xi_norm"]

    def block(self, name: str) -> np.ndarray:
        """Columns name_0, name_1, ... stacked as an array of shape (rows, n)."""
        cols = []
        i = 0
        while f"{name}_{i}" in self.columns:
            cols.append(self.columns[f"{name}_{i}"])
            i += 1
        if not cols:
            raise HarnessToolError(f"{self.folder}/trace.csv has no column {name}_0")
        return np.stack(cols, axis=1)

    def last_fifth(self) -> np.ndarray:
        """Mask of the rows in the last fifth of the run (where ultimate bounds are read)."""
        t = self.t
        return t >= t[-1] - 0.2 * (t[-1] - t[0])

    def ultimate_bound(self) -> float:
        """Largest |xi|_E over the last fifth of the run."""
        return float(self.xi[self.last_fifth()].max())


def read_trace(path: Path) -> dict[str, np.ndarray]:
    """trace.csv as a dict of float columns (empty columns for a trace without rows)."""
    if not path.is_file():
        raise HarnessToolError(f"{path} does not exist")
    lines = path.read_text().splitlines()
    if not lines or not lines[0].strip():
        raise HarnessToolError(f"{path} has no header line")
    header = lines[0].strip().split(",")
    rows = []
    for k, line in enumerate(lines[1:], start=2):
        fields = line.split(",")
        if len(fields) != len(header):
            raise HarnessToolError(
                f"{path}: line {k} has {len(fields)} values, the header {len(header)} columns"
                " (a truncated or foreign trace?)"
            )
        try:
            rows.append([float(x) for x in fields])
        except ValueError as e:
            raise HarnessToolError(f"{path}: line {k}: {e}") from e
    data = np.array(rows, dtype=float).reshape(len(rows), len(header))
    return {name: data[:, i] for i, name in enumerate(header)}


def load_run(folder: Path) -> Run:
    folder = Path(folder)
    meta_path = folder / "run.json"
    if not meta_path.exists():
        raise HarnessToolError(f"{meta_path} does not exist; is {folder} a run folder?")
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError) as e:
        raise HarnessToolError(f"{meta_path} is not readable JSON: {e}") from e
    if not isinstance(meta, dict):
        raise HarnessToolError(f"{meta_path} must hold a JSON object")
    return Run(folder=folder, meta=meta, columns=read_trace(folder / "trace.csv"))
