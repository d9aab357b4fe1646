"""`make soak`: 24 h of simulated time on the paper and multinode designs.

    python -m spo_harness.soak --bin-dir build/harness/bin --out build/soak [--duration S]

Runs harness/scenarios/soak.toml (paper design) and soak_multinode.toml
(multinode design) in the decimated record mode, float and fixed point, with
the firmware's 32-bit microsecond timer started 10 s before it wraps
(`--t0-us`), so 24 h cross 21 wraps. Each float run has a twin started at
t0 = 0, whose wraps fall at other simulated instants: the two must give
identical windows (every column but the timer's own) and identical figures,
which shows that a wrap changes nothing, neither the ultimate bound nor the
DISS check. It also checks that every wrap happened, that the counters only
grow and none saturated, and it reports, per job and to `OUT/soak.json`:
wall and CPU time, peak resident memory, file sizes, and per hour the
largest |xi|_E, the largest ratio to the bound of eqn: DISS and whether the
bound held. Exit status 1 if a check fails, 2 for bad input.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from .atomic import write_text_atomic
from .paths import BIN_DIR, SCENARIOS, HarnessToolError, binary
from .tool import tool_main

WRAP_US = 2**32
T0_US = WRAP_US - 10_000_000  # 10 s before the first wrap
DAY_S = 86400.0
# Columns of windows.csv that depend on the timer's start, not on the run.
TIMER_COLUMNS = ("fw_tick", "fw_wraps")
# Firmware counters saturate at 2^32 - 1 (docs/firmware.md); reaching it would hide counts.
FW_COUNTERS = (
    "accepted",
    "rejected_nonfinite",
    "rejected_stale",
    "queue_overflows",
    "saturations",
    "rejected_range",
    "divergences",
)
FW_SATURATED = 2**32 - 1


@dataclass(frozen=True)
class Job:
    design: str
    scenario: str
    build: str
    twin: bool  # also run from t0 = 0 and compare

    @property
    def name(self) -> str:
        return f"{self.design}-{self.build}"


JOBS = (
    Job("paper", "soak", "f32", True),
    Job("paper", "soak", "q", False),
    Job("multinode", "soak_multinode", "f32", True),
    Job("multinode", "soak_multinode", "q", False),
)


def expected_wraps(t0_us: int, duration_s: float) -> int:
    """Wraps of the 32-bit tick (t0 + t) mod 2^32 for t in [0, duration]."""
    return (t0_us + round(duration_s * 1e6)) // WRAP_US - t0_us // WRAP_US


def run_harness(cmd: list[str]) -> dict[str, float]:
    """Wall and CPU seconds of one harness run."""
    t0 = time.perf_counter()
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        if os.waitstatus_to_exitcode(status) != 0:
            err.seek(0)
            raise HarnessToolError(f"{' '.join(cmd[:2])} failed: {err.read().decode().strip()}")
    return {"wall_s": round(wall, 3), "cpu_s": round(usage.ru_utime + usage.ru_stime, 3)}


def read_windows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def per_hour(rows: list[dict[str, str]]) -> list[dict[str, object]]:
    """Largest |xi|_E and ratio to the DISS bound, and whether it held, per hour."""
    hours: dict[int, dict[str, object]] = {}
    for r in rows:
        h = int(float(r["t_start"]) // 3600)
        e = hours.setdefault(h, {"hour": h, "xi_max": 0.0, "ratio_max": 0.0, "bound_held": True})
        e["xi_max"] = max(float(e["xi_max"]), float(r["xi_max"]))  # type: ignore[arg-type]
        e["ratio_max"] = max(float(e["ratio_max"]), float(r["ratio_max"]))  # type: ignore[arg-type]
        e["bound_held"] = bool(e["bound_held"]) and r["bound_held"] == "1"
    return [hours[h] for h in sorted(hours)]


def around_wraps(rows: list[dict[str, str]], t0_us: int) -> list[dict[str, object]]:
    """For each wrap: |xi|_E and the DISS check in the window that holds it
    and in the windows just before and just after (None at the run's ends)."""

    def figures(k: int) -> dict[str, object] | None:
        if not 0 <= k < len(rows):
            return None
        r = rows[k]
        return {"window": k, "xi_max": float(r["xi_max"]), "ratio_max": float(r["ratio_max"]),
                "bound_held": r["bound_held"] == "1"}  # fmt: skip

    out = []
    previous = 0  # no wrap before the run
    for k, r in enumerate(rows):
        for wrap in range(previous + 1, int(r["fw_wraps"]) + 1):
            out.append({
                "wrap": wrap, "at_s": round((WRAP_US * wrap - t0_us % WRAP_US) * 1e-6, 6),
                "before": figures(k - 1), "holding": figures(k), "after": figures(k + 1),
            })  # fmt: skip
        previous = int(r["fw_wraps"])
    return out


def check_counters(rows: list[dict[str, str]]) -> list[str]:
    """Counters only grow and no firmware counter saturated."""
    problems = []
    cols = [c for c in rows[0] if c.startswith(("sent_", "delivered_")) or c in FW_COUNTERS]
    for c in cols:
        v = [int(r[c]) for r in rows]
        if any(b < a for a, b in itertools.pairwise(v)):
            problems.append(f"counter {c} decreased")
        if c in FW_COUNTERS and v[-1] >= FW_SATURATED:
            problems.append(f"firmware counter {c} saturated")
    return problems


def soak_job(job: Job, exe: Path, out: Path, duration: float) -> dict[str, object]:
    scenario = SCENARIOS / f"{job.scenario}.toml"
    folder = out / job.name
    base = [str(exe), "run", "--scenario", str(scenario), "--duration", repr(duration)]
    measured = run_harness([*base, "--t0-us", str(T0_US), "--out", str(folder)])
    run = folder / "day"
    rows = read_windows(run / "windows.csv")
    meta = json.loads((run / "run.json").read_text())
    fig = meta["figures"]
    problems = check_counters(rows)
    wraps = expected_wraps(T0_US, duration)
    if fig["fw_wraps"] != wraps:
        problems.append(f"{fig['fw_wraps']} timer wraps, expected {wraps}")
    if fig["status"] != "ok":
        problems.append(f"status: {fig['status']}")
    # The harness's own high-water mark (the kernel's figure for a child also
    # counts the forked parent's pages before exec).
    measured["peak_rss_kib"] = meta["peak_rss_kib"]
    result: dict[str, object] = {
        "job": job.name, "design": job.design, "build": job.build, "scenario": str(scenario.name),
        "simulated_s": duration, "t0_us": T0_US, "timer_wraps": fig["fw_wraps"], **measured,
        "files": {p.name: p.stat().st_size for p in sorted(run.iterdir())},
        "windows": len(rows), "ub_last_fifth": fig["ub_last_fifth"], "max_xi": fig["max_xi"],
        "max_ratio_diss": fig["max_ratio_diss"], "diss_covered": fig["diss_covered"],
        "packets": fig["packets"], "lost": fig["lost"], "accepted": fig["accepted"],
        "mati_flag_time_s": fig["mati_flag_time_s"],
        "per_hour": per_hour(rows), "around_wraps": around_wraps(rows, T0_US),
    }  # fmt: skip
    if job.twin:
        twin = out / f"{job.name}-t0"
        result["twin_t0_0"] = run_harness([*base, "--t0-us", "0", "--out", str(twin)])
        other = read_windows(twin / "day" / "windows.csv")
        strip = [{k: v for k, v in r.items() if k not in TIMER_COLUMNS} for r in rows]
        strip_other = [{k: v for k, v in r.items() if k not in TIMER_COLUMNS} for r in other]
        if strip != strip_other:
            problems.append("the run from t0 = 0 gives other windows: a timer wrap changed the run")
        f2 = json.loads((twin / "day" / "run.json").read_text())["figures"]
        drop = {"t0_us", "fw_wraps", "wall_s", "cpu_s"}
        if {k: v for k, v in fig.items() if k not in drop} != {
            k: v for k, v in f2.items() if k not in drop
        }:
            problems.append("the run from t0 = 0 gives other figures")
        result["identical_to_t0_0"] = strip == strip_other
    result["problems"] = problems
    return result


def main(argv: Sequence[str] | None = None) -> int:
    return tool_main("spo_harness.soak", _main, argv)


def _main(argv: Sequence[str] | None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--bin-dir", type=Path, default=BIN_DIR)
    ap.add_argument("--out", type=Path, default=Path("build/soak"))
    ap.add_argument(
        "--duration", type=float, default=DAY_S, help="simulated seconds (default 24 h)"
    )
    ap.add_argument(
        "--jobs", default=",".join(j.name for j in JOBS),
        help="comma-separated design-build jobs (default: all)",
    )  # fmt: skip
    args = ap.parse_args(argv)
    try:
        wanted = args.jobs.split(",")
        jobs = [j for j in JOBS if j.name in wanted]
        unknown = set(wanted) - {j.name for j in JOBS}
        if unknown or not jobs:
            raise HarnessToolError(
                f"--jobs: unknown {sorted(unknown)}; jobs are {[j.name for j in JOBS]}"
            )
        if not 0 < args.duration <= 1e9:
            raise HarnessToolError("--duration must be in (0, 1e9] s")
        args.out.mkdir(parents=True, exist_ok=True)
        results = []
        for job in jobs:
            r = soak_job(job, binary(job.design, job.build, args.bin_dir), args.out, args.duration)
            results.append(r)
            print(
                f"soak: {r['job']}: {r['simulated_s']:.0f} s simulated, {r['timer_wraps']} wraps, "
                f"{r['wall_s']} s wall, {r['cpu_s']} s CPU, peak RSS {r['peak_rss_kib']} KiB, "
                f"files {r['files']}, ub (last fifth) {r['ub_last_fifth']:.4g}, "
                f"max |xi|/DISS {r['max_ratio_diss']}"
                + (f", identical from t0 = 0: {r['identical_to_t0_0']}" if "twin_t0_0" in r else "")
            )
            for h in r["per_hour"]:  # type: ignore[attr-defined]
                print(
                    f"soak: {r['job']}: hour {h['hour']:2d}: max |xi|_E {h['xi_max']:.4g}, "
                    f"max |xi|/bound {h['ratio_max']:.3g}, bound held {h['bound_held']}"
                )
            for w in r["around_wraps"]:  # type: ignore[attr-defined]
                parts = [
                    f"{where} {f['xi_max']:.4g} (bound held {f['bound_held']})"
                    for where, f in (("before", w["before"]), ("holding", w["holding"]),
                                     ("after", w["after"]))
                    if f is not None
                ]  # fmt: skip
                print(
                    f"soak: {r['job']}: wrap {w['wrap']} at {w['at_s']} s: max |xi|_E "
                    + ", ".join(parts)
                )
            for p in r["problems"]:  # type: ignore[attr-defined]
                print(f"soak: {r['job']}: FAILED: {p}", file=sys.stderr)
        report = args.out / "soak.json"
        write_text_atomic(report, json.dumps(results, indent=2) + "\n")
        print(f"soak: report {report}")
    except (HarnessToolError, OSError) as e:
        print(f"spo_harness.soak: error: {e}", file=sys.stderr)
        return 2
    return 1 if any(r["problems"] for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
