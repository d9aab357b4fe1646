"""The plant: matrices of `eqn: plant`, network, timing request, gains, options, ranges.

A :class:`Plant` is made in one of three ways, all of which end in the one
validating constructor :func:`parse_plant` (= :meth:`Plant.from_dict`):

* :meth:`Plant.from_toml` reads a plant file (TOML, docs/design.md) within the
  limits of :func:`read_plant_text` (regular files only, size, nesting depth);
* :meth:`Plant.from_matrices` takes numpy arrays and keyword arguments, for use
  from Python;
* :meth:`Plant.from_dict` takes a parsed TOML document (a dict).

Every field is validated; each problem raises :class:`PlantFileError` naming
the field, so the command line can print one line and exit with code 2.
"""

from __future__ import annotations

import math
import os
import re
import unicodedata
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from host_design.errors import PlantFileError
from host_design.numerics import named, strict
from host_design.plant.limits import TAU_LIMIT_S, read_limits
from host_design.plant.plant_file import read_plant_file

MATRICES = ("A11", "A12", "A21", "A22", "B1", "B2", "C1s", "C2s", "C2f")
GAINS = ("L1s", "L1f", "L2s", "L2f")
CHANNELS = ("slow", "fast", "input")
# The protocols of `Assumption UGES protocol` the design supports (docs/theory.md A1);
# the one list of their names in Python.
PROTOCOLS = ("single", "round_robin", "tod")
OBJECTIVES = ("eps_T", "gamma", "tau_mati_s", "mati", "noise")
# Certificate methods (theory.md A16): "auto" issues the better of the two.
METHODS = ("auto", "direct", "singular_perturbation")
# The firmware's flows between receptions (spo_flow_t of spo.h, docs/firmware.md "Flows").
FLOWS = ("euler", "exact")

# Capacities of the firmware, read from firmware/include/spo/spo.h (host_design.plant.limits).
FIRMWARE = read_limits()
MAX_NX, MAX_NZ, MAX_NY = FIRMWARE.max_nx, FIRMWARE.max_nz, FIRMWARE.max_ny
MAX_NU, MAX_NODES, MAX_NODE_LEN = FIRMWARE.max_nu, FIRMWARE.max_nodes, FIRMWARE.max_node_len
# Largest magnitude of a matrix or gain entry: beyond it the products formed by the
# design (A_H^T A_H, P A, ...) lose every significant digit or overflow; scale the model.
MAX_ENTRY = 1e9

_TOP_KEYS = {"name", "epsilon", *MATRICES, "node", "protocol", "timing", "gains", "design"}
_TOP_KEYS |= {"ranges", "x0", "z0", "note", "firmware"}
_PARAM_RE = re.compile(r"^\s*([+-]?)\s*(?:([0-9.eE+-]+)\s*\*\s*)?([A-Za-z_][A-Za-z0-9_]*)\s*$")
_PLAIN_KEY = re.compile(r"[A-Za-z0-9_.-]{1,64}")


def _key(k: object) -> str:
    """A key of the document as it appears in a message: plain keys as they are,
    anything else (spaces, control characters, very long) as a Python literal."""
    s = str(k)
    return s if _PLAIN_KEY.fullmatch(s) else repr(s[:64] + ("..." if len(s) > 64 else ""))


def _show(v: object) -> str:
    """A value in a message: repr, except integers too long to print usefully."""
    if isinstance(v, int) and not isinstance(v, bool) and abs(v) >= 10**20:
        digits = len(str(abs(v))) if abs(v) < 10**4000 else "over 4000"
        return f"<integer of {digits} digits>"
    r = repr(v)
    return r if len(r) <= 80 else r[:77] + "..."


def _real(v: object, fieldname: str) -> float:
    """A finite number (int or float, not bool) as a float, or PlantFileError."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise PlantFileError(fieldname, f"must be a finite number, got {_show(v)}")
    try:
        f = float(v)
    except OverflowError:
        raise PlantFileError(
            fieldname, f"must be a finite number, got {_show(v)} (beyond the float range)"
        ) from None
    if not math.isfinite(f):
        raise PlantFileError(fieldname, f"must be a finite number, got {_show(v)}")
    return f


def _bounded(
    v: object,
    fieldname: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = True,
    hi_open: bool = False,
) -> float:
    """:func:`_real` within [lo, hi] (each end open or closed)."""
    f = _real(v, fieldname)
    if lo is not None and (f < lo or (lo_open and f == lo)):
        raise PlantFileError(fieldname, f"must be {'>' if lo_open else '>='} {lo}, got {f}")
    if hi is not None and (f > hi or (hi_open and f == hi)):
        raise PlantFileError(fieldname, f"must be {'<' if hi_open else '<='} {hi}, got {f}")
    return f


def _free_text(v: object, fieldname: str) -> str:
    """A string without control or format characters (tab and newline allowed): it is
    copied into design.json and report.md, where such bytes would act on a terminal
    or hide text."""
    if not isinstance(v, str):
        raise PlantFileError(fieldname, "must be a string")
    for i, ch in enumerate(v):
        if ch not in "\t\n" and unicodedata.category(ch) in ("Cc", "Cf", "Cs"):
            raise PlantFileError(
                fieldname,
                f"contains the control character U+{ord(ch):04X} at position {i} "
                "(only tab and newline are allowed)",
            )
    return v


@dataclass(frozen=True)
class Node:
    """One network node: rows [first, first + count) of its channel's vector.

    Attributes
    ----------
    name : str
        Node name, ``[A-Za-z0-9_.-]{1,32}``.
    channel : str
        ``"slow"``, ``"fast"`` or ``"input"``.
    first, count : int
        The node's rows of its channel's vector (y_s, y_f or u).
    """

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


@dataclass(frozen=True)
class GainSpec:
    """Observer gains: given matrices, or an affine parametrisation with a search box.

    Attributes
    ----------
    mode : str
        ``"given"`` (analysis of the gains as they are) or ``"search"``.
    entries : Mapping[str, list[list[GainEntry]]]
        L1s, L1f, L2s, L2f entry by entry.
    params : Mapping[str, tuple[float, float]]
        Search box of each parameter (search mode).
    initial : Mapping[str, float]
        Optional initial point of the search.
    """

    mode: str
    entries: Mapping[str, list[list[GainEntry]]]
    params: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    initial: Mapping[str, float] = field(default_factory=dict)

    def evaluate(self, values: Mapping[str, float]) -> dict[str, np.ndarray]:
        """The four gain matrices for parameter values ``values``."""
        out: dict[str, np.ndarray] = {}
        for gname, rows in self.entries.items():
            mat = np.zeros((len(rows), len(rows[0])))
            for i, row in enumerate(rows):
                for j, ent in enumerate(row):
                    mat[i, j] = ent.const if ent.name is None else ent.coef * values[ent.name]
            out[gname] = mat
        return out


def _fraction(v: object, fieldname: str) -> float:
    return _bounded(v, fieldname, lo=1e-6, lo_open=False, hi=1.0, hi_open=True)


def _table_keys(table: object, name: str, allowed: list[str]) -> dict[str, Any]:
    """The keys of the option table ``name``, refusing a non-table and any key not allowed."""
    if not isinstance(table, Mapping):
        raise PlantFileError(name, "must be a table")
    unknown = sorted(set(map(str, table)) - set(allowed))
    if unknown:
        raise PlantFileError(f"{name}.{_key(unknown[0])}", f"unknown key (allowed: {allowed})")
    return dict(table)


@dataclass(frozen=True)
class Options:
    """Design options (the ``[design]`` table); None means "chosen by the tool".

    Every value is validated on construction (:class:`PlantFileError` naming
    ``design.<option>``), whether it comes from a plant file or from Python.

    Attributes
    ----------
    objective : str
        ``"eps_T"`` (max eps*·T*, the paper's), ``"gamma"`` (min gamma_s + gamma_f) or
        ``"tau_mati_s"`` (max T(L_s, gamma_s, lambda_s)), ``"mati"`` (max the MATIs
        the direct certificate gives at the plant's eps) or ``"noise"`` (min its DISS
        gains at the required MATI pair).
    method : str
        Certificate to issue: ``"auto"`` (the better of the two), ``"direct"`` or
        ``"singular_perturbation"`` (theory.md A16).
    required_mati : tuple of two floats or None
        (tau_mati_s, tau_mati_f) the direct certificate must reach, seconds, each in
        (0, 4000]; None: (timing.tau_mati_s, eps T*).
    a_rho_s, a_rho_f : float or None
        Fixed a_rho of Condition 2 / Condition 1, in [1e-9, 1e9]; None: a grid.
    lambda_s_star, lambda_f_star : float or None
        Fixed lambda_s*, lambda_f* in (0, 1); None: a grid.
    eta_split_s : tuple of three floats or None
        Weights of eta_s1 : eta_s2 : eta_s3.
    mu_frac, mu1_frac : float
        mu and mu1 as fractions of Lambda11, 1e-6 <= mu1_frac < mu_frac < 1.
    theta_frac : float
        Noise budget theta (theory.md A7), in [1e-6, 10].
    grid : int
        Points per gain parameter of the search grid, 2..50.
    refine : int
        Rounds of compass search after the grid, 0..200.
    """

    objective: str = "eps_T"
    method: str = "auto"
    required_mati: tuple[float, float] | None = None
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

    def __post_init__(self) -> None:
        def put(name: str, value: object) -> None:
            object.__setattr__(self, name, value)

        if self.objective not in OBJECTIVES:
            raise PlantFileError(
                "design.objective",
                f"must be one of {list(OBJECTIVES)}, got {_show(self.objective)}",
            )
        if self.method not in METHODS:
            raise PlantFileError(
                "design.method", f"must be one of {list(METHODS)}, got {_show(self.method)}"
            )
        req = self.required_mati
        if req is not None:
            ok = isinstance(req, list | tuple) and len(req) == 2
            ok = ok and all(isinstance(v, int | float) and not isinstance(v, bool) for v in req)
            if not ok:
                raise PlantFileError(
                    "design.required_mati", "must be two numbers [tau_mati_s, tau_mati_f]"
                )
            pair = tuple(
                _bounded(v, "design.required_mati", lo=0.0, hi=TAU_LIMIT_S, hi_open=False)
                for v in req  # type: ignore[union-attr]
            )
            put("required_mati", (pair[0], pair[1]))
        # a_rho far outside the grid 1e-3..1e2 makes Lambda11 or the LMI scaling degenerate
        for k in ("a_rho_s", "a_rho_f"):
            v = getattr(self, k)
            if v is not None:
                put(k, _bounded(v, f"design.{k}", lo=1e-9, lo_open=False, hi=1e9))
        for k in ("lambda_s_star", "lambda_f_star"):
            v = getattr(self, k)
            if v is not None:
                put(k, _bounded(v, f"design.{k}", lo=0.0, hi=1.0, hi_open=True))
        sp = self.eta_split_s
        if sp is not None:
            ok = isinstance(sp, list | tuple) and len(sp) == 3
            ok = ok and all(isinstance(v, int | float) and not isinstance(v, bool) for v in sp)
            weights = [_real(v, "design.eta_split_s") for v in sp] if ok else []  # type: ignore[union-attr]
            if not ok or not all(w > 0 for w in weights):
                raise PlantFileError("design.eta_split_s", "must be three positive weights")
            put("eta_split_s", (weights[0], weights[1], weights[2]))
        mu = _fraction(self.mu_frac, "design.mu_frac")
        mu1 = _fraction(self.mu1_frac, "design.mu1_frac")
        if mu1 >= mu:
            raise PlantFileError("design.mu1_frac", f"must be < mu_frac = {mu}, got {mu1}")
        put("mu_frac", mu)
        put("mu1_frac", mu1)
        th = _bounded(self.theta_frac, "design.theta_frac", lo=1e-6, lo_open=False, hi=10.0)
        put("theta_frac", th)
        for k, lo, hi in (("grid", 2, 50), ("refine", 0, 200)):
            v = getattr(self, k)
            if not isinstance(v, int) or isinstance(v, bool) or not lo <= v <= hi:
                raise PlantFileError(f"design.{k}", f"must be an integer in {lo}..{hi}")

    @classmethod
    def from_table(cls, table: Mapping[str, Any]) -> Options:
        """Options from a ``[design]`` table; unknown keys are errors."""
        return cls(**_table_keys(table, "design", [f.name for f in fields(cls)]))


@dataclass(frozen=True)
class FirmwareOptions:
    """The firmware's flow between receptions (the ``[firmware]`` table).

    Every value is validated on construction (:class:`PlantFileError` naming
    ``firmware.<key>``), whether it comes from a plant file or from Python.

    Attributes
    ----------
    flow : str
        ``"euler"`` (explicit Euler sub-steps, the default) or ``"exact"`` (the
        matrix-exponential tables of the exact flow, docs/firmware.md "Flows").
    step_us : int or None
        The exact flow's full step in microseconds, 1..SPO_MAX_STEP_LIMIT_US of
        spo.h; None: chosen by the tool (the largest power of two not above
        tau_miati_f). Used by the exact flow only: the Euler step follows from the
        plant's stability (design.json ``euler``).
    """

    flow: str = "euler"
    step_us: int | None = None

    def __post_init__(self) -> None:
        if self.flow not in FLOWS:
            raise PlantFileError(
                "firmware.flow", f"must be one of {list(FLOWS)}, got {_show(self.flow)}"
            )
        step = self.step_us
        if step is not None:
            limit = FIRMWARE.max_step_us
            if not isinstance(step, int) or isinstance(step, bool) or not 1 <= step <= limit:
                raise PlantFileError(
                    "firmware.step_us", f"must be an integer in 1..{limit}, got {_show(step)}"
                )

    @classmethod
    def from_table(cls, table: Mapping[str, Any]) -> FirmwareOptions:
        """Options from a ``[firmware]`` table; unknown keys are errors."""
        return cls(**_table_keys(table, "firmware", [f.name for f in fields(cls)]))


@dataclass(frozen=True)
class Plant:
    """A validated plant.

    Made by :meth:`from_toml`, :meth:`from_matrices` or :meth:`from_dict`, never
    directly: all three validate every field. Matrices are read-only arrays.

    Attributes
    ----------
    name : str
        Design name, ``[A-Za-z0-9_.-]{1,64}``.
    epsilon : float
        The time-scale separation eps of `eqn: plant`, in (0, 1).
    mats : Mapping[str, numpy.ndarray]
        A11, A12, A21, A22, B1, B2, C1s, C2s, C2f.
    nodes : tuple of Node
        In the firmware's order: all slow, then fast, then input nodes.
    protocol : Mapping[str, str]
        Protocol of the ``"slow"`` and ``"fast"`` channels (one of :data:`PROTOCOLS`).
    tau_mati_s, tau_miati_s : float
        Requested slow MATI and MIATI, seconds.
    a_fast : float
        tau_miati_f / tau_mati_f, in (0, 1/2].
    gains : GainSpec
        Given gains or their parametrisation.
    options : Options
        Design options.
    ranges : Mapping[str, float]
        Largest magnitudes of x, z, y_s, y_f, u (fixed-point scaling).
    x0, z0 : numpy.ndarray or None
        Initial estimates (None: zero).
    note : str
        Free text copied to design.json and report.md.
    firmware : FirmwareOptions
        The firmware's flow between receptions and its step (``[firmware]``).
    """

    name: str
    epsilon: float
    mats: Mapping[str, np.ndarray]
    nodes: tuple[Node, ...]
    protocol: Mapping[str, str]
    tau_mati_s: float
    tau_miati_s: float
    a_fast: float
    gains: GainSpec
    options: Options
    ranges: Mapping[str, float]
    x0: np.ndarray | None
    z0: np.ndarray | None
    note: str = ""
    firmware: FirmwareOptions = field(default_factory=FirmwareOptions)

    @property
    def n_x(self) -> int:
        """Number of slow states."""
        return int(self.mats["A11"].shape[0])

    @property
    def n_z(self) -> int:
        """Number of fast states."""
        return int(self.mats["A22"].shape[0])

    @property
    def n_ys(self) -> int:
        """Number of slow outputs."""
        return int(self.mats["C1s"].shape[0])

    @property
    def n_yf(self) -> int:
        """Number of fast outputs."""
        return int(self.mats["C2f"].shape[0])

    @property
    def n_u(self) -> int:
        """Number of inputs."""
        return int(self.mats["B1"].shape[1])

    def channel_nodes(self, channel: str) -> list[Node]:
        """The nodes of one channel, in order."""
        return [n for n in self.nodes if n.channel == channel]

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any], default_name: str = "plant") -> Plant:
        """Validate a parsed plant file (a dict as ``tomllib`` returns it).

        Parameters
        ----------
        doc : Mapping
            The document, keys as in docs/design.md.
        default_name : str
            Name used when ``doc`` has no ``name``.

        Returns
        -------
        Plant

        Raises
        ------
        PlantFileError
            Naming the first field that is missing, malformed or inconsistent.
        """
        return parse_plant(doc, default_name)

    @classmethod
    def from_toml(cls, path: str | os.PathLike[str]) -> Plant:
        """Read and validate a plant file.

        Parameters
        ----------
        path : str or os.PathLike
            A regular file of at most :data:`MAX_FILE_BYTES` bytes of UTF-8 TOML.

        Returns
        -------
        Plant
            Named after the file's stem unless the file sets ``name``.

        Raises
        ------
        PlantFileError
            If the file cannot be read, is not a regular file, is too large or too
            deeply nested, is not TOML, or a field is invalid.
        """
        return load_plant(path)

    @classmethod
    def from_matrices(
        cls,
        *,
        epsilon: float,
        A11: Any,
        A12: Any,
        A21: Any,
        A22: Any,
        B1: Any,
        B2: Any,
        C1s: Any,
        C2s: Any,
        C2f: Any,
        gains: Mapping[str, Any],
        tau_mati_s: float,
        tau_miati_s: float | None = None,
        a: float | None = None,
        name: str = "plant",
        note: str = "",
        nodes: Sequence[Node | Mapping[str, Any]] | None = None,
        protocol: Mapping[str, str] | None = None,
        options: Options | Mapping[str, Any] | None = None,
        ranges: Mapping[str, float] | None = None,
        x0: Any = None,
        z0: Any = None,
        firmware: FirmwareOptions | Mapping[str, Any] | None = None,
    ) -> Plant:
        """A plant from matrices (numpy arrays or lists of rows) and keyword arguments.

        The arguments are those of the plant file (docs/design.md) under the same
        names; they are validated exactly as a plant file is.

        Parameters
        ----------
        epsilon : float
            eps of `eqn: plant`, in (0, 1).
        A11, A12, A21, A22, B1, B2, C1s, C2s, C2f : array_like
            The matrices of `eqn: plant` (2-D).
        gains : Mapping
            ``{"L1s": ..., "L1f": ..., "L2s": ..., "L2f": ...}`` (given gains), or a
            whole ``[gains]`` table with ``mode = "search"``, ``params`` and entries
            that name parameters.
        tau_mati_s : float
            Requested slow MATI, seconds.
        tau_miati_s : float, optional
            Slow MIATI (default: ``tau_mati_s``).
        a : float, optional
            tau_miati_f / tau_mati_f in (0, 1/2] (default 1/2).
        name, note : str
            Design name and free text.
        nodes : sequence of Node or mappings, optional
            Default: one node per channel.
        protocol : Mapping, optional
            ``{"slow": ..., "fast": ...}``, default ``"single"``.
        options : Options or Mapping, optional
            Design options (an :class:`Options` or a ``[design]`` table).
        ranges : Mapping, optional
            Largest magnitudes of ``x z y_s y_f u`` (default 10 each).
        x0, z0 : array_like, optional
            Initial estimates.
        firmware : FirmwareOptions or Mapping, optional
            The firmware's flow (a :class:`FirmwareOptions` or a ``[firmware]``
            table, e.g. ``{"flow": "exact"}``); default: the Euler flow.

        Returns
        -------
        Plant

        Raises
        ------
        PlantFileError
            Naming the first invalid argument (by its plant-file name).

        Examples
        --------
        >>> import numpy as np
        >>> from host_design import Plant
        >>> p = Plant.from_matrices(
        ...     epsilon=0.01, A11=[[-1.0]], A12=[[0.5]], A21=[[0.2]], A22=[[-2.0]],
        ...     B1=[[1.0]], B2=[[0.0]], C1s=[[1.0]], C2s=[[0.0]], C2f=[[1.0]],
        ...     gains={"L1s": [[1.0]], "L1f": [[0.0]], "L2s": [[0.0]], "L2f": [[0.0]]},
        ...     tau_mati_s=0.05)
        >>> p.n_x, p.n_z, [n.channel for n in p.nodes]
        (1, 1, ['slow', 'fast', 'input'])
        """
        mats = {"A11": A11, "A12": A12, "A21": A21, "A22": A22, "B1": B1, "B2": B2}
        mats |= {"C1s": C1s, "C2s": C2s, "C2f": C2f}
        doc: dict[str, Any] = {"name": name, "note": note, "epsilon": epsilon}
        doc |= {k: _rows_of(v) for k, v in mats.items()}
        g = dict(gains) if isinstance(gains, Mapping) else gains
        if isinstance(g, dict):
            g = {k: (_rows_of(v) if k in GAINS else v) for k, v in g.items()}
        doc["gains"] = g
        timing: dict[str, Any] = {"tau_mati_s": tau_mati_s}
        if tau_miati_s is not None:
            timing["tau_miati_s"] = tau_miati_s
        if a is not None:
            timing["a"] = a
        doc["timing"] = timing
        if nodes is not None:
            doc["node"] = [
                {f.name: getattr(n, f.name) for f in fields(Node)} if isinstance(n, Node) else n
                for n in nodes
            ]
        if protocol is not None:
            doc["protocol"] = protocol
        if isinstance(options, Options):
            doc["design"] = {
                f.name: getattr(options, f.name)
                for f in fields(Options)
                if getattr(options, f.name) is not None
            }
        elif options is not None:
            doc["design"] = options
        if ranges is not None:
            doc["ranges"] = ranges
        if isinstance(firmware, FirmwareOptions):
            doc["firmware"] = {
                f.name: getattr(firmware, f.name)
                for f in fields(FirmwareOptions)
                if getattr(firmware, f.name) is not None
            }
        elif firmware is not None:
            doc["firmware"] = firmware
        for k, v in (("x0", x0), ("z0", z0)):
            if v is not None:
                doc[k] = np.asarray(v).tolist() if isinstance(v, np.ndarray) else v
        return parse_plant(doc)


def _rows_of(v: Any) -> Any:
    """Arrays (and numpy scalars inside lists) as plain lists; anything else as it is,
    for the validator to judge."""
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, list | tuple):
        try:
            arr = np.asarray(v)
        except ValueError:  # ragged: the validator says which rows differ
            return v
        if arr.dtype.kind in "biuf":
            return arr.tolist()
    return v


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _matrix(raw: Any, fieldname: str, shape: tuple[int | None, int | None]) -> np.ndarray:
    """Normalise a list of rows into a 2-D float array of the expected shape."""
    if not isinstance(raw, list) or not raw or not all(isinstance(r, list) for r in raw):
        raise PlantFileError(fieldname, "must be a non-empty list of rows (list of lists)")
    widths = {len(r) for r in raw}
    if len(widths) != 1 or 0 in widths:
        raise PlantFileError(fieldname, f"rows have different or zero lengths {sorted(widths)}")
    values: list[list[float]] = []
    for r in raw:
        row = []
        for v in r:
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise PlantFileError(fieldname, f"entry {_show(v)} is not a number")
            try:
                row.append(float(v))
            except OverflowError:
                raise PlantFileError(
                    fieldname, f"entry {_show(v)} exceeds {MAX_ENTRY:g} in magnitude"
                ) from None
        values.append(row)
    mat = np.array(values, dtype=float)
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
    return _readonly(mat)


def _square(doc: Mapping[str, Any], key: str) -> np.ndarray:
    mat = _matrix(doc[key], key, (None, None))
    if mat.shape[1] != mat.shape[0]:
        raise PlantFileError(key, f"must be square, has shape {mat.shape[0]}x{mat.shape[1]}")
    return mat


def _number(
    table: Mapping[str, Any],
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
    return _bounded(table[key], fieldname, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open)


def _table(doc: Mapping[str, Any], key: str, allowed: set[str]) -> Mapping[str, Any]:
    t = doc.get(key, {})
    if not isinstance(t, Mapping):
        raise PlantFileError(key, "must be a table")
    unknown = sorted(set(map(str, t)) - allowed)
    if unknown:
        raise PlantFileError(
            f"{key}.{_key(unknown[0])}", f"unknown key (allowed: {sorted(allowed)})"
        )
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


def _gain_entry(v: Any, fieldname: str, params: Mapping[str, tuple[float, float]]) -> GainEntry:
    if isinstance(v, bool):
        raise PlantFileError(fieldname, f"entry {v!r} is not a number or parameter name")
    if isinstance(v, int | float):
        try:
            f = float(v)
        except OverflowError:
            f = math.inf
        if not math.isfinite(f) and isinstance(v, float):
            raise PlantFileError(fieldname, "contains a non-finite value")
        if not abs(f) <= MAX_ENTRY:
            raise PlantFileError(fieldname, f"entry {_show(v)} exceeds {MAX_ENTRY:g} in magnitude")
        return GainEntry(const=f)
    if isinstance(v, str):
        m = _PARAM_RE.match(v)
        if not m:
            raise PlantFileError(fieldname, f"entry {_show(v)} is not of the form [-][coef*]name")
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
    raise PlantFileError(fieldname, f"entry {_show(v)} is not a number or parameter name")


def _gains(doc: Mapping[str, Any], dims: dict[str, tuple[int, int]]) -> GainSpec:
    t = _table(doc, "gains", {"mode", "params", "initial", *GAINS})
    mode = t.get("mode", "given")
    if mode not in ("given", "search"):
        raise PlantFileError("gains.mode", f"must be 'given' or 'search', got {_show(mode)}")
    params: dict[str, tuple[float, float]] = {}
    initial: dict[str, float] = {}
    if mode == "search":
        raw = t.get("params")
        if not isinstance(raw, Mapping) or not raw:
            raise PlantFileError("gains.params", "search mode needs a table name = [lo, hi]")
        for name, box in raw.items():
            fname = f"gains.params.{_key(name)}"
            ok = isinstance(box, list) and len(box) == 2
            ok = ok and all(isinstance(b, int | float) and not isinstance(b, bool) for b in box)
            lo_hi = [_real(b, fname) for b in box] if ok else []
            if not ok or not lo_hi[0] < lo_hi[1]:
                raise PlantFileError(fname, "must be [lo, hi] with lo < hi")
            if max(abs(lo_hi[0]), abs(lo_hi[1])) > MAX_ENTRY:
                raise PlantFileError(fname, f"bounds exceed {MAX_ENTRY:g}")
            params[name] = (lo_hi[0], lo_hi[1])
        raw_init = t.get("initial", {})
        if not isinstance(raw_init, Mapping):
            raise PlantFileError("gains.initial", "must be a table name = value")
        for name, v in raw_init.items():
            fname = f"gains.initial.{_key(name)}"
            if name not in params:
                raise PlantFileError(fname, "is not a declared parameter")
            lo, hi = params[name]
            if not isinstance(v, int | float) or isinstance(v, bool) or not lo <= v <= hi:
                raise PlantFileError(fname, f"must be a number in [{lo}, {hi}]")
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


def _nodes(doc: Mapping[str, Any], sizes: dict[str, int]) -> tuple[Node, ...]:
    raw = doc.get("node")
    if raw is None:
        return tuple(Node(name=ch, channel=ch, first=0, count=sizes[ch]) for ch in CHANNELS)
    if not isinstance(raw, list) or not all(isinstance(n, Mapping) for n in raw):
        raise PlantFileError("node", "must be an array of tables [[node]]")
    nodes: list[Node] = []
    names: set[str] = set()
    for i, n in enumerate(raw):
        f = f"node[{i}]"
        unknown = sorted(set(map(str, n)) - {"name", "channel", "first", "count"})
        if unknown:
            raise PlantFileError(f"{f}.{_key(unknown[0])}", "unknown key")
        name = n.get("name", f"node{i}")
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]{1,32}", name):
            raise PlantFileError(
                f"{f}.name", f"must be 1..32 characters of [A-Za-z0-9_.-], got {_show(name)}"
            )
        if name in names:
            raise PlantFileError(f"{f}.name", f"must be unique, {name!r} is used twice")
        names.add(name)
        ch = n.get("channel")
        if ch not in CHANNELS:
            raise PlantFileError(
                f"{f}.channel", f"must be one of {list(CHANNELS)}, got {_show(ch)}"
            )
        first, count = n.get("first"), n.get("count")
        for k, v in (("first", first), ("count", count)):
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise PlantFileError(f"{f}.{k}", f"must be a non-negative integer, got {_show(v)}")
        assert isinstance(first, int) and isinstance(count, int)
        if count < 1 or count > MAX_NODE_LEN:
            raise PlantFileError(f"{f}.count", f"must be in 1..{MAX_NODE_LEN}, got {_show(count)}")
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
    return tuple(sorted(nodes, key=lambda n: (order[n.channel], n.first)))


def parse_plant(doc: Mapping[str, Any], default_name: str = "plant") -> Plant:
    """Validate a parsed plant file and return the :class:`Plant` (see :meth:`Plant.from_dict`)."""
    if not isinstance(doc, Mapping):
        raise PlantFileError("plant file", "must be a table of keys (a TOML document)")
    unknown = sorted(set(map(str, doc)) - _TOP_KEYS)
    if unknown:
        raise PlantFileError(_key(unknown[0]), f"unknown key (allowed: {sorted(_TOP_KEYS)})")
    name = doc.get("name", default_name)
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]{1,64}", name):
        raise PlantFileError("name", "must be 1..64 characters of [A-Za-z0-9_.-]")
    if "epsilon" not in doc:
        raise PlantFileError("epsilon", "missing")
    eps = _bounded(doc["epsilon"], "epsilon", lo=0.0, hi=1.0, hi_open=True)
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
    with strict(), named("A22"):
        s = np.linalg.svd(a22, compute_uv=False)
    if s[-1] <= 1e-10 * max(1.0, s[0]):
        raise PlantFileError("A22", f"must be invertible (smallest singular value {s[-1]:.3g})")
    with strict(), named("C1s"):
        if not observable(a11, c1s):
            raise PlantFileError("C1s", "the pair (A11, C1s) is not observable")
    with strict(), named("C2f"):
        if not observable(a22, c2f):
            raise PlantFileError("C2f", "the pair (A22, C2f) is not observable")

    nodes = _nodes(doc, {"slow": nys, "fast": nyf, "input": nu})
    pt = _table(doc, "protocol", {"slow", "fast"})
    protocol: dict[str, str] = {}
    for ch in ("slow", "fast"):
        p = pt.get(ch, "single")
        if p not in PROTOCOLS:
            raise PlantFileError(
                f"protocol.{ch}", f"must be one of {list(PROTOCOLS)}, got {_show(p)}"
            )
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
    tau_s = _bounded(tt["tau_mati_s"], "timing.tau_mati_s", lo=1e-6, lo_open=False, hi=TAU_LIMIT_S)
    tau_mi = _number(tt, "tau_miati_s", "timing.tau_miati_s", default=tau_s, lo=1e-6, lo_open=False)
    assert tau_mi is not None
    if tau_mi > tau_s:
        raise PlantFileError("timing.tau_miati_s", f"{tau_mi} exceeds tau_mati_s = {tau_s}")
    a_fast = _number(tt, "a", "timing.a", default=0.5, lo=0.0, hi=0.5)
    assert a_fast is not None

    gains = _gains(doc, {"L1s": (nx, nys), "L1f": (nx, nyf), "L2s": (nz, nys), "L2f": (nz, nyf)})
    design_table = doc.get("design", {})
    options = Options.from_table(design_table)

    rt = _table(doc, "ranges", {"x", "z", "y_s", "y_f", "u"})
    ranges: dict[str, float] = {}
    for k in ("x", "z", "y_s", "y_f", "u"):
        v = _number(rt, k, f"ranges.{k}", default=10.0, lo=0.0, hi=1e6)
        assert v is not None
        ranges[k] = v

    x0 = None if "x0" not in doc else _readonly(_matrix([doc["x0"]], "x0", (1, nx))[0].copy())
    z0 = None if "z0" not in doc else _readonly(_matrix([doc["z0"]], "z0", (1, nz))[0].copy())
    note = _free_text(doc.get("note", ""), "note")
    firmware = FirmwareOptions.from_table(doc.get("firmware", {}))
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


def load_plant(path: str | os.PathLike[str]) -> Plant:
    """Read and validate a plant file (see :meth:`Plant.from_toml`)."""
    return parse_plant(read_plant_file(path), default_name=Path(path).stem)
