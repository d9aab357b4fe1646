"""`make bench`: a 1000-run campaign of 40 s paper runs in summary mode, and 1 -> 2 worker scaling.

Runs the campaign (paper design, scenario (i) u_s = t, uniform random timing,
seeds 1..1000) from scratch on a LocalCluster of 2 workers and measures the
wall time of the whole `run_campaign` call: Dask start-up, tasks, the table,
the figures and summary.md. Then the same with 1 worker, and reports the
speed-up of the run phase (tasks only; start-up does not scale with workers)
and of the whole call. Prints one JSON line per measurement with the load
average before and after (the machine may be shared), then a verdict line
against the targets (whole campaign <= 30 s, run-phase speed-up >= 1.7); it
exits 0 either way, like every benchmark, and 2 only if the campaign itself
fails. `cpu_share` (the
harness processes' CPU time over the workers' wall time) tells a loaded machine
from a slow campaign: on an idle machine it is near 1.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from ..paths import SCENARIOS, HarnessToolError
from .cli import run_campaign

TARGET_WALL_S = 30.0
TARGET_SPEEDUP = 1.7

CAMPAIGN = """\
name = "bench_paper_1000"
title = "bench: paper scenario (i), u_s = t, uniform timing, 1000 seeds"
design = "paper"
batch = {batch}

[scenario]
file = "{scenario}"
cases = ["u_t"]
set = {{ network = {{ timing = "uniform" }} }}

[axes]
seed = {{ first = 1, count = {runs} }}
"""


def measure(path: Path, workers: int, tmp: Path) -> dict[str, float]:
    out = tmp / f"out_{workers}"
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    o = run_campaign(path, out, workers=workers, quiet=True, cache=tmp / "cache")
    wall = time.perf_counter() - t0
    ok = sum(1 for s in o.table.column("status").to_pylist() if s == "ok")
    if ok != o.table.num_rows:
        raise HarnessToolError(f"bench campaign: {o.table.num_rows - ok} runs failed")
    harness_cpu = sum(o.table.column("cpu_s").to_pylist())
    return {
        "workers": workers,
        "runs": o.table.num_rows,
        "wall_s": round(wall, 3),
        "startup_s": round(o.ready_s, 3),
        "run_s": round(o.run_s, 3),
        "runs_per_s": round(o.table.num_rows / o.run_s, 1),
        # CPU seconds the harness processes used, and the share of the workers' wall time
        # they got: well below 1 means other processes took the cores.
        "harness_cpu_s": round(harness_cpu, 3),
        "cpu_share": round(harness_cpu / (o.run_s * workers), 3),
        "load_before": round(load0, 2),
        "load_after": round(os.getloadavg()[0], 2),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--batch", type=int, default=25)
    args = ap.parse_args(argv)
    try:
        with tempfile.TemporaryDirectory(prefix="spo_campaign_bench_") as tmp:
            path = Path(tmp) / "bench.toml"
            path.write_text(
                CAMPAIGN.format(
                    batch=args.batch, runs=args.runs, scenario=SCENARIOS / "paper_inputs.toml"
                )
            )
            two = measure(path, 2, Path(tmp))
            one = measure(path, 1, Path(tmp))
    except HarnessToolError as e:
        print(f"spo_harness.campaign.bench: error: {e}", file=sys.stderr)
        return 2
    speedup_run = one["run_s"] / two["run_s"]
    speedup_wall = one["wall_s"] / two["wall_s"]
    for row in (two, one):
        print(json.dumps({"bench": "campaign", "case": "paper_inputs/u_t 40 s", **row}))
    print(
        json.dumps(
            {
                "bench": "campaign_scaling",
                "speedup_run_phase": round(speedup_run, 2),
                "speedup_whole": round(speedup_wall, 2),
                "target_speedup": TARGET_SPEEDUP,
                "wall_s_2_workers": two["wall_s"],
                "target_wall_s": TARGET_WALL_S,
                "cores": os.cpu_count(),
            }
        )
    )
    # A benchmark reports its verdict and does not fail: on a shared machine the scaling figure
    # depends on what else runs, and `make bench` must print every benchmark's figures.
    wall_ok = two["wall_s"] <= TARGET_WALL_S
    scale_ok = speedup_run >= TARGET_SPEEDUP
    print(
        f"campaign: {two['runs']} runs in {two['wall_s']:.1f} s with 2 workers, target <= "
        f"{TARGET_WALL_S:g} s: {'met' if wall_ok else 'MISSED'}; 1 -> 2 workers "
        f"{speedup_run:.2f}x, target >= {TARGET_SPEEDUP:g}x: {'met' if scale_ok else 'MISSED'}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
