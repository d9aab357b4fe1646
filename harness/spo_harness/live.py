"""`make live`: one live run with the roles as separate processes over LCM UDP multicast.

    python -m spo_harness.live --bin build/harness/bin/spo-harness-paper-f32 \\
        --scenario harness/scenarios/live.toml --case u_ramp --speed 1 --out build/live

The monitor and the observer start first and subscribe; then the plant
process paces the simulated clock to the wall clock (times the speed factor).
Use a URL with ?ttl=0 so that nothing leaves the machine; watch the run with
`make spy` in another terminal.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

DEFAULT_URL = "udpm://239.255.76.67:7667?ttl=0"


def run_live(
    exe: Path,
    scenario: Path,
    case: str,
    url: str,
    speed: float,
    out: Path,
    duration: float | None = None,
    settle_s: float = 0.5,
) -> dict[str, subprocess.CompletedProcess[str]]:
    """Start monitor, observer and plant; wait for all three; return their results."""
    if "ttl=0" not in url:
        raise ValueError(f"live URL {url} must carry ?ttl=0 so that packets stay on this machine")
    common = ["--scenario", str(scenario), "--case", case, "--url", url, "--speed", str(speed)]
    if duration is not None:
        common += ["--duration", str(duration)]
    folder = out / case
    procs = {
        "monitor": subprocess.Popen(
            [str(exe), "live", "--role", "monitor", *common, "--out", str(folder)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        ),
        "observer": subprocess.Popen(
            [str(exe), "live", "--role", "observer", *common],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        ),
    }
    time.sleep(settle_s)
    procs["plant"] = subprocess.Popen(
        [str(exe), "live", "--role", "plant", *common],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    results = {}
    for name in ("plant", "observer", "monitor"):
        p = procs[name]
        out_s, err_s = p.communicate()
        results[name] = subprocess.CompletedProcess(p.args, p.returncode, out_s, err_s)
    return results


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--bin", type=Path, required=True)
    ap.add_argument("--scenario", type=Path, required=True)
    ap.add_argument("--case", required=True)
    ap.add_argument("--url", default=DEFAULT_URL)
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--out", type=Path, default=Path("build/live"))
    args = ap.parse_args(argv)
    if not args.bin.exists():
        print(
            f"spo_harness.live: error: {args.bin} does not exist; run make -C harness all",
            file=sys.stderr,
        )
        return 2
    print(
        f"live: {args.scenario.name} case {args.case} on {args.url}, speed x{args.speed}; "
        "watch with `make spy`"
    )
    try:
        results = run_live(
            args.bin, args.scenario, args.case, args.url, args.speed, args.out, args.duration
        )
    except ValueError as e:
        print(f"spo_harness.live: error: {e}", file=sys.stderr)
        return 2
    status = 0
    for name, r in results.items():
        for line in (r.stdout + r.stderr).strip().splitlines():
            print(f"live {name}: {line}")
        if r.returncode != 0:
            status = 2
    print(f"live: run.lcmlog and trace.csv in {args.out / args.case}")
    return status


if __name__ == "__main__":
    sys.exit(main())
