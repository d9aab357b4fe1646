"""From a campaign to runs, and from runs to tasks: one harness scenario file per task.

Each run is one case of a generated scenario file; the case carries every
setting the run's axis values change (docs/harness.md, "Campaigns"). A run's
key is the SHA-256 of the harness binary, the scenario's own lines and the
case (its slug is derived from the key), so it changes exactly when the run
would give other figures, whatever else of the campaign changed. The runs of
one design, build and base scenario that have no stored result are cut into
tasks of `batch` runs; a task is one `run --summary` of the binary over all
its cases.
"""

from __future__ import annotations

import copy
import hashlib
import json
from dataclasses import dataclass, field
from typing import Any

import tomli_w

from .designs import Variant
from .file import AXES, NOISE_SIZE, BaseCase, Campaign, CampaignError, merge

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
    case: dict[str, Any] = field(repr=False)  # the generated [[cases]] table, slug = key
    key: str = ""

    @property
    def slug(self) -> str:
        return str(self.case["slug"])

    def columns(self) -> dict[str, Any]:
        """The table columns that say what this run was (axis values and design)."""
        cols: dict[str, Any] = {
            "run": self.index,
            "run_key": self.key,
            "base": self.base.label,
            "design": self.variant.name,
            "design_key": self.variant.key,
            "design_sha256": self.variant.cert.sha256,
            "certified": self.variant.cert.certified,
            "eps": self.variant.cert.eps,
            "flow": self.variant.flow,
            "build": self.build,
        }
        for k, v in self.point.items():
            if k in ("build", "eps", "flow"):
                continue
            cols[f"axis_{k}"] = json.dumps(v, sort_keys=True) if isinstance(v, dict) else v
        return cols


@dataclass(frozen=True)
class Task:
    """One harness invocation: a binary, a scenario text and the runs (keys) it holds."""

    key: str
    binary: str
    binary_sha256: str
    scenario_text: str = field(repr=False)
    slugs: tuple[str, ...]
    run_keys: tuple[str, ...]
    build: str = "f32"
    seeds: tuple[int | None, ...] = ()  # the seed each case asks for (None: the scenario's)

    @property
    def size(self) -> int:
        return len(self.slugs)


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


def _header(base: BaseCase, variant: Variant) -> dict[str, Any]:
    """The scenario's own lines of a generated scenario file (every setting is in the cases)."""
    spec = base.spec
    return {
        "name": str(spec.get("name", "campaign")),
        "title": str(spec.get("title", spec.get("name", "campaign"))),
        "design": variant.name,
        # The harness wants a run length at the top; every case sets its own.
        "duration_s": spec.get("duration_s", 20.0),
    }


def run_key(base: BaseCase, variant: Variant, build: str, case: dict[str, Any]) -> str:
    """SHA-256 of what decides a run's figures: the binary, the scenario lines, the case."""
    body = {k: v for k, v in case.items() if k != "slug"}
    text = json.dumps([_header(base, variant), body], sort_keys=True)
    return hashlib.sha256(f"{variant.binary_sha256[build]}\0{text}".encode()).hexdigest()[:32]


def make_run(
    index: int,
    base: BaseCase,
    variant: Variant,
    build: str,
    point: dict[str, Any],
    case: dict[str, Any],
) -> Run:
    """A run whose slug and key come from its content."""
    key = run_key(base, variant, build, case)
    case["slug"] = f"r{key[:20]}"
    return Run(index, base, variant, build, point, case, key)


def build_runs(campaign: Campaign, variants: dict[tuple[int, Any, Any], Variant]) -> list[Run]:
    """Every run of the campaign, in campaign order.

    Parameters
    ----------
    campaign : Campaign
        The campaign: for each plant, each base case and each point of its axes
        (the last axis varying fastest) one run.
    variants : dict
        The designs from designs.prepare.

    Returns
    -------
    list of Run
        Each with its generated case, its key and its slug.
    """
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
                case = case_for(base, variant, point, "", relative)
                runs.append(make_run(len(runs), base, variant, build, point, case))
    return runs


def build_tasks(runs: list[Run], batch: int) -> list[Task]:
    """Runs of the same design, build and base scenario, cut into tasks.

    Parameters
    ----------
    runs : list of Run
        The runs to run (a run listed twice, i.e. with the same key, runs once).
    batch : int
        Runs per task.

    Returns
    -------
    list of Task
        Each one harness scenario file and the keys, slugs and seeds of its runs.
    """
    groups: dict[tuple[str, str, str], dict[str, Run]] = {}
    for r in runs:
        groups.setdefault((r.variant.key, r.build, r.base.label), {}).setdefault(r.key, r)
    tasks: list[Task] = []
    for (_, build, _), unique in groups.items():
        group = list(unique.values())
        for k in range(0, len(group), batch):
            chunk = group[k : k + batch]
            v = chunk[0].variant
            doc = {**_header(chunk[0].base, v), "cases": [r.case for r in chunk]}
            text = tomli_w.dumps(doc)
            sha = v.binary_sha256[build]
            key = hashlib.sha256(f"{sha}\0{text}".encode()).hexdigest()[:32]
            tasks.append(
                Task(
                    key,
                    str(v.binaries[build]),
                    sha,
                    text,
                    tuple(r.slug for r in chunk),
                    tuple(r.key for r in chunk),
                    build,
                    tuple(r.case.get("seed") for r in chunk),
                )
            )
    return tasks
