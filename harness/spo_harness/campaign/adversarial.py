"""Adversarial timing: the worst transmission schedule, searched with the real firmware in the loop.

A schedule is `intervals` transmission intervals per searched channel, used
cyclically (the harness's timing = "schedule"); a channel not searched
transmits at its certified MATI. Each interval is lo + x (hi - lo) with x in
[0, 1]: [lo, hi] = the certified (tau_miati, tau_mati) of the channel
(box = "certified"), or [tau_miati, scale x tau_mati] (box = "outside").
scipy's differential evolution maximises the objective over x (one summary
run per candidate, each generation's candidates run as Dask tasks); the first
candidate is the constant schedule at the top of the box. Every evaluation is
a row of the result table, so a search run again with the same settings
reuses them. The worst schedule is then replayed in full-record mode and its
figures compared with the summary's.

A search inside the certified box of a certified design must never find a
run above the bound of eqn: DISS; if it does, the campaign says so and exits 1.
Outside the box the search shows where the observer fails: a run *fails* when
it diverged (its estimate not finite, or flagged by the firmware beyond the
design's ranges) or its ultimate bound exceeds `fail_bound` (default: the largest
|xi|_E of the run at the certified MATIs, the reference the search evaluates
first), and the report gives the failing schedule nearest the box: the
smallest f such that every one of its intervals is at most f times the
certified MATI of its channel. With the real firmware, the observer's
empirical MATIs are then at most f times the certified ones along that
schedule's direction.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import differential_evolution

from ..atomic import write_bytes_atomic
from ..certified import check_diss
from ..trace import load_run
from .designs import Variant
from .engine import Engine
from .file import Adversarial, BaseCase, Campaign
from .store import ResultStore
from .tasks import Run as CampaignRun
from .tasks import build_tasks, case_for, make_run

# Objective of a run that diverged (finite, so that the search can rank it).
DIVERGED = 1e12


def bounds(variant: Variant, spec: Adversarial, channel: str) -> tuple[float, float]:
    """[lo, hi] of the intervals of one channel, seconds."""
    miati, mati = variant.cert.box(channel)
    return miati, mati * (spec.scale if spec.box == "outside" else 1.0)


def schedule(variant: Variant, spec: Adversarial, x: np.ndarray) -> dict[str, list[float]]:
    """Intervals per channel (s, whole microseconds) of a candidate x in [0, 1]^(K * channels)."""
    out: dict[str, list[float]] = {}
    k = spec.intervals
    for i, ch in enumerate(spec.channels):
        lo, hi = bounds(variant, spec, ch)
        raw = lo + np.clip(x[i * k : (i + 1) * k], 0, 1) * (hi - lo)
        # Whole microseconds, inside [lo, hi] after rounding.
        us = np.clip(np.round(raw * 1e6), math.ceil(lo * 1e6 - 1e-6), math.floor(hi * 1e6 + 1e-6))
        out[ch] = [float(u) / 1e6 for u in us]
    for ch in ("slow", "fast"):
        if ch not in out:
            out[ch] = [math.floor(variant.cert.box(ch)[1] * 1e6 + 1e-6) / 1e6]
    return out


def network_for(
    variant: Variant, spec: Adversarial, sched: dict[str, list[float]]
) -> dict[str, Any]:
    """The network table of a scheduled run."""
    net: dict[str, Any] = {
        "timing": "schedule",
        "slow_intervals_s": sched["slow"],
        "fast_intervals_s": sched["fast"],
    }
    if spec.box == "outside":
        for ch in spec.channels:
            lo, hi = bounds(variant, spec, ch)
            net[f"tau_mati_{ch[0]}"] = hi
            net[f"tau_miati_{ch[0]}"] = lo
        net["beyond_certificate"] = True
    return net


def blew_up(row: dict[str, Any]) -> bool:
    """The estimate diverged: it stopped being finite (the harness's ``diverged``), the firmware
    flagged it beyond the design's ranges (``fw_diverged``: what the application is told when
    the estimate is meaningless), or |xi|_E stopped being a finite number (the summary line
    then has records but no max_xi)."""
    return (
        bool(row.get("diverged"))
        or bool(row.get("fw_diverged"))
        or ((row.get("records_written") or 0) > 0 and row.get("max_xi") is None)
    )


def objective(row: dict[str, Any], name: str) -> float:
    """What the search maximises, for one result row."""
    if blew_up(row):
        return DIVERGED
    v = row.get(name)
    if row.get("status") != "ok" or v is None or not math.isfinite(v):
        return 0.0  # a schedule the harness refused, or a failed run: nothing to learn
    return float(v)


class Search:
    """One search: a design, a build and a base case; evaluations go through the engine."""

    def __init__(
        self,
        campaign: Campaign,
        engine: Engine,
        store: ResultStore,
        variant: Variant,
        build: str,
        base: BaseCase,
        columns: list[dict[str, Any]],
        quiet: bool = True,
    ) -> None:
        self.campaign, self.engine, self.store = campaign, engine, store
        self.quiet = quiet
        self.variant, self.build, self.base = variant, build, base
        spec = campaign.adversarial
        assert spec is not None
        self.spec: Adversarial = spec
        self.columns = columns  # every evaluation's columns, shared by the campaign's searches
        self.runs: dict[str, CampaignRun] = {}
        self.evaluations = 0
        self.tasks_run = self.runs_run = 0
        self.generation = 0

    def _run(self, x: np.ndarray, tag: str) -> CampaignRun:
        case = case_for(self.base, self.variant, {}, "")
        net = case.setdefault("network", {})
        # The scenario's own bounds and periods give way to the searched box.
        for k in (
            "tau_mati_s",
            "tau_miati_s",
            "tau_mati_f",
            "tau_miati_f",
            "slow_period_s",
            "fast_period_s",
            "beyond_certificate",
        ):
            net.pop(k, None)
        net.update(network_for(self.variant, self.spec, schedule(self.variant, self.spec, x)))
        point = {"search": tag, "x": json.dumps([round(float(v), 12) for v in x])}
        run = make_run(len(self.columns), self.base, self.variant, self.build, point, case)
        self.columns.append(run.columns())
        self.runs[run.key] = run
        self.evaluations += 1
        return run

    def evaluate(self, xs: list[np.ndarray], tag: str) -> list[dict[str, Any]]:
        """One summary run per candidate (stored results reused): its row."""
        runs = [self._run(x, tag) for x in xs]
        stored = self.store.results()
        tasks = build_tasks([r for r in runs if r.key not in stored], self.campaign.batch)
        for t, rows in zip(tasks, self.engine.map_rows(tasks), strict=True):
            self.store.write(t.key, rows)
        self.tasks_run += len(tasks)
        self.runs_run += sum(t.size for t in tasks)
        stored = self.store.results()
        return [{**stored[r.key], **r.columns()} for r in runs]

    def run(self) -> dict[str, Any]:
        spec = self.spec
        dim = spec.intervals * len(spec.channels)
        x_ref = self._certified_x()
        ref = self.evaluate([x_ref], "reference")[0]
        fail_bound = spec.fail_bound or ref.get("max_xi")
        best: dict[str, Any] = {
            "value": objective(ref, spec.objective),
            "row": ref,
            "x": x_ref.tolist(),
        }
        history: list[float] = []
        failing: list[dict[str, Any]] = []

        def batch(x: np.ndarray) -> np.ndarray:
            cols = [x[:, j] for j in range(x.shape[1])]
            rows = self.evaluate(cols, f"generation {self.generation}")
            self.generation += 1
            vals = np.array([objective(r, spec.objective) for r in rows])
            for r, v, xx in zip(rows, vals, cols, strict=True):
                if v > best["value"]:
                    best.update(value=float(v), row=r, x=xx.tolist())
                ub = r.get("ub_last_fifth")
                if blew_up(r) or (fail_bound is not None and ub is not None and ub > fail_bound):
                    failing.append({"x": xx.tolist(), "ub_last_fifth": ub, "blew_up": blew_up(r)})
            history.append(float(best["value"]))
            if not self.quiet:
                print(
                    f"{self.campaign.name}: generation {self.generation - 1}: {len(rows)} "
                    f"schedules, worst {spec.objective} so far {best['value']:.4g}, "
                    f"{len(failing)} failing",
                    file=sys.stderr,
                    flush=True,
                )
            return -vals

        popsize = max(1, math.ceil(spec.population / dim))
        differential_evolution(
            batch,
            [(0.0, 1.0)] * dim,
            maxiter=max(0, spec.generations - 1),
            popsize=popsize,
            seed=spec.seed,
            vectorized=True,
            updating="deferred",
            polish=False,
            tol=0,
            atol=0,
            x0=x_ref,
        )
        worst = self.runs[best["row"]["run_key"]]
        result: dict[str, Any] = {
            "design": self.variant.key,
            "certified": self.variant.cert.certified,
            "build": self.build,
            "base": self.base.label,
            "box": spec.box,
            "scale": spec.scale,
            "bounds_s": {ch: list(bounds(self.variant, spec, ch)) for ch in spec.channels},
            "objective": spec.objective,
            "worst_value": best["value"],
            "worst_schedule_s": schedule(self.variant, spec, np.array(best["x"])),
            "worst_row": best["row"],
            "worst_scenario": build_tasks([worst], 1)[0].scenario_text,
            "worst_slug": worst.slug,
            "reference_row": ref,
            "fail_bound": fail_bound,
            "best_per_generation": history,
        }
        result["evaluations"] = self.evaluations
        result["distinct_schedules"] = len(self.runs)
        result["failing_schedules"] = len(failing)
        if failing:
            # The failing schedule nearest the box: the smallest f such that every interval
            # is at most f x its channel's certified MATI.
            def factor(sched: dict[str, list[float]]) -> float:
                return max(max(sched[ch]) / self.variant.cert.box(ch)[1] for ch in spec.channels)

            scheds = [schedule(self.variant, spec, np.array(f["x"])) for f in failing]
            nearest = min(scheds, key=factor)
            result["closest_failing_factor"] = factor(nearest)
            result["closest_failing_schedule_s"] = nearest
        return result

    def _certified_x(self) -> np.ndarray:
        """The candidate whose intervals are the certified MATIs (x = 1 inside the box)."""
        x = []
        for ch in self.spec.channels:
            lo, hi = bounds(self.variant, self.spec, ch)
            mati = self.variant.cert.box(ch)[1]
            x += [(mati - lo) / (hi - lo)] * self.spec.intervals
        return np.array(x)


def run_search(
    campaign: Campaign,
    engine: Engine,
    variants: dict[Any, Variant],
    store: ResultStore,
    columns: list[dict[str, Any]],
    quiet: bool = False,
) -> tuple[int, int]:
    """One search per design, build and base case; writes adversarial.json.

    Parameters
    ----------
    campaign : Campaign
        A campaign with an [adversarial] section.
    engine : Engine
        Where the evaluations run.
    variants : dict
        The designs (designs.prepare).
    store : ResultStore
        Stored results (reused) and where new ones go.
    columns : list of dict
        Every evaluation's columns are appended here as it is made (so an
        interrupted search keeps what it ran).
    quiet : bool
        No progress lines.

    Returns
    -------
    tuple of int
        Tasks and runs run now.
    """
    spec = campaign.adversarial
    assert spec is not None
    builds = list(a.values) if (a := campaign.axis("build")) else ["f32"]
    results = []
    n_tasks = n_runs = 0
    for variant in variants.values():
        if spec.box == "certified" and not variant.cert.certified and not quiet:
            print(
                f"{campaign.name}: design {variant.key} is {variant.cert.verdict()}: "
                "no bound to hold inside its box",
                file=sys.stderr,
                flush=True,
            )
        for build in builds:
            for base in campaign.bases:
                s = Search(campaign, engine, store, variant, build, base, columns, quiet)
                results.append(s.run())
                n_tasks += s.tasks_run
                n_runs += s.runs_run
                if not quiet:
                    r = results[-1]
                    print(
                        f"{campaign.name}: {variant.key}/{build}/{base.label}: "
                        f"{r['evaluations']} schedules, worst {spec.objective} = "
                        f"{r['worst_value']:.4g}",
                        file=sys.stderr,
                        flush=True,
                    )
    text = json.dumps(results, indent=2) + "\n"
    write_bytes_atomic(store.out / "adversarial.json", text.encode())
    return n_tasks, n_runs


def replay_worst(variants: dict[Any, Variant], out: Path) -> list[dict[str, Any]]:
    """Replay each search's worst schedule in full-record mode.

    Parameters
    ----------
    variants : dict
        The designs (for their binaries and certificates).
    out : Path
        The campaign folder: reads and rewrites adversarial.json (a ``replay``
        entry per search) and writes ``worst/<i>/`` (trace.csv, run.lcmlog,
        run.json, the scenario).

    Returns
    -------
    list of dict
        The search results with their replay: ultimate bound, largest |xi|_E
        and DISS check from trace.csv, and whether they match the summary line.
    """
    results = json.loads((out / "adversarial.json").read_text())
    by_key = {v.key: v for v in variants.values()}
    for i, res in enumerate(results):
        row = res["worst_row"]
        variant = by_key[res["design"]]
        binary = variant.binaries[res["build"]]
        folder = out / "worst" / str(i)
        folder.parent.mkdir(exist_ok=True)
        with tempfile.TemporaryDirectory(prefix=".worst.", dir=folder.parent) as tmp:
            scen = Path(tmp) / "worst.toml"
            scen.write_text(res["worst_scenario"])
            proc = subprocess.run(
                [
                    str(binary),
                    "run",
                    "--scenario",
                    str(scen),
                    "--case",
                    res["worst_slug"],
                    "--out",
                    str(Path(tmp) / "runs"),
                ],
                capture_output=True,
                text=True,
                check=False,
            )
            # Exit status 1: the run ran, but its status is not ok (it diverged, say).
            if proc.returncode not in (0, 1):
                res["replay"] = {"status": f"failed: {proc.stderr.strip()}"}
                continue
            run_dir = next((Path(tmp) / "runs").iterdir())
            full = load_run(run_dir)
            if len(full.t) == 0:
                res["replay"] = {"status": f"no record written: {proc.stdout.strip()}"}
                continue
            replay: dict[str, Any] = {
                "folder": str(folder),
                "ub_last_fifth": full.ultimate_bound(),
                "max_xi": float(np.max(full.xi)),
                "summary_ub_last_fifth": row.get("ub_last_fifth"),
                # trace.csv holds 10 significant digits (%.9e)
            }
            if variant.cert.certified:
                check = check_diss(full)
                replay["max_ratio_diss"] = check.ratio_max
                replay["diss_bound_held"] = check.held
            replay["matches_summary"] = bool(
                row.get("ub_last_fifth") is not None
                and math.isclose(replay["ub_last_fifth"], row["ub_last_fifth"], rel_tol=1e-8)
            )
            res["replay"] = replay
            if folder.exists():
                shutil.rmtree(folder)
            scen.rename(run_dir / "worst.toml")
            run_dir.rename(folder)
    write_bytes_atomic(out / "adversarial.json", (json.dumps(results, indent=2) + "\n").encode())
    return results
