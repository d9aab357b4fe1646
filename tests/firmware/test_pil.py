"""Processor-in-the-loop: the firmware images on QEMU, replayed on a host build of the library.

`make -C firmware pil-check` builds the images (firmware/targets), the host libraries
(libpil_f32.so with SPO_FORCE_FMAF, libpil_q.so) and runs this file. Each image boots in
qemu-system-arm and plays the paper design's script (firmware/tools/pil_driver.py); its call
log (every spo_init, spo_receive, spo_advance, spo_recover with its arguments and status) is
replayed on the host build, and every status, every estimate and the final diagnostics must
be equal: bit for bit, in both numeric builds (docs/firmware.md, "On a Cortex-M (QEMU)").
"""

from __future__ import annotations

import ctypes
import functools
import importlib.util
import json
import os
import struct
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _tool(name: str) -> ModuleType:
    """A script of firmware/tools/, loaded from its file (it is not an installed module)."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "firmware" / "tools" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up while it executes
    spec.loader.exec_module(module)
    return module


drv = _tool("pil_driver")

PIL_DIR = Path(os.environ.get("PIL_DIR", ROOT / "build" / "firmware" / "pil"))
DESIGN = Path(os.environ.get("PIL_DESIGN", ROOT / "build" / "design" / "paper"))
QEMU = os.environ.get("QEMU", "qemu-system-arm")
SHIFT = int(os.environ.get("PIL_SHIFT", "5"))

# image -> QEMU machine and the host build of the same numeric backend
IMAGES = {"an386-f32": ("mps2-an386", "libpil_f32.so"), "an385-q": ("mps2-an385", "libpil_q.so")}
SPO_MAX_NX = SPO_MAX_NZ = 10
SPO_OK = 0


def image_param(name: str):
    # one xdist worker per image: its tests share one QEMU run
    return pytest.param(name, marks=pytest.mark.xdist_group(name), id=name)


PARAMS = [image_param(n) for n in IMAGES]


class HostObserver:
    """The host build of the library (ctypes), one instance, configured with the same design."""

    def __init__(self, path: Path) -> None:
        u32, vp = ctypes.c_uint32, ctypes.c_void_p
        lib = ctypes.CDLL(str(path))
        lib.pil_observer_size.restype = ctypes.c_size_t
        lib.pil_design.restype = vp
        for name, args in {
            "spo_init": [vp, vp, u32],
            "spo_receive": [vp, ctypes.c_uint8, u32, vp, ctypes.c_uint8],
            "spo_advance": [vp, u32],
            "spo_get_estimate": [vp, vp, ctypes.c_size_t, vp, ctypes.c_size_t],
            "spo_get_diag": [vp, vp],
            "spo_recover": [vp, vp, vp],
        }.items():
            getattr(lib, name).argtypes = args
            getattr(lib, name).restype = ctypes.c_int
        self.lib = lib
        self.cfg = lib.pil_design()
        self.obs = (ctypes.c_uint64 * ((lib.pil_observer_size() + 7) // 8))()

    def init(self, t0: int) -> int:
        return self.lib.spo_init(self.obs, self.cfg, t0)

    def receive(self, node: int, t: int, words: list[int]) -> int:
        values = (ctypes.c_uint32 * max(1, len(words)))(*words)
        return self.lib.spo_receive(self.obs, node, t, values, len(words))

    def advance(self, t: int) -> int:
        return self.lib.spo_advance(self.obs, t)

    def recover(self) -> int:
        return self.lib.spo_recover(self.obs, None, None)

    def estimate(self, nx: int, nz: int) -> list[int]:
        x, z = (ctypes.c_uint32 * SPO_MAX_NX)(), (ctypes.c_uint32 * SPO_MAX_NZ)()
        self.lib.spo_get_estimate(self.obs, x, SPO_MAX_NX, z, SPO_MAX_NZ)
        return list(x[:nx]) + list(z[:nz])

    def diag(self) -> dict:
        d = (ctypes.c_uint32 * len(drv.SPO_DIAG_FIELDS))()
        assert self.lib.spo_get_diag(self.obs, d) == SPO_OK
        return dict(zip(drv.SPO_DIAG_FIELDS, d, strict=True))


@functools.cache
def pil_run(name: str) -> dict:
    machine, _ = IMAGES[name]
    elf = PIL_DIR / name / "pil.elf"
    if not elf.exists():
        # pil-check sets PIL_DIR and builds the images first; a plain `pytest tests` skips
        missing = f"{elf} missing: run `make -C firmware pil-check`"
        if "PIL_DIR" in os.environ:
            pytest.fail(missing)
        pytest.skip(missing)
    return drv.run_paper(machine, str(elf), str(DESIGN), QEMU, SHIFT, timeout=60.0)


def dims(run: dict) -> tuple[int, int]:
    d = run["info"]["dims"]
    return d & 0xFF, (d >> 8) & 0xFF


def replay(run: dict, name: str, lib: str | None = None) -> list[dict]:
    """Replay each phase's call log on a fresh host instance; every mismatch is returned."""
    host = HostObserver(PIL_DIR / "host" / (lib or IMAGES[name][1]))
    nx, nz = dims(run)
    mismatches: list[dict] = []
    summaries = []
    for ph in run["phases"]:
        frames = ph["frames"]
        first = next(i for i, f in enumerate(frames) if f["type"] == drv.F_LOG_INIT)
        counts = {"receive": 0, "advance": 0, "estimate": 0, "recover": 0}
        adv_status: list[int] = []
        for f in frames[first:]:
            w, kind = f["words"], f["type"]
            if kind == drv.F_LOG_INIT:
                got = host.init(w[0])
                if got != w[1]:
                    mismatches.append(
                        {"phase": ph["name"], "call": "init", "target": w[1], "host": got}
                    )
            elif kind == drv.F_LOG_RECV:
                counts["receive"] += 1
                got = host.receive(f["node"], w[0], w[2:])
                if got != w[1]:
                    mismatches.append(
                        {
                            "phase": ph["name"],
                            "call": "receive",
                            "t": w[0],
                            "target": w[1],
                            "host": got,
                        }
                    )
            elif kind == drv.F_LOG_ADVANCE:
                counts["advance"] += 1
                adv_status.append(host.advance(w[0]))
            elif kind == drv.F_LOG_RECOVER:
                counts["recover"] += 1
                got = host.recover()
                if got != w[0]:
                    mismatches.append(
                        {"phase": ph["name"], "call": "recover", "target": w[0], "host": got}
                    )
            elif kind == drv.F_ESTIMATE:
                # Read after the advance (and a recovery) it reports; packets logged in
                # between were only queued, which does not change the estimate.
                counts["estimate"] += 1
                status = adv_status.pop(0) if adv_status else None
                est = host.estimate(nx, nz)
                if status != w[1] or est != w[2:]:
                    mismatches.append(
                        {
                            "phase": ph["name"],
                            "call": "advance",
                            "t": w[0],
                            "target": [w[1], *w[2:]],
                            "host": [status, *est],
                        }
                    )
        diag = host.diag()
        for key in drv.SPO_DIAG_FIELDS:
            if diag[key] != ph["diag"][key]:
                mismatches.append(
                    {
                        "phase": ph["name"],
                        "call": "diag",
                        "field": key,
                        "target": ph["diag"][key],
                        "host": diag[key],
                    }
                )
        summaries.append(counts)
    run["replay_counts"] = summaries
    return mismatches


@pytest.mark.parametrize("name", PARAMS)
def test_boots_on_its_machine(name: str) -> None:
    run = pil_run(name)
    machine, _ = IMAGES[name]
    info = run["info"]
    want = drv.MACHINES[machine]
    assert info["cpuid"] == want["cpuid"] and info["scc_id"] == want["scc_id"]
    assert info["fixed"] == want["fixed"]
    assert info["init_status"] == SPO_OK
    assert info["version"] == 1
    # FPSCR (float build): round to nearest, no flush-to-zero, no default NaN, as the host's SSE
    # arithmetic, which the bit-for-bit replay relies on
    assert info["fpscr"] & 0x03C00000 == 0


@pytest.mark.parametrize("name", PARAMS)
def test_call_log_replays_bit_for_bit(name: str) -> None:
    """Every status, every estimate (raw float32 bits or Q words) and every spo_diag_t field."""
    run = pil_run(name)
    mismatches = replay(run, name)
    assert mismatches == [], f"{len(mismatches)} mismatches, first: {mismatches[:3]}"
    for counts, ph in zip(run["replay_counts"], run["phases"], strict=True):
        assert counts["receive"] == len(ph["sent"])
        assert counts["estimate"] == counts["advance"] > 50
    if name.endswith("f32"):
        # The same replay on a host build that multiplies and adds separately (no
        # SPO_FORCE_FMAF) differs: the bits compared are the ones the fused multiply-adds
        # decide, and the equality above is not that of a comparison that sees nothing.
        unfused = replay(run, name, "libpil_f32_nofma.so")
        assert any(m["call"] == "advance" for m in unfused)


@pytest.mark.parametrize("name", PARAMS)
def test_every_packet_arrives_once_in_order(name: str) -> None:
    run = pil_run(name)
    assert run["parser_crc_errors"] == 0
    for ph in run["phases"]:
        recv = [f for f in ph["frames"] if f["type"] == drv.F_LOG_RECV]
        assert len(recv) == len(ph["sent"])
        prev = None
        for f, s in zip(recv, ph["sent"], strict=True):
            assert (f["node"], f["words"][2:]) == (s["node"], s["words"])
            assert f["words"][1] == SPO_OK
            late = (f["words"][0] - s["t_us"]) & 0xFFFFFFFF
            assert late < 5000, "stamped at frame completion, after its HOLD"
            if prev is not None:
                assert 0 < (f["words"][0] - prev) & 0xFFFFFFFF < 1 << 31
            prev = f["words"][0]
        d = ph["diag"]
        assert d["tx_drops"] == d["rx_crc_errors"] == d["rx_bad"] == d["rx_overruns"] == 0
        assert d["rejected_stale"] == d["queue_overflows"] == d["divergences"] == 0
        # all but packets stamped after the last advance took effect
        assert len(ph["sent"]) - 2 <= d["accepted"] <= len(ph["sent"])
    # the first phase starts 1 s before the 32-bit wrap of the target's time and crosses it
    cmd = run["phases"][0]
    t0 = cmd["t0_us"]
    assert t0 > 0xFFFFFFFF - 1_000_000
    assert any(f["words"][0] < t0 for f in cmd["frames"] if f["type"] == drv.F_LOG_ADVANCE)


@pytest.mark.parametrize("name", PARAMS)
def test_estimates_follow_the_plant(name: str) -> None:
    """The target's estimates against the simulated plant whose outputs it received: a sanity
    bound (the observer starts at the plant's state, so only the sampling of the packets and
    the Euler flow separate them), not the equivalence, which the replay checks exactly."""
    run = pil_run(name)
    fixed, q = bool(run["info"]["fixed"]), run["info"]["q_sig"]
    for ph in run["phases"]:
        est = [f for f in ph["frames"] if f["type"] == drv.F_ESTIMATE]
        last = est[-1]
        w = drv.word_values(last["words"][2:], fixed, q)
        t_rel = (last["words"][0] - ph["t0_us"]) & 0xFFFFFFFF
        plant = ph["plant"]
        k = int(np.searchsorted(plant["t_us"], t_rel, side="right")) - 1
        truth = np.concatenate([plant["x"][k], plant["z"][k]])
        err = float(np.max(np.abs(w - truth)))
        scale = float(np.max(np.abs(truth)))
        ph["plant_error"] = err
        assert np.all(np.isfinite(w))
        # measured 1.5e-4 (command) and 1.5e-3 (period: the plant is sampled at the last
        # packet, up to 5 ms before the estimate) of states near 1.1
        assert err < 0.01 * scale + 1e-3, (ph["name"], err, scale)


@pytest.mark.parametrize("name", PARAMS)
def test_stack_high_water_within_static_bound(name: str) -> None:
    run = pil_run(name)
    with open(PIL_DIR / name / "stack.json") as fh:
        static = json.load(fh)
    used = max(ph["diag"]["stack_size"] - ph["diag"]["stack_unused"] for ph in run["phases"])
    assert 0 < used <= static["static_bound"] < run["info"]["stack_size"]
    summary = {
        "image": name,
        "machine": run["machine"],
        "text": static["text"],
        "data": static["data"],
        "bss": static["bss"],
        "stack_reserved": run["info"]["stack_size"],
        "stack_used_measured": used,
        "stack_static_bound": static["static_bound"],
        "host_seconds": round(run["host_seconds"], 2),
        "icount_shift": run["shift"],
        "stamp_after_hold_us": stamp_lateness(run),
    }
    with open(PIL_DIR / f"pil-check-{name}.json", "w") as fh:
        json.dump(summary, fh, indent=1)
    print(json.dumps(summary))


def stamp_lateness(run: dict) -> dict:
    """How long after its HOLD instant each packet was stamped (receiving the frame)."""
    late = []
    for ph in run["phases"]:
        recv = [f for f in ph["frames"] if f["type"] == drv.F_LOG_RECV]
        late += [
            (f["words"][0] - s["t_us"]) & 0xFFFFFFFF for f, s in zip(recv, ph["sent"], strict=True)
        ]
    a = np.array(late)
    return {"min": int(a.min()), "median": float(np.median(a)), "max": int(a.max())}


def test_frame_codec_round_trip() -> None:
    """The driver's frames: CRC-16/CCITT-FALSE check value, resynchronisation after garbage."""
    assert drv.crc16(b"123456789") == 0x29B1
    frames = drv.encode(drv.F_PONG, 3, [1, 0xFFFFFFFF]) + drv.encode(drv.F_INFO, 0, [7])
    corrupt = bytearray(frames)
    corrupt[6] ^= 0x40  # a payload bit of the first frame
    parser = drv.FrameParser()
    got = parser.feed(b"\x00\xa5\x13" + bytes(corrupt) + frames[:10])
    got += parser.feed(frames[10:])
    assert [(f.type, f.node, f.words) for f in got] == [
        (drv.F_INFO, 0, [7]),
        (drv.F_PONG, 3, [1, 0xFFFFFFFF]),
        (drv.F_INFO, 0, [7]),
    ]
    assert parser.crc_errors == 1
    assert drv.value_words([1.5], True, 22) == [int(1.5 * (1 << 22))]
    assert drv.value_words([-1.0], True, 22) == [(-(1 << 22)) & 0xFFFFFFFF]
    assert drv.value_words([1.0], False, 0) == [struct.unpack("<I", struct.pack("<f", 1.0))[0]]
