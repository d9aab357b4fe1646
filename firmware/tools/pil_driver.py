#!/usr/bin/env python3
"""Host driver of the processor-in-the-loop images (docs/firmware.md, "On a Cortex-M (QEMU)").

Boots one image of ``firmware/targets`` in qemu-system-arm, with UART0 on a Unix socket and
``-icount shift=N,sleep=off``, and plays a scripted packet sequence for a design through the
target's serial protocol (``firmware/targets/tgt_proto.h``, mirrored below): DATA frames that
the target's receive ISR hands to ``spo_receive``, HOLD frames that place them in the target's
time, ADVANCE frames or the target's own step period for ``spo_advance``. It collects every
frame the target sends: the INFO of each ``spo_init``, the call log, the estimates, the
diagnostics.

    pil_driver.py --machine mps2-an386 --elf build/firmware/pil/an386-f32/pil.elf \\
                  --design build/design/paper --out run.json

Standard library and numpy only.
"""

from __future__ import annotations

import argparse
import binascii
import hashlib
import json
import os
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

# --- protocol (tgt_proto.h) ---------------------------------------------------------------
SYNC = b"\xa5\x5a"
MAX_WORDS = 24
F_DATA = 0x01
F_ADVANCE = 0x10
F_HOLD = 0x11
F_MODE = 0x12
F_DIAG = 0x13
F_INIT = 0x14
F_PING = 0x15
MODE_PERIOD = 0x1
MODE_LOG = 0x2
MODE_EST = 0x4
F_INFO = 0x80
F_LOG_INIT = 0x81
F_LOG_RECV = 0x82
F_LOG_ADVANCE = 0x83
F_LOG_RECOVER = 0x84
F_ESTIMATE = 0x90
F_DIAG_REPLY = 0x91
F_PONG = 0x92
F_FAULT = 0xEE

INFO_FIELDS = (
    "version cpuid scc_id fixed q_sig dims t0_us init_status sizeof_observer stack_size mode "
    "period_us clock_start_us design_sha max_step_us fpscr"
).split()
DIAG_FIELDS = (
    "t_us accepted rejected_node rejected_length rejected_nonfinite rejected_stale "
    "queue_overflows saturations mati_exceeded_mask last_error rejected_range divergences "
    "diverged mati_channel_mask diag_status stack_size stack_unused tx_drops rx_frames "
    "rx_crc_errors rx_bad rx_overruns"
).split()
SPO_DIAG_FIELDS = DIAG_FIELDS[:14]

# What each machine must report (SCB CPUID, SCC ID of the FPGA image), so that an image never
# runs on the wrong model unnoticed.
MACHINES = {
    "mps2-an386": {"cpuid": 0x410FC240, "scc_id": 0x41043860, "fixed": 0},  # Cortex-M4 r0p0
    "mps2-an385": {"cpuid": 0x410FC231, "scc_id": 0x41043850, "fixed": 1},  # Cortex-M3 r0p1
}


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF): binascii's CRC-CCITT from 0xFFFF."""
    return binascii.crc_hqx(data, 0xFFFF)


def encode(ftype: int, node: int, words: Sequence[int] = ()) -> bytes:
    words = [int(w) & 0xFFFFFFFF for w in words]
    body = bytes((ftype, node, len(words))) + struct.pack(f"<{len(words)}I", *words)
    return SYNC + body + struct.pack("<H", crc16(body))


@dataclass
class Frame:
    type: int
    node: int
    words: list[int]

    def as_dict(self) -> dict:
        return {"type": self.type, "node": self.node, "words": self.words}


class FrameParser:
    """Incremental decoder of the target's frames; resynchronises at the next sync."""

    def __init__(self) -> None:
        self.buf = bytearray()
        self.crc_errors = 0

    def feed(self, data: bytes) -> list[Frame]:
        self.buf += data
        out = []
        while True:
            i = self.buf.find(SYNC)
            if i < 0:
                del self.buf[: max(0, len(self.buf) - 1)]
                return out
            if i:
                del self.buf[:i]
            if len(self.buf) < 5:
                return out
            count = self.buf[4]
            if count > MAX_WORDS:
                del self.buf[:1]
                continue
            n = 5 + 4 * count + 2
            if len(self.buf) < n:
                return out
            body = bytes(self.buf[2 : n - 2])
            if crc16(body) != struct.unpack("<H", self.buf[n - 2 : n])[0]:
                self.crc_errors += 1
                del self.buf[:1]
                continue
            out.append(Frame(body[0], body[1], list(struct.unpack(f"<{count}I", body[3:]))))
            del self.buf[:n]


class PilError(RuntimeError):
    pass


class QemuTarget:
    """One qemu-system-arm process with UART0 on a Unix socket that this object listens on.

    QEMU connects as the client before the guest starts, so no byte of the boot is lost.
    """

    def __init__(
        self,
        machine: str,
        elf: str,
        qemu: str = "qemu-system-arm",
        shift: int = 5,
        timeout: float = 60.0,
    ) -> None:
        self.machine, self.elf, self.qemu, self.shift = machine, elf, qemu, shift
        self.deadline = time.monotonic() + timeout
        self.frames: list[Frame] = []
        self.cond = threading.Condition()
        self.parser = FrameParser()
        self.proc: subprocess.Popen | None = None
        self.sock: socket.socket | None = None
        self.reader: threading.Thread | None = None
        self.closed = False
        self.stderr = b""

    def command(self, path: str) -> list[str]:
        return [
            self.qemu, "-M", self.machine, "-nographic", "-monitor", "none",
            "-serial", f"unix:{path}",
            # Deterministic guest time: 2^shift ns per instruction, and while the core sleeps
            # time jumps to the next timer deadline instead of following the host clock.
            "-icount", f"shift={self.shift},sleep=off",
            "-kernel", self.elf,
        ]  # fmt: skip

    def __enter__(self) -> QemuTarget:
        self.tmp = tempfile.TemporaryDirectory(prefix="pil-")
        path = os.path.join(self.tmp.name, "uart0")
        srv = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        srv.bind(path)
        srv.listen(1)
        self.proc = subprocess.Popen(
            self.command(path),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        srv.settimeout(self.remaining(10.0))
        try:
            self.sock, _ = srv.accept()
        except TimeoutError as exc:
            self.close()
            raise PilError(f"{self.machine}: QEMU did not connect: {self.stderr!r}") from exc
        finally:
            srv.close()
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def remaining(self, cap: float | None = None) -> float:
        left = self.deadline - time.monotonic()
        if left <= 0:
            raise PilError(f"{self.machine}: timeout")
        return min(left, cap) if cap is not None else left

    def _read(self) -> None:
        assert self.sock is not None
        while True:
            try:
                data = self.sock.recv(65536)
            except OSError:
                data = b""
            with self.cond:
                if not data:
                    self.closed = True
                    self.cond.notify_all()
                    return
                self.frames.extend(self.parser.feed(data))
                self.cond.notify_all()

    def send(self, data: bytes) -> None:
        assert self.sock is not None
        self.sock.settimeout(self.remaining())
        self.sock.sendall(data)

    def wait_for(self, pred: Callable[[Frame], bool], start: int = 0) -> tuple[int, Frame]:
        """The first frame at index >= start that satisfies pred (a FAULT frame raises)."""
        with self.cond:
            i = start
            while True:
                while i < len(self.frames):
                    f = self.frames[i]
                    if f.type == F_FAULT:
                        raise PilError(
                            f"{self.machine}: target fault: ipsr={f.words[0]} "
                            f"pc={f.words[1]:#x} lr={f.words[2]:#x} cfsr={f.words[3]:#x}"
                        )
                    if pred(f):
                        return i, f
                    i += 1
                if self.closed:
                    raise PilError(f"{self.machine}: the target's UART closed")
                self.cond.wait(self.remaining(1.0))

    def close(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                _, self.stderr = self.proc.communicate(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                _, self.stderr = self.proc.communicate()
        if self.sock is not None:
            self.sock.close()
        if self.reader is not None:
            self.reader.join(timeout=5)
        if hasattr(self, "tmp"):
            self.tmp.cleanup()


# --- the scripted sequence of the paper design ----------------------------------------------


@dataclass
class Event:
    t_us: int  # offset from the phase's spo_init
    kind: str  # "data" or "advance"
    node: int = 0
    values: list[float] = field(default_factory=list)


def load_design(design_dir: str) -> dict:
    path = os.path.join(design_dir, "design.json")
    with open(path, "rb") as fh:
        raw = fh.read()
    design = json.loads(raw)
    design["_sha256"] = hashlib.sha256(raw).hexdigest()
    return design


def input_signal(t: float) -> float:
    """u_s of the script: a step with a slow sine, within the paper's input range."""
    return 2.0 + np.sin(2.0 * np.pi * 0.8 * t)


def expm(m: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (small matrices)."""
    norm = float(np.linalg.norm(m, 1))
    s = max(0, int(np.ceil(np.log2(norm))) + 1) if norm > 0 else 0
    a = m / 2.0**s
    term = np.eye(m.shape[0])
    out = term.copy()
    for k in range(1, 24):
        term = term @ a / k
        out = out + term
    for _ in range(s):
        out = out @ out
    return out


def simulate_plant(
    design: dict, input_changes: list[tuple[float, float]], sample_times: list[float]
) -> tuple[np.ndarray, np.ndarray]:
    """The plant of design.json (fast rows divided by epsilon) from rest, with the input held
    between its packets, sampled exactly (zero-order-hold discretisation) at sample_times."""
    p = design["plant"]
    eps = p["epsilon"]
    a11, a12, a21, a22 = (np.array(p[k], float) for k in ("A11", "A12", "A21", "A22"))
    b1, b2 = np.array(p["B1"], float), np.array(p["B2"], float)
    nx, nz = a11.shape[0], a22.shape[0]
    a = np.block([[a11, a12], [a21 / eps, a22 / eps]])
    b = np.vstack([b1, b2 / eps])
    n, m = a.shape[0], b.shape[1]
    aug = np.zeros((n + m, n + m))
    aug[:n, :n], aug[:n, n:] = a, b

    def flow(w: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
        if h <= 0.0:
            return w
        e = expm(aug * h)
        return e[:n, :n] @ w + e[:n, n:] @ u

    marks = sorted(
        [(t, 0, v) for t, v in input_changes] + [(t, 1, k) for k, t in enumerate(sample_times)]
    )
    w, u, t_now = np.zeros(n), np.zeros(m), 0.0
    xs, zs = np.zeros((len(sample_times), nx)), np.zeros((len(sample_times), nz))
    for t, kind, v in marks:  # an input change at a sample instant applies after it
        w, t_now = flow(w, u, t - t_now), t
        if kind == 0:
            u = np.full(m, v)
        else:
            xs[v], zs[v] = w[:nx], w[nx:]
    return xs, zs


def paper_script(
    design: dict, duration_s: float, fast_us: int, slow_us: int, advance_us: int | None
) -> tuple[list[Event], dict]:
    """Packets of every node of the design at its period (fast nodes at fast_us, slow and input
    nodes at slow_us, the input node half a slow period after the slow one, so none coincide)
    with values from the simulated plant, plus ADVANCE events every advance_us if given."""
    p = design["plant"]
    nodes = design["nodes"]
    c1s, c2s, c2f = (np.array(p[k], float) for k in ("C1s", "C2s", "C2f"))
    start = 1000  # us after spo_init
    end = start + int(duration_s * 1e6)
    input_times = []
    events: list[Event] = []
    for j, nd in enumerate(nodes):
        period = fast_us if nd["channel"] == "fast" else slow_us
        phase = {"slow": 0, "fast": 300 + 17 * j, "input": slow_us // 2}[nd["channel"]]
        t = start + phase
        while t < end:
            events.append(Event(t, "data", j))
            if nd["channel"] == "input":
                input_times.append(t)
            t += period
    if advance_us:
        events += [Event(t, "advance") for t in range(start + advance_us // 2, end, advance_us)]
    events.sort(key=lambda e: (e.t_us, e.kind))
    changes = [(t * 1e-6, float(input_signal(t * 1e-6))) for t in input_times]
    samples = [e.t_us * 1e-6 for e in events]
    xs, zs = simulate_plant(design, changes, samples)
    for k, e in enumerate(events):
        if e.kind != "data":
            continue
        nd = nodes[e.node]
        rows = slice(nd["first"], nd["first"] + nd["count"])
        if nd["channel"] == "slow":
            y = (c1s @ xs[k])[rows]
        elif nd["channel"] == "fast":
            y = (c2s @ xs[k] + c2f @ zs[k])[rows]
        else:
            y = np.full(nd["count"], input_signal(e.t_us * 1e-6))
        e.values = [float(v) for v in y]
    plant = {"t_us": [e.t_us for e in events], "x": xs, "z": zs}
    return events, plant


def value_words(values: list[float], fixed: bool, q_sig: int) -> list[int]:
    """The raw spo_real_t words of a DATA frame: float32 bits, or Q(q_sig) int32."""
    if fixed:
        return [int(np.int32(np.round(v * (1 << q_sig)))) & 0xFFFFFFFF for v in values]
    return [struct.unpack("<I", struct.pack("<f", v))[0] for v in values]


def word_values(words: list[int], fixed: bool, q_sig: int) -> np.ndarray:
    if fixed:
        return np.array([struct.unpack("<i", struct.pack("<I", w))[0] for w in words], float) / (
            1 << q_sig
        )
    return np.array([struct.unpack("<f", struct.pack("<I", w))[0] for w in words], float)


def info_dict(f: Frame) -> dict:
    return dict(zip(INFO_FIELDS, f.words, strict=True))


def diag_dict(f: Frame) -> dict:
    return dict(zip(DIAG_FIELDS, f.words, strict=True))


class Session:
    """Phases played on one booted target; each phase starts with spo_init (INIT)."""

    def __init__(self, target: QemuTarget, design: dict, expect: dict) -> None:
        self.t = target
        self.design = design
        _, boot = target.wait_for(lambda f: f.type == F_INFO)
        self.info = info_dict(boot)
        for key, want in expect.items():
            if self.info[key] != want:
                raise PilError(
                    f"{target.machine}: INFO {key} = {self.info[key]:#x}, expected {want:#x}"
                )
        if self.info["design_sha"] != int(design["_sha256"][:8], 16):
            raise PilError(f"{target.machine}: the image was built from another design.json")
        if self.info["init_status"] != 0:
            raise PilError(
                f"{target.machine}: spo_init at boot returned {self.info['init_status']}"
            )
        self.fixed = bool(self.info["fixed"])
        self.q_sig = self.info["q_sig"]
        self.seq = 0

    def sync(self) -> int:
        """Wait until the target has done everything sent so far; index after its PONG."""
        self.seq += 1
        seq = self.seq
        mark = len(self.t.frames)
        self.t.send(encode(F_PING, 0, [seq]))
        i, _ = self.t.wait_for(lambda f: f.type == F_PONG and f.words[0] == seq, mark)
        return i + 1

    def phase(
        self,
        name: str,
        events: list[Event],
        mode: int,
        period_us: int = 0,
        end_us: int | None = None,
    ) -> dict:
        start = self.sync()
        self.t.send(encode(F_MODE, 0, [mode | MODE_LOG, period_us]) + encode(F_INIT, 0))
        _, f = self.t.wait_for(lambda f: f.type == F_INFO, start)
        t0 = f.words[INFO_FIELDS.index("t0_us")]
        out = bytearray()
        sent = []
        for e in events:
            t_abs = (t0 + e.t_us) & 0xFFFFFFFF
            out += encode(F_HOLD, 0, [t_abs])
            if e.kind == "data":
                words = value_words(e.values, self.fixed, self.q_sig)
                out += encode(F_DATA, e.node, words)
                sent.append({"t_us": t_abs, "node": e.node, "words": words})
            else:
                out += encode(F_ADVANCE, 0)
        if end_us is not None:
            out += encode(F_HOLD, 0, [(t0 + end_us) & 0xFFFFFFFF])
        # stop the step period before the diagnostics, so that they are final
        out += encode(F_MODE, 0, [MODE_LOG, 0]) + encode(F_DIAG, 0)
        self.t.send(bytes(out))
        end = self.sync()
        frames = self.t.frames[start:end]  # from LOG_INIT, queued before INFO
        diags = [diag_dict(f) for f in frames if f.type == F_DIAG_REPLY]
        if not diags:
            raise PilError(f"{self.t.machine}: {name}: no DIAG reply (transmit ring overflow?)")
        diag = diags[-1]
        return {
            "name": name,
            "t0_us": t0,
            "mode": mode,
            "period_us": period_us,
            "sent": sent,
            "frames": [f.as_dict() for f in frames],
            "diag": diag,
        }


def run_paper(
    machine: str,
    elf: str,
    design_dir: str,
    qemu: str = "qemu-system-arm",
    shift: int = 5,
    timeout: float = 60.0,
) -> dict:
    """The paper design's script on one image: a command-driven phase (HOLD + ADVANCE every
    10 ms) from boot, which crosses the 32-bit wrap of the target's time, and a phase on the
    target's own 1 ms step period, where packets arrive while spo_advance runs."""
    design = load_design(design_dir)
    expect = MACHINES[machine]
    t_start = time.monotonic()
    with QemuTarget(machine, elf, qemu, shift, timeout) as target:
        s = Session(target, design, expect)
        ev_a, plant_a = paper_script(design, 1.2, 5000, 100000, 10000)
        ev_b, plant_b = paper_script(design, 1.0, 5000, 100000, None)
        phases = [
            s.phase("command", ev_a, 0),
            s.phase("period", ev_b, MODE_PERIOD | MODE_EST, 1000, end_us=1000 + 1_000_000),
        ]
        phases[0]["plant"], phases[1]["plant"] = plant_a, plant_b
    return {
        "machine": machine,
        "elf": elf,
        "shift": shift,
        "info": s.info,
        "phases": phases,
        "host_seconds": time.monotonic() - t_start,
        "parser_crc_errors": target.parser.crc_errors,
    }


def to_json(result: dict) -> dict:
    out = dict(result)
    out["phases"] = []
    for ph in result["phases"]:
        ph = dict(ph)
        plant = ph.pop("plant", None)
        if plant is not None:
            ph["plant"] = {
                "t_us": plant["t_us"],
                "x": plant["x"].tolist(),
                "z": plant["z"].tolist(),
            }
        out["phases"].append(ph)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--machine", required=True, choices=sorted(MACHINES))
    ap.add_argument("--elf", required=True)
    ap.add_argument("--design", required=True, help="design directory (design.json)")
    ap.add_argument("--qemu", default=os.environ.get("QEMU", "qemu-system-arm"))
    ap.add_argument("--shift", type=int, default=5, help="-icount shift (ns per instruction: 2^N)")
    ap.add_argument("--timeout", type=float, default=60.0)
    ap.add_argument("--out", help="write every frame as JSON")
    args = ap.parse_args(argv)
    result = run_paper(args.machine, args.elf, args.design, args.qemu, args.shift, args.timeout)
    for ph in result["phases"]:
        d = ph["diag"]
        print(
            f"{args.machine} {ph['name']}: {len(ph['sent'])} packets, accepted {d['accepted']}, "
            f"stack used {d['stack_size'] - d['stack_unused']} B of {d['stack_size']}"
        )
    print(f"{args.machine}: {result['host_seconds']:.2f} s")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(to_json(result), fh)
    return 0


if __name__ == "__main__":
    sys.exit(main())
