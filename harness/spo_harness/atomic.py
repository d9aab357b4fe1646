"""Writing result files without following a symlink planted at their name."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path


def umask() -> int:
    """The process's umask, read without setting it (os.umask can only read it by setting
    it, and a thread creating a file meanwhile would get the temporary value)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """Have `write(tmp)` write a fresh temporary file beside `path`, then rename it to `path`.

    The temporary file is created exclusively (never an existing file or a
    symlink), and the rename replaces whatever `path` was (a symlink is
    replaced, not followed). On an error nothing is left behind. The file
    gets the mode of any new file of the user's (mkstemp's is 0600).
    """
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o666 & ~umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_text_atomic(path: Path, text: str) -> None:
    """`path.write_text(text)`, through a temporary file (see write_atomic)."""
    write_atomic(path, lambda tmp: tmp.write_text(text))


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """`path.write_bytes(data)`, through a temporary file (see write_atomic)."""
    write_atomic(path, lambda tmp: tmp.write_bytes(data))
