"""How every spo_harness command-line tool ends: one table of exit statuses and one
wrapper that turns bad input and Ctrl-C into a single line on stderr."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence

from .paths import HarnessToolError

EXIT_OK = 0
EXIT_VIOLATION = 1  # a run the theorem covers exceeded its DISS bound (soak: a problem)
EXIT_BAD_INPUT = 2  # refused before anything was run, or a role refused its input
EXIT_PEER_LOST = 3  # live: a role lost a peer
EXIT_INTERRUPTED = 130  # Ctrl-C or SIGTERM (128 + SIGINT, as a shell reports it)


def tool_main(
    prog: str, body: Callable[[Sequence[str] | None], int], argv: Sequence[str] | None
) -> int:
    """Run a tool's ``body(argv)``: its own status, or EXIT_BAD_INPUT with one line for a
    HarnessToolError, or EXIT_INTERRUPTED with one line for Ctrl-C, never a traceback."""
    try:
        return body(argv)
    except HarnessToolError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
