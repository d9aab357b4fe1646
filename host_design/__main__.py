"""Entry point of ``python -m host_design`` and of the ``spo-design`` command."""

from __future__ import annotations

import _thread
import signal
import sys
import threading


def _ctrl_c_reaches_python() -> None:
    """Deliver Ctrl-C as KeyboardInterrupt in the main thread, even during a solve.

    The SDP solvers install their own SIGINT handler while they solve and, on Ctrl-C,
    end the solve as failed; the design would go on with the next solver and finish as
    if nothing had been pressed. So SIGINT is blocked in every thread (before numpy and
    the solvers start theirs, which inherit the mask) and taken by one watcher thread,
    which raises KeyboardInterrupt in the main thread as soon as the running C call
    returns.
    """
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})

    def watch() -> None:
        while True:
            signal.sigwait({signal.SIGINT})
            _thread.interrupt_main()

    threading.Thread(target=watch, name="spo-design-sigint", daemon=True).start()


def main(argv: list[str] | None = None) -> int:
    _ctrl_c_reaches_python()
    from host_design.cli import main as cli_main  # numpy and the solvers load only now

    return cli_main(argv)


if __name__ == "__main__":
    sys.exit(main())
