"""Plant file (TOML) reading and validation.

The plant file states the matrices of `eqn: plant` under the paper's names,
the network nodes and protocols, the timing request, the observer gains (given,
or a parametrisation to search over), design options and signal ranges. Every
field is validated here; each problem raises :class:`PlantFileError` naming the
field, so the command line can print one line and exit with code 2.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from host_design.errors import PlantFileError

MATRICES = ("A11", "A12", "A21", "A22", "B1", "B2", "C1s", "C2s", "C2f")
GAINS = ("L1s", "L1f", "L2s", "L2f")
CHANNELS = ("slow", "fast", "input")
PROTOCOLS = ("single", "round_robin", "tod")
OBJECTIVES = ("eps_T", "gamma", "tau_mati_s")

# Capacities of firmware/include/spo/spo.h (defaults of its SPO_MAX_* macros).
MAX_NX, MAX_NZ, MAX_NY, MAX_NU, MAX_NODES, MAX_NODE_LEN = 10, 10, 10, 4, 16, 8
# Largest magnitude of a matrix or gain entry: beyond it the products formed by the
# design (A_H^T A_H, P A, ...) lose every significant digit or overflow; scale the model.
MAX_ENTRY = 1e9

_TOP_KEYS = {"name", "epsilon", *MATRICES, "node", "protocol", "timing", "gains", "design"}
_TOP_KEYS |= {"ranges", "x0", "z0", "note", "firmware"}
FLOWS = ("euler", "exact")
MAX_STEP_US = 1_000_000  # SPO_MAX_STEP_LIMIT_US of firmware/include/spo/spo.h
_PARAM_RE = re.compile(r"^\s*([+-]?)\s*(?:([0-9.eE+-]+)\s*\*\s*)?([A-Za-z_][A-Za-z0-9_]*)\s*$")


@dataclass(frozen=True)
class Node:
    """One network node: rows [first, first + count) of its channel's vector."""

    name: str
    channel: str
    first: int
    count: int


@dataclass(frozen=True)
class GainEntry:
    """One entry of a parametrised gain matrix: ``coef * params[name]`` or a constant."""

    const: float
    name: str | None = None
    coef: float = 0.0


@dataclass
class GainSpec:
    """Observer gains: given matrices, or affine parametrisation with a search box."""

    mode: str  # "given" | "search"
    entries: dict[str, list[list[GainEntry]]]
    params: dict[str, tuple[float, float]] = field(default_factory=dict)
    initial: dict[str, float] = field(default_factory=dict)

    def evaluate(self, values: dict[str, float]) -> dict[str, np.ndarray]:
        """The four gain matrices for parameter values ``values``."""
        out: dict[str, np.ndarray] = {}
        for gname, rows in self.entries.items():
            mat = np.zeros((len(rows), len(rows[0])))
            for i, row in enumerate(rows):
                for j, ent in enumerate(row):
                    mat[i, j] = ent.const if ent.name is None else ent.coef * values[ent.name]
            out[gname] = mat
        return out


@dataclass
class Options:
    """Design options (`[design]` table); None means "chosen by the tool"."""

    objective: str = "eps_T"
    a_rho_s: float | None = None
    a_rho_f: float | None = None
    lambda_s_star: float | None = None
    lambda_f_star: float | None = None
    eta_split_s: tuple[float, float, float] | None = None
    mu_frac: float = 0.6
    mu1_frac: float = 0.4
    theta_frac: float = 0.1
    grid: int = 5
    refine: int = 12


@dataclass(frozen=True)
class FirmwareOptions:
    """The `[firmware]` table: the flow between receptions and, optionally, its step."""

    flow: str = "euler"  # "euler" | "exact"
    step_us: int | None = None  # None: chosen by the tool


@dataclass
class Plant:
    """A validated plant file."""

    name: str
    epsilon: float
    mats: dict[str, np.ndarray]
    nodes: list[Node]
    protocol: dict[str, str]
    tau_mati_s: float
    tau_miati_s: float
    a_fast: float
    gains: GainSpec
    options: Options
    ranges: dict[str, float]
    x0: np.ndarray | None
    z0: np.ndarray | None
    note: str = ""
    firmware: FirmwareOptions = field(default_factory=FirmwareOptions)

    @property
    def n_x(self) -> int:
        return int(self.mats["A11"].shape[0])

    @property
    def n_z(self) -> int:
        return int(self.mats["A22"].shape[0])

    @property
    def n_ys(self) -> int:
        return int(self.mats["C1s"].shape[0])

    @property
    def n_yf(self) -> int:
        return int(self.mats["C2f"].shape[0])

    @property
    def n_u(self) -> int:
        return int(self.mats["B1"].shape[1])

    def channel_nodes(self, channel: str) -> list[Node]:
        return [n for n in self.nodes if n.channel == channel]


def _matrix(raw: Any, fieldname: str, shape: tuple[int | None, int | None]) -> np.ndarray:
    """Normalise a list of rows into a 2-D float array of the expected shape."""
    if not isinstance(raw, list) or not raw or not all(isinstance(r, list) for r in raw):
        raise PlantFileError(fieldname, "must be a non-empty list of rows (list of lists)")
    widths = {len(r) for r in raw}
    if len(widths) != 1 or 0 in widths:
        raise PlantFileError(fieldname, f"rows have different or zero lengths {sorted(widths)}")
    for r in raw:
        for v in r:
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise PlantFileError(fieldname, f"entry {v!r} is not a number")
    mat = np.array(raw, dtype=float)
    if not np.all(np.isfinite(mat)):
        raise PlantFileError(fieldname, "contains a non-finite value (nan or inf)")
    if np.any(np.abs(mat) > MAX_ENTRY):
        raise PlantFileError(
            fieldname, f"entry {float(np.max(np.abs(mat))):g} exceeds {MAX_ENTRY:g} in magnitude"
        )
    rows, cols = shape
    if (rows is not None and mat.shape[0] != rows) or (cols is not None and mat.shape[1] != cols):
        want = f"{rows if rows is not None else '?'}x{cols if cols is not None else '?'}"
        raise PlantFileError(fieldname, f"has shape {mat.shape[0]}x{mat.shape[1]}, expected {want}")
    return mat


def _square(doc: dict[str, Any], key: str) -> np.ndarray:
    mat = _matrix(doc[key], key, (None, None))
    if mat.shape[1] != mat.shape[0]:
        raise PlantFileError(key, f"must be square, has shape {mat.shape[0]}x{mat.shape[1]}")
    return mat


def _number(
    table: dict[str, Any],
    key: str,
    fieldname: str,
    *,
    default: float | None = None,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = True,
    hi_open: bool = False,
) -> float | None:
    if key not in table:
        return default
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise PlantFileError(fieldname, f"must be a finite number, got {v!r}")
    v = float(v)
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise PlantFileError(fieldname, f"must be {'>' if lo_open else '>='} {lo}, got {v}")
    if hi is not None and (v > hi or (hi_open and v == hi)):
        raise PlantFileError(fieldname, f"must be {'<' if hi_open else '<='} {hi}, got {v}")
    return v


def _table(doc: dict[str, Any], key: str, allowed: set[str]) -> dict[str, Any]:
    t = doc.get(key, {})
    if not isinstance(t, dict):
        raise PlantFileError(key, "must be a table")
    unknown = sorted(set(t) - allowed)
    if unknown:
        raise PlantFileError(f"{key}.{unknown[0]}", f"unknown key (allowed: {sorted(allowed)})")
    return t


def observable(a: np.ndarray, c: np.ndarray) -> bool:
    """Rank test of the observability matrix, with a relative SVD tolerance."""
    n = a.shape[0]
    blocks = [c]
    for _ in range(n - 1):
        blocks.append(blocks[-1] @ a)
    obs = np.vstack(blocks)
    s = np.linalg.svd(obs, compute_uv=False)
    return bool(s.size >= n and s[n - 1] > 1e-9 * max(1.0, s[0]))


def _gain_entry(v: Any, fieldname: str, params: dict[str, tuple[float, float]]) -> GainEntry:
    if isinstance(v, bool):
        raise PlantFileError(fieldname, f"entry {v!r} is not a number or parameter name")
    if isinstance(v, int | float):
        if not math.isfinite(v):
            raise PlantFileError(fieldname, "contains a non-finite value")
        if abs(v) > MAX_ENTRY:
            raise PlantFileError(fieldname, f"entry {v:g} exceeds {MAX_ENTRY:g} in magnitude")
        return GainEntry(const=float(v))
    if isinstance(v, str):
        m = _PARAM_RE.match(v)
        if not m:
            raise PlantFileError(fieldname, f"entry {v!r} is not of the form [-][coef*]name")
        sign, coef, name = m.groups()
        if name not in params:
            raise PlantFileError(fieldname, f"parameter {name!r} is not declared in gains.params")
        try:
            c = float(coef) if coef else 1.0
        except ValueError:
            raise PlantFileError(fieldname, f"entry {v!r}: {coef!r} is not a number") from None
        if not (math.isfinite(c) and abs(c) <= MAX_ENTRY):
            raise PlantFileError(fieldname, f"entry {v!r}: coefficient must be finite, <= 1e9")
        return GainEntry(const=0.0, name=name, coef=-c if sign == "-" else c)
    raise PlantFileError(fieldname, f"entry {v!r} is not a number or parameter name")


def _gains(doc: dict[str, Any], dims: dict[str, tuple[int, int]]) -> GainSpec:
    t = _table(doc, "gains", {"mode", "params", "initial", *GAINS})
    mode = t.get("mode", "given")
    if mode not in ("given", "search"):
        raise PlantFileError("gains.mode", f"must be 'given' or 'search', got {mode!r}")
    params: dict[str, tuple[float, float]] = {}
    initial: dict[str, float] = {}
    if mode == "search":
        raw = t.get("params")
        if not isinstance(raw, dict) or not raw:
            raise PlantFileError("gains.params", "search mode needs a table name = [lo, hi]")
        for name, box in raw.items():
            ok = isinstance(box, list) and len(box) == 2
            ok = ok and all(isinstance(b, int | float) and not isinstance(b, bool) for b in box)
            if not ok or not all(math.isfinite(b) for b in box) or not box[0] < box[1]:
                raise PlantFileError(f"gains.params.{name}", "must be [lo, hi] with lo < hi")
            if max(abs(box[0]), abs(box[1])) > MAX_ENTRY:
                raise PlantFileError(f"gains.params.{name}", f"bounds exceed {MAX_ENTRY:g}")
            params[name] = (float(box[0]), float(box[1]))
        raw_init = t.get("initial", {})
        if not isinstance(raw_init, dict):
            raise PlantFileError("gains.initial", "must be a table name = value")
        for name, v in raw_init.items():
            if name not in params:
                raise PlantFileError(f"gains.initial.{name}", "is not a declared parameter")
            lo, hi = params[name]
            if not isinstance(v, int | float) or isinstance(v, bool) or not lo <= v <= hi:
                raise PlantFileError(f"gains.initial.{name}", f"must be a number in [{lo}, {hi}]")
            initial[name] = float(v)
    elif "params" in t or "initial" in t:
        raise PlantFileError("gains.params", "only allowed with mode = 'search'")
    entries: dict[str, list[list[GainEntry]]] = {}
    for g in GAINS:
        fname = f"gains.{g}"
        rows, cols = dims[g]
        if g not in t:
            raise PlantFileError(fname, f"missing ({rows}x{cols} list of rows)")
        raw = t[g]
        if not isinstance(raw, list) or not all(isinstance(r, list) for r in raw):
            raise PlantFileError(fname, "must be a list of rows")
        if len(raw) != rows or any(len(r) != cols for r in raw):
            got = f"{len(raw)}x{len(raw[0]) if raw else 0}"
            raise PlantFileError(fname, f"has shape {got}, expected {rows}x{cols}")
        entries[g] = [[_gain_entry(v, fname, params) for v in r] for r in raw]
    used = {e.name for rows_ in entries.values() for r in rows_ for e in r if e.name}
    unused = sorted(set(params) - used)
    if unused:
        raise PlantFileError(f"gains.params.{unused[0]}", "is declared but used by no gain")
    return GainSpec(mode=mode, entries=entries, params=params, initial=initial)


def _nodes(doc: dict[str, Any], sizes: dict[str, int]) -> list[Node]:
    raw = doc.get("node")
    if raw is None:
        return [Node(name=ch, channel=ch, first=0, count=sizes[ch]) for ch in CHANNELS]
    if not isinstance(raw, list) or not all(isinstance(n, dict) for n in raw):
        raise PlantFileError("node", "must be an array of tables [[node]]")
    nodes: list[Node] = []
    names: set[str] = set()
    for i, n in enumerate(raw):
        f = f"node[{i}]"
        unknown = sorted(set(n) - {"name", "channel", "first", "count"})
        if unknown:
            raise PlantFileError(f"{f}.{unknown[0]}", "unknown key")
        name = n.get("name", f"node{i}")
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]{1,32}", name):
            raise PlantFileError(
                f"{f}.name", f"must be 1..32 characters of [A-Za-z0-9_.-], got {name!r}"
            )
        if name in names:
            raise PlantFileError(f"{f}.name", f"must be unique, {name!r} is used twice")
        names.add(name)
        ch = n.get("channel")
        if ch not in CHANNELS:
            raise PlantFileError(f"{f}.channel", f"must be one of {list(CHANNELS)}, got {ch!r}")
        first, count = n.get("first"), n.get("count")
        for k, v in (("first", first), ("count", count)):
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise PlantFileError(f"{f}.{k}", f"must be a non-negative integer, got {v!r}")
        assert isinstance(first, int) and isinstance(count, int)
        if count < 1 or count > MAX_NODE_LEN:
            raise PlantFileError(f"{f}.count", f"must be in 1..{MAX_NODE_LEN}, got {count}")
        nodes.append(Node(name=name, channel=ch, first=first, count=count))
    for ch in CHANNELS:
        mine = sorted((n for n in nodes if n.channel == ch), key=lambda n: n.first)
        pos = 0
        for n in mine:
            if n.first != pos:
                what = "overlaps the previous node" if n.first < pos else f"leaves rows {pos}.."
                raise PlantFileError(f"node {n.name!r}", f"{what} of channel {ch}")
            pos += n.count
        if pos != sizes[ch]:
            raise PlantFileError(
                f"node (channel {ch})", f"nodes cover {pos} rows, the channel has {sizes[ch]}"
            )
    if len(nodes) > MAX_NODES:
        raise PlantFileError("node", f"{len(nodes)} nodes exceed the firmware's {MAX_NODES}")
    order = {ch: i for i, ch in enumerate(CHANNELS)}
    return sorted(nodes, key=lambda n: (order[n.channel], n.first))


def parse_plant(doc: dict[str, Any], default_name: str = "plant") -> Plant:
    """Validate a parsed TOML document and return the :class:`Plant`."""
    unknown = sorted(set(doc) - _TOP_KEYS)
    if unknown:
        raise PlantFileError(unknown[0], f"unknown key (allowed: {sorted(_TOP_KEYS)})")
    name = doc.get("name", default_name)
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]{1,64}", name):
        raise PlantFileError("name", "must be 1..64 characters of [A-Za-z0-9_.-]")
    if "epsilon" not in doc:
        raise PlantFileError("epsilon", "missing")
    eps = _number(doc, "epsilon", "epsilon", lo=0.0, hi=1.0, hi_open=True)
    assert eps is not None
    for m in MATRICES:
        if m not in doc:
            raise PlantFileError(m, "missing")
    a11, a22 = _square(doc, "A11"), _square(doc, "A22")
    nx, nz = a11.shape[0], a22.shape[0]
    b1 = _matrix(doc["B1"], "B1", (nx, None))
    nu = b1.shape[1]
    c1s = _matrix(doc["C1s"], "C1s", (None, nx))
    c2f = _matrix(doc["C2f"], "C2f", (None, nz))
    nys, nyf = c1s.shape[0], c2f.shape[0]
    mats = {
        "A11": a11,
        "A12": _matrix(doc["A12"], "A12", (nx, nz)),
        "A21": _matrix(doc["A21"], "A21", (nz, nx)),
        "A22": a22,
        "B1": b1,
        "B2": _matrix(doc["B2"], "B2", (nz, nu)),
        "C1s": c1s,
        "C2s": _matrix(doc["C2s"], "C2s", (nyf, nx)),
        "C2f": c2f,
    }
    for what, n, cap in (("A11", nx, MAX_NX), ("A22", nz, MAX_NZ), ("B1", nu, MAX_NU)):
        if n > cap:
            raise PlantFileError(what, f"dimension {n} exceeds the firmware capacity {cap}")
    for what, n in (("C1s", nys), ("C2f", nyf)):
        if n > MAX_NY:
            raise PlantFileError(what, f"{n} outputs exceed the firmware capacity {MAX_NY}")
    s = np.linalg.svd(a22, compute_uv=False)
    if s[-1] <= 1e-10 * max(1.0, s[0]):
        raise PlantFileError("A22", f"must be invertible (smallest singular value {s[-1]:.3g})")
    if not observable(a11, c1s):
        raise PlantFileError("C1s", "the pair (A11, C1s) is not observable")
    if not observable(a22, c2f):
        raise PlantFileError("C2f", "the pair (A22, C2f) is not observable")

    nodes = _nodes(doc, {"slow": nys, "fast": nyf, "input": nu})
    pt = _table(doc, "protocol", {"slow", "fast"})
    protocol: dict[str, str] = {}
    for ch in ("slow", "fast"):
        p = pt.get(ch, "single")
        if p not in PROTOCOLS:
            raise PlantFileError(f"protocol.{ch}", f"must be one of {list(PROTOCOLS)}, got {p!r}")
        count = sum(1 for n in nodes if n.channel == ch)
        if p == "single" and count != 1:
            raise PlantFileError(
                f"protocol.{ch}", f"'single' needs one node, channel has {count}; use round_robin"
            )
        protocol[ch] = p

    tt = _table(doc, "timing", {"tau_mati_s", "tau_miati_s", "a"})
    if "tau_mati_s" not in tt:
        raise PlantFileError("timing.tau_mati_s", "missing (requested slow MATI, seconds)")
    # microseconds, uint32 in the firmware: 1 us .. 4000 s
    tau_s = _number(tt, "tau_mati_s", "timing.tau_mati_s", lo=1e-6, lo_open=False, hi=4000.0)
    assert tau_s is not None
    tau_mi = _number(tt, "tau_miati_s", "timing.tau_miati_s", default=tau_s, lo=1e-6, lo_open=False)
    assert tau_mi is not None
    if tau_mi > tau_s:
        raise PlantFileError("timing.tau_miati_s", f"{tau_mi} exceeds tau_mati_s = {tau_s}")
    a_fast = _number(tt, "a", "timing.a", default=0.5, lo=0.0, hi=0.5)
    assert a_fast is not None

    gains = _gains(doc, {"L1s": (nx, nys), "L1f": (nx, nyf), "L2s": (nz, nys), "L2f": (nz, nyf)})
    options = _options(doc)

    rt = _table(doc, "ranges", {"x", "z", "y_s", "y_f", "u"})
    ranges: dict[str, float] = {}
    for k in ("x", "z", "y_s", "y_f", "u"):
        v = _number(rt, k, f"ranges.{k}", default=10.0, lo=0.0, hi=1e6)
        assert v is not None
        ranges[k] = v

    x0 = None if "x0" not in doc else _matrix([doc["x0"]], "x0", (1, nx))[0]
    z0 = None if "z0" not in doc else _matrix([doc["z0"]], "z0", (1, nz))[0]
    note = doc.get("note", "")
    if not isinstance(note, str):
        raise PlantFileError("note", "must be a string")
    firmware = _firmware(doc)
    return Plant(
        name=name,
        epsilon=eps,
        mats=mats,
        nodes=nodes,
        protocol=protocol,
        tau_mati_s=tau_s,
        tau_miati_s=tau_mi,
        a_fast=a_fast,
        gains=gains,
        options=options,
        ranges=ranges,
        x0=x0,
        z0=z0,
        note=note,
        firmware=firmware,
    )


def _firmware(doc: dict[str, Any]) -> FirmwareOptions:
    t = _table(doc, "firmware", {"flow", "step_us"})
    flow = t.get("flow", "euler")
    if flow not in FLOWS:
        raise PlantFileError("firmware.flow", f"must be one of {list(FLOWS)}, got {flow!r}")
    step = t.get("step_us")
    if step is not None and (
        not isinstance(step, int) or isinstance(step, bool) or not 1 <= step <= MAX_STEP_US
    ):
        raise PlantFileError("firmware.step_us", f"must be an integer in 1..{MAX_STEP_US}")
    return FirmwareOptions(flow=flow, step_us=step)


def _options(doc: dict[str, Any]) -> Options:
    keys = {"objective", "a_rho_s", "a_rho_f", "lambda_s_star", "lambda_f_star", "eta_split_s"}
    keys |= {"mu_frac", "mu1_frac", "theta_frac", "grid", "refine"}
    t = _table(doc, "design", keys)
    o = Options()
    obj = t.get("objective", "eps_T")
    if obj not in OBJECTIVES:
        raise PlantFileError("design.objective", f"must be one of {list(OBJECTIVES)}, got {obj!r}")
    o.objective = obj
    # a_rho far outside the grid 1e-3..1e2 makes Lambda11 or the LMI scaling degenerate
    o.a_rho_s = _number(t, "a_rho_s", "design.a_rho_s", lo=1e-9, lo_open=False, hi=1e9)
    o.a_rho_f = _number(t, "a_rho_f", "design.a_rho_f", lo=1e-9, lo_open=False, hi=1e9)
    o.lambda_s_star = _number(
        t, "lambda_s_star", "design.lambda_s_star", lo=0.0, hi=1.0, hi_open=True
    )
    o.lambda_f_star = _number(
        t, "lambda_f_star", "design.lambda_f_star", lo=0.0, hi=1.0, hi_open=True
    )
    if "eta_split_s" in t:
        sp = t["eta_split_s"]
        ok = isinstance(sp, list) and len(sp) == 3
        ok = ok and all(isinstance(v, int | float) and not isinstance(v, bool) for v in sp)
        if not ok or not all(math.isfinite(v) and v > 0 for v in sp):
            raise PlantFileError("design.eta_split_s", "must be three positive weights")
        o.eta_split_s = (float(sp[0]), float(sp[1]), float(sp[2]))
    frac = {"lo": 1e-6, "lo_open": False, "hi": 1.0, "hi_open": True}
    mu = _number(t, "mu_frac", "design.mu_frac", default=0.6, **frac)  # type: ignore[arg-type]
    mu1 = _number(t, "mu1_frac", "design.mu1_frac", default=0.4, **frac)  # type: ignore[arg-type]
    assert mu is not None and mu1 is not None
    if mu1 >= mu:
        raise PlantFileError("design.mu1_frac", f"must be < mu_frac = {mu}, got {mu1}")
    o.mu_frac, o.mu1_frac = mu, mu1
    th = _number(t, "theta_frac", "design.theta_frac", default=0.1, lo=1e-6, lo_open=False, hi=10.0)
    assert th is not None
    o.theta_frac = th
    for k, lo, hi in (("grid", 2, 50), ("refine", 0, 200)):
        if k in t:
            v = t[k]
            if not isinstance(v, int) or isinstance(v, bool) or not lo <= v <= hi:
                raise PlantFileError(f"design.{k}", f"must be an integer in {lo}..{hi}")
            setattr(o, k, v)
    return o


def load_plant(path: str | Path) -> Plant:
    """Read and validate a plant file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise PlantFileError(str(p), f"cannot read file ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise PlantFileError(str(p), "is not UTF-8 text") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PlantFileError(str(p), f"is not valid TOML ({exc})") from None
    return parse_plant(doc, default_name=p.stem)
