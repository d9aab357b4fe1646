"""spo-campaign: thousands of firmware-in-the-loop runs on Dask, from one machine to a cluster.

    python -m spo_harness.campaign CAMPAIGN.toml [--out DIR] [--scheduler tcp://host:port]
                                   [--workers N] [--cache DIR] [--quiet]

Reads a campaign file (docs/harness.md, "Campaigns"), makes and builds the
designs it needs (cached), runs every combination of its axes with the
harness in summary mode on a Dask LocalCluster (default: one worker per core)
or the scheduler named, streams each finished task into
DIR/parts/*.parquet and writes DIR/results.parquet, one figure per axis and
DIR/summary.md. A campaign with an [adversarial] section searches for the
worst transmission schedule instead (spo_harness.campaign.adversarial). Run again, it
runs only the runs whose inputs changed. Exit status: 0 done, 1 a certified
run broke its bound, 2 bad input (nothing run), 130 interrupted (every
finished task kept).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pyarrow as pa

from ..atomic import write_bytes_atomic
from ..paths import BUILD, HarnessToolError
from .designs import DEFAULT_CACHE, Variant, prepare
from .file import DESIGN_AXES, Campaign, CampaignError, load_campaign
from .store import ResultStore, check_dir
from .tasks import build_runs, build_tasks

if TYPE_CHECKING:
    from .engine import Engine


@dataclass
class Outcome:
    """What one invocation did."""

    out: Path
    table: pa.Table
    runs: int  # runs of the campaign
    tasks_run: int
    runs_run: int  # runs run now (the others had a stored result)
    wall_s: float
    interrupted: bool = False
    violations: int = 0  # covered runs whose |xi|_E exceeded the bound of eqn: DISS
    ready_s: float = 0.0  # from the start to the cluster up and the designs ready
    run_s: float = 0.0  # running the tasks (streaming included)


def violations(table: pa.Table) -> int:
    """Runs the theorem covers whose largest |xi|_E / DISS bound exceeded 1."""
    if table.num_rows == 0 or "max_ratio_diss" not in table.column_names:
        return 0
    cov = table.column("diss_covered").to_pylist()
    ratio = table.column("max_ratio_diss").to_pylist()
    return sum(1 for c, r in zip(cov, ratio, strict=True) if c and r is not None and r > 1)


def _describe(variants: dict[Any, Variant]) -> list[dict[str, Any]]:
    return [
        {
            "key": v.key,
            "design": v.name,
            "plant": str(v.plant) if v.plant else None,
            "eps": v.cert.eps,
            "method": v.cert.method,  # the issued certificate's (design.json `certificate`)
            "eps_star": v.cert.eps_star,  # the repaired singular-perturbation chain's
            "flow": v.flow,
            "certified": v.cert.certified,
            "verdict": v.cert.verdict(),
            "box": {ch: list(v.cert.box(ch)) for ch in ("slow", "fast")},
            "design_json": str(v.cert.path),
            "binaries": {b: str(p) for b, p in v.binaries.items()},
        }
        for v in variants.values()
    ]


def run_grid(
    campaign: Campaign,
    engine: Engine,
    variants: dict[Any, Variant],
    store: ResultStore,
    columns: list[dict[str, Any]],
    quiet: bool = False,
) -> tuple[int, int]:
    """Run every run of the campaign's axes that has no stored result.

    Puts the columns of every run (campaign order) into `columns` first; returns the
    tasks and the runs run now.
    """
    runs = build_runs(campaign, variants)
    columns += [r.columns() for r in runs]
    stored = store.results()
    tasks = build_tasks([r for r in runs if r.key not in stored], campaign.batch)
    from .engine import stderr_progress

    progress = stderr_progress(campaign.name, sum(t.size for t in tasks), quiet)
    engine.run(tasks, lambda t, rows: store.write(t.key, rows), progress)
    return len(tasks), sum(t.size for t in tasks)


def run_campaign(
    path: Path,
    out: Path | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    cache: Path = DEFAULT_CACHE,
    quiet: bool = False,
    connect_timeout_s: float = 10.0,
) -> Outcome:
    """Run a campaign file: designs, runs on Dask, table, figures and summary.md.

    Parameters
    ----------
    path : Path
        The campaign file.
    out : Path, optional
        Output folder (default ``build/campaigns/<name>``); must not be, or lie
        in, a symbolic link.
    scheduler : str, optional
        Address of a running Dask scheduler; default: a LocalCluster.
    workers : int, optional
        LocalCluster workers (default: one per core).
    cache : Path
        Design and binary cache.
    quiet : bool
        No progress lines.
    connect_timeout_s : float
        How long to wait for the scheduler.

    Returns
    -------
    Outcome
        The table and what was run now.

    Raises
    ------
    HarnessToolError
        Bad input, before any run (CampaignError for the campaign file).
    KeyboardInterrupt
        Ctrl-C or SIGTERM: its argument is the Outcome, after the table of every
        finished run has been written.
    """
    from . import adversarial, report  # matplotlib only where figures are made

    t0 = time.perf_counter()
    campaign = load_campaign(path)
    if campaign.adversarial is not None:
        for a in campaign.axes:
            if a.name not in (*DESIGN_AXES, "build"):
                raise CampaignError(
                    f"campaign {path}: an [adversarial] campaign takes only the axes eps, flow "
                    f"and build (it searches the schedule itself), not {a.name}"
                )
    out = out or BUILD / "campaigns" / campaign.name
    runs: list[dict[str, Any]] = []
    n_run = runs_run = 0
    interrupted = False
    # The output folder and the designs before the cluster: a refusal is reported without
    # waiting for workers to start, and a LocalCluster's workers do not compete with the
    # designs.
    check_dir(out)
    variants = prepare(campaign, cache)
    # Dask is imported only once there is something to run: bad arguments and refused
    # inputs are answered without it.
    from .engine import Engine

    with Engine(scheduler, workers, connect_timeout_s) as engine:
        store = ResultStore(out)
        t_ready = time.perf_counter()
        write_bytes_atomic(
            store.out / "campaign.json",
            (
                json.dumps(
                    {
                        "campaign": str(campaign.path),
                        "name": campaign.name,
                        "designs": _describe(variants),
                    },
                    indent=2,
                )
                + "\n"
            ).encode(),
        )
        try:
            if campaign.adversarial is None:
                n_run, runs_run = run_grid(campaign, engine, variants, store, runs, quiet)
            else:
                n_run, runs_run = adversarial.run_search(
                    campaign, engine, variants, store, runs, quiet
                )
        except KeyboardInterrupt:
            interrupted = True
        t_ran = time.perf_counter()
    table = store.write_table(runs)
    outcome = Outcome(
        store.out,
        table,
        len(runs),
        n_run,
        runs_run,
        time.perf_counter() - t0,
        interrupted,
        violations(table),
        t_ready - t0,
        t_ran - t_ready,
    )
    if interrupted:
        raise KeyboardInterrupt(outcome)
    if campaign.adversarial is not None:
        adversarial.replay_worst(variants, store.out)
    report.write_report(campaign, variants, table, store.out)
    return outcome


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        print(f"spo-campaign: error: {message} (see --help)", file=sys.stderr)
        raise SystemExit(2)


def main(argv: list[str] | None = None) -> int:
    ap = _Parser(
        prog="spo-campaign",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("campaign", type=Path, help="campaign file (TOML)")
    ap.add_argument("--out", type=Path, help="output folder (default: build/campaigns/<name>)")
    ap.add_argument("--scheduler", help="address of a running Dask scheduler (tcp://host:port)")
    ap.add_argument("--workers", type=int, help="LocalCluster workers (default: one per core)")
    ap.add_argument("--cache", type=Path, default=DEFAULT_CACHE, help="design and binary cache")
    ap.add_argument("--quiet", action="store_true", help="no progress lines")
    ap.add_argument(
        "--connect-timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="seconds to wait for the scheduler (default 10)",
    )
    args = ap.parse_args(argv)
    if args.workers is not None and args.workers < 1:
        print("spo-campaign: error: --workers must be >= 1", file=sys.stderr)
        return 2
    if not args.connect_timeout > 0:
        print("spo-campaign: error: --connect-timeout must be > 0", file=sys.stderr)
        return 2
    try:
        o = run_campaign(
            args.campaign,
            args.out,
            args.scheduler,
            args.workers,
            args.cache,
            args.quiet,
            args.connect_timeout,
        )
    except HarnessToolError as e:
        print(f"spo-campaign: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        o = e.args[0] if e.args and isinstance(e.args[0], Outcome) else None
        kept = f"{o.table.num_rows} finished runs kept in {o.out}" if o else "nothing kept"
        print(f"spo-campaign: interrupted: {kept}", file=sys.stderr)
        return 130
    print(
        f"spo-campaign: {o.table.num_rows} runs ({o.runs_run} run now in {o.tasks_run} tasks, "
        f"{o.table.num_rows - o.runs_run} from stored results) in {o.wall_s:.1f} s -> {o.out}"
    )
    if o.violations:
        print(
            f"spo-campaign: {o.violations} runs of a certified design exceeded the bound of "
            "eqn: DISS (see summary.md)",
            file=sys.stderr,
        )
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
