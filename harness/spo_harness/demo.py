"""`make demo`: run the paper's two scenarios and write figures and a summary.

python -m spo_harness.demo --bin-dir build/harness/bin --out build/demo SCENARIO.toml...

Besides the scenarios named, the demo runs the cases of --diss SCENARIO
(default: harness/scenarios/multinode.toml) that the theorem covers (a certified
design, its protocols, no loss, duplication or delay) and plots their |xi|_E
against the right-hand side of eqn: DISS (`<name>_diss.png`); `--diss none`
leaves that out. Every figure and summary.md say whether the design is certified.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tomllib
from collections.abc import Sequence
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from .atomic import write_atomic, write_text_atomic
from .certified import Certificate, case_coverage, certificate_of_binary, check_diss
from .paths import BIN_DIR, ROOT, SCENARIOS, HarnessToolError, binary
from .tool import tool_main
from .trace import Run, load_run


def read_scenario(scenario: Path) -> dict[str, object]:
    try:
        spec = tomllib.loads(scenario.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise HarnessToolError(f"cannot read scenario {scenario}: {e}") from e
    if not isinstance(spec.get("design"), str):
        raise HarnessToolError(f"scenario {scenario}: 'design' must name the design (a string)")
    cases = spec.get("cases")
    if not isinstance(cases, list) or not all(
        isinstance(c, dict) and isinstance(c.get("slug"), str) for c in cases
    ):
        raise HarnessToolError(
            f"scenario {scenario}: 'cases' must be [[cases]] tables, each with a slug"
        )
    return spec


def run_scenario(
    scenario: Path, out: Path, bin_dir: Path, build: str = "f32", cases: list[str] | None = None
) -> list[Run]:
    """Run the cases (default: every case) of a scenario with the harness binary of its design."""
    spec = read_scenario(scenario)
    exe = binary(str(spec["design"]), build, bin_dir)
    folder = out / str(spec["name"])
    slugs = cases if cases is not None else [str(c["slug"]) for c in spec["cases"]]  # type: ignore[attr-defined]
    select = [a for slug in cases for a in ("--case", slug)] if cases is not None else []
    proc = subprocess.run(
        [str(exe), "run", "--scenario", str(scenario), "--out", str(folder), *select],
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        raise HarnessToolError(f"{exe.name} failed on {scenario}: {proc.stderr.strip()}")
    return [load_run(folder / slug) for slug in slugs]


def save_figure(fig: plt.Figure, path: Path) -> None:
    """A PNG written through a fresh file renamed into place (never through a symlink)."""
    try:
        write_atomic(path, lambda tmp: fig.savefig(tmp, format="png"))
    finally:
        plt.close(fig)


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
    save_figure(fig, path)


def plot_diss(runs: list[Run], cert: Certificate, title: str, path: Path) -> None:
    """|xi|_E (solid) and the right-hand side of eqn: DISS (dashed) per run,
    log scale; below, their ratio, which the theorem keeps at or below 1."""
    fig, (ax, ax2) = plt.subplots(
        2, 1, figsize=(8, 8), dpi=110, sharex=True, gridspec_kw={"height_ratios": [2, 1]}
    )
    for k, r in enumerate(runs):
        color = f"C{k}"
        ax.semilogy(r.t, r.xi, color=color, lw=1.0, label=f"{r.meta['case']}: {XI}")
        ax.semilogy(
            r.t, r.columns["diss_bound"], color=color, lw=1.4, ls="--",
            label=f"{r.meta['case']}: bound of eqn: DISS",
        )  # fmt: skip
        ax2.semilogy(r.t, r.xi / r.columns["diss_bound"], color=color, lw=1.0, label=r.meta["case"])
    ax.set_ylabel(XI + " and DISS bound")
    ax.set_title(f"{title.replace('|xi|_E', XI)}\ndesign {cert.design}: {cert.verdict(greek=True)}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax2.axhline(1.0, color="k", lw=1.0, ls=":", label="ratio 1 (bound reached)")
    ax2.set_xlabel("time t [s]")
    ax2.set_ylabel(XI + " / DISS bound")
    ax2.grid(True, which="both", alpha=0.3)
    ax2.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)


def _shown(path: Path) -> str:
    """A run folder relative to the repository when it lies inside it."""
    p = path.resolve()
    return str(p.relative_to(ROOT.resolve())) if p.is_relative_to(ROOT.resolve()) else str(p)


def summarize(
    runs: list[Run], baseline: str | None = None, cert: Certificate | None = None,
    spec: dict[str, object] | None = None,
) -> list[dict[str, object]]:  # fmt: skip
    """One row per run; with the design's certificate (and the scenario, to tell
    which cases the theorem covers) also the check of eqn: DISS."""
    base = next((r for r in runs if r.folder.name == baseline), None)
    cases = {str(c["slug"]): c for c in (spec or {}).get("cases", [])}  # type: ignore[attr-defined]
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
            "design": r.meta["design"],
            "design_sha256": r.meta["design_sha256"],
        }
        if base is not None and r is not base:
            # Largest |xi - xi_baseline| over the last fifth of the run.
            row["ultimate_bound_vs_baseline"] = float(noise_driven(r, base)[r.last_fifth()].max())
        if cert is not None and spec is not None:
            row["design_certified"] = cert.certified
            row["eps"], row["eps_star"] = cert.eps, cert.eps_star
            row["certificate_method"] = cert.method
            why = case_coverage(spec, cases[r.folder.name], cert)
            row["diss_covered"] = not why
            if why:
                row["diss_not_covered_because"] = why
            else:
                # Over every recorded instant (trace.csv's xi_norm and diss_bound).
                check = check_diss(r)
                row["diss_ratio_max"] = check.ratio_max
                row["diss_ratio_max_t_s"] = check.t_at_max
                row["diss_bound_held"] = check.held
        rows.append(row)
    return rows


def write_markdown(
    rows: list[dict[str, object]], figures: list[Path], certs: list[Certificate], path: Path
) -> None:
    lines = [
        "# spo harness demo",
        "",
        "## Designs",
        "",
        "| design | ε | issued by | τ_mati_s (s) | τ_mati_f (s) | repaired chain ε* | "
        "paper's chain ε* | certificate | conservatism figure |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for c in certs:
        what = (
            f"**certified** (slow {c.protocols['slow']}, fast {c.protocols['fast']}): "
            "the bound of eqn: DISS holds on every run the theorem covers"
            if c.certified
            else f"**NOT certified**: {c.reason}; no bound is guaranteed for these runs"
        )
        fig = conservatism_figure(c)
        lines.append(
            f"| {c.design} | {c.eps:.3g} | {c.method} | {c.timing['tau_mati_s']:.4g} | "
            f"{c.timing['tau_mati_f']:.4g} | {c.eps_star:.3g} | {c.paper_eps_star:.3g} | "
            f"{what} | {_shown(fig) if fig else '—'} |"
        )
    lines += [
        "",
        "## Runs",
        "",
        "Ultimate bound = largest |xi|_E over the last fifth of each run "
        "(deterministic runs of the firmware observer, float32 build). "
        "'vs baseline': the same for |xi - xi_baseline|, the part of the error "
        "driven by what distinguishes the case from the scenario's baseline case.",
        "",
        "| scenario | design | case | ultimate bound | vs baseline | "
        "slow / fast / input packets | folder |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        s = r["packets_sent"]
        assert isinstance(s, dict)
        vs = r.get("ultimate_bound_vs_baseline")
        vs_text = f"{vs:.3g}" if isinstance(vs, float) else ""
        lines.append(
            f"| {r['scenario']} | {r['design']} | {r['case']} | {r['ultimate_bound']:.4g} | "
            f"{vs_text} | {s['slow']} / {s['fast']} / {s['input']} | {r['run_folder']} |"
        )
    covered = [r for r in rows if r.get("diss_covered")]
    if covered:
        lines += [
            "",
            "## The bound of eqn: DISS on the certified design",
            "",
            "Largest |xi|_E / (k |xi(0)| e^(-rate t) + gamma_v1 |v1| + gamma_v2 |v2| + "
            "gamma_udot |u_dot|) over every recorded instant (trace.csv `xi_norm`, "
            "`diss_bound`; constants from design.json `diss`). The theorem says it is <= 1.",
            "",
            "| scenario | case | largest ratio | at t [s] | bound held | folder |",
            "|---|---|---|---|---|---|",
        ]
        for r in covered:
            ratio, t = r["diss_ratio_max"], r["diss_ratio_max_t_s"]
            ratio_text = f"{ratio:.4g}" if isinstance(ratio, float) else "not finite"
            t_text = f"{t:.3f}" if isinstance(t, float) else ""
            held = "yes" if r["diss_bound_held"] else "**NO**"
            lines.append(
                f"| {r['scenario']} | {r['case']} | {ratio_text} | {t_text} | {held} | "
                f"{r['run_folder']} |"
            )
    lines += ["", "Figures:", ""] + [f"- {f.name}" for f in figures] + [""]
    write_text_atomic(path, "\n".join(lines))


def conservatism_figure(cert: Certificate) -> Path | None:
    """The design tool's conservatism.png beside the design.json, when it wrote one."""
    fig = cert.path.parent / "conservatism.png"
    return fig if fig.is_file() else None


def _certificate(
    spec: dict[str, object], bin_dir: Path, certs: dict[str, Certificate]
) -> Certificate:
    """The certificate of the scenario's design, read once per design into `certs`."""
    design = str(spec["design"])
    if design not in certs:
        certs[design] = certificate_of_binary(binary(design, "f32", bin_dir))
    return certs[design]


def _figure_path(out: Path, spec: dict[str, object], suffix: str = "") -> Path:
    """out/<scenario name, as a safe file name><suffix>.png"""
    return out / f"{re.sub(r'[^a-z0-9_-]', '_', str(spec['name']))}{suffix}.png"


def main(argv: Sequence[str] | None = None) -> int:
    return tool_main("spo_harness.demo", _main, argv)


def _main(argv: Sequence[str] | None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("scenarios", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, default=Path("build/demo"))
    ap.add_argument("--bin-dir", type=Path, default=BIN_DIR)
    ap.add_argument(
        "--diss", default=str(SCENARIOS / "multinode.toml"),
        help="scenario of a certified design whose covered cases are plotted against "
        "the bound of eqn: DISS ('none': no such figure)",
    )  # fmt: skip
    args = ap.parse_args(argv)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        rows: list[dict[str, object]] = []
        figures: list[Path] = []
        certs: dict[str, Certificate] = {}
        for sc in args.scenarios:
            spec = read_scenario(sc)
            cert = _certificate(spec, args.bin_dir, certs)
            runs = run_scenario(sc, args.out, args.bin_dir)
            fig = _figure_path(args.out, spec)
            baseline = spec.get("baseline")
            title = f"{spec.get('title', spec['name'])}\ndesign {cert.design}: " + cert.verdict(
                greek=True
            )
            plot(runs, title, fig, str(baseline) if baseline else None)
            figures.append(fig)
            rows += summarize(runs, str(baseline) if baseline else None, cert, spec)
        if args.diss != "none":
            sc = Path(args.diss)
            spec = read_scenario(sc)
            cert = _certificate(spec, args.bin_dir, certs)
            if not cert.certified:
                raise HarnessToolError(
                    f"--diss {sc}: design {cert.design} is {cert.verdict()}; "
                    "the DISS figure needs a certified design"
                )
            covered = [
                str(c["slug"])
                for c in spec["cases"]  # type: ignore[attr-defined]
                if not case_coverage(spec, c, cert)
            ]
            if not covered:
                raise HarnessToolError(
                    f"--diss {sc}: no case keeps to the model design {cert.design} is "
                    f"certified for (slow {cert.protocols['slow']}, fast "
                    f"{cert.protocols['fast']}, no loss, duplication or delay)"
                )
            runs = run_scenario(sc, args.out, args.bin_dir, cases=covered)
            fig = _figure_path(args.out, spec, "_diss")
            plot_diss(runs, cert, f"{spec['name']}: |xi|_E against the bound of eqn: DISS", fig)
            figures.append(fig)
            rows += summarize(runs, None, cert, spec)
        write_text_atomic(args.out / "summary.json", json.dumps(rows, indent=2) + "\n")
        write_markdown(rows, figures, list(certs.values()), args.out / "summary.md")
    except HarnessToolError as e:
        print(f"spo_harness.demo: error: {e}", file=sys.stderr)
        return 2
    for c in certs.values():
        print(f"demo: design  {c.design} {c.verdict()}")
        print(
            f"demo: chain   {c.design} repaired singular-perturbation chain eps* = "
            f"{c.eps_star:.3g} (the paper's chain: eps* = {c.paper_eps_star:.3g})"
        )
        fig = conservatism_figure(c)
        if fig is not None:
            print(f"demo: figure  {_shown(fig)} (certified boxes against periodic sampling)")
    for r in rows:
        if r.get("diss_covered"):
            held = "held" if r["diss_bound_held"] else "VIOLATED"
            print(
                f"demo: DISS    {r['scenario']}/{r['case']}: largest |xi|/bound "
                f"{r['diss_ratio_max']:.4g}, bound {held}"
            )
    for f in figures:
        print(f"demo: figure  {f}")
    print(f"demo: summary {args.out / 'summary.json'}")
    print(f"demo: report  {args.out / 'summary.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
