"""The result table of a campaign: one Parquet part per finished task, written as it arrives.

``<out>/parts/<task key>.parquet`` holds the rows of one task, each with its
run's key (tasks.run_key) and what the harness said. A part is
written to a temporary file in the same folder and renamed into place, so a
part is either complete or absent, whatever stops the campaign; a run whose
key is in a part is not run again. ``<out>/results.parquet`` is the table of
the campaign's runs that have a result, in campaign order, each row what the
run was (its columns in this campaign) joined with its stored result,
rewritten the same way whenever the campaign ends (completed or interrupted).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from ..atomic import write_bytes_atomic
from .file import CampaignError
from .run import WORKER_FAILURE


def check_dir(path: Path) -> Path:
    """Refuse, creating nothing, a `path` that is, or lies in, a symbolic link, or that
    exists and is not a directory."""
    path = Path(path)
    for p in (path, *path.parents):
        if p.is_symlink():
            raise CampaignError(f"--out {path}: {p} is a symbolic link; name a real directory")
    if path.exists() and not path.is_dir():
        raise CampaignError(f"--out {path}: exists and is not a directory")
    return path


def safe_dir(path: Path) -> Path:
    """Create `path` (and its parents) after :func:`check_dir`."""
    path = check_dir(path)
    path.mkdir(parents=True, exist_ok=True)
    return path


def rows_table(rows: list[dict[str, Any]]) -> pa.Table:
    """A table of rows whose keys differ (a failed run has fewer): the union of the columns,
    in first-seen order, missing values null."""
    names = list(dict.fromkeys(k for r in rows for k in r))
    return pa.table({k: pa.array([r.get(k) for r in rows]) for k in names})


def _parquet_bytes(table: pa.Table) -> bytes:
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    return sink.getvalue().to_pybytes()


class ResultStore:
    """Parts and the consolidated table of one campaign output folder.

    Parameters
    ----------
    out : Path
        The output folder, created if missing; refused if it is, or lies in, a
        symbolic link.
    """

    def __init__(self, out: Path) -> None:
        self.out = safe_dir(out)
        self.parts = safe_dir(self.out / "parts")
        self.table_path = self.out / "results.parquet"

    def part(self, key: str) -> Path:
        return self.parts / f"{key}.parquet"

    def write(self, key: str, rows: list[dict[str, Any]]) -> None:
        write_bytes_atomic(self.part(key), _parquet_bytes(rows_table(rows)))
        self._cache = None

    _cache: dict[str, dict[str, Any]] | None = None

    def results(self) -> dict[str, dict[str, Any]]:
        """Run key -> stored row, over every readable part (a later part wins)."""
        if self._cache is None:
            out: dict[str, dict[str, Any]] = {}
            for p in sorted(self.parts.glob("*.parquet")):
                if p.is_symlink():
                    continue
                try:
                    rows = pq.read_table(p).to_pylist()
                except (OSError, pa.ArrowException):
                    continue  # not a part this store wrote completely
                out.update(
                    {
                        r["run_key"]: r
                        for r in rows
                        if r.get("run_key") and not str(r.get("status")).startswith(WORKER_FAILURE)
                    }
                )
            self._cache = out
        return self._cache

    def table(self, runs: list[dict[str, Any]]) -> pa.Table:
        """The rows of the given runs (their columns) that have a stored result, in order."""
        stored = self.results()
        rows = [{**stored[r["run_key"]], **r} for r in runs if r["run_key"] in stored]
        return rows_table(rows)

    def write_table(self, runs: list[dict[str, Any]]) -> pa.Table:
        table = self.table(runs)
        write_bytes_atomic(self.table_path, _parquet_bytes(table))
        return table
