"""Writing the output directory: all or nothing, and no symbolic link followed.

:func:`write_tree` writes the files into a fresh temporary directory beside
``out`` (same parent, so the same file system) and only then puts that
directory in the place of ``out``:

* when ``out`` does not exist, by one rename;
* when it does, by one atomic exchange of the two directories (Linux
  ``renameat2(RENAME_EXCHANGE)``), after which the previous contents, now in
  the temporary name, are removed. Where the exchange is unavailable, ``out``
  is first renamed aside and renamed back if the second rename fails.

A failure at any point before that (an unwritable parent, a full disk) removes
the temporary directory and leaves an existing ``out`` exactly as it was.
Nothing inside an existing ``out`` is ever opened: a symbolic link there
(``out/design.json`` -> any file) is moved away and unlinked with the rest,
never written through. ``out`` itself must be a real directory (not a link)
that holds nothing but entries of the tree being written (for a design:
design.json, report.md, firmware/, harness/), so that replacing it cannot
delete anything else.

:func:`check_out` makes the same refusals beforehand, without writing anything, so
that the command line refuses an unusable ``out`` before it computes the design;
:func:`write_tree` still checks again when it writes.
"""

from __future__ import annotations

import ctypes
import errno
import os
import shutil
import stat
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path, PurePosixPath

from host_design.errors import OutputError

_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _exchange(a: str, b: str) -> bool:
    """Atomically exchange the paths a and b; False where the system cannot."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p]
    renameat2.argtypes += [ctypes.c_uint]
    rc = renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), b)


def _check_existing(out: Path, own: frozenset[str]) -> bool:
    """Whether ``out`` exists; refuse it when replacing it could lose anything (an entry
    that is not among ``own``, the top-level entries of what is being written)."""
    try:
        st = os.lstat(out)
    except (FileNotFoundError, NotADirectoryError):
        return False
    except OSError as exc:
        raise OutputError(f"--out {out}: {exc.strerror or exc}") from None
    if stat.S_ISLNK(st.st_mode):
        raise OutputError(f"--out {out}: is a symbolic link; name the directory itself")
    if not stat.S_ISDIR(st.st_mode):
        raise OutputError(f"--out {out}: exists and is not a directory")
    try:
        entries = os.listdir(out)
    except OSError as exc:
        raise OutputError(f"--out {out}: {exc.strerror or exc}") from None
    foreign = sorted(e for e in entries if e not in own)
    if foreign:
        raise OutputError(
            f"--out {out}: holds {foreign[0]!r}, which the design tool did not write; "
            "choose a new or empty directory"
        )
    return True


def _write_file(path: Path, data: bytes) -> None:
    """Create ``path`` (never an existing file, never through a link) and write ``data``."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
    fd = os.open(path, flags | getattr(os, "O_CLOEXEC", 0), 0o666)
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view) :]
    finally:
        os.close(fd)


def _place(tmp: Path, out: Path, exists: bool) -> Path | None:
    """Put ``tmp`` at ``out``; return where the previous ``out`` now is (to remove)."""
    if not exists:
        try:
            os.rename(tmp, out)
            return None
        except OSError as exc:  # created meanwhile (another run): exchange instead
            if exc.errno not in (errno.EEXIST, errno.ENOTEMPTY):
                raise
    if _exchange(str(tmp), str(out)):
        return tmp
    aside = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
    os.rmdir(aside)
    os.rename(out, aside)
    try:
        os.rename(tmp, out)
    except OSError:
        os.rename(aside, out)
        raise
    return aside


def _out_path(out: str | os.PathLike[str]) -> Path:
    if str(out) == "":
        raise OutputError("--out: must be a non-empty path")
    path = Path(out)
    if path.name in ("", ".", ".."):
        path = Path(os.path.abspath(path))
    return path


def _probe_parent(out: Path) -> None:
    """Raise the OSError write_tree would meet creating ``out``'s parent and its temporary
    directory there; create nothing that stays (a probe directory is removed at once)."""
    parent, missing = out.parent, None
    base = parent
    while not os.path.lexists(base) and base.parent != base:
        missing, base = base, base.parent
    if missing is None or not os.path.isdir(base):
        # Nothing is created here: the parent exists (then only a non-directory fails),
        # or a non-directory blocks the path, under which no mkdir can succeed.
        parent.mkdir(parents=True, exist_ok=True)
    if missing is None:
        os.rmdir(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=parent))
        return
    # write_tree would create ``missing`` in ``base`` first; a probe directory there fails
    # the same way (permissions, a read-only or full file system) and is named like it.
    try:
        os.rmdir(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=base))
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(missing)) from None


def check_out(out: str | os.PathLike[str], entries: Iterable[str]) -> None:
    """Refuse ``out`` as :func:`write_tree` would, before there is anything to write.

    Parameters
    ----------
    out : str or os.PathLike
        The output directory that a later :func:`write_tree` will write.
    entries : Iterable[str]
        The top-level entries of what will be written (``design.json``, ``firmware``,
        ...): an existing ``out`` may hold these and nothing else.

    Raises
    ------
    OutputError
        With write_tree's message: ``out`` is empty, a symbolic link, not a directory,
        holds other entries, or it or its temporary directory cannot be created.
    """
    path = _out_path(out)
    _check_existing(path, frozenset(entries))
    try:
        _probe_parent(path)
    except OSError as exc:
        raise OutputError(f"--out {exc.filename or path}: {exc.strerror or exc}") from None


def write_tree(files: Mapping[str, bytes], out: str | os.PathLike[str]) -> None:
    """Write ``files`` (relative POSIX path -> bytes) as the directory ``out``, atomically.

    Parameters
    ----------
    files : Mapping[str, bytes]
        The files, e.g. ``Design.files()``; paths relative, without ``..``.
    out : str or os.PathLike
        The output directory: created (with its parents) or replaced as a whole.

    Raises
    ------
    OutputError
        ``out`` is empty, a symbolic link, not a directory, or holds entries the
        design tool did not write; or writing failed (then ``out`` is unchanged).
    """
    out = _out_path(out)
    for rel in files:
        parts = PurePosixPath(rel).parts
        if not parts or PurePosixPath(rel).is_absolute() or ".." in parts:
            raise OutputError(f"output file {rel!r}: not a relative path inside --out")
    exists = _check_existing(out, frozenset(PurePosixPath(rel).parts[0] for rel in files))
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    except OSError as exc:
        raise OutputError(f"--out {exc.filename or out}: {exc.strerror or exc}") from None
    try:
        for rel, data in files.items():
            path = tmp.joinpath(*PurePosixPath(rel).parts)
            path.parent.mkdir(parents=True, exist_ok=True)
            _write_file(path, data)
        os.chmod(tmp, 0o777 & ~_umask())
        old = _place(tmp, out, exists)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise OutputError(f"--out {out}: {exc.strerror or exc}; {out} is unchanged") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if old is not None:
        try:
            shutil.rmtree(old)
        except FileNotFoundError:
            pass
        except OSError as exc:
            raise OutputError(
                f"--out {out}: written, but its previous contents, moved to {old}, could not "
                f"be removed ({exc.strerror or exc})"
            ) from None
