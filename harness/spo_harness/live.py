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
import tomllib
from collections.abc import Sequence
from pathlib import Path

from .tool import tool_main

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
    grace_s: float = 30.0,
) -> dict[str, subprocess.CompletedProcess[str]]:
    """Start monitor, observer and plant; wait for all three; return their results.

    Each role gives up by itself when a peer falls silent (exit status 3);
    should one still run `grace_s` after the run's wall-clock length, it is
    killed and reported with status -9."""
    if "ttl=0" not in url:
        raise ValueError(f"live URL {url} must carry ?ttl=0 so that packets stay on this machine")
    common = ["--scenario", str(scenario), "--case", case, "--url", url, "--speed", str(speed)]
    if duration is not None:
        common += ["--duration", str(duration)]
    folder = out / case

    def start(role: str, *extra: str) -> subprocess.Popen[str]:
        return subprocess.Popen(
            [str(exe), "live", "--role", role, *common, *extra],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )

    procs = {"monitor": start("monitor", "--out", str(folder)), "observer": start("observer")}
    time.sleep(settle_s)
    procs["plant"] = start("plant")
    length_s = (duration if duration is not None else _scenario_duration(scenario)) / speed
    deadline = time.monotonic() + length_s + grace_s
    results = {}
    for name in ("plant", "observer", "monitor"):
        p = procs[name]
        try:
            out_s, err_s = p.communicate(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            out_s, err_s = p.communicate()
            err_s += f"spo_harness.live: the {name} role did not stop in time and was killed\n"
        results[name] = subprocess.CompletedProcess(p.args, p.returncode, out_s, err_s)
    return results


def _scenario_duration(scenario: Path) -> float:
    """The longest run length a scenario file states (the binary validates the rest)."""
    try:
        data = tomllib.loads(scenario.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise ValueError(f"cannot read scenario {scenario}: {e}") from e
    lengths = [data.get("duration_s", 0)]
    lengths += [c.get("duration_s", 0) for c in data.get("cases", []) if isinstance(c, dict)]
    return max(float(x) for x in lengths if isinstance(x, int | float)) or 0.0


def main(argv: Sequence[str] | None = None) -> int:
    return tool_main("spo_harness.live", _main, argv)


def _main(argv: Sequence[str] | None) -> int:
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
    if not args.speed > 0:
        print("spo_harness.live: error: --speed must be > 0", file=sys.stderr)
        return 2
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
            # 3: a role lost a peer; anything else (bad input, killed): 2.
            status = max(status, 3 if r.returncode == 3 else 2)
    # Only where the monitor says it moved its folder into place ("monitor: ... -> DIR",
    # when it ends or loses a peer); after bad input or a kill nothing was written.
    written = [
        line.rsplit(" -> ", 1)[1]
        for line in results["monitor"].stdout.splitlines()
        if line.startswith("monitor: ") and " -> " in line
    ]
    if results["monitor"].returncode in (0, 3) and written:
        print(f"live: run.lcmlog and trace.csv in {written[-1]}")
    return status


if __name__ == "__main__":
    sys.exit(main())
