"""The result table of a campaign: one Parquet part per finished task, written as it arrives.

``<out>/parts/<task key>.parquet`` holds the rows of one task. A part is
written to a temporary file in the same folder and renamed into place, so a
part is either complete or absent, whatever stops the campaign; a task whose
part exists (with one row per run) is not run again. ``<out>/results.parquet``
is the table of every part of the campaign, in campaign order, rewritten the
same way whenever the campaign ends (completed or interrupted).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from .campaign_file import CampaignError


def safe_dir(path: Path) -> Path:
    """Create `path` (and its parents) and refuse one that is, or lies in, a symbolic link."""
    path = Path(path)
    for p in (path, *path.parents):
        if p.is_symlink():
            raise CampaignError(f"--out {path}: {p} is a symbolic link; name a real directory")
    if path.exists() and not path.is_dir():
        raise CampaignError(f"--out {path}: exists and is not a directory")
    path.mkdir(parents=True, exist_ok=True)
    return path


def write_atomic(path: Path, data: bytes) -> None:
    """Write `data` to `path` through a temporary file beside it (a link at `path` is replaced,
    never followed)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _parquet_bytes(table: pa.Table) -> bytes:
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    return sink.getvalue().to_pybytes()


class ResultStore:
    """Parts and the consolidated table of one campaign output folder."""

    def __init__(self, out: Path) -> None:
        self.out = safe_dir(out)
        self.parts = safe_dir(self.out / "parts")
        self.table_path = self.out / "results.parquet"

    def part(self, key: str) -> Path:
        return self.parts / f"{key}.parquet"

    def done(self, key: str, size: int) -> bool:
        """True when the task's part exists and holds one row per run."""
        p = self.part(key)
        if not p.is_file() or p.is_symlink():
            return False
        try:
            return pq.read_metadata(p).num_rows == size
        except (OSError, pa.ArrowException):
            return False

    def write(self, key: str, rows: list[dict[str, Any]]) -> None:
        write_atomic(self.part(key), _parquet_bytes(pa.Table.from_pylist(rows)))

    def rows(self, keys: list[str]) -> pa.Table:
        """The rows of the given tasks that have a part, in the order given."""
        tables = [pq.read_table(self.part(k)) for k in keys if self.part(k).is_file()]
        if not tables:
            return pa.table({})
        return pa.concat_tables(tables, promote_options="permissive")

    def write_table(self, keys: list[str]) -> pa.Table:
        table = self.rows(keys)
        write_atomic(self.table_path, _parquet_bytes(table))
        return table
