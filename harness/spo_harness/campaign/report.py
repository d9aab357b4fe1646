"""Figures and summary.md of a campaign, from its result table.

For each axis with more than one value, ``axis_<name>.png``: the ultimate
bound (largest |xi|_E over the last fifth of each run) against the axis value,
median with the 10-90 % and min-max spread over every other axis and seed; and,
where the theorem covers runs, the largest |xi|_E / DISS bound against the
line 1. For the seed axis, a histogram over seeds instead. ``summary.md``
lists the designs and their certificates, run counts, a table per axis, the
worst run and every failure reason.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import pyarrow as pa

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.ticker import MaxNLocator, NullFormatter

from ..atomic import write_atomic, write_bytes_atomic
from ..trace import load_run
from .designs import Variant
from .file import AXES, Campaign

XI = r"$|\xi|_{\mathcal{E}}$"
UB = "ub_last_fifth"


def _col(table: pa.Table, name: str) -> list[Any]:
    return table.column(name).to_pylist() if name in table.column_names else [None] * len(table)


def _ok(table: pa.Table) -> np.ndarray:
    st = _col(table, "status")
    ub = _col(table, UB)
    return np.array(
        [s == "ok" and u is not None and math.isfinite(u) for s, u in zip(st, ub, strict=True)],
        dtype=bool,
    )


def _label(v: Any) -> str:
    if isinstance(v, str) and v.startswith("{"):
        d = json.loads(v)
        return ", ".join(f"{k}={d[k]}" for k in sorted(d))
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _save(fig: plt.Figure, path: Path) -> None:
    # straight into the exclusively created temporary file: a fixed temporary
    # name could be a symlink planted beforehand, which savefig would follow
    try:
        write_atomic(path, lambda tmp: fig.savefig(tmp, format="png"))
    finally:
        plt.close(fig)


def _groups(values: list[Any], y: np.ndarray, ok: np.ndarray) -> tuple[list[Any], list[np.ndarray]]:
    keys = list(dict.fromkeys(v for v, o in zip(values, ok, strict=True) if o))
    return keys, [y[ok & np.array([v == k for v in values])] for k in keys]


def plot_axis(table: pa.Table, axis: str, title: str, path: Path, xlabel: str = "") -> None:
    """Ultimate bound against one axis, one median curve with spread bands per base case
    (spread over every other axis and seed), and below it the worst DISS ratio where the
    theorem covers runs."""
    ok = _ok(table)
    values = _col(table, f"axis_{axis}")
    bases = _col(table, "base")
    ub = np.array([u if u is not None else np.nan for u in _col(table, UB)], dtype=float)
    keys = list(dict.fromkeys(v for v, o in zip(values, ok, strict=True) if o))
    numeric = all(isinstance(k, int | float) for k in keys)
    if numeric:
        keys = sorted(keys)
    pos = {k: (float(k) if numeric else float(i)) for i, k in enumerate(keys)}
    ratio = np.array([np.nan if r is None else r for r in _col(table, "max_ratio_diss")], float)
    covered = np.array([bool(c) for c in _col(table, "diss_covered")]) & ok & np.isfinite(ratio)
    rows = 2 if covered.any() else 1
    fig, axes = plt.subplots(rows, 1, figsize=(8, 4.2 * rows), dpi=110, squeeze=False, sharex=True)
    ax = axes[0, 0]
    for c, b in enumerate(dict.fromkeys(bases)):
        in_base = ok & np.array([x == b for x in bases])
        ks, gs = _groups(values, ub, in_base)
        if not ks:
            continue
        order = sorted(range(len(ks)), key=lambda i: pos[ks[i]])
        x = np.array([pos[ks[i]] for i in order])
        q = np.array([np.percentile(gs[i], [0, 10, 50, 90, 100]) for i in order])
        color = f"C{c % 10}"
        ax.fill_between(x, q[:, 0], q[:, 4], alpha=0.12, color=color, lw=0)
        ax.fill_between(x, q[:, 1], q[:, 3], alpha=0.3, color=color, lw=0)
        ax.plot(x, q[:, 2], "o-", color=color, lw=1.4, ms=3, label=f"{b}: median")
    ax.set_yscale("log")
    ax.set_ylabel(f"ultimate bound (max {XI}, last fifth)")
    ax.set_title(
        f"{title}\n{int(ok.sum())} runs; bands: 10-90 % and min-max over every other axis and seed",
        fontsize=9,
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    xs = np.array(list(pos.values()))
    if numeric and len(xs) > 1 and xs.min() > 0 and xs.max() / xs.min() >= 20:
        for a in axes[:, 0]:
            a.set_xscale("log")
    finite = ub[ok & np.isfinite(ub)]
    if finite.size and finite.min() > 0 and finite.max() / finite.min() < 10:
        ax.set_yscale("linear")  # within a decade a log scale shows no labels
    if numeric and len(keys) <= 12:
        for a in axes[:, 0]:
            a.xaxis.set_minor_formatter(NullFormatter())
            a.set_xticks(list(pos.values()), [_label(k) for k in keys], fontsize=7)
    if rows == 2:
        ax2 = axes[1, 0]
        rk, rg = _groups(values, ratio, covered)
        order = sorted(range(len(rk)), key=lambda i: pos.get(rk[i], 0.0))
        ax2.semilogy(
            [pos[rk[i]] for i in order],
            [rg[i].max() for i in order],
            "s-",
            color="C3",
            ms=3,
            label=f"worst case: max {XI} / DISS bound",
        )
        ax2.axhline(1.0, color="k", ls=":", lw=1, label="certified bound (ratio 1)")
        ax2.set_ylabel(f"{XI} / bound of eqn: DISS")
        ax2.grid(True, which="both", alpha=0.3)
        ax2.legend(fontsize=8)
    bottom = axes[-1, 0]
    bottom.set_xlabel(xlabel or axis)
    if not numeric:
        bottom.set_xticks(
            list(pos.values()), [_label(k) for k in keys], rotation=20, fontsize=7, ha="right"
        )
    fig.tight_layout()
    _save(fig, path)


def plot_seeds(table: pa.Table, title: str, path: Path) -> None:
    """Histogram of the ultimate bound over seeds, one panel per base case (each on its own
    scale: the cases differ far more than the seeds do); and the DISS ratio of covered runs."""
    ok = _ok(table)
    ub = np.array([u if u is not None else np.nan for u in _col(table, UB)], dtype=float)
    bases = _col(table, "base")
    ratio = np.array([np.nan if r is None else r for r in _col(table, "max_ratio_diss")], float)
    covered = np.array([bool(c) for c in _col(table, "diss_covered")]) & ok & np.isfinite(ratio)
    names = [b for b in dict.fromkeys(bases) if (ok & np.array([x == b for x in bases])).any()]
    panels = len(names) + (1 if covered.any() else 0)
    cols = min(3, panels)
    rows = math.ceil(panels / cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(4.6 * cols, 3.4 * rows + 0.6), dpi=110, squeeze=False
    )
    flat = list(axes.ravel())
    for k, b in enumerate(names):
        ax = flat[k]
        sel = ok & np.array([x == b for x in bases])
        v = ub[sel]
        ax.hist(v, bins=30, color=f"C{k % 10}", alpha=0.8)
        ax.axvline(float(v.max()), color="k", ls="--", lw=1)
        ax.set_title(
            f"{b}\n{sel.sum()} seeds, median {np.median(v):.4g}, max {v.max():.4g}", fontsize=8
        )
        ax.set_xlabel(f"ultimate bound (max {XI}, last fifth)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.ticklabel_format(axis="x", useOffset=False)
        ax.xaxis.set_major_locator(MaxNLocator(4))
        ax.grid(True, alpha=0.3)
    if covered.any():
        ax = flat[len(names)]
        ax.hist(ratio[covered], bins=30, color="C3", alpha=0.7)
        ax.axvline(1.0, color="k", ls=":", label="certified bound (ratio 1)")
        worst = float(ratio[covered].max())
        ax.axvline(worst, color="C3", ls="--", label=f"worst case {worst:.3g}")
        ax.set_xlabel(f"max {XI} / bound of eqn: DISS", fontsize=8)
        ax.set_title("worst case against the certified bound", fontsize=8)
        ax.legend(fontsize=7)
        ax.grid(True, alpha=0.3)
    for ax in flat[panels:]:
        ax.set_visible(False)
    fig.suptitle(f"{title}: over seeds", fontsize=10)
    fig.tight_layout()
    _save(fig, path)


def plot_adversarial(results: list[dict[str, Any]], out: Path, title: str) -> Path:
    """Per search: the best objective per generation, and the worst schedule's full record
    (|xi|_E against time, with the bound of eqn: DISS when the design is certified)."""
    n = len(results)
    fig, axes = plt.subplots(n, 2, figsize=(11, 3.8 * n), dpi=110, squeeze=False)
    for i, res in enumerate(results):
        ax = axes[i, 0]
        best = res["best_per_generation"]
        ax.plot(range(len(best)), best, "o-", ms=3, label="worst found so far")
        ref = res["reference_row"].get(res["objective"])
        if ref is not None:
            ax.axhline(ref, color="k", ls="--", lw=1, label="at the certified MATIs")
        if res.get("fail_bound") and res["box"] == "outside":
            ax.axhline(res["fail_bound"], color="C3", ls=":", lw=1, label="fail bound")
        ax.set_yscale("log")
        ax.set_xlabel("generation")
        ax.set_ylabel(res["objective"])
        ax.set_title(
            f"{res['design']} / {res['build']} / {res['base']}: box {res['box']}"
            + (f" x{res['scale']:g}" if res["box"] == "outside" else ""),
            fontsize=8,
        )
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
        ax2 = axes[i, 1]
        folder = out / "worst" / str(i)
        if (folder / "trace.csv").is_file():
            run = load_run(folder)
            ax2.semilogy(run.t, run.xi, lw=1, label=f"{XI}, worst schedule (full record)")
            bound = run.columns["diss_bound"]
            if res["certified"] and np.all(np.isfinite(bound)):
                ax2.semilogy(run.t, bound, "--", lw=1.2, label="bound of eqn: DISS")
            ax2.set_xlabel("time t [s]")
            ax2.set_title("worst case found against the certified bound", fontsize=8)
            ax2.grid(True, which="both", alpha=0.3)
            ax2.legend(fontsize=7)
        else:
            ax2.set_visible(False)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = out / "adversarial.png"
    _save(fig, path)
    return path


def _adversarial_lines(results: list[dict[str, Any]]) -> list[str]:
    lines = ["", "## Adversarial search", ""]
    for i, r in enumerate(results):
        sched = "; ".join(
            f"{ch}: " + ", ".join(f"{1e3 * v:.4g}" for v in r["worst_schedule_s"][ch]) + " ms"
            for ch in ("slow", "fast")
        )
        ref = r["reference_row"].get(r["objective"])
        lines += [
            f"### {i}: {r['design']} / {r['build']} / {r['base']}, box {r['box']}"
            + (
                f" (intervals up to {r['scale']:g} x the certified MATIs)"
                if r["box"] == "outside"
                else " (certified)"
            ),
            "",
            f"- {r['evaluations']} evaluations ({r['distinct_schedules']} distinct schedules), "
            f"objective {r['objective']}",
            f"- at the certified MATIs (constant): {_fmt(ref)}",
            f"- worst found: {_fmt(r['worst_value'])}, schedule (cyclic) {sched}",
        ]
        rep = r.get("replay", {})
        if "ub_last_fifth" in rep:
            held = rep.get("diss_bound_held")
            lines.append(
                f"- replayed in full-record mode (worst/{i}/): ultimate bound "
                f"{_fmt(rep['ub_last_fifth'])}, "
                f"{'the same as' if rep['matches_summary'] else '**DIFFERENT FROM**'} the summary"
                + (
                    ""
                    if held is None
                    else f"; bound of eqn: DISS {'held' if held else 'exceeded'} (largest ratio "
                    f"{_fmt(rep.get('max_ratio_diss'))})"
                )
            )
        elif rep:
            lines.append(f"- replay: {rep.get('status')}")
        if r["box"] == "outside":
            if r.get("failing_schedules"):
                near = r["closest_failing_schedule_s"]
                lines.append(
                    f"- {r['failing_schedules']} schedules failed (diverged or beyond the ranges, "
                    "or ultimate bound "
                    f"above {_fmt(r['fail_bound'])}); the nearest to the box has every interval "
                    f"at most {r['closest_failing_factor']:.3g} x the certified MATI: "
                    + "; ".join(
                        f"{ch}: " + ", ".join(f"{1e3 * v:.4g}" for v in near[ch]) + " ms"
                        for ch in near
                    )
                )
            else:
                lines.append(f"- no schedule failed (ultimate bound above {_fmt(r['fail_bound'])})")
        lines.append("")
    return lines


def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.4g}"
    return _label(v)


def write_report(
    campaign: Campaign, variants: dict[Any, Variant], table: pa.Table, out: Path
) -> list[Path]:
    """Figures per axis (and adversarial.png) and summary.md.

    Parameters
    ----------
    campaign : Campaign
        The campaign (axes, title, [adversarial]).
    variants : dict
        Its designs, for the certificates table.
    table : pyarrow.Table
        The result table (results.parquet).
    out : Path
        The campaign folder; every file is written through a temporary file.

    Returns
    -------
    list of Path
        The figures written.
    """
    figures: list[Path] = []
    ok = _ok(table)
    if ok.any():
        for a in campaign.axes:
            if a.name in ("build", "eps", "flow"):
                column = a.name
                table_a = table.append_column(f"axis_{a.name}", table.column(column))
            else:
                table_a = table
            if len(a.values) < 2 and a.name != "seed":
                continue
            path = out / f"axis_{a.name}.png"
            if a.name == "seed":
                plot_seeds(table_a, campaign.title, path)
            else:
                unit = AXES[a.name].about
                if a.relative:
                    unit = f"{a.name}: x the certified {AXES[a.name].relative} of design.json"
                plot_axis(table_a, a.name, campaign.title, path, unit)
            figures.append(path)
    lines = [
        f"# Campaign {campaign.name}",
        "",
        campaign.title,
        "",
        "## Designs",
        "",
        "| design | key | ε | ε* (chain) | certificate | slow box [s] | fast box [s] |",
        "|---|---|---|---|---|---|---|",
    ]
    for v in variants.values():
        s, f = v.cert.box("slow"), v.cert.box("fast")
        lines.append(
            f"| {v.name} | {v.key} | {v.cert.eps:.4g} | {v.cert.eps_star:.3g} | "
            f"{v.cert.verdict()} | [{s[0]:.4g}, {s[1]:.4g}] | [{f[0]:.4g}, {f[1]:.4g}] |"
        )
    status = _col(table, "status")
    diverged = sum(1 for d in _col(table, "diverged") if d)
    covered = [bool(c) for c in _col(table, "diss_covered")]
    ratio = _col(table, "max_ratio_diss")
    cov_ratio = [r for c, r, o in zip(covered, ratio, ok, strict=True) if c and o and r is not None]
    broken = sum(1 for r in cov_ratio if r > 1)
    lines += [
        "",
        "## Runs",
        "",
        f"- runs: {table.num_rows}; ok: {int(ok.sum())}; failed: "
        f"{sum(1 for s in status if s != 'ok')}; diverged: {diverged}",
        f"- runs the theorem covers (the harness's `diss_covered`: certified design, its "
        f"protocols, no loss, delay or duplication, every interval in the certified box): "
        f"{sum(covered)}",
    ]
    if cov_ratio:
        verdict = f"**{broken} BROKE THE BOUND**" if broken else "none broke the bound"
        lines.append(
            f"- largest |xi|_E / bound of eqn: DISS over the covered runs: {max(cov_ratio):.4g} "
            f"({verdict})"
        )
    ub = [u if o else None for u, o in zip(_col(table, UB), ok, strict=True)]
    if ok.any():
        worst = int(np.nanargmax(np.array([np.nan if u is None else u for u in ub], float)))
        row = {k: table.column(k)[worst].as_py() for k in table.column_names}
        keys = ["run", "base", "design_key", "build"] + [k for k in row if k.startswith("axis_")]
        keys += [UB, "ub_whole", "max_xi", "max_ratio_diss", "diverged", "mati_flag_time_s"]
        lines += [
            "",
            "## Worst run (largest ultimate bound)",
            "",
            "| column | value |",
            "|---|---|",
        ] + [f"| {k} | {_fmt(row.get(k))} |" for k in keys if k in row]
    for a in campaign.axes:
        col = f"axis_{a.name}" if a.name not in ("build", "eps", "flow") else a.name
        values = _col(table, col)
        lines += [
            "",
            f"## Axis {a.name}",
            "",
            "| value | runs ok | median ultimate bound | max ultimate bound | "
            "max \\|xi\\|/DISS bound (covered) | failed |",
            "|---|---|---|---|---|---|",
        ]
        for val in dict.fromkeys(values):
            sel = [v == val for v in values]
            u = [x for x, s in zip(ub, sel, strict=True) if s and x is not None]
            r = [
                x
                for x, c, s, o in zip(ratio, covered, sel, ok, strict=True)
                if s and c and o and x is not None
            ]
            nf = sum(1 for st, s in zip(status, sel, strict=True) if s and st != "ok")
            lines.append(
                f"| {_fmt(val)} | {len(u)} | {_fmt(float(np.median(u))) if u else ''} | "
                f"{_fmt(max(u)) if u else ''} | {_fmt(max(r)) if r else ''} | {nf} |"
            )
    reasons = Counter(s for s in status if s != "ok")
    if reasons:
        lines += ["", "## Failed runs", "", "| runs | reason |", "|---|---|"]
        lines += [f"| {n} | {r} |" for r, n in reasons.most_common()]
    adv = out / "adversarial.json"
    if campaign.adversarial is not None and adv.is_file():
        results = json.loads(adv.read_text())
        figures.append(plot_adversarial(results, out, campaign.title))
        lines += _adversarial_lines(results)
    lines += ["", "## Files", "", "- results.parquet: one row per run (parts/: one per task)"]
    lines += [f"- {p.name}" for p in figures]
    write_bytes_atomic(out / "summary.md", ("\n".join(lines) + "\n").encode())
    return figures
