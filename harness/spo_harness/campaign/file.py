"""Campaign files (TOML): what to run, checked completely before anything runs.

A campaign names its designs (``design`` = a design `make designs` built, or
``plants`` = plant files the campaign designs itself), one or more base
scenarios (harness scenario files and the cases of them to start from), and
axes to vary. Every combination of axis values is one run (docs/harness.md,
"Campaigns"). `AXES` is the one list of axis names, what each accepts and
what it sets.
"""

from __future__ import annotations

import copy
import itertools
import math
import re
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..paths import HarnessToolError


class CampaignError(HarnessToolError):
    """A campaign file is wrong, or something it names cannot be used."""


@dataclass(frozen=True)
class AxisKind:
    """What an axis accepts and which part of a run it sets."""

    kind: str  # "int", "number", "probability", "choice", "table", "string"
    sets: str  # "seed", "network.<key>", "u", "v1", "v2", "v1_amplitude", "eps", "build", ...
    about: str
    choices: tuple[str, ...] = ()
    relative: str = ""  # design.json timing key a `relative = true` value multiplies


AXES: dict[str, AxisKind] = {
    "seed": AxisKind("int", "seed", "random seed of the run (timing, loss, noise)"),
    "timing": AxisKind(
        "choice", "network.timing", "timing model", ("periodic", "uniform", "worst_case")
    ),
    "slow_mati": AxisKind(
        "number",
        "network.tau_mati_s",
        "slow MATI, s (relative: x certified)",
        relative="tau_mati_s",
    ),
    "fast_mati": AxisKind(
        "number",
        "network.tau_mati_f",
        "fast MATI, s (relative: x certified)",
        relative="tau_mati_f",
    ),
    "slow_period": AxisKind("number", "network.slow_period_s", "slow period, s (periodic timing)"),
    "fast_period": AxisKind("number", "network.fast_period_s", "fast period, s (periodic timing)"),
    "loss": AxisKind("probability", "network.loss", "probability a transmission is lost"),
    "duplicate": AxisKind("probability", "network.duplicate", "probability of a duplicate"),
    "delay_s": AxisKind("number", "network.delay_s", "transmission-to-arrival delay, s"),
    "jitter_s": AxisKind("number", "network.jitter_s", "extra delay, uniform on [0, jitter_s]"),
    "input": AxisKind("table", "u", "input profile u_s (a harness input table)"),
    "v1": AxisKind("table", "v1", "slow noise model (a harness noise table)"),
    "v2": AxisKind("table", "v2", "fast noise model (a harness noise table)"),
    "v1_amplitude": AxisKind("number", "v1_amplitude", "size of the v1 noise model"),
    "v2_amplitude": AxisKind("number", "v2_amplitude", "size of the v2 noise model"),
    "duration_s": AxisKind("number", "duration_s", "run length, s"),
    "eps": AxisKind("number", "eps", "plant epsilon (one design per value; needs `plants`)"),
    "flow": AxisKind("string", "flow", "firmware flow (one design per value; needs `plants`)"),
    "build": AxisKind("choice", "build", "firmware build", ("f32", "q")),
}
# The parameter that sets the size of each noise model (the *_amplitude axes).
NOISE_SIZE = {"sinusoid": "amplitude", "uniform": "bound", "gaussian": "sigma"}
# Axes that need a design of their own per value.
DESIGN_AXES = ("eps", "flow")
TOP_KEYS = {"name", "title", "design", "plants", "batch", "scenario", "axes", "adversarial"}
SCENARIO_KEYS = {"file", "cases", "set"}
ADVERSARIAL_KEYS = {
    "channels",
    "intervals",
    "box",
    "scale",
    "objective",
    "generations",
    "population",
    "seed",
    "fail_bound",
}
OBJECTIVES = ("ub_last_fifth", "max_ratio_diss", "max_xi")
_NAME = re.compile(r"^[a-z0-9_-]+$")


@dataclass(frozen=True)
class Axis:
    name: str
    values: tuple[Any, ...]
    relative: bool = False  # values multiply the design's certified value (AxisKind.relative)


@dataclass(frozen=True)
class BaseCase:
    """One case of a base scenario: the scenario (as parsed TOML) and the case's slug."""

    label: str  # "<scenario name>/<slug>"
    scenario_file: Path
    spec: dict[str, Any] = field(repr=False)
    slug: str = ""


@dataclass(frozen=True)
class Adversarial:
    """The [adversarial] section: a search over transmission schedules."""

    channels: tuple[str, ...]
    intervals: int  # intervals per channel in one cycle of the schedule
    box: str  # "certified" or "outside"
    scale: float  # outside: the upper end is scale x tau_mati
    objective: str
    generations: int
    population: int
    seed: int
    fail_bound: float | None


@dataclass(frozen=True)
class Campaign:
    path: Path
    name: str
    title: str
    design: str | None  # a design `make designs` built
    plants: tuple[Path, ...]  # or plant files to design
    batch: int
    bases: tuple[BaseCase, ...]
    axes: tuple[Axis, ...]
    adversarial: Adversarial | None

    def axis(self, name: str) -> Axis | None:
        return next((a for a in self.axes if a.name == name), None)

    def points(self) -> Iterator[dict[str, Any]]:
        """Every combination of axis values, in a fixed order (the last axis varies fastest)."""
        names = [a.name for a in self.axes]
        for combo in itertools.product(*(a.values for a in self.axes)):
            yield dict(zip(names, combo, strict=True))

    @property
    def n_points(self) -> int:
        return math.prod(len(a.values) for a in self.axes)


def _fail(path: Path, msg: str) -> CampaignError:
    return CampaignError(f"campaign {path}: {msg}")


def _number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _check_value(path: Path, name: str, kind: AxisKind, v: object, relative: bool) -> Any:
    where = f"axis {name}"
    if kind.kind == "int":
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 2**53:
            raise _fail(path, f"{where}: {v!r} is not an integer in [0, 2^53]")
        return v
    if kind.kind in ("number", "probability"):
        if not _number(v):
            raise _fail(path, f"{where}: {v!r} is not a finite number")
        x = float(v)  # type: ignore[arg-type]
        if kind.kind == "probability" and not 0 <= x < 1:
            raise _fail(path, f"{where}: {x} is not a probability in [0, 1)")
        if name in ("eps", "slow_mati", "fast_mati", "slow_period", "fast_period", "duration_s"):
            if not x > 0:
                raise _fail(path, f"{where}: {x} must be > 0")
        elif x < 0:
            raise _fail(path, f"{where}: {x} must be >= 0")
        return x
    if kind.kind == "choice":
        if v not in kind.choices:
            raise _fail(path, f"{where}: {v!r} is not one of {', '.join(kind.choices)}")
        return v
    if kind.kind == "string":
        if not isinstance(v, str) or not _NAME.match(v):
            raise _fail(path, f"{where}: {v!r} must be a name (a-z, 0-9, _, -)")
        return v
    if not isinstance(v, dict) or not isinstance(v.get("kind"), str):
        raise _fail(path, f"{where}: {v!r} must be a table with a kind (as in a scenario file)")
    return v


def _axis_values(path: Path, name: str, spec: object) -> Axis:
    """An axis: a list of values, or a table with `values`, or a range."""
    kind = AXES[name]
    relative = False
    if isinstance(spec, list):
        raw: list[object] = spec
    elif isinstance(spec, dict) and kind.kind == "table" and "kind" in spec:
        raw = [spec]
    elif isinstance(spec, dict):
        extra = set(spec) - {"values", "start", "stop", "num", "log", "first", "count", "relative"}
        if extra:
            raise _fail(path, f"axis {name}: unknown key {sorted(extra)[0]!r}")
        relative = bool(spec.get("relative", False))
        if not isinstance(spec.get("relative", False), bool):
            raise _fail(path, f"axis {name}: relative must be true or false")
        if relative and not kind.relative:
            raise _fail(path, f"axis {name}: relative values apply only to slow_mati and fast_mati")
        if "values" in spec:
            raw = spec["values"] if isinstance(spec["values"], list) else [spec["values"]]
        elif "first" in spec or "count" in spec:
            first, count = spec.get("first", 0), spec.get("count")
            if not all(isinstance(x, int) and not isinstance(x, bool) for x in (first, count)):
                raise _fail(path, f"axis {name}: first and count must be integers")
            raw = list(range(first, first + count))  # type: ignore[operator]
        elif {"start", "stop", "num"} <= set(spec):
            start, stop, num = spec["start"], spec["stop"], spec["num"]
            if not (_number(start) and _number(stop)) or not isinstance(num, int):
                raise _fail(path, f"axis {name}: start and stop must be numbers, num an integer")
            if spec.get("log", False):
                if not (start > 0 and stop > 0):  # type: ignore[operator]
                    raise _fail(path, f"axis {name}: a log range needs start and stop > 0")
                raw = [float(x) for x in np.geomspace(start, stop, max(num, 0))]  # type: ignore[arg-type]
            else:
                raw = [float(x) for x in np.linspace(start, stop, max(num, 0))]  # type: ignore[arg-type]
            if kind.kind == "int":
                raw = [round(x) for x in raw]  # type: ignore[call-overload]
        else:
            raise _fail(
                path,
                f"axis {name}: give values = [...], first/count, or start/stop/num",
            )
    else:
        raw = [spec]
    if not raw:
        raise _fail(path, f"axis {name} is empty (no values)")
    values = tuple(_check_value(path, name, kind, v, relative) for v in raw)
    return Axis(name, values, relative)


def _read_toml(path: Path, what: str) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise CampaignError(f"cannot read {what} {path}: {e}") from e


def merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """`over` laid on `base`: tables merge key by key, everything else is replaced."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict) and "kind" not in v:
            out[k] = merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _bases(path: Path, raw: object) -> tuple[BaseCase, ...]:
    tables = raw if isinstance(raw, list) else [raw]
    if not tables or not all(isinstance(t, dict) for t in tables):
        raise _fail(path, "[scenario] must be a table (or [[scenario]] tables) with a file")
    out: list[BaseCase] = []
    for t in tables:
        extra = set(t) - SCENARIO_KEYS
        if extra:
            raise _fail(path, f"unknown key 'scenario.{sorted(extra)[0]}'")
        if not isinstance(t.get("file"), str):
            raise _fail(path, "scenario.file must name a harness scenario file")
        file = (path.parent / t["file"]).resolve()
        spec = _read_toml(file, "scenario")
        over = t.get("set", {})
        if not isinstance(over, dict):
            raise _fail(path, "scenario.set must be a table of scenario keys")
        spec = merge(spec, over)
        cases = spec.get("cases")
        if (
            not isinstance(cases, list)
            or not cases
            or not all(isinstance(c, dict) and isinstance(c.get("slug"), str) for c in cases)
        ):
            raise _fail(path, f"scenario {file} has no [[cases]] with slugs")
        slugs = [c["slug"] for c in cases]
        wanted = t.get("cases", slugs)
        if not isinstance(wanted, list) or not all(isinstance(s, str) for s in wanted):
            raise _fail(path, "scenario.cases must be a list of case slugs")
        if not wanted:
            raise _fail(path, f"scenario.cases for {file.name} is empty")
        for s in wanted:
            if s not in slugs:
                raise _fail(path, f"scenario {file.name} has no case {s!r} (cases: {slugs})")
            out.append(BaseCase(f"{spec.get('name', file.stem)}/{s}", file, spec, s))
    labels = [b.label for b in out]
    if len(set(labels)) != len(labels):
        raise _fail(path, "a base case is named twice")
    return tuple(out)


def _adversarial(path: Path, raw: object) -> Adversarial:
    if not isinstance(raw, dict):
        raise _fail(path, "[adversarial] must be a table")
    extra = set(raw) - ADVERSARIAL_KEYS
    if extra:
        raise _fail(path, f"unknown key 'adversarial.{sorted(extra)[0]}'")
    channels = raw.get("channels", ["slow", "fast"])
    if (
        not isinstance(channels, list)
        or not channels
        or not set(channels) <= {"slow", "fast"}
        or len(set(channels)) != len(channels)
    ):
        raise _fail(path, "adversarial.channels must be a non-empty list of slow, fast")

    def integer(key: str, dflt: int, lo: int, hi: int) -> int:
        v = raw.get(key, dflt)
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise _fail(path, f"adversarial.{key} must be an integer in [{lo}, {hi}]")
        return v

    box = raw.get("box", "certified")
    if box not in ("certified", "outside"):
        raise _fail(path, "adversarial.box must be 'certified' or 'outside'")
    scale = raw.get("scale", 1.0 if box == "certified" else 10.0)
    if not _number(scale) or not 1 <= scale <= 1000:
        raise _fail(path, "adversarial.scale must be a number in [1, 1000]")
    if box == "certified" and scale != 1:
        raise _fail(path, "adversarial.scale applies only to box = 'outside'")
    objective = raw.get("objective", "ub_last_fifth")
    if objective not in OBJECTIVES:
        raise _fail(path, f"adversarial.objective must be one of {', '.join(OBJECTIVES)}")
    fail_bound = raw.get("fail_bound")
    if fail_bound is not None and (not _number(fail_bound) or not fail_bound > 0):
        raise _fail(path, "adversarial.fail_bound must be a number > 0")
    return Adversarial(
        channels=tuple(channels),
        intervals=integer("intervals", 4, 1, 64),
        box=box,
        scale=float(scale),
        objective=objective,
        generations=integer("generations", 10, 1, 1000),
        population=integer("population", 8, 2, 1000),
        seed=integer("seed", 1, 0, 2**31),
        fail_bound=None if fail_bound is None else float(fail_bound),
    )


def load_campaign(path: Path) -> Campaign:
    """Read and check a campaign file.

    Parameters
    ----------
    path : Path
        The campaign file (TOML, docs/harness.md "Campaigns"); relative paths
        inside it are relative to its folder.

    Returns
    -------
    Campaign
        Designs, base cases and axes, every value checked.

    Raises
    ------
    CampaignError
        One line naming the file and what is wrong (unknown key or axis, empty
        axis, value out of range, a scenario or case that does not exist).
    """
    path = Path(path)
    raw = _read_toml(path, "campaign")
    extra = set(raw) - TOP_KEYS
    if extra:
        raise _fail(path, f"unknown key {sorted(extra)[0]!r}")
    name = raw.get("name")
    if not isinstance(name, str) or not _NAME.match(name):
        raise _fail(path, "name must be a non-empty name of a-z, 0-9, _ and -")
    design, plants = raw.get("design"), raw.get("plants")
    if (design is None) == (plants is None):
        raise _fail(path, "give either design = NAME (built by `make designs`) or plants = [...]")
    if design is not None and (not isinstance(design, str) or not _NAME.match(design)):
        raise _fail(path, "design must be the name of a design in build/design")
    plant_paths: tuple[Path, ...] = ()
    if plants is not None:
        if not isinstance(plants, list) or not all(isinstance(p, str) for p in plants):
            raise _fail(path, "plants must be a list of plant file paths")
        if not plants:
            raise _fail(path, "plants is empty")
        plant_paths = tuple((path.parent / p).resolve() for p in plants)
        for p in plant_paths:
            if not p.is_file():
                raise _fail(path, f"plant file {p} does not exist")
    batch = raw.get("batch", 50)
    if isinstance(batch, bool) or not isinstance(batch, int) or not 1 <= batch <= 10000:
        raise _fail(path, "batch (runs per task) must be an integer in [1, 10000]")
    if "scenario" not in raw:
        raise _fail(path, "needs a [scenario] table naming a harness scenario file")
    bases = _bases(path, raw["scenario"])
    axes_raw = raw.get("axes", {})
    if not isinstance(axes_raw, dict):
        raise _fail(path, "[axes] must be a table")
    axes = []
    for k, v in axes_raw.items():
        if k not in AXES:
            raise _fail(path, f"unknown axis {k!r} (axes: {', '.join(AXES)})")
        axes.append(_axis_values(path, k, v))
    if design is not None:
        for a in axes:
            if a.name in DESIGN_AXES:
                raise _fail(path, f"axis {a.name} makes one design per value: it needs plants")
    adversarial = _adversarial(path, raw["adversarial"]) if "adversarial" in raw else None
    title = raw.get("title", name)
    if not isinstance(title, str):
        raise _fail(path, "title must be a string")
    return Campaign(
        path=path.resolve(),
        name=name,
        title=title,
        design=design,
        plants=plant_paths,
        batch=batch,
        bases=bases,
        axes=tuple(axes),
        adversarial=adversarial,
    )
