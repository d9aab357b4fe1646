"""`make -C harness bench`: how much faster than real time the harness runs.

Full-record runs (LCM log and trace.csv of every message and record, one
process per case) and summary runs (`run --summary`, a batch of cases in one
process, as campaigns use it) of the paper and multinode designs, float and
fixed point. The real-time factor is simulated seconds per second of CPU
time of the harness process (user + system, from the kernel's accounting of
the child): what one core delivers, however loaded the machine is; the wall
time is printed beside it. Best of `--repeats`; exits 1 if a case falls
below its target.
"""

from __future__ import annotations

import argparse
import json
import os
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
# Simulated seconds per CPU second. Issue 11: 500x full record and 5000x
# summary on the paper design (float build); the others are floors a little
# below what they measure, so that a slowdown shows (the fixed-point firmware
# and the multinode design, with its 243 us Euler step and six states, cost
# more per simulated second).
TARGETS = {
    ("full", "paper", "f32"): 500.0,
    ("full", "paper", "q"): 400.0,
    ("full", "multinode", "f32"): 100.0,
    ("full", "multinode", "q"): 100.0,
    ("summary", "paper", "f32"): 5000.0,
    ("summary", "paper", "q"): 2500.0,
    ("summary", "multinode", "f32"): 500.0,
    ("summary", "multinode", "q"): 300.0,
}
SUMMARY_BATCH = 20  # cases per summary process (seeds 1..20 of the same case)


def run_measured(cmd: list[str]) -> tuple[float, float, str]:
    """(CPU seconds, wall seconds, stdout) of one harness process."""
    t0 = time.perf_counter()
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(cmd, stdout=out, stderr=err)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        if proc.returncode != 0:
            raise HarnessToolError(f"{Path(cmd[0]).name} failed: {err.read().decode().strip()}")
        return usage.ru_utime + usage.ru_stime, wall, out.read().decode()


def batch_scenario(scenario: Path, case: str, n: int, folder: Path) -> Path:
    """A copy of `scenario` with `n` copies of one case, seeds 1..n."""
    text = scenario.read_text()
    head, _, rest = text.partition("[[cases]]")
    # The demo's baseline names a case the batch renames.
    head = "\n".join(x for x in head.splitlines() if not x.startswith("baseline")) + "\n"
    block = next(b for b in ("[[cases]]" + rest).split("[[cases]]") if f'slug = "{case}"' in b)
    cases = [
        "[[cases]]" + block.replace(f'slug = "{case}"', f'slug = "{case}_{k}"') + f"seed = {k}\n"
        for k in range(1, n + 1)
    ]
    path = folder / f"bench_{scenario.stem}.toml"
    path.write_text(head + "".join(cases))
    return path


def measure(
    exe: Path, scenario: Path, case: str, mode: str, repeats: int
) -> tuple[float, float, int]:
    """Best CPU and wall seconds over `repeats`, and the number of runs each took."""
    best_cpu, best_wall = float("inf"), float("inf")
    with tempfile.TemporaryDirectory(prefix="spoh_bench_") as tmp:
        if mode == "summary":
            path, n = batch_scenario(scenario, case, SUMMARY_BATCH, Path(tmp)), SUMMARY_BATCH
            cmd = [str(exe), "run", "--scenario", str(path), "--summary"]
        else:
            n = 1
            cmd = [str(exe), "run", "--scenario", str(scenario), "--case", case, "--out", tmp]
        for _ in range(repeats):
            cpu, wall, out = run_measured(cmd)
            if mode == "summary":
                lines = [json.loads(x) for x in out.splitlines()]
                if len(lines) != n or any(x["status"] != "ok" for x in lines):
                    raise HarnessToolError(f"{exe.name}: a summary run did not finish ok")
            best_cpu, best_wall = min(best_cpu, cpu), min(best_wall, wall)
    return best_cpu, best_wall, n


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--bin-dir", type=Path, default=BIN_DIR)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    ok = True
    try:
        for mode in ("full", "summary"):
            for design, scenario, case, sim_s in CASES:
                for build in ("f32", "q"):
                    cpu, wall, n = measure(
                        binary(design, build, args.bin_dir),
                        SCENARIOS / f"{scenario}.toml",
                        case,
                        mode,
                        args.repeats,
                    )
                    factor = n * sim_s / cpu
                    target = TARGETS[(mode, design, build)]
                    ok &= factor >= target
                    row = {
                        "bench": f"harness_{mode}",
                        "design": design,
                        "build": build,
                        "case": f"{scenario}/{case}",
                        "runs": n,
                        "simulated_s": n * sim_s,
                        "cpu_s": round(cpu, 4),
                        "wall_s": round(wall, 4),
                        "realtime_factor_per_core": round(factor, 1),
                        "realtime_factor_wall": round(n * sim_s / wall, 1),
                        "target": target,
                    }
                    print(json.dumps(row))
    except HarnessToolError as e:
        print(f"spo_harness.bench: error: {e}", file=sys.stderr)
        return 2
    if not ok:
        print("spo_harness.bench: a case ran below its target", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
