"""`make -C harness bench`: how much faster than real time deterministic runs are.

Runs each benchmark case a few times with the float and fixed-point builds,
prints the real-time factor (simulated seconds per wall second, best of the
repeats) and exits 1 if a case falls below the target.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .paths import BIN_DIR, SCENARIOS, HarnessToolError, binary

# (design, scenario, case, simulated seconds)
CASES = [
    ("paper", "paper_inputs", "u_t", 40.0),
    ("multinode", "multinode", "round_robin_lossy", 12.0),
]
TARGET_REALTIME_FACTOR = 100.0


def measure(exe: Path, scenario: Path, case: str, repeats: int) -> float:
    """Best wall time of `repeats` runs of one case, seconds."""
    best = float("inf")
    with tempfile.TemporaryDirectory(prefix="spoh_bench_") as tmp:
        for _ in range(repeats):
            t0 = time.perf_counter()
            proc = subprocess.run(
                [str(exe), "run", "--scenario", str(scenario), "--case", case, "--out", tmp],
                capture_output=True,
                text=True,
                check=False,
            )
            wall = time.perf_counter() - t0
            if proc.returncode != 0:
                raise HarnessToolError(f"{exe.name} failed: {proc.stderr.strip()}")
            best = min(best, wall)
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--bin-dir", type=Path, default=BIN_DIR)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    ok = True
    try:
        for design, scenario, case, sim_s in CASES:
            for build in ("f32", "q"):
                wall = measure(
                    binary(design, build, args.bin_dir),
                    SCENARIOS / f"{scenario}.toml",
                    case,
                    args.repeats,
                )
                factor = sim_s / wall
                ok &= factor >= TARGET_REALTIME_FACTOR
                row = {
                    "bench": "harness_deterministic",
                    "design": design,
                    "build": build,
                    "case": f"{scenario}/{case}",
                    "simulated_s": sim_s,
                    "wall_s": round(wall, 4),
                    "realtime_factor": round(factor, 1),
                    "target": TARGET_REALTIME_FACTOR,
                }
                print(json.dumps(row))
    except HarnessToolError as e:
        print(f"spo_harness.bench: error: {e}", file=sys.stderr)
        return 2
    if not ok:
        print(
            f"spo_harness.bench: a case ran below {TARGET_REALTIME_FACTOR}x real time",
            file=sys.stderr,
        )
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
