"""Accuracy and cost of the two flows against epsilon (issue "Exact flow between receptions").

Usage: bench_flows.py OUTDIR M4F_ELF M0P_ELF

For the paper's plant and gains (host_design/examples/paper.toml) at epsilon in
{0.1, 0.016, 1e-3, 1e-4}, both flows and both numeric builds:

* workload: the paper's scenario (i) with u_s = 100 (the large operating point,
  where the Euler error is largest), no noise, x_p(0) = (0.1, 0.1), z_p(0) =
  (-0.2, -0.2); the fast node every tau_mati_f = eps T* (T* = 0.4523, the paper
  design's), slow and input nodes every 0.15 s; spo_advance at every packet and
  at a 1 kHz main-loop tick; 2 s.
* accuracy: the real library (built for the host, both backends: the Cortex-M
  assembly loops give the same bits, `make -C firmware cross-check-asm`) runs the
  configuration host_design generates; its estimate at every tick is compared with
  the exact continuous-time observer of the same packets (matrix exponentials,
  here): max |error| / max |state|. Euler: the largest integer step (us) within
  1e-4 (searched); exact: the tool's default step (accuracy does not depend on it).
* cost: instructions per second of real time on the Cortex-M4F (float32) and
  Cortex-M0+ (fixed point) builds: the workload's counts of receptions, jumps,
  advances, full steps and remainder pieces times the instructions of each,
  measured in unicorn on the benchmark images (bench_unicorn.py); the model is
  checked against a direct count of a 0.2 s run.
* flash and RAM of the tables (design.json 'flow'), sizeof(spo_observer_t).

Prints a table, writes OUTDIR/flows.json and OUTDIR/flows.png (instructions/s vs
epsilon). A benchmark, not a test: it fails only when a build or run fails.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tempfile
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from bench_unicorn import Costs, Machine, measure
from gen_bench_config import sources
from scipy.linalg import expm

from host_design.outputs.codegen import config_arrays, exact_step_us, firmware_flow
from host_design.plant.plant import FIRMWARE, Plant, parse_plant

ROOT = Path(__file__).resolve().parents[2]
FW = ROOT / "firmware"
EPSILONS = (0.1, 0.016, 1e-3, 1e-4)
T_STAR = 0.4523  # the paper design's T* (host_design/examples/paper.toml)
DURATION_US = 2_000_000
TICK_US = 1000
TOL = 1e-4
U = 100.0
WARN = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror"]


def plant_at(eps: float, flow: str) -> Plant:
    doc = tomllib.loads((ROOT / "host_design" / "examples" / "paper.toml").read_text())
    doc["epsilon"] = eps
    doc["firmware"] = {"flow": flow}
    return parse_plant(doc)


# ------------------------------------------------------------------ workload


WORKLOADS = {
    "paper timing": lambda eps: max(1, round(eps * T_STAR * 1e6)),  # fast every eps T*
    "fast node at 1 kHz": lambda eps: 1000,  # a sensor rate that does not scale with eps
}


def workload(eps: float, fast: int) -> list[tuple[int, int, int]]:
    """Events (t_us, kind, node): kind 0 packet of node, 1 tick (record); the fast node
    every `fast` us, slow and input every 0.15 s, ticks every 1 ms."""
    ev: dict[int, tuple[int, int]] = {}
    for node, first, period in ((0, 2100, 150_000), (2, 4300, 150_000), (1, 500, fast)):
        t = first
        while t < DURATION_US:
            while t in ev:  # slow and fast never at the same instant
                t += 1
            ev[t] = (0, node)
            t += period
    for t in range(TICK_US, DURATION_US + 1, TICK_US):
        if t not in ev:
            ev[t] = (1, -1)
    return [(t, k, n) for t, (k, n) in sorted(ev.items())]


class Flow:
    """Exact flow of w' = A w + b (b constant) with cached e^{A h}."""

    def __init__(self, a: np.ndarray) -> None:
        self.a = a
        self.cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def __call__(self, w: np.ndarray, b: np.ndarray, dt_us: int) -> np.ndarray:
        pg = self.cache.get(dt_us)
        if pg is None:
            n = self.a.shape[0]
            aug = np.zeros((2 * n, 2 * n))
            aug[:n, :n] = self.a
            aug[:n, n:] = np.eye(n)
            e = expm(aug * (dt_us * 1e-6))
            pg = self.cache.setdefault(dt_us, (e[:n, :n], e[:n, n:]))
        return pg[0] @ w + pg[1] @ b


def simulate(plant: Plant, events: list[tuple[int, int, int]]) -> tuple[list[str], np.ndarray]:
    """The workload file for the driver and the exact observer at the ticks."""
    m, e = plant.mats, plant.epsilon
    g = plant.gains.evaluate({})
    a = np.block([[m["A11"], m["A12"]], [m["A21"] / e, m["A22"] / e]])
    b = np.vstack([m["B1"], m["B2"] / e])[:, 0] * U
    ls = np.vstack([g["L1s"], g["L2s"] / e])[:, 0]
    lf = np.vstack([g["L1f"], g["L2f"] / e])[:, 0]
    cs = np.concatenate([m["C1s"][0], np.zeros(2)])
    cf = np.concatenate([m["C2s"][0], m["C2f"][0]])
    flow = Flow(a)
    wp = np.array([0.1, 0.1, -0.2, -0.2])
    wo = np.zeros(4)
    ys = yos = yf = yof = uh = 0.0
    lines, rec = [], []
    t_now = 0
    for t, kind, node in events:
        dt = t - t_now
        if dt:
            wp = flow(wp, b, dt)
            wo = flow(wo, uh / U * b + ls * (ys - yos) + lf * (yf - yof), dt)
            t_now = t
        if kind == 0:
            if node == 0:
                ys, yos = float(cs @ wp), float(cs @ wo)
                val = ys
            elif node == 1:
                yf, yof = float(cf @ wp), float(cf @ wo)
                val = yf
            else:
                uh = U
                val = U
            lines.append(f"p {t} {node} {val!r}")
        else:
            lines.append(f"r {t}")
            rec.append(wo.copy())
    return lines, np.array(rec)


# ------------------------------------------------------------------ firmware


def build_driver(plant: Plant, step_us: int, fixed: bool, tmp: Path) -> Path:
    tmp.mkdir(parents=True, exist_ok=True)
    header, source = sources(plant, "spo_design", step_us, plant.epsilon * T_STAR * 0.5)
    (tmp / "spo_design.h").write_text(header)
    (tmp / "spo_design.c").write_text(source)
    exe = tmp / ("drv_q" if fixed else "drv_f")
    cmd = ["gcc", *WARN, *(["-DSPO_FIXED=1"] if fixed else []), f"-I{FW / 'include'}",
           f"-I{tmp}", str(FW / "src" / "spo.c"), str(tmp / "spo_design.c"),
           str(FW / "bench" / "flow_driver.c"), "-o", str(exe)]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return exe


def run_error(exe: Path, wl: Path, ref: np.ndarray, step: int | None) -> float:
    args = [str(exe), str(wl)] + ([str(step)] if step is not None else [])
    r = subprocess.run(args, capture_output=True, text=True, check=False)
    if r.returncode != 0:
        return math.inf  # diverged (unstable step) or refused
    got = np.loadtxt(r.stdout.splitlines())[:, 1:]
    return float(np.max(np.abs(got - ref)) / np.max(np.abs(ref)))


def euler_stable_us(plant: Plant) -> int:
    m, e = plant.mats, plant.epsilon
    a = np.block([[m["A11"], m["A12"]], [m["A21"] / e, m["A22"] / e]])
    mus = [mu for mu in np.linalg.eigvals(a) if mu.real < 0]
    return int(min(-2 * mu.real / abs(mu) ** 2 for mu in mus) * 1e6)


def largest_euler_step(exe: Path, wl: Path, ref: np.ndarray, stable: int) -> tuple[int, float]:
    """Largest integer step within TOL (0 if even 1 us fails) and its error."""
    hi, lo, err_lo = max(1, stable), 0, math.inf
    h = hi
    while h >= 1:  # coarse: shrink by 0.7 until one passes
        err = run_error(exe, wl, ref, h)
        if err <= TOL:
            lo, err_lo = h, err
            break
        hi = h
        h = int(h * 0.7) if h > 1 else 0
    if lo == 0:
        return 0, run_error(exe, wl, ref, 1)
    while hi - lo > max(1, lo // 50):  # refine to 2 %
        mid = (lo + hi) // 2
        err = run_error(exe, wl, ref, mid)
        if err <= TOL:
            lo, err_lo = mid, err
        else:
            hi = mid
    return lo, err_lo


# ------------------------------------------------------------------ cost


def counts(events: list[tuple[int, int, int]], flow: str, step: int) -> dict[str, int]:
    """Calls and flow operations of the workload, as spo_advance performs them: per
    advance, one flow of the interval (the packet is stamped at the advance's
    target): full steps, then the Euler remainder or one piece per set bit."""
    c = {"receive": 0, "jump": 0, "advance": 0, "steps": 0, "pieces": 0, "flows_full": 0,
         "flows_part": 0}  # fmt: skip
    t_now = 0
    for t, kind, _node in events:
        dt = t - t_now
        t_now = t
        full, rem = divmod(dt, step)
        c["steps"] += full
        c["flows_full"] += full > 0
        if rem:
            c["flows_part"] += 1
            c["pieces"] += bin(rem).count("1") if flow == "exact" else 1
        c["advance"] += 1
        if kind == 0:
            c["receive"] += 1
            c["jump"] += 1
    return c


def flow_per_second(c: dict[str, int], k: Costs) -> float:
    """Instructions of the flows alone (steps and pieces, with their setup)."""
    piece = max(k.piece, 0.0)
    total = (c["flows_full"] * (k.first_step - k.step) + c["steps"] * k.step
             + c["flows_part"] * (k.first_piece - piece) + c["pieces"] * piece)  # fmt: skip
    return total / (DURATION_US * 1e-6)


def per_second(c: dict[str, int], k: Costs) -> float:
    """Instructions of everything the workload calls: receptions, jumps, advances, flows."""
    calls = c["receive"] * k.receive + c["jump"] * k.jump + c["advance"] * k.advance0
    return calls / (DURATION_US * 1e-6) + flow_per_second(c, k)


def direct_count(elf: str, index: int, events: list[tuple[int, int, int]], t_end: int) -> float:
    """Instructions of spo_receive + spo_advance over [0, t_end), run in unicorn."""
    m = Machine(elf)
    assert m.call("bench_init", index).status == 0
    total = 0
    for t, kind, node in events:
        if t >= t_end:
            break
        if kind == 0:
            m.call("bench_values", 102400 if node == 2 else 256, 0)
            total += m.call("bench_receive", node, t, 1).instructions
        total += m.call("bench_advance", t).instructions
    return total / (t_end * 1e-6)


def cheapest(events: list[tuple[int, int, int]], costs: dict[Any, Costs]) -> int:
    """The exact flow's step with the fewest M4F instructions for these events: powers
    of two, and multiples of 50 us up to 2 ms (an application's tick)."""
    k = costs[("float32", "exact")]
    cands = sorted({2**j for j in range(20)} | {50 * j for j in range(1, 41)})
    return min(cands, key=lambda h: per_second(counts(events, "exact", h), k))


@dataclass
class Row:
    workload: str
    eps: float
    flow: str
    build: str
    step_us: int
    rel_error: float
    instr_per_s: float  # everything the workload calls
    flow_instr_per_s: float  # the flows alone
    steps_per_s: float
    table_bytes: int


def main(argv: list[str]) -> int:
    if len(argv) != 3:
        sys.stderr.write("usage: bench_flows.py OUTDIR M4F_ELF M0P_ELF\n")
        return 2
    out, m4f, m0p = Path(argv[0]), argv[1], argv[2]
    out.mkdir(parents=True, exist_ok=True)
    costs = {
        ("float32", "euler"): measure(m4f, 0, 1, 500),
        ("float32", "exact"): measure(m4f, 1, 1, 2048),
        ("fixed", "euler"): measure(m0p, 0, 1, 500),
        ("fixed", "exact"): measure(m0p, 1, 1, 2048),
    }
    rows: list[Row] = []
    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        for wname, fast_of, eps in ((w, f, e) for w, f in WORKLOADS.items() for e in EPSILONS):
            events = workload(eps, fast_of(eps))
            for flow in ("euler", "exact"):
                plant = plant_at(eps, flow)
                lines, ref = simulate(plant, events)
                wl = tmp / f"wl_{eps:g}_{fast_of(eps)}.txt"
                wl.write_text("\n".join(lines) + "\n")
                if flow == "euler":
                    steps = {"euler": max(1, min(euler_stable_us(plant), FIRMWARE.max_step_us))}
                else:
                    # the tool's default, and the step the cost model finds cheapest for
                    # this workload (accuracy does not depend on the step)
                    default = exact_step_us(plant, eps * T_STAR * 0.5) or 1
                    steps = {"exact": default, "exact (cheapest step)": cheapest(events, costs)}
                for label, step0 in steps.items():
                    for build, fixed in (("float32", False), ("fixed", True)):
                        exe = build_driver(plant, step0, fixed, tmp / f"{eps:g}_{step0}_{build}")
                        if flow == "euler":
                            step, err = largest_euler_step(exe, wl, ref, step0)
                        else:
                            step, err = step0, run_error(exe, wl, ref, None)
                        tb = 0
                        if flow == "exact":
                            arrays = config_arrays(plant, plant.gains.evaluate({}))
                            fl = firmware_flow(plant, arrays, step)
                            tb = fl.table_bytes if build == "float32" else fl.table_bytes_fixed
                        c = counts(events, flow, max(step, 1))
                        k = costs[(build, flow)]
                        ips = per_second(c, k) if step else math.inf
                        fps = flow_per_second(c, k) if step else math.inf
                        rows.append(Row(wname, eps, label, build, step, err, ips, fps,
                                        c["steps"] / (DURATION_US * 1e-6), tb))  # fmt: skip
    # the cost model against a direct count (0.2 s of the epsilon = 0.016 workload,
    # benchmark images: Euler 500 us, exact 2048 us)
    ev = workload(0.016, WORKLOADS["paper timing"](0.016))
    checks = []
    for build, elf in (("float32", m4f), ("fixed", m0p)):
        for index, flow, step in ((0, "euler", 500), (1, "exact", 2048)):
            c = counts([e for e in ev if e[0] < 200_000], flow, step)
            model = per_second(c, costs[(build, flow)]) * DURATION_US / 200_000
            direct = direct_count(elf, index, ev, 200_000)
            checks.append((build, flow, model, direct))
    report(rows, costs, checks, out)
    return 0


def report(rows: list[Row], costs: dict[Any, Costs], checks: list[Any], out: Path) -> None:
    print("Flows against epsilon: paper plant and gains, scenario (i) u_s = 100, 2 s, slow and "
          "input nodes every 0.15 s, advance at every packet and every 1 ms")  # fmt: skip
    for wname in WORKLOADS:
        print(f"\n{wname}:" + (f" fast node every eps*{T_STAR} s" if wname == "paper timing"
                                else ""))  # fmt: skip
        print("| eps | flow | build | step (us) | max rel. error | full steps/s | flow instr/s | "
              "all instr/s | table flash (B) |")  # fmt: skip
        print("|---|---|---|---|---|---|---|---|---|")
        table(r for r in rows if r.workload == wname)
    print()
    print("Euler: the largest integer step within 1e-4 of the exact observer (searched to 2 %);")
    print("exact: the default step (largest power of two <= tau_miati_f), whatever its accuracy.")
    print("Cost model (instructions per call, unicorn, -O2) against a direct count, 0.2 s at "
          "eps = 0.016:")  # fmt: skip
    for build, flow, model, direct in checks:
        print(f"  {build:7} {flow:5}: model {model / 1e6:.4g} M/s, counted {direct / 1e6:.4g} M/s "
              f"({100 * (model - direct) / direct:+.1f} %)")  # fmt: skip
    doc = {
        "rows": [asdict(r) for r in rows],
        "costs": {f"{b}/{f}": asdict(k) for (b, f), k in costs.items()},
        "model_check": [{"build": b, "flow": f, "model": m, "counted": d} for b, f, m, d in checks],
    }
    for r in doc["rows"]:
        for k in ("instr_per_s", "flow_instr_per_s"):
            if not math.isfinite(r[k]):
                r[k] = None
    (out / "flows.json").write_text(json.dumps(doc, indent=2) + "\n")
    plot(rows, out / "flows.png")
    print(f"wrote {out / 'flows.json'} and {out / 'flows.png'}")


def table(rows: Any) -> None:
    for r in rows:
        step = f"{r.step_us}" if r.step_us else "none (1 us fails)"
        ips = f"{r.instr_per_s / 1e6:.3g} M" if math.isfinite(r.instr_per_s) else "—"
        fps = f"{r.flow_instr_per_s / 1e6:.3g} M" if math.isfinite(r.flow_instr_per_s) else "—"
        print(f"| {r.eps:g} | {r.flow} | {'M4F ' if r.build == 'float32' else 'M0+ '}{r.build} "
              f"| {step} | {r.rel_error:.2e} | {r.steps_per_s:.4g} | {fps} | {ips} "
              f"| {r.table_bytes} |")  # fmt: skip


def plot(rows: list[Row], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8), sharey=True)
    for ax, wname in zip(axes, WORKLOADS, strict=True):
        for build, mark in (("float32", "o"), ("fixed", "s")):
            for flow, style in (("euler", "--"), ("exact", "-"), ("exact (cheapest step)", ":")):
                pts = [(r.eps, r.instr_per_s) for r in rows if r.build == build
                       and r.flow == flow and r.workload == wname
                       and math.isfinite(r.instr_per_s)]  # fmt: skip
                if pts:
                    xs, ys = zip(*pts, strict=True)
                    cpu = "M4F float32" if build == "float32" else "M0+ fixed"
                    ax.loglog(xs, ys, style, marker=mark, label=f"{cpu}, {flow}")
        ax.invert_xaxis()
        ax.set_xlabel("epsilon")
        ax.set_title(f"{wname} (Euler at its largest step within 1e-4)", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("instructions per second of real time")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
