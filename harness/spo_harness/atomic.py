"""Writing result files without following a symlink planted at their name."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """Have `write(tmp)` write a fresh temporary file beside `path`, then rename it to `path`.

    The temporary file is created exclusively (never an existing file or a
    symlink), and the rename replaces whatever `path` was (a symlink is
    replaced, not followed). On an error nothing is left behind.
    """
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_text_atomic(path: Path, text: str) -> None:
    """`path.write_text(text)`, through a temporary file (see write_atomic)."""
    write_atomic(path, lambda tmp: tmp.write_text(text))
