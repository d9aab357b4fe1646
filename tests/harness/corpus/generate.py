"""Generator of the harness's hostile-input corpus (tests/harness/corpus/).

    .venv/bin/python tests/harness/corpus/generate.py [--bin-dir build/harness/bin]

Writes, next to this file:

- scenarios/*.toml: hostile scenario files, each a small edit of base.toml
  (the issue 10 holes and every other scenario check);
- logs/*.lcmlog: a good log of a 0.2 s run of base.toml (paper design) and
  hostile copies of it (framing corruptions, a message that does not
  decode, no run header, a header after the first packet);
- fuzz/*.bin: seeds of the datagram fuzz target (harness/src/fuzz): real
  packets and truths of that log and crafted malformed ones.

cases.toml, written by hand, says for each file what the harness must
answer: the exact exit status and message. tests/harness/test_corpus.py
runs them all, and checks that the stored scenarios are what this generator
writes. Re-run it after a change of the LCM types or of base.toml.
"""

from __future__ import annotations

import argparse
import shutil
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]

from spo_harness.lcmlog import LOG_MAGIC, iter_events  # noqa: E402
from spo_harness.paths import import_types  # noqa: E402

BASE = (HERE / "base.toml").read_text()
TIMING = 'timing = "uniform"\n'

# name: (text of base.toml replaced, replacement), or a list of such pairs
SCENARIOS: dict[str, tuple[str, str] | list[tuple[str, str]]] = {
    # issue 10, harness paragraph
    "escaping_name": ('name = "corpus"', 'name = "../../../../escaped"'),
    "duplicate_one": (TIMING, TIMING + "duplicate = 1.0\n"),
    "huge_state": ("x_p = [0.1, 0.1]", "x_p = [1e300, 0.1]"),
    "huge_ramp": (
        'u = { kind = "ramp", a = 0.3, b = -0.2 }',
        'u = { kind = "ramp", a = 1e300, b = 0.0 }',
    ),
    "flt_max_noise": [
        ('v1 = { kind = "uniform", bound = 0.01 }', 'v1 = { kind = "uniform", bound = 3.4e38 }'),
        ("duration_s = 0.2", "duration_s = 2.0"),
    ],
    # just beyond the range y_f = 4 of the paper design (not FLT_MAX): refused in both builds
    "fast_noise_beyond_range": (
        'v1 = { kind = "uniform", bound = 0.01 }',
        'v1 = { kind = "uniform", bound = 0.01 }\nv2 = { kind = "uniform", bound = 8.0 }',
    ),
    "packet_flood": ("tau_mati_f = 0.007\ntau_miati_f = 0.0035\n", "tau_mati_f = 2e-6\n"),
    # names, probabilities, times
    "name_with_slash": ('name = "corpus"', 'name = "a/b"'),
    "name_upper": ('name = "corpus"', 'name = "Corpus"'),
    "slug_dots": ('slug = "base"', 'slug = ".."'),
    "loss_one": (TIMING, TIMING + "loss = 1.0\n"),
    "negative_duplicate": (TIMING, TIMING + "duplicate = -0.5\n"),
    "nan_loss": (TIMING, TIMING + "loss = nan\n"),
    "run_too_long": ("duration_s = 0.2", "duration_s = 2e9"),
    "record_beyond_wrap_span": (
        "duration_s = 0.2\nrecord_dt_s = 0.01",
        "duration_s = 5000.0\nrecord_dt_s = 2500.0",
    ),
    "window_below_record": (
        '[record]\nmode = "full"',
        '[record]\nmode = "decimated"\nwindow_s = 0.001',
    ),
    "unknown_record_mode": ('mode = "full"', 'mode = "sparse"'),
    # timing
    "schedule_outside": (
        TIMING,
        'timing = "schedule"\nslow_intervals_s = [0.15, 0.3]\nfast_intervals_s = [0.005]\n',
    ),
    "schedule_one_list": (TIMING, 'timing = "schedule"\nslow_intervals_s = [0.15]\n'),
    "mati_above_design": ("tau_mati_f = 0.007", "tau_mati_f = 0.05"),
    "rate_per_network": (TIMING, TIMING + "max_packet_rate = 50.0\n"),
    # signals and feedback
    "triangle_zero_period": (
        'u = { kind = "ramp", a = 0.3, b = -0.2 }',
        'u = { kind = "triangle", amplitude = 1.0, period = 0.0 }',
    ),
    "feedback_wrong_size": ("[initial]", "feedback = [[1.0, 2.0]]\n\n[initial]"),
    "feedback_ragged": ("[initial]", "feedback = [[1.0, 2.0, 3.0, 4.0], [1.0]]\n\n[initial]"),
    "seed_per_case_fraction": ('slug = "base"', 'slug = "base"\nseed = 2.5'),
    "initial_per_case_wrong_size": (
        'slug = "base"',
        'slug = "base"\ninitial = { x_p = [1.0, 2.0, 3.0] }',
    ),
}


def scenarios() -> dict[str, str]:
    out = {}
    for name, edits in SCENARIOS.items():
        text = BASE
        for old, new in edits if isinstance(edits, list) else [edits]:
            if old not in text:
                raise SystemExit(f"generate.py: {name}: {old!r} is not in base.toml")
            text = text.replace(old, new, 1)
        out[name] = text
    return out


def event(num: int, stamp: int, channel: str, data: bytes) -> bytes:
    ch = channel.encode()
    return struct.pack(">Iqqii", LOG_MAGIC, num, stamp, len(ch), len(data)) + ch + data


def good_log(bin_dir: Path) -> bytes:
    """A 0.2 s run of base.toml, its scenario named by a relative path (the
    header then holds no machine path)."""
    with tempfile.TemporaryDirectory() as tmp:
        shutil.copy(HERE / "base.toml", Path(tmp) / "base.toml")
        exe = str(bin_dir / "spo-harness-paper-f32")
        subprocess.run([exe, "run", "--scenario", "base.toml", "--out", "o"],
                       cwd=tmp, check=True, capture_output=True)  # fmt: skip
        return (Path(tmp) / "o" / "base" / "run.lcmlog").read_bytes()


def logs(good: bytes, events: list[tuple[int, int, str, bytes]]) -> dict[str, bytes]:
    first_len = 28 + len(events[0][2]) + len(events[0][3])
    packet = next(e for e in events if e[2] == "SPO_PACKET")
    header = events[0]
    rest = events[1:]
    no_header = [e for e in events if e[2] != "SPO_RUN"]
    late = [rest[0], header, *rest[1:]]
    # A packet with its value count raised: it no longer decodes.
    bad = bytearray(packet[3])
    bad[39:41] = struct.pack(">h", 500)
    bad_events = [e if e is not packet else (e[0], e[1], e[2], bytes(bad)) for e in events]
    return {
        "good": good,
        "empty": b"",
        "truncated_payload": good[:-7],
        "truncated_header": good[:20],
        "bad_marker": b"\x00" + good[1:],
        "garbage_between_events": good[:first_len] + b"garbage!" + good[first_len:],
        "negative_payload_length": good[:24] + b"\xff\xff\xff\xff" + good[28:],
        "undecodable_packet": b"".join(event(*e) for e in bad_events),
        "no_run_header": b"".join(event(*e) for e in no_header),
        "header_after_packet": b"".join(event(*e) for e in late),
    }


def datagram(channel: str, payload: bytes) -> bytes:
    return bytes([0 if channel == "SPO_PACKET" else 1]) + struct.pack(">H", len(payload)) + payload


def fuzz_seeds(events: list[tuple[int, int, str, bytes]]) -> dict[str, bytes]:
    spo_lcm = import_types()

    grams = [(ch, data) for _, _, ch, data in events if ch in ("SPO_PACKET", "SPO_TRUTH")]
    packets = [g for g in grams if g[0] == "SPO_PACKET"]
    truths = [g for g in grams if g[0] == "SPO_TRUTH"]
    seeds = {
        "first_packets": b"".join(datagram(*g) for g in packets[:3]),
        "one_truth": datagram(*truths[1]),
        "run_start": b"".join(datagram(*g) for g in grams[:60]),
    }
    template = spo_lcm.spo_packet_t.decode(packets[0][1])

    def crafted(**fields: object) -> bytes:
        p = spo_lcm.spo_packet_t.decode(template.encode())
        for k, v in fields.items():
            setattr(p, k, v)
        return datagram("SPO_PACKET", p.encode())

    seeds["nan_value"] = crafted(values=[float("nan")] * template.num_values)
    seeds["flt_max_value"] = crafted(values=[3.4028234e38] * template.num_values)
    seeds["node_out_of_range"] = crafted(node=300)
    seeds["unknown_node"] = crafted(node=200)
    seeds["wrong_length"] = crafted(num_values=template.num_values + 1,
                                    values=[0.0] * (template.num_values + 1),
                                    noise=[0.0] * (template.num_values + 1))  # fmt: skip
    seeds["arrival_beyond_wrap_span"] = crafted(utime=2**31 + 5, arrival_utime=2**31 + 5)
    seeds["negative_arrival"] = crafted(utime=-1, arrival_utime=-1)
    seeds["stale_after_truth"] = datagram(*truths[2]) + crafted(utime=0, arrival_utime=0)
    seeds["short_garbage"] = b"\x00\x00\x05\x01\x02\x03\x04\x05"
    return seeds


def write(folder: Path, files: dict[str, bytes | str], suffix: str) -> None:
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir()
    for name, data in files.items():
        path = folder / f"{name}{suffix}"
        if isinstance(data, str):
            path.write_text(data)
        else:
            path.write_bytes(data)


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--bin-dir", type=Path, default=ROOT / "build" / "harness" / "bin")
    ap.add_argument(
        "--out", type=Path, default=HERE, help="where to write (default: next to this file)"
    )
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    write(args.out / "scenarios", dict(scenarios()), ".toml")
    good = good_log(args.bin_dir)
    with tempfile.NamedTemporaryFile(suffix=".lcmlog") as f:
        f.write(good)
        f.flush()
        events = list(iter_events(Path(f.name)))
    write(args.out / "logs", dict(logs(good, events)), ".lcmlog")
    write(args.out / "fuzz", dict(fuzz_seeds(events)), ".bin")
    print(f"generate.py: corpus written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
