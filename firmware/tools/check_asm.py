"""The assembly inner loops give the same bits as the C loops they replace.

Usage: check_asm.py ASM_ELF C_ELF [ASM_ELF C_ELF ...]

Each pair is one benchmark image (firmware/bench/bench_main.c) built twice, with
the assembly kernels of spo_arith_q.h and spo_arith_f32.h and with -DSPO_NO_ASM. Both run the same
seeded call sequence (packets of every node with varied values and stamps,
advances of full steps, remainders and long flows) in unicorn's Cortex-M4 model
for each benchmark configuration (both flows), and after every advance the
estimate and the carried rounding of every state must be bit-identical.
Exit status 1 on the first difference (printed), 0 otherwise.
"""

from __future__ import annotations

import random
import sys

from bench_unicorn import CONFIGS, Machine

CALLS = 120


def run(elf: str, index: int, seed: int) -> list[list[int]]:
    m = Machine(elf, count=False)
    assert m.call("bench_init", index).status == 0
    rng = random.Random(seed)
    n_nodes = 3 if index < 2 else 5
    blocks = [1, 1, 1] if index < 2 else [5, 5, 5, 5, 4]
    words = 8 if index < 2 else 40  # x, z and their carried rounding
    t = 0
    out = []
    for _ in range(CALLS):
        node = rng.randrange(n_nodes)
        t += rng.choice([1, 3, 77, 499, 500, 1023, 2048, 2049, 7000, 20000])
        m.call("bench_values", rng.randrange(-2000, 2000), rng.randrange(-300, 300))
        m.call("bench_receive", node, t, blocks[node])
        t += rng.choice([0, 1, 5, 640, 3001])
        m.call("bench_advance", t)
        out.append([m.call("bench_word", i).status for i in range(words)])
    return out


def main(argv: list[str]) -> int:
    if len(argv) < 2 or len(argv) % 2:
        sys.stderr.write("usage: check_asm.py ASM_ELF C_ELF [...]\n")
        return 2
    for a, c in zip(argv[::2], argv[1::2], strict=True):
        for index, name, flow, _block, _step in CONFIGS:
            ra, rc = run(a, index, 7 + index), run(c, index, 7 + index)
            for k, (wa, wc) in enumerate(zip(ra, rc, strict=True)):
                if wa != wc:
                    sys.stderr.write(
                        f"check_asm: {a} differs from {c} ({name}, {flow}) after call {k}: "
                        f"{[hex(v) for v in wa[:8]]} != {[hex(v) for v in wc[:8]]}\n"
                    )
                    return 1
            print(f"check_asm: {a.rsplit('/', 1)[-1]} == C loops ({name}, {flow}, {CALLS} calls)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
