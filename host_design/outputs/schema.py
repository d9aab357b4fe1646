"""design.json: its schema, and its one reader in Python.

:data:`SCHEMA` lists every key of design.json with the type of its value; it is
the one definition of the file's layout. The writer (host_design.outputs.output) is
tested against it (every key it writes is here and every key here is written),
docs/design.md documents each key (tested), and :func:`read_design_json`
checks a file against it and returns a typed :class:`DesignDocument`. The
harness analysis (spo_harness.design, spo_harness.certified) reads design.json
only through this module. Unknown keys are errors: a key added to the writer
must be added here.

Matrix shapes are given in the dimensions of the design: n_x, n_z (from
plant.A11 and plant.A22), n_u (columns of plant.B1), n_ys, n_yf (rows of
plant.C1s and plant.C2s) and n_es = n_ys + n_u.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from host_design.errors import DesignJsonError
from host_design.plant.plant import CHANNELS, FIRMWARE, FLOWS, GAINS, MATRICES, PROTOCOLS
from host_design.plant.reading import ReadRefused, read_limited

MAX_BYTES = 16 << 20  # a design of the firmware's largest size is about 100 kB
# The plant matrices whose shapes define n_x, n_z, n_u, n_ys, n_yf.
DEFINING = ("plant.A11", "plant.A22", "plant.B1", "plant.C1s", "plant.C2s")


@dataclass(frozen=True)
class Number:
    """A JSON number; ``finite``: never null (non-finite values are written as null)."""

    finite: bool = False
    ge: float | None = None  # lower bound (inclusive)
    gt: float | None = None  # lower bound (exclusive)


@dataclass(frozen=True)
class Integer:
    """An integer-valued JSON number in [lo, hi]."""

    lo: int
    hi: int


@dataclass(frozen=True)
class Flag:
    """true or false."""


@dataclass(frozen=True)
class Text:
    """A string; ``choices``: one of them."""

    choices: tuple[str, ...] = ()


@dataclass(frozen=True)
class Matrix:
    """A matrix as a non-empty list of equal-length rows of finite numbers."""

    rows: str | None  # a dimension name, or None: any (and it defines the dimension)
    cols: str | None


@dataclass(frozen=True)
class NumberMap:
    """An object whose keys are free (parameter names) and whose values are numbers."""


@dataclass(frozen=True)
class NodeList:
    """The node list: all slow, then fast, then input nodes, covering every row once."""


Spec = Number | Integer | Flag | Text | Matrix | NumberMap | NodeList | Mapping[str, Any]

_N = Number()
_FINITE = Number(finite=True)
_BOUND = Number(ge=0.0)  # a constant of eqn: DISS (null when nothing certifies)
_PROTOCOL = {
    "kind": Text(PROTOCOLS), "nodes": Integer(1, 255), "a_W": _N, "abar_W": _N,
    "lambda": _N, "M": _N,
}  # fmt: skip
# null for the Euler flow, which has no tables
_TABLE_QUANT = {k: _N for k in ("max_rel_row_quant_error", "drift_bound_per_s",
                                "piece_error_bound")}  # fmt: skip
_CONDITION = {"lambda_max": _N, "margin": _N, "solver": Text(), "P_min_eig": _N}
_APPENDIX = (
    "eta_s1 eta_s2 eta_s3 eta_11 eta_12 a_Vs_v1 a_Vs_v2 a_s a_f a_Vs abar_Vs a_Vf abar_Vf "
    "a_Us abar_Us a_Uf abar_Uf b1 b2 b3 b3_0 a_Delta1 a_Delta2 a_Delta3 lambda1 lambda2 "
    "lambda3 lambda4 lambda5 Lambda11 mu mu1 lambda_tilde lam quad_a quad_b quad_c d_max d "
    "a_d a_v a_U abar_U eps_star r_U k rate k_sharp rate_sharp gamma_v1 gamma_v2 gamma_udot "
    "gamma_v1_paper_formula gamma_v2_paper_formula gamma_udot_paper_formula"
).split()
# The methods whose certificates design.json carries (host_design.outputs.result.METHOD_KEYS)
# and each one's own numbers in ``certificates.<method>`` (docs/design.md).
_DIRECT_CONSTANTS = tuple(
    "T_s T_f T_s_best T_f_best t_factor ref_s ref_f L_s L_f gamma_s gamma_f c_f2 lambda_s "
    "lambda_f lambda_s_star lambda_f_star eta_s eta_f alpha rate_U g_u g_v1 g_v2 a_U abar_U "
    "lam_max margin sigma".split()
)
METHOD_CONSTANTS: dict[str, tuple[str, ...]] = {
    "direct": _DIRECT_CONSTANTS,
    "direct_max": _DIRECT_CONSTANTS,
    "singular_perturbation": tuple(
        "T_star d kappa rho kappa2 d_cap g_e g_v kappa_s theta_frac a_v a_U abar_U mu "
        "eps_star_mu".split()
    ),
    "paper_chain": ("k_sharp", "rate_sharp"),
}
ISSUED_METHODS = ("direct", "singular_perturbation", "none")
# the boxes whose conservatism is measured, and those the falsification attacks
MEASURED_BOXES = ("direct", "direct_max", "singular_perturbation")
FALSIFIED_BOXES = ("direct", "direct_max")
_CERT_COMMON = {
    "certified": Flag(), "eps_star": _N, "tau_mati_s": _N, "tau_mati_f": _N,
    "tau_mati_u": _N, "k": _N, "rate": _N, "gamma_v1": _N, "gamma_v2": _N,
    "gamma_udot": _N, "assumes_v2_zero": Flag(), "reason": Text(),
}  # fmt: skip
_EDGE = {
    "measured": Flag(), "tau_s": _N, "tau_f": _N, "h_s_max": _N, "h_f_max": _N,
    "s_open": Flag(), "f_open": Flag(), "ratio_s": _N, "ratio_f": _N, "box_stable": Flag(),
}  # fmt: skip
_FALSIFIED = {
    "measured": Flag(), "holds": Flag(), "flow_excess": _N, "jump_excess": _N,
    "growth_margin": _N, "worst_growth": _N, "steps": Integer(0, 2**53),
}  # fmt: skip
_PLANT_SHAPES = {
    "A11": ("n_x", "n_x"), "A12": ("n_x", "n_z"), "A21": ("n_z", "n_x"), "A22": ("n_z", "n_z"),
    "B1": ("n_x", "n_u"), "B2": ("n_z", "n_u"), "C1s": ("n_ys", "n_x"),
    "C2s": ("n_yf", "n_x"), "C2f": ("n_yf", "n_z"),
}  # fmt: skip
_GAIN_SHAPES = {
    "L1s": ("n_x", "n_ys"), "L1f": ("n_x", "n_yf"), "L2s": ("n_z", "n_ys"),
    "L2f": ("n_z", "n_yf"),
}  # fmt: skip

# Every key of design.json, in the order the writer writes them.
SCHEMA: dict[str, Spec] = {
    "name": Text(),
    "tool": {"name": Text(), "version": Text()},
    "note": Text(),
    "plant": {"epsilon": Number(finite=True, gt=0.0),
              **{k: Matrix(*_PLANT_SHAPES[k]) for k in MATRICES}},
    "nodes": NodeList(),
    "protocol": {"slow": _PROTOCOL, "fast": _PROTOCOL},
    "gains": {**{k: Matrix(*_GAIN_SHAPES[k]) for k in GAINS}, "params": NumberMap(),
              "mode": Text(("given", "search"))},
    "lmi": {"P_s": Matrix("n_x", "n_x"), "P_f": Matrix("n_z", "n_z"), "gamma_s": _N,
            "gamma_f": _N, "a_rho_s": _N, "a_rho_f": _N, "eta_1": _N},
    "mati": {k: _N for k in ("L_s", "L_f", "T_s", "tau_mati_s", "lambda_s_star", "eta_s",
                             "T_star", "lambda_f_star", "eps_star", "tau_mati_f",
                             "eps_star_T_star")},
    "timing": {**{k: Number(finite=True, gt=0.0) for k in (
        "tau_mati_s", "tau_miati_s", "tau_mati_f", "tau_miati_f", "tau_mati_u")},
        "a": _FINITE, "input_with_slow": Flag()},
    "certificate": {
        "method": Text(ISSUED_METHODS), "eps": Number(finite=True, gt=0.0),
        "certified": Flag(), "needs_miati": Flag(),
        **{k: v for k, v in _CERT_COMMON.items()
           if k not in ("certified", "eps_star", "assumes_v2_zero")},
        "refusals": {m: Text() for m in METHOD_CONSTANTS},
    },
    "eps_certified": Flag(),
    "diss": {"gamma_v1": _BOUND, "gamma_v2": _BOUND, "gamma_udot": _BOUND, "k": _BOUND,
             "rate": _BOUND, "certified": Flag(), "assumes_v2_zero": Flag()},
    "appendix": {k: _N for k in _APPENDIX},
    "coords": {"Hx": Matrix("n_z", "n_x"), "Hys": Matrix("n_z", "n_ys"),
               "Hus": Matrix("n_z", "n_u"), "Hv2": Matrix("n_z", "n_yf")},
    "matrices": {
        "A11f": Matrix("n_z", "n_z"), "D": Matrix("n_x", "n_z"), "A11r": Matrix("n_x", "n_x"),
        "A12r": Matrix("n_x", "n_ys"), "A13r": Matrix("n_x", "n_u"),
        "A15r": Matrix("n_x", "n_yf"), "A12s": Matrix("n_x", "n_es"),
        "A21s": Matrix("n_es", "n_x"), "A22s": Matrix("n_es", "n_es"),
        "AHs": Matrix("n_es", "n_x"), "AHf": Matrix("n_yf", "n_z"),
    },
    "certificates": {
        "condition_1": _CONDITION, "condition_2": _CONDITION,
        "lemma_phi_s": {"fall_time": _N, "tau_mati_s": _N, "residual": _N},
        "tau_mati_s_below_T_s": Flag(), "A11f_max_real_eig": _N,
        **{m: {**_CERT_COMMON, **{k: _N for k in keys}} for m, keys in METHOD_CONSTANTS.items()},
    },
    "conservatism": {
        "measured": Flag(), "exact": Flag(), "figure": Text(), "grid_points": Integer(0, 1000),
        "h_s_min": _N, "h_s_max": _N, "h_f_min": _N, "h_f_max": _N, "stable_fraction": _N,
        "boxes": {b: _EDGE for b in MEASURED_BOXES},
        "falsification": {b: _FALSIFIED for b in FALSIFIED_BOXES},
    },
    "euler": {"max_stable_step_s": _N, "recommended_step_s": _N},
    "fixed": {"q_sig": Integer(0, 31), "q_coef": Integer(0, 31), "sig_range": _N,
              "coef_max": _N, "max_rel_quant_error": _N},
    "flow": {"kind": Text(FLOWS), "step_us": Integer(1, FIRMWARE.max_step_us),
             "n_pow": Integer(0, FIRMWARE.max_pow), "table_bytes": Integer(0, 2**53),
             "table_bytes_fixed": Integer(0, 2**53),
             "quantisation": {b: _TABLE_QUANT for b in ("float32", "fixed")}},
    "ranges": {k: _N for k in ("x", "z", "y_s", "y_f", "u")},
    "search": {"evaluations": Integer(0, 2**53), "objective": Text(), "score": _N},
}  # fmt: skip


def schema_keys(spec: Mapping[str, Spec] = SCHEMA, prefix: str = "") -> list[str]:
    """Every key path of the schema (``"mati.eps_star"``), sections included."""
    out: list[str] = []
    for k, v in spec.items():
        out.append(prefix + k)
        if isinstance(v, Mapping):
            out += schema_keys(v, prefix + k + ".")
    return out


@dataclass(frozen=True)
class DocNode:
    """One node of design.json ``nodes``."""

    name: str
    channel: str  # "slow", "fast" or "input"
    first: int
    count: int


@dataclass(frozen=True)
class DesignDocument:
    """A design.json checked against :data:`SCHEMA`.

    Attributes
    ----------
    path : pathlib.Path or None
        Where it was read from.
    sha256 : str
        SHA-256 of its bytes (what the generated sources carry).
    raw : dict
        The whole document, as parsed.
    name : str
        Design name.
    epsilon : float
        The plant's epsilon.
    mats : Mapping[str, numpy.ndarray]
        The nine plant matrices.
    gains : Mapping[str, numpy.ndarray]
        L1s, L1f, L2s, L2f.
    coords : Mapping[str, numpy.ndarray]
        Hx, Hys, Hus, Hv2: delta_y = delta_z - (Hx dx + Hys (e_ys + v1hat) + Hv2 v2hat
        + Hus e_us).
    nodes : tuple of DocNode
        In the firmware's order.
    protocols : Mapping[str, str]
        Protocol kind of the ``"slow"`` and ``"fast"`` channels.
    timing : Mapping[str, float]
        The ``timing`` section's MATIs and MIATIs, seconds.
    diss : Mapping[str, float]
        gamma_v1, gamma_v2, gamma_udot, k, rate of the issued certificate (NaN when
        nothing certifies).
    method : str
        The method that issued the certificate (``certificate.method``; ``none``).
    needs_miati : bool
        Whether it also needs intervals of at least the MIATIs (``certificate.needs_miati``).
    reason : str
        Why that method was issued, or why none could be (``certificate.reason``).
    refusals : Mapping[str, str]
        Each method's refusal reason ("" when it certifies).
    eps_star : float or None
        eps* of the repaired singular-perturbation chain
        (``certificates.singular_perturbation.eps_star``; None when it computed none).
    paper_eps_star : float or None
        eps* of the paper's chain made sound (``mati.eps_star``).
    eps_certified, diss_certified, assumes_v2_zero : bool
        Flags of the issued certificate.
    q_sig, q_coef : int
        Fixed-point formats.
    """

    path: Path | None
    sha256: str
    raw: dict[str, Any]
    name: str
    epsilon: float
    mats: Mapping[str, np.ndarray]
    gains: Mapping[str, np.ndarray]
    coords: Mapping[str, np.ndarray]
    nodes: tuple[DocNode, ...]
    protocols: Mapping[str, str]
    timing: Mapping[str, float]
    diss: Mapping[str, float]
    method: str
    needs_miati: bool
    reason: str
    refusals: Mapping[str, str]
    eps_star: float | None
    paper_eps_star: float | None
    eps_certified: bool
    diss_certified: bool
    assumes_v2_zero: bool
    q_sig: int
    q_coef: int

    @property
    def n_x(self) -> int:
        """Number of slow states."""
        return int(self.mats["A11"].shape[0])

    @property
    def n_z(self) -> int:
        """Number of fast states."""
        return int(self.mats["A22"].shape[0])


class _Checker:
    """Walks a document along the schema; the dimensions are fixed as they are met."""

    def __init__(self) -> None:
        self.dims: dict[str, int] = {}

    def section(self, obj: object, spec: Mapping[str, Spec], where: str) -> None:
        if not isinstance(obj, dict):
            raise DesignJsonError(f"{where.rstrip('.') or 'the top level'} must be an object")
        # the matrices that define the dimensions are checked before those sized by them
        order = sorted(spec, key=lambda k: where + k not in DEFINING)
        for key in order:
            sub = spec[key]
            if key not in obj:
                raise DesignJsonError(f"missing key {where}{key}")
            self.value(obj[key], sub, where + key)
        unknown = [k for k in obj if k not in spec]
        if unknown:
            raise DesignJsonError(f"unknown key {where}{unknown[0]} (not in the schema)")

    def value(self, v: object, spec: Spec, name: str) -> None:
        if isinstance(spec, Mapping):
            self.section(v, spec, name + ".")
        elif isinstance(spec, Number):
            self.number(v, spec, name)
        elif isinstance(spec, Integer):
            integer(v, name, spec.lo, spec.hi)
        elif isinstance(spec, Flag):
            if not isinstance(v, bool):
                raise DesignJsonError(f"{name} must be true or false")
        elif isinstance(spec, Text):
            if not isinstance(v, str):
                raise DesignJsonError(f"{name} must be a string")
            if spec.choices and v not in spec.choices:
                raise DesignJsonError(f"{name} is {v!r}, expected {_either(spec.choices)}")
        elif isinstance(spec, Matrix):
            self.matrix(v, spec, name)
        elif isinstance(spec, NumberMap):
            if not isinstance(v, dict):
                raise DesignJsonError(f"{name} must be an object")
            for k, x in v.items():
                self.number(x, _N, f"{name}.{k}")
        else:
            self.nodes(v, name)

    def number(self, v: object, spec: Number, name: str) -> None:
        if v is None and not spec.finite:
            return
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            what = "a finite number" if spec.finite else "a number or null"
            if spec.gt is not None:
                what += f" > {spec.gt:g}"
            raise DesignJsonError(f"{name} must be {what}")
        if spec.gt is not None and not v > spec.gt:
            raise DesignJsonError(f"{name} must be a number > {spec.gt:g}")
        if spec.ge is not None and not v >= spec.ge:
            raise DesignJsonError(f"{name} must be >= {spec.ge:g} (a bound of eqn: DISS)")

    def matrix(self, v: object, spec: Matrix, name: str) -> None:
        ok = isinstance(v, list) and bool(v)
        ok = ok and all(isinstance(r, list) and r and len(r) == len(v[0]) for r in v)  # type: ignore[index, union-attr]
        ok = ok and all(
            isinstance(x, int | float) and not isinstance(x, bool)
            for r in v  # type: ignore[union-attr]
            for x in r
        )
        if not ok:
            raise DesignJsonError(
                f"{name} must be a non-empty list of equal-length rows of numbers"
            )
        assert isinstance(v, list)
        if not all(math.isfinite(x) for r in v for x in r):
            raise DesignJsonError(f"{name} must hold finite numbers")
        shape = (len(v), len(v[0]))
        want = []
        for dim, n in zip((spec.rows, spec.cols), shape, strict=True):
            if dim is None:
                want.append(n)
            else:
                self.dims.setdefault(dim, n)
                want.append(self.dims[dim])
        if list(shape) != want:
            raise DesignJsonError(f"{name} is {shape[0]}x{shape[1]}, expected {want[0]}x{want[1]}")

    def nodes(self, v: object, name: str) -> None:
        if not isinstance(v, list) or not v:
            raise DesignJsonError(f"{name} must be a non-empty list")
        sizes = {"slow": self.dims["n_ys"], "fast": self.dims["n_yf"], "input": self.dims["n_u"]}
        covered = {ch: [0] * n for ch, n in sizes.items()}
        last = 0
        for i, n in enumerate(v):
            w = f"{name}[{i}]."
            if not isinstance(n, dict):
                raise DesignJsonError(f"{name}[{i}] must be an object")
            for key in n:
                if key not in ("name", "channel", "first", "count"):
                    raise DesignJsonError(f"unknown key {w}{key} (not in the schema)")
            for key in ("name", "channel", "first", "count"):
                if key not in n:
                    raise DesignJsonError(f"missing key {w}{key}")
            if not isinstance(n["name"], str):
                raise DesignJsonError(f"{w}name must be a string")
            ch = n["channel"]
            if ch not in CHANNELS:
                raise DesignJsonError(f"{w}channel is {ch!r}, expected {_either(CHANNELS)}")
            first = integer(n["first"], w + "first", 0, 255)
            count = integer(n["count"], w + "count", 1, 255)
            if CHANNELS.index(ch) < last:
                raise DesignJsonError(f"{name} must list all slow, then fast, then input nodes")
            last = CHANNELS.index(ch)
            if first + count > sizes[ch]:
                raise DesignJsonError(f"{w}rows outside the channel's {sizes[ch]} rows")
            for r in range(first, first + count):
                covered[ch][r] += 1
        if any(c != 1 for rows in covered.values() for c in rows):
            raise DesignJsonError("the nodes must cover every row of every channel exactly once")


def _either(choices: tuple[str, ...]) -> str:
    return ", ".join(choices[:-1]) + " or " + choices[-1]


def integer(v: object, name: str, lo: int, hi: int) -> int:
    """An integer-valued number in [lo, hi], or DesignJsonError naming ``name``."""
    ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
    if not ok or v != int(v) or not lo <= v <= hi:  # type: ignore[arg-type, operator]
        raise DesignJsonError(f"{name} must be an integer in [{lo}, {hi}]")
    return int(v)  # type: ignore[arg-type]


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise DesignJsonError(f"key {k!r} appears twice in one object")
        out[k] = v
    return out


def parse_design_json(data: bytes, path: Path | None = None) -> DesignDocument:
    """Check the bytes of a design.json against :data:`SCHEMA` (see :func:`read_design_json`)."""
    where = f"design.json {path}: " if path is not None else "design.json: "
    try:
        try:
            raw = json.loads(data.decode("utf-8"), object_pairs_hook=_no_duplicates)
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise DesignJsonError(f"not valid JSON ({exc})") from None
        except ValueError as exc:  # an integer beyond Python's conversion limit
            raise DesignJsonError(f"not valid JSON ({str(exc).split(';')[0]})") from None
        except RecursionError:
            raise DesignJsonError("not valid JSON (nested too deeply)") from None
        checker = _Checker()
        checker.section(raw, SCHEMA, "")
        tm = raw["timing"]
        if not (tm["tau_miati_s"] <= tm["tau_mati_s"] and tm["tau_miati_f"] <= tm["tau_mati_f"]):
            raise DesignJsonError("timing needs 0 < tau_miati <= tau_mati for slow and fast")
        ct = raw["certificate"]
        if not (ct["certified"] == raw["eps_certified"] == raw["diss"]["certified"]
                and ct["certified"] == (ct["method"] != "none")):  # fmt: skip
            raise DesignJsonError(
                "certificate.certified, eps_certified and diss.certified must agree, and "
                "certificate.method is none exactly when nothing is certified"
            )
    except DesignJsonError as exc:
        raise DesignJsonError(where + str(exc)) from None

    def arrays(section: str, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
        return {k: np.array(raw[section][k], dtype=float) for k in keys}

    diss = raw["diss"]
    return DesignDocument(
        path=path,
        sha256=hashlib.sha256(data).hexdigest(),
        raw=raw,
        name=raw["name"],
        epsilon=float(raw["plant"]["epsilon"]),
        mats=arrays("plant", MATRICES),
        gains=arrays("gains", GAINS),
        coords=arrays("coords", ("Hx", "Hys", "Hus", "Hv2")),
        nodes=tuple(
            DocNode(n["name"], n["channel"], int(n["first"]), int(n["count"])) for n in raw["nodes"]
        ),
        protocols={ch: raw["protocol"][ch]["kind"] for ch in ("slow", "fast")},
        timing={k: float(v) for k, v in tm.items() if k.startswith("tau_")},
        diss={k: _float(diss[k]) for k in ("gamma_v1", "gamma_v2", "gamma_udot", "k", "rate")},
        method=raw["certificate"]["method"],
        needs_miati=raw["certificate"]["needs_miati"],
        reason=raw["certificate"]["reason"],
        refusals=dict(raw["certificate"]["refusals"]),
        eps_star=_optional(raw["certificates"]["singular_perturbation"]["eps_star"]),
        paper_eps_star=_optional(raw["mati"]["eps_star"]),
        eps_certified=raw["eps_certified"],
        diss_certified=diss["certified"],
        assumes_v2_zero=diss["assumes_v2_zero"],
        q_sig=int(raw["fixed"]["q_sig"]),
        q_coef=int(raw["fixed"]["q_coef"]),
    )


def _float(v: float | None) -> float:
    return math.nan if v is None else float(v)


def _optional(v: float | None) -> float | None:
    return None if v is None else float(v)


def read_design_json(path: str | os.PathLike[str]) -> DesignDocument:
    """Read a design.json and check it against :data:`SCHEMA`.

    Parameters
    ----------
    path : str or os.PathLike
        A regular file of at most :data:`MAX_BYTES` bytes.

    Returns
    -------
    DesignDocument

    Raises
    ------
    DesignJsonError
        ``design.json PATH: <what is wrong>``: unreadable, not JSON, a missing or
        unknown key, a value of the wrong type or shape, an inconsistent node layout.

    Examples
    --------
    >>> from host_design import read_design_json
    >>> doc = read_design_json("build/design/paper/design.json")  # doctest: +SKIP
    >>> doc.protocols["slow"], doc.timing["tau_mati_s"]  # doctest: +SKIP
    ('single', 0.15)
    """
    p = Path(path)
    try:
        data = read_limited(p, MAX_BYTES, "a design.json")
    except ReadRefused as exc:
        raise DesignJsonError(f"design.json {p}: {exc}") from None
    return parse_design_json(data, p)
