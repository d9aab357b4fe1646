"""Running one campaign task on a worker: the harness in summary mode over a batch of cases.

This module is what a Dask worker imports (it must be importable there: docs/
harness.md, "Campaigns", says how workers get the project). A task never
raises for a failing run: a case the harness refuses or that crashes is
recorded with its reason in `status`, and the other cases of the batch still
run.
"""

from __future__ import annotations

import functools
import json
import os
import re
import subprocess
import tempfile
from pathlib import Path
from typing import Any

from .designs import file_sha256
from .tasks import Task

# Longest one harness invocation may take before its runs are recorded as failed.
TIMEOUT_S = 600.0
_WHERE = re.compile(r"^scenario \S+: case '[^']*': ")
# Exit status _invoke gives when the harness did not run to an exit (no signal is this).
NOT_RUN = -1000


@functools.lru_cache(maxsize=64)
def _sha256_of(path: str, mtime_ns: int, size: int) -> str:
    del mtime_ns, size  # part of the key: a rebuilt binary is hashed again
    return file_sha256(Path(path))


def binary_sha256(path: str) -> str:
    """SHA-256 of a binary, hashed once per worker process while the file is unchanged
    (a harness binary is tens of MB; hashing it for every task would cost more than
    the runs)."""
    st = os.stat(path)
    return _sha256_of(path, st.st_mtime_ns, st.st_size)


def flatten(obj: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested tables of a summary line as flat columns (`packets.slow` -> `packets_slow`)."""
    out: dict[str, Any] = {}
    for k, v in obj.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, name + "_"))
        elif isinstance(v, list):
            out[name] = json.dumps(v)
        else:
            out[name] = v
    return out


# Failures of the worker rather than of the run: not stored as results, so a campaign
# run again retries them.
WORKER_FAILURE = "failed: worker: "


def _failed(reason: str) -> dict[str, Any]:
    return {"status": f"failed: {reason}"}


def _worker_failed(reason: str) -> dict[str, Any]:
    return {"status": WORKER_FAILURE + reason}


def _invoke(binary: str, scenario: Path, slugs: list[str] | None) -> tuple[int, str, str]:
    # Its own session: the kernel's autogroup scheduler gives each harness run its own
    # share of a shared machine's cores, as it gives every other session (in one
    # session, the workers of a campaign would share one); and a terminal's Ctrl-C
    # reaches only the campaign, which stops the runs itself (Engine.close).
    select = [a for s in slugs for a in ("--case", s)] if slugs else []
    try:
        proc = subprocess.run(
            [binary, "run", "--scenario", str(scenario), "--summary", *select],
            capture_output=True,
            text=True,
            check=False,
            timeout=TIMEOUT_S,
            start_new_session=True,
        )
    except subprocess.TimeoutExpired:
        return NOT_RUN, "", f"worker: no answer within {TIMEOUT_S:.0f} s"
    except OSError as e:
        return NOT_RUN, "", f"worker: cannot start {binary}: {e}"
    return proc.returncode, proc.stdout, proc.stderr


def _parse(stdout: str, slugs: tuple[str, ...] | list[str]) -> list[dict[str, Any]] | None:
    """The summary lines of the given cases, in that order (matched by the line's `case`)."""
    by_case: dict[str, dict[str, Any]] = {}
    for ln in stdout.splitlines():
        if not ln.startswith("{"):
            continue
        try:
            row = json.loads(ln)
        except ValueError:
            return None
        if isinstance(row, dict) and isinstance(row.get("case"), str):
            by_case[row["case"]] = row
    if not all(s in by_case for s in slugs):
        return None
    return [by_case[s] for s in slugs]


def _reason(rc: int, stderr: str) -> str:
    if NOT_RUN < rc < 0:
        # Killed by a signal (a Ctrl-C reaching the process group, an OOM kill): says
        # nothing about the run, so it is a worker failure and is tried again.
        return f"worker: the harness was killed by signal {-rc}"
    last = (stderr.strip().splitlines() or [f"exit status {rc}"])[-1]
    # The task's temporary scenario file and the run's slug say nothing: without them,
    # equal reasons group in summary.md.
    return _WHERE.sub("", last.removeprefix("spo-harness: error: "))


def run_task(task: Task) -> list[dict[str, Any]]:
    """Run one task with the harness in summary mode (on a Dask worker).

    Parameters
    ----------
    task : Task
        The binary (path and SHA-256), the scenario text and its runs.

    Returns
    -------
    list of dict
        One row per run, in the task's order: ``run_key``, the summary line
        flattened (``packets.slow`` -> ``packets_slow``) and ``status``. Never
        raises for a failing run: its row says ``failed: <reason>`` (or
        ``failed: worker: <reason>`` when the worker, not the run, failed).
    """
    summaries: list[dict[str, Any]]
    if not Path(task.binary).is_file():
        summaries = [_worker_failed(f"{task.binary} does not exist on this worker")] * task.size
    elif binary_sha256(task.binary) != task.binary_sha256:
        summaries = [_worker_failed(f"{task.binary} here is not the binary the campaign built")]
        summaries *= task.size
    else:
        with tempfile.TemporaryDirectory(prefix="spo_campaign_") as tmp:
            scenario = Path(tmp) / "task.toml"
            scenario.write_text(task.scenario_text)
            rc, out, err = _invoke(task.binary, scenario, None)
            # Exit status 1: every case ran and printed its line, some with a status
            # other than ok (the line says why).
            parsed = _parse(out, task.slugs) if rc in (0, 1) else None
            if parsed is not None:
                summaries = [flatten(s) for s in parsed]
            elif task.size == 1:
                summaries = [
                    _failed(_reason(rc, err) if rc not in (0, 1) else "unreadable summary line")
                ]
            else:
                # One bad case stops the whole batch (the harness checks every
                # case first): run them one by one to find it and keep the rest.
                summaries = []
                for slug in task.slugs:
                    rc, out, err = _invoke(task.binary, scenario, [slug])
                    one = _parse(out, [slug]) if rc in (0, 1) else None
                    summaries.append(
                        flatten(one[0])
                        if one
                        else _failed(
                            _reason(rc, err) if rc not in (0, 1) else "unreadable summary line"
                        )
                    )
    rows = []
    for key, seed, summary in zip(task.run_keys, task.seeds, summaries, strict=True):
        row = {"run_key": key, **summary}
        asked = {"build": task.build, "seed": seed}
        for k, want in asked.items():
            if want is not None and k in summary and summary[k] != want:
                row["status"] = (
                    f"failed: the harness ran {k} {summary[k]}, the campaign asked {want}"
                )
        row.setdefault("status", "ok")
        rows.append(row)
    return rows
