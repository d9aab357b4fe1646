"""`make demo`: run the paper's two scenarios and write figures and a summary.

python -m spo_harness.demo --bin-dir build/harness/bin --out build/demo SCENARIO.toml...
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from .paths import BIN_DIR, ROOT, HarnessToolError, binary
from .trace import Run, load_run


def run_scenario(scenario: Path, out: Path, bin_dir: Path, build: str = "f32") -> list[Run]:
    """Run every case of a scenario with the harness binary of its design."""
    try:
        spec = tomllib.loads(scenario.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise HarnessToolError(f"cannot read scenario {scenario}: {e}") from e
    exe = binary(str(spec["design"]), build, bin_dir)
    folder = out / str(spec["name"])
    proc = subprocess.run(
        [str(exe), "run", "--scenario", str(scenario), "--out", str(folder)],
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        raise HarnessToolError(f"{exe.name} failed on {scenario}: {proc.stderr.strip()}")
    return [load_run(folder / str(c["slug"])) for c in spec["cases"]]


def plot(runs: list[Run], title: str, path: Path) -> None:
    """|xi|_E against time, one curve per case, log scale."""
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=110)
    for r in runs:
        ax.semilogy(r.t, r.xi, lw=1.0, label=str(r.meta["case"]))
    ax.set_xlabel("time t [s]")
    ax.set_ylabel(r"$|\xi|_{\mathcal{E}}$")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _shown(path: Path) -> str:
    """A run folder relative to the repository when it lies inside it."""
    p = path.resolve()
    return str(p.relative_to(ROOT.resolve())) if p.is_relative_to(ROOT.resolve()) else str(p)


def summarize(runs: list[Run]) -> list[dict[str, object]]:
    rows = []
    for r in runs:
        rows.append(
            {
                "scenario": r.meta["scenario"],
                "case": r.meta["case"],
                "run_folder": _shown(r.folder),
                "ultimate_bound": r.ultimate_bound(),
                "packets_sent": r.meta["sent"],
                "duration_s": r.meta["duration_s"],
                "build": r.meta["build"],
                "design_sha256": r.meta["design_sha256"],
            }
        )
    return rows


def write_markdown(rows: list[dict[str, object]], figures: list[Path], path: Path) -> None:
    lines = [
        "# spo harness demo",
        "",
        "Ultimate bound = largest |xi|_E over the last fifth of each run "
        "(deterministic runs of the firmware observer, float32 build).",
        "",
        "| scenario | case | ultimate bound | slow / fast / input packets | run folder |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        s = r["packets_sent"]
        assert isinstance(s, dict)
        lines.append(
            f"| {r['scenario']} | {r['case']} | {r['ultimate_bound']:.4g} | "
            f"{s['slow']} / {s['fast']} / {s['input']} | {r['run_folder']} |"
        )
    lines += ["", "Figures:", ""] + [f"- {f.name}" for f in figures] + [""]
    path.write_text("\n".join(lines))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("scenarios", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, default=Path("build/demo"))
    ap.add_argument("--bin-dir", type=Path, default=BIN_DIR)
    args = ap.parse_args(argv)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        rows: list[dict[str, object]] = []
        figures: list[Path] = []
        for sc in args.scenarios:
            runs = run_scenario(sc, args.out, args.bin_dir)
            spec = tomllib.loads(sc.read_text())
            fig = args.out / f"{re.sub(r'[^a-z0-9_-]', '_', str(spec['name']))}.png"
            plot(runs, str(spec.get("title", spec["name"])), fig)
            figures.append(fig)
            rows += summarize(runs)
        (args.out / "summary.json").write_text(json.dumps(rows, indent=2) + "\n")
        write_markdown(rows, figures, args.out / "summary.md")
    except HarnessToolError as e:
        print(f"spo_harness.demo: error: {e}", file=sys.stderr)
        return 2
    for f in figures:
        print(f"demo: figure  {f}")
    print(f"demo: summary {args.out / 'summary.json'}")
    print(f"demo: report  {args.out / 'summary.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
