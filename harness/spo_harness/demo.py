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
import numpy as np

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
    design = spec.get("design")
    if not isinstance(design, str):
        raise HarnessToolError(f"scenario {scenario}: 'design' must name the design (a string)")
    exe = binary(design, build, bin_dir)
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


PARTS = ("delta_x", "e_ys", "e_us", "delta_y", "e_f")
XI = r"$|\xi|_{\mathcal{E}}$"


def noise_driven(run: Run, base: Run) -> np.ndarray:
    """|e(run) - e(base)| with e = (delta_x, e_s, delta_y, e_f): the part of the
    error that the difference between the cases drives (the error is linear)."""
    diff = np.hstack([run.block(p) - base.block(p) for p in PARTS])
    return np.linalg.norm(diff, axis=1)


def plot(runs: list[Run], title: str, path: Path, baseline: str | None = None) -> None:
    """|xi|_E against time, one curve per case, log scale; with a baseline
    case, a second panel with every other case's difference from it."""
    base = next((r for r in runs if r.folder.name == baseline), None)
    rows = 2 if base is not None else 1
    fig, axes = plt.subplots(rows, 1, figsize=(8, 4.5 * rows), dpi=110, squeeze=False)
    ax = axes[0, 0]
    for r in runs:
        ax.semilogy(r.t, r.xi, lw=1.0, label=str(r.meta["case"]))
    ax.set_xlabel("time t [s]")
    ax.set_ylabel(XI)
    ax.set_title(title.replace("|xi|_E", XI))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    if base is not None:
        ax2 = axes[1, 0]
        for r in runs:
            if r is not base:
                ax2.semilogy(r.t[1:], noise_driven(r, base)[1:], lw=1.0, label=str(r.meta["case"]))
        ax2.set_xlabel("time t [s]")
        ax2.set_ylabel(r"$|\xi - \xi_{\mathrm{baseline}}|$")
        ax2.set_title(f"difference from the baseline case: {base.meta['case']}")
        ax2.grid(True, which="both", alpha=0.3)
        ax2.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _shown(path: Path) -> str:
    """A run folder relative to the repository when it lies inside it."""
    p = path.resolve()
    return str(p.relative_to(ROOT.resolve())) if p.is_relative_to(ROOT.resolve()) else str(p)


def summarize(runs: list[Run], baseline: str | None = None) -> list[dict[str, object]]:
    base = next((r for r in runs if r.folder.name == baseline), None)
    rows = []
    for r in runs:
        row: dict[str, object] = {
            "scenario": r.meta["scenario"],
            "case": r.meta["case"],
            "run_folder": _shown(r.folder),
            "ultimate_bound": r.ultimate_bound(),
            "packets_sent": r.meta["sent"],
            "duration_s": r.meta["duration_s"],
            "build": r.meta["build"],
            "design_sha256": r.meta["design_sha256"],
        }
        if base is not None and r is not base:
            # Largest |xi - xi_baseline| over the last fifth of the run.
            last = r.t >= r.t[-1] - 0.2 * (r.t[-1] - r.t[0])
            row["ultimate_bound_vs_baseline"] = float(noise_driven(r, base)[last].max())
        rows.append(row)
    return rows


def write_markdown(rows: list[dict[str, object]], figures: list[Path], path: Path) -> None:
    lines = [
        "# spo harness demo",
        "",
        "Ultimate bound = largest |xi|_E over the last fifth of each run "
        "(deterministic runs of the firmware observer, float32 build). "
        "'vs baseline': the same for |xi - xi_baseline|, the part of the error "
        "driven by what distinguishes the case from the scenario's baseline case.",
        "",
        "| scenario | case | ultimate bound | vs baseline | slow / fast / input packets | folder |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        s = r["packets_sent"]
        assert isinstance(s, dict)
        vs = r.get("ultimate_bound_vs_baseline")
        vs_text = f"{vs:.3g}" if isinstance(vs, float) else ""
        lines.append(
            f"| {r['scenario']} | {r['case']} | {r['ultimate_bound']:.4g} | {vs_text} | "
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
            baseline = spec.get("baseline")
            plot(
                runs, str(spec.get("title", spec["name"])), fig, str(baseline) if baseline else None
            )
            figures.append(fig)
            rows += summarize(runs, str(baseline) if baseline else None)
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
