"""From a campaign to runs, and from runs to tasks: one harness scenario file per task.

Each run is one case of a generated scenario file; the case carries every
setting the run's axis values change (docs/harness.md, "Campaigns"). The runs
of one design, build and base scenario are cut into tasks of `batch` runs;
a task is one `run --summary` of the harness binary over all its cases. Its
key is the SHA-256 of the binary and the scenario text, so a task whose inputs
did not change keeps its key and its stored result.
"""

from __future__ import annotations

import copy
import hashlib
import json
from dataclasses import dataclass, field
from typing import Any

import tomli_w

from .campaign_designs import Variant
from .campaign_file import AXES, NOISE_SIZE, BaseCase, Campaign, CampaignError, merge
from .certified import case_coverage

# Scenario keys a case inherits from the scenario unless it sets them.
CASE_KEYS = ("u", "v1", "v2", "network", "duration_s", "record_dt_s", "seed", "initial")
TOP_LEVEL = ("duration_s", "record_dt_s", "seed", "initial")


@dataclass(frozen=True)
class Run:
    """One run: its place in the campaign and the values that define it."""

    index: int
    base: BaseCase
    variant: Variant
    build: str
    point: dict[str, Any]
    case: dict[str, Any] = field(repr=False)  # the generated [[cases]] table

    def columns(self) -> dict[str, Any]:
        """The table columns that say what this run was (axis values and design)."""
        cols: dict[str, Any] = {
            "run": self.index,
            "base": self.base.label,
            "design": self.variant.name,
            "design_key": self.variant.key,
            "design_sha256": self.variant.cert.sha256,
            "certified": self.variant.cert.certified,
            "eps": self.variant.cert.eps,
            "flow": self.variant.flow,
            "build": self.build,
        }
        why = coverage(self.variant, self.case)
        cols["covered"] = not why
        cols["not_covered_because"] = why
        for k, v in self.point.items():
            if k in ("build", "eps", "flow"):
                continue
            cols[f"axis_{k}"] = json.dumps(v, sort_keys=True) if isinstance(v, dict) else v
        return cols


@dataclass(frozen=True)
class Task:
    """One harness invocation: a binary, a scenario text and the runs it holds."""

    key: str
    binary: str
    binary_sha256: str
    scenario_text: str = field(repr=False)
    slugs: tuple[str, ...]
    runs: tuple[dict[str, Any], ...] = field(repr=False)  # Run.columns() per case, same order

    @property
    def size(self) -> int:
        return len(self.slugs)


def coverage(variant: Variant, case: dict[str, Any]) -> str:
    """Why the theorem does not cover a generated case ("" when it does): the checks of
    certified.case_coverage, and every interval inside the certified box of its channel."""
    why = case_coverage({}, case, variant.cert)
    if why:
        return why
    net = case.get("network", {})
    for ch in ("slow", "fast"):
        miati, mati = variant.cert.box(ch)
        c = ch[0]
        if net.get(f"tau_mati_{c}", mati) > mati * (1 + 1e-9):
            return f"tau_mati_{c} = {net[f'tau_mati_{c}']:.6g} s above the certified {mati:.6g} s"
        intervals = net.get(f"{ch}_intervals_s") or []
        if intervals and (
            min(intervals) < miati * (1 - 1e-9) or max(intervals) > mati * (1 + 1e-9)
        ):
            return f"{ch} schedule intervals outside the certified [{miati:.6g}, {mati:.6g}] s"
    return ""


def _effective(base: BaseCase) -> dict[str, Any]:
    """The base case with the scenario's defaults and top-level settings filled in."""
    spec = base.spec
    case = next(c for c in spec["cases"] if c["slug"] == base.slug)
    out: dict[str, Any] = {"name": case.get("name", base.slug)}
    defaults = spec.get("defaults", {}) if isinstance(spec.get("defaults"), dict) else {}
    for k in ("u", "v1", "v2"):
        if k in case:
            out[k] = copy.deepcopy(case[k])
        elif k in defaults:
            out[k] = copy.deepcopy(defaults[k])
    net = merge(spec.get("network", {}) or {}, case.get("network", {}) or {})
    if net:
        out["network"] = net
    for k in TOP_LEVEL:
        if k in case:
            out[k] = copy.deepcopy(case[k])
        elif k in spec:
            out[k] = copy.deepcopy(spec[k])
    return out


def _scaled_noise(model: Any, size: float, axis: str) -> Any:
    if isinstance(model, list):
        return [_scaled_noise(m, size, axis) for m in model]
    if not isinstance(model, dict) or model.get("kind") not in NOISE_SIZE:
        raise CampaignError(
            f"axis {axis}: the run's noise model {model!r} has no size "
            f"(needs one of {', '.join(NOISE_SIZE)})"
        )
    m = dict(model)
    key = NOISE_SIZE[m["kind"]]
    if key == "sigma" and "clip" in m and m.get("sigma"):
        m["clip"] = m["clip"] * size / m["sigma"]
    m[key] = size
    return m


def case_for(
    base: BaseCase,
    variant: Variant,
    point: dict[str, Any],
    slug: str,
    relative: dict[str, bool] | None = None,
) -> dict[str, Any]:
    """The [[cases]] table of one run; `relative[axis]`: its values multiply the certified MATI."""
    case = _effective(base)
    case["slug"] = slug
    net = case.setdefault("network", {})
    for name, value in point.items():
        sets = AXES[name].sets
        if sets.startswith("network."):
            key = sets.split(".", 1)[1]
            if AXES[name].relative:
                channel = key[-1]  # tau_mati_s / tau_mati_f
                miati, mati = variant.cert.box("slow" if channel == "s" else "fast")
                value = value * mati if (relative or {}).get(name) else value
                # The MIATI keeps the design's ratio tau_miati / tau_mati.
                net[f"tau_miati_{channel}"] = value * miati / mati
                if value > mati * (1 + 1e-12):
                    net["beyond_certificate"] = True
            net[key] = value
        elif sets in ("u", "v1", "v2", "seed", "duration_s"):
            case[sets] = copy.deepcopy(value)
    for name in ("v1_amplitude", "v2_amplitude"):
        if name in point:
            which = name[:2]
            case[which] = _scaled_noise(case.get(which, {"kind": "none"}), point[name], name)
    if not net:
        del case["network"]
    return case


def build_runs(campaign: Campaign, variants: dict[tuple[int, Any, Any], Variant]) -> list[Run]:
    """Every run of the campaign, in campaign order."""
    relative = {a.name: a.relative for a in campaign.axes}
    runs: list[Run] = []
    n_plants = max(1, len(campaign.plants))
    for pi in range(n_plants):
        for base in campaign.bases:
            for point in campaign.points():
                key = (pi, point.get("eps"), point.get("flow"))
                if campaign.design is not None:
                    key = (0, None, None)
                variant = variants[key]
                build = point.get("build", "f32")
                i = len(runs)
                runs.append(
                    Run(
                        i,
                        base,
                        variant,
                        build,
                        point,
                        case_for(base, variant, point, f"r{i}", relative),
                    )
                )
    return runs


def scenario_text(base: BaseCase, variant: Variant, cases: list[dict[str, Any]]) -> str:
    """A harness scenario file holding the given cases (every setting lives in the cases)."""
    spec = base.spec
    doc: dict[str, Any] = {
        "name": str(spec.get("name", "campaign")),
        "title": str(spec.get("title", spec.get("name", "campaign"))),
        "design": variant.name,
        # The harness wants a run length at the top; every case sets its own.
        "duration_s": spec.get("duration_s", 20.0),
    }
    doc["cases"] = cases
    return tomli_w.dumps(doc)


def build_tasks(runs: list[Run], batch: int) -> list[Task]:
    """Runs of the same design, build and base scenario, cut into tasks of `batch` runs."""
    groups: dict[tuple[str, str, str], list[Run]] = {}
    for r in runs:
        groups.setdefault((r.variant.key, r.build, r.base.label), []).append(r)
    tasks: list[Task] = []
    for (_, build, _), group in groups.items():
        for k in range(0, len(group), batch):
            chunk = group[k : k + batch]
            v = chunk[0].variant
            text = scenario_text(chunk[0].base, v, [r.case for r in chunk])
            sha = v.binary_sha256[build]
            key = hashlib.sha256(f"{sha}\0{text}".encode()).hexdigest()[:32]
            tasks.append(
                Task(
                    key,
                    str(v.binaries[build]),
                    sha,
                    text,
                    tuple(str(r.case["slug"]) for r in chunk),
                    tuple(r.columns() for r in chunk),
                )
            )
    return tasks
