#!/usr/bin/env python3
"""Sizes and the static stack bound of a processor-in-the-loop image (firmware/targets).

    pil_stack.py --elf pil.elf --objdump arm-none-eabi-objdump --size arm-none-eabi-size \\
                 --machine mps2-an386 --su DIR... --out stack.json
    pil_stack.py --table stack.json...

Frames come from GCC's -fstack-usage (.su files of the application, the design configuration
and the library, the latter compiled a second time with the cross build's flags plus
-fstack-usage and checked to be the linked code). The call graph comes from the image's
disassembly, so that it includes the calls the compiler adds itself (libgcc's __aeabi_*,
memcpy); the frames of functions without a .su (newlib, libgcc) are read from their prologue
(push, vpush, sub sp). The bound of a context is its deepest call chain; the image's bound
adds one exception frame per preemption level of the priorities set in tgt_main.c.

Standard library only.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import re
import subprocess
import sys

# Preemption levels of tgt_main.c, lowest first: the main loop, then SysTick, timer 1 and the
# dual timer (one priority, so they do not preempt each other), the UART receive ISR, timer 0.
LEVELS = [
    ["main"],
    ["SysTick_Handler", "TIMER1_Handler", "DUALTIMER_Handler"],
    ["UART0RX_Handler"],
    ["TIMER0_Handler"],
]
# Bytes an exception entry pushes: 8 words, or 26 with the FP context (Cortex-M4F, lazy
# stacking reserves the space), plus up to 4 bytes to align the stack to 8.
EXC_FRAME = {"mps2-an386": 104 + 4, "mps2-an385": 32 + 4}

FUNC_RE = re.compile(r"^([0-9a-f]+) <([^>]+)>:$")
CALL_RE = re.compile(r"\t(bl|blx|b|b\.w|b\.n)\s+([0-9a-f]+)\s+<([^>+]+)>$")
PUSH_RE = re.compile(r"\t(push|stmdb)(?:\.w)?\s+(?:sp!,\s*)?\{([^}]*)\}")
VPUSH_RE = re.compile(r"\tvpush\s+\{([^}]*)\}")
SUB_RE = re.compile(r"\tsub(?:\.w|w)?\s+sp,\s*(?:sp,\s*)?#(\d+)")


def base_name(sym: str) -> str:
    """GCC's clone suffix: spo_flow.isra.0 in the ELF is spo_flow.isra in a .su file."""
    return re.sub(r"\.\d+$", "", sym)


def read_su(dirs: list[str]) -> dict[str, int]:
    frames: dict[str, int] = {}
    for d in dirs:
        for path in glob.glob(os.path.join(d, "*.su")):
            with open(path) as fh:
                for line in fh:
                    where, size, kind = line.rstrip("\n").split("\t")
                    if "static" not in kind:
                        raise SystemExit(f"pil_stack: {where}: {kind} stack, no static bound")
                    name = where.rsplit(":", 1)[1]
                    frames[name] = max(frames.get(name, 0), int(size))
    return frames


def reg_count(regs: str) -> int:
    n = 0
    for part in regs.split(","):
        part = part.strip()
        if "-" in part:
            lo, hi = (int(re.sub(r"\D", "", x)) for x in part.split("-"))
            n += hi - lo + 1
        elif part:
            n += 1
    return n


def disassemble(objdump: str, elf: str) -> dict[str, dict]:
    """Per function: its calls (bl, and branches to another function's entry) and the bytes
    its prologue reserves."""
    out = subprocess.run(
        [objdump, "-d", "--no-show-raw-insn", elf], check=True, capture_output=True, text=True
    ).stdout
    funcs: dict[str, dict] = {}
    cur = None
    for line in out.splitlines():
        m = FUNC_RE.match(line)
        if m:
            cur = funcs.setdefault(
                m.group(2), {"calls": set(), "prologue": 0, "n": 0, "indirect": False}
            )
            continue
        if cur is None or not line.startswith(" "):
            continue
        cur["n"] += 1
        m = CALL_RE.search(line)
        if m:
            cur["calls"].add(m.group(3))
        elif re.search(r"\tblx\s+r\d+", line):
            cur["indirect"] = True
        if cur["n"] <= 6:  # the prologue
            if m := PUSH_RE.search(line):
                cur["prologue"] += 4 * reg_count(m.group(2))
            elif m := VPUSH_RE.search(line):
                cur["prologue"] += 8 * reg_count(m.group(1))
            elif m := SUB_RE.search(line):
                cur["prologue"] += int(m.group(1))
    for name, f in funcs.items():
        f["calls"].discard(name)  # a loop's branch back to the entry is not a call
    return funcs


def analyse(elf: str, objdump: str, size: str, machine: str, su_dirs: list[str]) -> dict:
    frames = read_su(su_dirs)
    funcs = disassemble(objdump, elf)
    sizes = subprocess.run([size, "-A", elf], check=True, capture_output=True, text=True).stdout
    sections = {}
    for line in sizes.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[1].isdigit():
            sections[parts[0]] = int(parts[1])
    berkeley = (
        subprocess.run([size, elf], check=True, capture_output=True, text=True)
        .stdout.splitlines()[1]
        .split()
    )
    text, data, bss = (int(x) for x in berkeley[:3])

    def frame(name: str) -> tuple[int, str]:
        b = base_name(name)
        if b in frames:
            return frames[b], "su"
        return funcs[name]["prologue"], "prologue"

    memo: dict[str, tuple[int, list]] = {}
    stack: list[str] = []

    def deepest(name: str) -> tuple[int, list]:
        if name in memo:
            return memo[name]
        if name in stack:
            raise SystemExit(f"pil_stack: recursion through {name}: no static bound")
        if funcs.get(name, {}).get("indirect"):
            raise SystemExit(f"pil_stack: {name} calls through a register: no static bound")
        stack.append(name)
        own, src = frame(name)
        best, path = 0, []
        for callee in sorted(funcs[name]["calls"]):
            if callee not in funcs:
                continue
            c, p = deepest(callee)
            if c > best:
                best, path = c, p
        stack.pop()
        memo[name] = (own + best, [(name, own, src), *path])
        return memo[name]

    contexts = {}
    for level in LEVELS:
        for root in level:
            total, path = deepest(root)
            contexts[root] = {
                "bytes": total,
                "path": [{"function": n, "frame": f, "from": s} for n, f, s in path],
            }
    library = {}
    for entry in ("spo_init", "spo_receive", "spo_advance", "spo_get_estimate", "spo_get_diag"):
        total, path = deepest(entry)
        library[entry] = {"bytes": total, "path": [n for n, _, _ in path]}
    exc = EXC_FRAME[machine]
    bound = contexts["main"]["bytes"] + sum(
        exc + max(contexts[r]["bytes"] for r in level) for level in LEVELS[1:]
    )
    largest = sorted(((f, n) for n, f in frames.items()), reverse=True)[:8]
    return {
        "elf": elf,
        "machine": machine,
        "text": text,
        "data": data,
        "bss": bss,
        "sections": sections,
        "contexts": contexts,
        "library": library,
        "exception_frame": exc,
        "static_bound": bound,
        "largest_frames": [{"function": n, "frame": f} for f, n in largest],
        "no_su": sorted(
            {p["function"] for c in contexts.values() for p in c["path"] if p["from"] == "prologue"}
        ),
    }


def table(paths: list[str]) -> str:
    """Sizes in bytes (arm-none-eabi-size) and static stack chains in bytes (-fstack-usage)."""
    rows = [
        "| image | machine | text (flash) | data | bss (RAM) | spo_init | spo_advance | "
        "spo_receive | main chain | receive ISR | static bound |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for p in paths:
        with open(p) as fh:
            r = json.load(fh)
        c = r["contexts"]
        rows.append(
            f"| {os.path.basename(os.path.dirname(p))} | {r['machine']} | {r['text']} | "
            f"{r['data']} | {r['bss']} | {r['library']['spo_init']['bytes']} | "
            f"{r['library']['spo_advance']['bytes']} | "
            f"{r['library']['spo_receive']['bytes']} | {c['main']['bytes']} | "
            f"{c['UART0RX_Handler']['bytes']} | {r['static_bound']} |"
        )
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--table", nargs="+", help="print the figures of these stack.json files")
    ap.add_argument("--elf")
    ap.add_argument("--objdump", default="arm-none-eabi-objdump")
    ap.add_argument("--size", default="arm-none-eabi-size")
    ap.add_argument("--machine", choices=sorted(EXC_FRAME))
    ap.add_argument("--su", nargs="+", default=[], help="directories with .su files")
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    if args.table:
        print(table(args.table))
        return 0
    if not (args.elf and args.machine and args.out):
        ap.error("--elf, --machine and --out are required without --table")
    result = analyse(args.elf, args.objdump, args.size, args.machine, args.su)
    with open(args.out, "w") as fh:
        json.dump(result, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
