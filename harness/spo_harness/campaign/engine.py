"""Dask distributed for campaigns: a LocalCluster or an existing scheduler, tasks streamed back.

`Engine` connects before any run starts (an unreachable scheduler is a
CampaignError), runs tasks as Dask futures, hands each finished task's rows to
a callback the moment it completes, and prints progress (runs done, runs/s,
ETA). Ctrl-C (or SIGTERM) cancels what is still queued, closes the client and
a LocalCluster (which stops its worker processes) and re-raises
KeyboardInterrupt; whatever the callback stored stays stored.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys
import time
from collections.abc import Callable, Iterable
from types import FrameType, TracebackType
from typing import Any, TextIO

import psutil
from distributed import Client, LocalCluster, as_completed

from .file import CampaignError
from .run import run_task
from .tasks import Task


class Progress:
    """One line per update (at most every `every` s): runs done, runs/s, ETA."""

    def __init__(self, name: str, total: int, stream: TextIO | None, every: float = 1.0) -> None:
        self.name, self.total, self.stream, self.every = name, total, stream, every
        self.done = 0
        self.t0 = time.perf_counter()
        self._last = 0.0

    def add(self, n: int, force: bool = False) -> None:
        self.done += n
        now = time.perf_counter()
        if self.stream is None or self.total == 0 or not (force or now - self._last >= self.every):
            return
        self._last = now
        rate = self.done / max(now - self.t0, 1e-9)
        eta = (self.total - self.done) / rate if rate > 0 else float("inf")
        eta_text = f"{eta:.0f} s" if eta != float("inf") else "?"
        print(
            f"{self.name}: {self.done}/{self.total} runs, {rate:.1f} runs/s, ETA {eta_text}",
            file=self.stream,
            flush=True,
        )


def _sigterm(signum: int, frame: FrameType | None) -> None:
    del signum, frame
    raise KeyboardInterrupt


class Engine:
    """A Dask client (and the LocalCluster it owns, if any) for the length of a `with` block.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler (``tcp://host:port``); default: start a
        LocalCluster of `workers` processes with one thread each.
    workers : int, optional
        LocalCluster size (default: one per core).
    timeout_s : float
        How long to wait for the scheduler.

    Raises
    ------
    CampaignError
        The scheduler cannot be reached, or its address is not one.
    """

    def __init__(
        self, scheduler: str | None = None, workers: int | None = None, timeout_s: float = 10.0
    ) -> None:
        self.cluster: LocalCluster | None = None
        try:
            if scheduler is None:
                n = workers or os.cpu_count() or 1
                # Ctrl-C in a terminal signals the whole process group: the worker
                # processes start with SIGINT ignored (inherited, and Python keeps it so),
                # so that only this process handles it and then shuts them down.
                on_main = self._on_main_thread()
                old = signal.signal(signal.SIGINT, signal.SIG_IGN) if on_main else None
                try:
                    self.cluster = LocalCluster(
                        n_workers=n,
                        threads_per_worker=1,
                        processes=True,
                        dashboard_address=":0",  # any free port: never a clash
                        silence_logs=logging.CRITICAL,
                    )
                finally:
                    if on_main:
                        signal.signal(signal.SIGINT, old)
                self.client = Client(self.cluster, timeout=timeout_s)
            else:
                if not scheduler.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
                    raise CampaignError(
                        f"--scheduler {scheduler}: expected an address like tcp://host:8786"
                    )
                self.client = Client(scheduler, timeout=timeout_s)
        except (OSError, TimeoutError) as e:
            self.close()
            raise CampaignError(f"cannot reach the Dask scheduler {scheduler}: {e}") from None
        self._old_term = signal.getsignal(signal.SIGTERM)

    def __enter__(self) -> Engine:
        if self._on_main_thread():
            signal.signal(signal.SIGTERM, _sigterm)
        return self

    def __exit__(
        self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
        if self._on_main_thread():
            signal.signal(signal.SIGTERM, self._old_term)

    @staticmethod
    def _on_main_thread() -> bool:
        import threading

        return threading.current_thread() is threading.main_thread()

    def _worker_processes(self) -> list[psutil.Process]:
        """This LocalCluster's worker processes and everything they started."""
        out: list[psutil.Process] = []
        for nanny in (self.cluster.workers if self.cluster is not None else {}).values():
            pid = getattr(nanny, "pid", None)  # the worker process a Nanny runs
            if pid is None:
                continue
            with contextlib.suppress(psutil.Error):
                worker = psutil.Process(pid)
                out += [worker, *worker.children(recursive=True)]
        return out

    def close(self) -> None:
        """Close the client and the LocalCluster, and end every process the cluster's
        workers started that is still running (harness runs in their own sessions, which
        closing a worker does not stop)."""
        client = getattr(self, "client", None)
        mine = self._worker_processes()
        if client is not None:
            client.close()
        if self.cluster is not None:
            self.cluster.close()
            self.cluster = None
        for p in mine:
            with contextlib.suppress(psutil.Error):
                p.kill()  # psutil checks that it is still the process it was (pid reuse)

    def run(
        self,
        tasks: Iterable[Task],
        on_done: Callable[[Task, list[dict[str, Any]]], None],
        progress: Progress | None = None,
    ) -> None:
        """Run every task; `on_done(task, rows)` as each one finishes, in completion order."""
        futures = {}
        for t in tasks:  # a task listed twice (same key) runs once
            if f"spo-task-{t.key}" not in futures:
                f = self.client.submit(run_task, t, key=f"spo-task-{t.key}", pure=False)
                futures[f.key] = (f, t)
        try:
            for f in as_completed([f for f, _ in futures.values()]):
                task = futures[f.key][1]
                rows = f.result()
                on_done(task, rows)
                if progress is not None:
                    progress.add(task.size)
        except KeyboardInterrupt:
            self.client.cancel([f for f, _ in futures.values()], force=True)
            raise
        finally:
            if progress is not None and progress.stream is not None:
                progress.add(0, force=True)

    def map_rows(self, tasks: list[Task]) -> list[list[dict[str, Any]]]:
        """The rows of each task, in the order given (for searches that need them all)."""
        out: dict[str, list[dict[str, Any]]] = {}
        self.run(tasks, lambda t, rows: out.__setitem__(t.key, rows))
        return [out[t.key] for t in tasks]


def stderr_progress(name: str, total: int, quiet: bool) -> Progress:
    return Progress(name, total, None if quiet else sys.stderr)
