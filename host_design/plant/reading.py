"""Reading an input file within limits: regular files only, bounded size, never blocking.

Shared by the readers of plant files (host_design.plant.plant_file) and of design.json
(host_design.outputs.schema). A FIFO, a device or a socket is refused without reading
from it (it is opened non-blocking and checked with fstat), so nothing blocks
and nothing endless is read.
"""

from __future__ import annotations

import os
import stat

_KINDS = (
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


class ReadRefused(ValueError):
    """The file cannot be read, or not within the limits; the message says why."""


def read_limited(path: str | os.PathLike[str], max_bytes: int, what: str = "file") -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` bytes.

    Parameters
    ----------
    path : str or os.PathLike
        The file (a symbolic link to a regular file is read).
    max_bytes : int
        Largest accepted size.
    what : str
        What the file is, for the message ("a plant file").

    Raises
    ------
    ReadRefused
        "cannot read file (<reason>)", "is a FIFO, not a regular file", "is N bytes,
        more than <what>'s M", ...
    """
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        fd = os.open(path, flags | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise ReadRefused(f"cannot read file ({exc.strerror})") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise ReadRefused("cannot read file (Is a directory)")
        if not stat.S_ISREG(st.st_mode):
            kind = next((k for test, k in _KINDS if test(st.st_mode)), "not a plain file")
            raise ReadRefused(f"is {kind}, not a regular file")
        if st.st_size > max_bytes:
            raise ReadRefused(f"is {st.st_size} bytes, more than {what}'s {max_bytes}")
        chunks, size = [], 0
        while size <= max_bytes:
            chunk = os.read(fd, max_bytes + 1 - size)
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
        if size > max_bytes:
            raise ReadRefused(f"grew beyond {what}'s {max_bytes} bytes while being read")
    except OSError as exc:
        raise ReadRefused(f"cannot read file ({exc.strerror})") from None
    finally:
        os.close(fd)
    return b"".join(chunks)
