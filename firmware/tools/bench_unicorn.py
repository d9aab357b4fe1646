"""Count instructions of spo_* calls by running Cortex-M builds in unicorn.

Usage: bench_unicorn.py LABEL=ELF [LABEL=ELF ...]

Each ELF is a benchmark image (firmware/bench/bench_main.c) linked with
firmware/examples/cortex_m.ld. All images run on unicorn's Cortex-M4 model
(ARMv6-M code is a subset of ARMv7E-M, so the M0+ build runs unchanged and
its instruction count is that of the M0+ binary; cycles are not modelled).
This is a benchmark, not a test: it prints a table and fails only if a call
returns an error status.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass

from unicorn import UC_ARCH_ARM, UC_HOOK_CODE, UC_MODE_MCLASS, UC_MODE_THUMB, Uc
from unicorn import arm_const as arm

FLASH, FLASH_LEN = 0x08000000, 256 * 1024
RAM, RAM_LEN = 0x20000000, 64 * 1024
RET = FLASH + FLASH_LEN - 16  # return address trap, never executed
PREFIX = os.environ.get("ARM_PREFIX", "arm-none-eabi-")

# (config index in bench_init, name, flow, node 0 block size, max_step_us)
CONFIGS = [
    (0, "paper n=2", "euler", 1, 500),
    (1, "paper n=2", "exact", 1, 2048),
    (2, "n=10", "euler", 5, 200),
    (3, "n=10", "exact", 5, 1024),
]
K_STEPS = 20


@dataclass
class Call:
    status: int
    instructions: int
    stack: int


class Machine:
    def __init__(self, elf: str, count: bool = True) -> None:
        self.syms = symbols(elf)
        self.uc = Uc(UC_ARCH_ARM, UC_MODE_THUMB | UC_MODE_MCLASS)
        self.uc.ctl_set_cpu_model(arm.UC_CPU_ARM_CORTEX_M4)
        self.uc.mem_map(FLASH, FLASH_LEN)
        self.uc.mem_map(RAM, RAM_LEN)
        with tempfile.TemporaryDirectory() as tmp:
            for sections, base in (
                ([".isr_vector", ".text", ".ARM.exidx"], FLASH),
                ([".data"], None),
            ):
                out = os.path.join(tmp, "img.bin")
                args = [PREFIX + "objcopy", "-O", "binary"]
                for s in sections:
                    args += ["-j", s]
                subprocess.run([*args, elf, out], check=True)
                with open(out, "rb") as f:
                    blob = f.read()
                addr = base if base is not None else self.syms.get("_sdata", (RAM, 0))[0]
                if blob:
                    self.uc.mem_write(addr, blob)
        self.count = 0
        self.min_sp = RAM + RAM_LEN
        if count:  # a Python call per instruction: only when counting
            self.uc.hook_add(UC_HOOK_CODE, self._hook)

    def _hook(self, uc: Uc, address: int, size: int, user: object) -> None:
        self.count += 1
        sp = uc.reg_read(arm.UC_ARM_REG_SP)
        if sp < self.min_sp:
            self.min_sp = sp

    def call(self, name: str, *args: int) -> Call:
        top = RAM + RAM_LEN
        regs = [arm.UC_ARM_REG_R0, arm.UC_ARM_REG_R1, arm.UC_ARM_REG_R2, arm.UC_ARM_REG_R3]
        for reg, val in zip(regs, args, strict=False):
            self.uc.reg_write(reg, val & 0xFFFFFFFF)
        self.uc.reg_write(arm.UC_ARM_REG_SP, top)
        self.uc.reg_write(arm.UC_ARM_REG_LR, RET | 1)
        self.count = 0
        self.min_sp = top
        self.uc.emu_start(self.syms[name][0] | 1, RET)
        status = self.uc.reg_read(arm.UC_ARM_REG_R0)
        return Call(status, self.count, top - self.min_sp)


def symbols(elf: str) -> dict[str, tuple[int, int]]:
    out = subprocess.run([PREFIX + "nm", "-S", elf], check=True, capture_output=True, text=True)
    syms: dict[str, tuple[int, int]] = {}
    for line in out.stdout.splitlines():
        parts = line.split()
        if len(parts) == 4:
            syms[parts[3]] = (int(parts[0], 16), int(parts[1], 16))
        elif len(parts) == 3:
            syms[parts[2]] = (int(parts[0], 16), 0)
    return syms


def ok(c: Call, what: str) -> Call:
    if c.status != 0:
        sys.stderr.write(f"bench: {what} returned status {c.status}\n")
        sys.exit(1)
    return c


@dataclass
class Costs:
    """Instructions of the building blocks of a run, for one build and configuration."""

    receive: int
    step: float  # one more full flow step
    piece: float  # exact: one more power-of-two piece (Euler: 0, one remainder either way)
    jump: int  # extra cost of applying one queued packet
    advance0: int  # spo_advance with nothing to do
    init: int
    stack: int
    size: int
    stack_init: int = 0  # bytes, spo_init (the exact-flow table checks)
    first_step: int = 0  # a flow of one full step, over advance0 (with the per-flow setup)
    first_piece: int = 0  # a flow of 1 us: one piece / one remainder step, over advance0


def measure(elf: str, index: int, block: int, step: int) -> Costs:
    m = Machine(elf)
    init = ok(m.call("bench_init", index), "spo_init")
    empty = ok(m.call("bench_advance", 0), "spo_advance (empty)")
    recv = ok(m.call("bench_receive", 0, 0, block), "spo_receive")
    jump = ok(m.call("bench_advance", 0), "spo_advance (one packet)")
    one = ok(m.call("bench_advance", step), "spo_advance (1 step)")
    many = ok(m.call("bench_advance", step + K_STEPS * step), "spo_advance (K steps)")
    t = step + K_STEPS * step
    p1 = ok(m.call("bench_advance", t + 1), "spo_advance (1 us)")
    p3 = ok(m.call("bench_advance", t + 4), "spo_advance (3 us)")
    s1 = ok(m.call("bench_advance", t + 4 + step), "spo_advance (1 step)")
    size = m.syms["g_obs"][1]
    calls = (empty, recv, jump, one, many, p1, p3, s1)
    return Costs(
        receive=recv.instructions,
        step=(many.instructions - one.instructions) / (K_STEPS - 1),
        piece=float(p3.instructions - p1.instructions),
        jump=jump.instructions - empty.instructions,
        advance0=empty.instructions,
        init=init.instructions,
        stack=max(c.stack for c in calls),
        size=size,
        stack_init=init.stack,
        first_step=s1.instructions - empty.instructions,
        first_piece=p1.instructions - empty.instructions,
    )


def bench(label: str, elf: str) -> list[str]:
    rows = []
    for index, name, flow, block, step in CONFIGS:
        c = measure(elf, index, block, step)
        rows.append(
            f"| {label:<8} | {name:<9} | {flow:<5} | {step:>5} | {c.receive:>7} | {c.step:>6.0f} "
            f"| {c.piece:>6.0f} | {c.jump:>6} | {c.advance0:>8} | {c.init:>7} | {c.stack:>5} "
            f"| {c.stack_init:>5} | {c.size:>6} |"
        )
    return rows


def main(argv: list[str]) -> int:
    if not argv:
        sys.stderr.write("usage: bench_unicorn.py LABEL=ELF [...]\n")
        return 2
    print("Instructions per call on the unicorn Cortex-M4 model (all builds -O2)")
    print(
        "| build    | config    | flow  | step  | receive | step   | piece  | jump   | advance0 "
        "| init    | stack | stack init | sizeof |"
    )
    print(
        "|----------|-----------|-------|-------|---------|--------|--------|--------|----------"
        "|---------|-------|-------|--------|"
    )
    for spec in argv:
        label, _, elf = spec.partition("=")
        for row in bench(label, elf):
            print(row)
    print("receive: spo_receive of a node-0 packet (1 value; 5 for n=10). step: max_step_us us.")
    print(
        f"step: one full flow step of spo_advance, (I({K_STEPS} steps) - I(1 step)) / "
        f"{K_STEPS - 1}. piece: I(advance 3 us) - I(advance 1 us): one more remainder piece "
        "(exact: a 2 us table; Euler: both are one remainder sub-step, so ~0)."
    )
    print("jump: extra cost of spo_advance applying one queued packet (drain, jump, forcing).")
    print(
        "advance0: spo_advance with an empty queue and no time elapsed. stack: bytes, deepest "
        "run-time call (receive, advance); stack init: spo_init, which checks the tables."
    )
    print(
        "sizeof: bytes of spo_observer_t with the default capacities (SPO_MAX_* = 10/10/10/4/16/8)."
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
