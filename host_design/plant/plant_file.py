"""Reading a plant file: a regular UTF-8 TOML file within the limits of a plant file.

A plant of the firmware's largest size is a few kB, no value of the format
nests deeper than a matrix inside a table (three levels of [ ] / { }) and no
key has more than three parts (gains.params.<name>), so the limits below refuse
anything else before it is parsed: FIFOs, devices and sockets without reading
from them (nothing blocks, nothing endless is read), files beyond
:data:`MAX_FILE_BYTES`, nesting beyond :data:`MAX_NESTING` (the standard
library's TOML parser recurses once per level) and dotted keys beyond
:data:`MAX_KEY_PARTS` parts (it takes time quadratic in them).
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from host_design.errors import PlantFileError
from host_design.plant.reading import ReadRefused, read_limited

MAX_FILE_BYTES = 1 << 20
MAX_NESTING = 8
MAX_KEY_PARTS = 8  # the plant file's deepest key is gains.params.<name>


@dataclass(frozen=True)
class Shape:
    """What :func:`measure` finds in TOML text before it is parsed."""

    depth: int  # deepest nesting of [ ] and { }
    key_parts: int  # most parts of one dotted key (a.b.c: 3)


def measure(text: str) -> Shape:
    """Nesting depth and dotted-key length of TOML text, outside strings and comments.

    The TOML parser of the standard library recurses once per level of [ ] / { }
    (a file nested thousands of levels deep exhausts the stack) and takes time
    quadratic in the parts of a dotted key (a 50 000-part key takes most of a
    minute), so both are measured here, in one pass without recursion, before
    parsing. Keys are told from values by position: before ``=`` on a line or in
    an inline table, and inside a table header.
    """
    stack: list[str] = []  # "[" (array) or "{" (inline table) or "h" (table header)
    best = parts = most = 0
    key = True  # at a key position
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c == "#":
            j = text.find("\n", i)
            i = n if j < 0 else j
            continue
        if c in "\"'":
            i = _string_end(text, i)
            continue
        if key and c == ".":
            parts += 1
            most = max(most, parts + 1)
        elif c == "=" and key:
            key, parts = False, 0
        elif c == "\n" and not stack:
            key, parts = True, 0
        elif c == "[":
            stack.append("h" if key and not stack else "[")
        elif c == "{":
            stack.append("{")
            key, parts = True, 0
        elif c in "]}" and stack:
            if stack.pop() == "h":
                parts = 0
            key = False  # after an array, an inline table or a header: a value (or the line end)
        elif c == "," and stack and stack[-1] == "{":
            key, parts = True, 0
        best = max(best, len(stack))
        i += 1
    return Shape(best, most)


def _string_end(text: str, i: int) -> int:
    """Index just after the TOML string that starts at i (basic or literal, one-line
    or multi-line; an unterminated string runs to the end of its line or the text)."""
    q, n = text[i], len(text)
    multi = text.startswith(q * 3, i)
    j = i + (3 if multi else 1)
    while j < n:
        if q == '"' and text[j] == "\\":
            j += 2
        elif multi and text.startswith(q * 3, j):
            j += 3
            while j < n and text[j] == q:  # up to two more quotes belong to the content
                j += 1
            return j
        elif not multi and (text[j] == q or text[j] == "\n"):
            return j + 1
        else:
            j += 1
    return n


def read_plant_text(path: str | os.PathLike[str]) -> str:
    """The text of a plant file: a regular UTF-8 file of at most :data:`MAX_FILE_BYTES`.

    Raises
    ------
    PlantFileError
        Naming the path and the problem (host_design.plant.reading.read_limited).
    """
    try:
        data = read_limited(path, MAX_FILE_BYTES, "a plant file")
    except ReadRefused as exc:
        raise PlantFileError(str(path), str(exc)) from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise PlantFileError(str(path), "is not UTF-8 text") from None


def read_plant_file(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a plant file and parse it as TOML.

    Parameters
    ----------
    path : str or os.PathLike
        The plant file.

    Returns
    -------
    dict
        The TOML document (validated by :func:`host_design.plant.plant.parse_plant`).

    Raises
    ------
    PlantFileError
        Naming the path: unreadable, not a regular file, too large, not UTF-8,
        nested too deeply, or not TOML.
    """
    p = Path(path)
    text = read_plant_text(p)
    shape = measure(text)
    if shape.depth > MAX_NESTING:
        raise PlantFileError(
            str(p),
            f"nests [ ] or {{ }} {shape.depth} levels deep (a plant file: at most {MAX_NESTING})",
        )
    if shape.key_parts > MAX_KEY_PARTS:
        raise PlantFileError(
            str(p),
            f"has a dotted key of {shape.key_parts} parts (a plant file: at most {MAX_KEY_PARTS})",
        )
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PlantFileError(str(p), f"is not valid TOML ({exc})") from None
    except ValueError as exc:  # an integer literal beyond Python's conversion limit
        raise PlantFileError(str(p), f"is not valid TOML ({str(exc).split(';')[0]})") from None
    except RecursionError:
        raise PlantFileError(str(p), "is nested too deeply to parse") from None
