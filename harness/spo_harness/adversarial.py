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
it diverged or its ultimate bound exceeds `fail_bound` (default: the largest
|xi|_E of the run at the certified MATIs, the reference the search evaluates
first), and the report gives the shortest longest-interval per channel at
which a failing schedule was found (the empirical MATI is at most that).
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from scipy.optimize import differential_evolution

from .campaign_designs import Variant
from .campaign_engine import Engine, stderr_progress
from .campaign_file import Adversarial, BaseCase, Campaign
from .campaign_store import ResultStore, write_atomic
from .campaign_tasks import Run as CampaignRun
from .campaign_tasks import Task, build_tasks, case_for
from .certified import check_diss
from .trace import load_run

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


def objective(row: dict[str, Any], name: str) -> float:
    """What the search maximises, for one result row."""
    if row.get("diverged"):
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
        first_index: int,
    ) -> None:
        self.campaign, self.engine, self.store = campaign, engine, store
        self.variant, self.build, self.base = variant, build, base
        self.spec = campaign.adversarial
        assert self.spec is not None
        self.next_index = first_index
        self.tasks: list[Task] = []
        self.generation = 0

    def _runs(self, xs: list[np.ndarray], tag: str) -> list[CampaignRun]:
        runs = []
        for x in xs:
            point: dict[str, Any] = {}
            case = case_for(self.base, self.variant, point, f"r{self.next_index}")
            sched = schedule(self.variant, self.spec, x)
            case["network"] = {
                **case.get("network", {}),
                **network_for(self.variant, self.spec, sched),
            }
            for k in (
                "tau_mati_s",
                "tau_miati_s",
                "tau_mati_f",
                "tau_miati_f",
                "slow_period_s",
                "fast_period_s",
            ):
                if self.spec.box == "certified":
                    case["network"].pop(k, None)
            run = CampaignRun(self.next_index, self.base, self.variant, self.build, {}, case)
            runs.append(run)
            self.next_index += 1
        for r, x in zip(runs, xs, strict=True):
            r.point["search"] = tag
            r.point["x"] = json.dumps([round(float(v), 12) for v in x])
        return runs

    def evaluate(self, xs: list[np.ndarray], tag: str) -> list[dict[str, Any]]:
        """Rows of one summary run per candidate (stored results reused)."""
        runs = self._runs(xs, tag)
        tasks = build_tasks(runs, self.campaign.batch)
        self.tasks += tasks
        pending = [t for t in tasks if not self.store.done(t.key, t.size)]
        rows_by_task: dict[str, list[dict[str, Any]]] = {}
        if pending:
            for t, rows in zip(pending, self.engine.map_rows(pending), strict=True):
                self.store.write(t.key, rows)
                rows_by_task[t.key] = rows
        out: list[dict[str, Any]] = []
        for t in tasks:
            rows = rows_by_task.get(t.key) or self.store.rows([t.key]).to_pylist()
            out += rows
        return out

    def run(self) -> dict[str, Any]:
        spec = self.spec
        dim = spec.intervals * len(spec.channels)
        ref = self.evaluate(
            [np.ones(dim) if spec.box == "certified" else self._certified_x()], "reference"
        )[0]
        fail_bound = spec.fail_bound or ref.get("max_xi")
        best: dict[str, Any] = {"value": -math.inf}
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
                if r.get("diverged") or (
                    fail_bound is not None and ub is not None and ub > fail_bound
                ):
                    failing.append(
                        {"x": xx.tolist(), "ub_last_fifth": ub, "diverged": bool(r.get("diverged"))}
                    )
            history.append(float(best["value"]))
            return -vals

        popsize = max(1, math.ceil(spec.population / dim))
        differential_evolution(
            lambda x: batch(np.atleast_2d(x).T if np.ndim(x) == 1 else x),
            [(0.0, 1.0)] * dim,
            maxiter=max(0, spec.generations - 1),
            popsize=popsize,
            seed=spec.seed,
            vectorized=True,
            updating="deferred",
            polish=False,
            tol=0,
            atol=0,
            x0=np.ones(dim),
        )
        sched = schedule(self.variant, spec, np.array(best["x"]))
        result: dict[str, Any] = {
            "design": self.variant.key,
            "certified": self.variant.cert.certified,
            "build": self.build,
            "base": self.base.label,
            "box": spec.box,
            "scale": spec.scale,
            "objective": spec.objective,
            "worst_value": best["value"],
            "worst_schedule_s": sched,
            "worst_run": best["row"]["run"],
            "worst_scenario": next(
                t.scenario_text
                for t in self.tasks
                if any(c["run"] == best["row"]["run"] for c in t.runs)
            ),
            "worst_row": {k: v for k, v in best["row"].items() if not isinstance(v, bytes)},
            "reference_row": ref,
            "fail_bound": fail_bound,
            "evaluations": self.next_index,
            "best_per_generation": history,
            "bounds_s": {ch: list(bounds(self.variant, spec, ch)) for ch in spec.channels},
        }
        if failing:
            result["failing_schedules"] = len(failing)
            result["shortest_failing_longest_interval_s"] = {
                ch: min(max(schedule(self.variant, spec, np.array(f["x"]))[ch]) for f in failing)
                for ch in spec.channels
            }
        return result

    def _certified_x(self) -> np.ndarray:
        """The candidate whose intervals are the certified MATIs (outside box: not x = 1)."""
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
    quiet: bool = False,
) -> tuple[list[Task], int, int]:
    """One search per design, build and base case; writes adversarial.json."""
    spec = campaign.adversarial
    assert spec is not None
    builds = list(a.values) if (a := campaign.axis("build")) else ["f32"]
    results, tasks = [], []
    index = 0
    progress = stderr_progress(campaign.name, 0, quiet)
    for variant in variants.values():
        if spec.box == "certified" and not variant.cert.certified and not quiet:
            print(
                f"{campaign.name}: design {variant.key} is {variant.cert.verdict()}: "
                "no bound to hold inside its box",
                flush=True,
            )
        for build in builds:
            for base in campaign.bases:
                s = Search(campaign, engine, store, variant, build, base, index)
                results.append(s.run())
                index = s.next_index
                tasks += s.tasks
                progress.add(0, force=True)
    write_atomic(store.out / "adversarial.json", (json.dumps(results, indent=2) + "\n").encode())
    return tasks, len(tasks), index


def replay_worst(
    campaign: Campaign, variants: dict[Any, Variant], table: pa.Table, out: Path
) -> list[dict[str, Any]]:
    """Replay each search's worst schedule in full-record mode into out/worst/<i>/ and check
    that the full record gives the summary's figures."""
    results = json.loads((out / "adversarial.json").read_text())
    by_key = {v.key: v for v in variants.values()}
    rows = {r["run"]: r for r in table.to_pylist()}
    for i, res in enumerate(results):
        row = rows[res["worst_run"]]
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
                    f"r{row['run']}",
                    "--out",
                    str(Path(tmp) / "runs"),
                ],
                capture_output=True,
                text=True,
                check=False,
            )
            if proc.returncode != 0:
                res["replay"] = {"status": f"failed: {proc.stderr.strip()}"}
                continue
            run_dir = next((Path(tmp) / "runs").iterdir())
            full = load_run(run_dir)
            replay: dict[str, Any] = {
                "folder": str(folder),
                "ub_last_fifth": full.ultimate_bound(),
                "max_xi": float(np.max(full.xi)),
                "summary_ub_last_fifth": row.get("ub_last_fifth"),
            }
            if variant.cert.certified:
                check = check_diss(full)
                replay["max_ratio_diss"] = check.ratio_max
                replay["diss_bound_held"] = check.held
            replay["matches_summary"] = bool(
                row.get("ub_last_fifth") is not None
                and math.isclose(replay["ub_last_fifth"], row["ub_last_fifth"], rel_tol=1e-9)
            )
            res["replay"] = replay
            if folder.exists():
                shutil.rmtree(folder)
            scen.rename(run_dir / "worst.toml")
            run_dir.rename(folder)
    write_atomic(out / "adversarial.json", (json.dumps(results, indent=2) + "\n").encode())
    return results
