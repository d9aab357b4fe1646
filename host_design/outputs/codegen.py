"""Firmware configuration: spo_design.h / spo_design.c for spo_config_t.

One .c holds both number formats; `SPO_FIXED` selects the int32 Q values.
Fixed-point scaling (stated again in the generated comments):

* signals and states: Q(31-q_sig).q_sig, value = int / 2^q_sig, with q_sig the
  largest value such that twice the largest declared signal range fits;
* Euler coefficients: Q(31-q_coef).q_coef, chosen the same way from twice the
  largest stored coefficient (fast rows already divided by epsilon);
* exact-flow tables: one format per table row (Psi and G share it), the largest
  with the row's absolute sum below 2^31, so the firmware's dot products cannot
  overflow (docs/firmware.md, "Flows").

The exact flow (`[firmware] flow = "exact"`): with w = (x, z), v = (u, r_s, r_f)
held constant between receptions, `eqn: observer` is w' = A w + M v and its flow
over h is exactly w + Psi(h) w + G(h) v with Psi(h) = e^{A h} - I and
G(h) = Gamma(h) M, Gamma(h) = int_0^h e^{A s} ds. Tables are generated for the
full step and for 2^k us (k < bit length of step - 1): any remainder is a sum of
distinct powers of two, composed exactly by the firmware.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from host_design.errors import DesignError
from host_design.plant.plant import FIRMWARE, Plant

CHANNEL_ENUM = {"slow": "SPO_CH_SLOW", "fast": "SPO_CH_FAST", "input": "SPO_CH_INPUT"}
ARRAYS = ("A11", "A12", "A21_e", "A22_e", "B1", "B2_e", "C1s", "C2s", "C2f")
ARRAYS += ("L1s", "L1f", "L2s_e", "L2f_e")
# Limits of the exact flow's tables, read from spo.h (host_design.plant.limits).
MAX_STEP_US, MAX_Q_TABLE = FIRMWARE.max_step_us, FIRMWARE.max_q_table


@dataclass
class FixedFormat:
    q_sig: int
    q_coef: int
    sig_range: float
    coef_max: float
    max_rel_quant_error: float  # largest |q(c) - c| / max|c| over all arrays


def config_arrays(plant: Plant, gains: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The coefficient arrays of spo_config_t (fast rows divided by epsilon)."""
    m, e = plant.mats, plant.epsilon
    return {
        "A11": m["A11"],
        "A12": m["A12"],
        "A21_e": m["A21"] / e,
        "A22_e": m["A22"] / e,
        "B1": m["B1"],
        "B2_e": m["B2"] / e,
        "C1s": m["C1s"],
        "C2s": m["C2s"],
        "C2f": m["C2f"],
        "L1s": gains["L1s"],
        "L1f": gains["L1f"],
        "L2s_e": gains["L2s"] / e,
        "L2f_e": gains["L2f"] / e,
    }


def flow_matrices(arrays: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """A and M of `eqn: observer` written as w' = A w + M v, w = (x, z), v = (u, r_s, r_f)."""
    a = np.block([[arrays["A11"], arrays["A12"]], [arrays["A21_e"], arrays["A22_e"]]])
    m = np.block(
        [
            [arrays["B1"], arrays["L1s"], arrays["L1f"]],
            [arrays["B2_e"], arrays["L2s_e"], arrays["L2f_e"]],
        ]
    )
    return a, m


def _frac_bits(magnitude: float, what: str) -> int:
    """Fractional bits of a signed 32-bit Q format holding 2*magnitude."""
    if magnitude <= 0.0:
        return 30
    int_bits = max(0, math.ceil(math.log2(2.0 * magnitude)))
    q = 31 - int_bits
    if q < 1:
        raise DesignError(f"{what}: magnitude {magnitude:g} does not fit a Q format in int32")
    return min(q, 30)


def _fix(v: np.ndarray | float, frac: int) -> np.ndarray | np.floating:
    """v * 2^frac rounded half away from zero, as SPO_FIX in spo_scalar.h does."""
    return np.sign(v) * np.floor(np.abs(v) * 2.0**frac + 0.5)


def fixed_format(plant: Plant, arrays: dict[str, np.ndarray]) -> FixedFormat:
    sig = max(plant.ranges.values())
    coef = max(float(np.max(np.abs(a))) for a in arrays.values())
    q_sig = _frac_bits(sig, "ranges")
    q_coef = _frac_bits(coef, "largest configuration coefficient")
    err = 0.0
    for a in arrays.values():
        q = _fix(a, q_coef) / 2.0**q_coef
        err = max(err, float(np.max(np.abs(q - a))))
    return FixedFormat(q_sig, q_coef, sig, coef, err / max(coef, 1e-300))


# ------------------------------------------------------------------ exact flow


def pieces(step_us: int) -> int:
    """n_pow: power-of-two tables needed for every remainder below step_us."""
    return (step_us - 1).bit_length()


def exact_pair(a: np.ndarray, m: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Psi(h) = e^{A h} - I and G(h) = Gamma(h) M for h seconds.

    Gamma(h) = int_0^h e^{A s} ds is the top-right block of expm([[A, I], [0, 0]] h)
    (Van Loan); Psi = A Gamma is the same as e^{A h} - I without its cancellation
    for small h (the increment keeps its relative precision).
    """
    n = a.shape[0]
    aug = np.zeros((2 * n, 2 * n))
    aug[:n, :n] = a * h
    aug[:n, n:] = np.eye(n) * h
    gamma = expm(aug)[:n, n:]
    return a @ gamma, gamma @ m


@dataclass(frozen=True)
class ExactTables:
    """The exact-flow tables in double precision, and their quantised forms.

    Index k < n_pow is the table of 2^k us, index n_pow the full step; arrays are
    read-only.
    """

    step_us: int
    n_pow: int
    psi: tuple[np.ndarray, ...]  # [n_pow + 1] of (n, n)
    g: tuple[np.ndarray, ...]  # [n_pow + 1] of (n, m)
    q_rows: np.ndarray  # (n_pow + 1, n) fixed-point row formats
    psi_q: tuple[np.ndarray, ...]  # integer images at q_rows (as float64)
    g_q: tuple[np.ndarray, ...]


def row_formats(psi: np.ndarray, g: np.ndarray, what: str) -> np.ndarray:
    """Per-row fractional bits: the most with sum|row| * 2^q < 2^31 (so each quantised entry
    fits int32 and the integer row sum stays below 2^31 + n/2 < 2^32 - 1, the bound the
    firmware checks)."""
    l1 = np.sum(np.abs(psi), axis=1) + np.sum(np.abs(g), axis=1)
    q = np.empty(len(l1), dtype=int)
    for i, s in enumerate(l1):
        if s == 0.0:
            q[i] = MAX_Q_TABLE
            continue
        qi = math.ceil(31.0 - math.log2(s)) - 1
        if qi < 1:
            raise DesignError(
                f"{what}: row {i} has absolute sum {s:.3g}, too large for the fixed-point "
                "exact flow (shorten firmware.step_us)"
            )
        q[i] = min(qi, MAX_Q_TABLE)
    return q


def exact_tables(a: np.ndarray, m: np.ndarray, step_us: int) -> ExactTables:
    """Tables of the exact flow for the full step and for 2^k us, k < n_pow."""
    if not 1 <= step_us <= MAX_STEP_US:
        raise DesignError(f"firmware step {step_us} us is not in 1..{MAX_STEP_US}")
    n_pow = pieces(step_us)
    hs = [2**k * 1e-6 for k in range(n_pow)] + [step_us * 1e-6]
    psi, g = [], []
    for h in hs:
        p, gg = exact_pair(a, m, h)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(gg))):
            raise DesignError(
                f"exact flow: e^(A h) is not finite for h = {h:.3g} s (the observer's flow "
                "matrix grows too fast; shorten firmware.step_us)"
            )
        if np.max(np.abs(p)) > 3.0e38 or np.max(np.abs(gg)) > 3.0e38:
            raise DesignError(f"exact flow: a table for h = {h:.3g} s overflows float32")
        psi.append(p)
        g.append(gg)
    q = np.array(
        [
            row_formats(p, gg, f"exact-flow table of {h * 1e6:.0f} us")
            for p, gg, h in zip(psi, g, hs, strict=True)
        ]
    )
    psi_q, g_q = [], []
    for p, gg, qr in zip(psi, g, q, strict=True):
        scale = 2.0 ** qr[:, None]
        psi_q.append(np.sign(p) * np.floor(np.abs(p) * scale + 0.5))
        g_q.append(np.sign(gg) * np.floor(np.abs(gg) * scale + 0.5))
    for a_ in (*psi, *g, *psi_q, *g_q, q):
        a_.setflags(write=False)
    return ExactTables(step_us, n_pow, tuple(psi), tuple(g), q, tuple(psi_q), tuple(g_q))


@dataclass(frozen=True)
class TableQuantisation:
    """The quantisation error of one build's exact-flow tables (design.json
    ``flow.quantisation.<build>``; :func:`_quant_figures` says how it is bounded).

    Attributes
    ----------
    max_rel_row_quant_error : float
        Largest sum_j |rounding error| / sum_j |entry| over the rows of all tables.
    drift_bound_per_s : float
        State error per second of flow in full steps, at full signal range.
    piece_error_bound : float
        Largest state error of one power-of-two piece, at full signal range.
    """

    max_rel_row_quant_error: float
    drift_bound_per_s: float
    piece_error_bound: float


def _quant_figures(t: ExactTables, plant: Plant) -> dict[str, TableQuantisation]:
    """Quantisation error of the tables and the state error it can cause.

    Per row i of a table pair (Psi, G) the rounded tables change one piece's increment by
    at most e_i = sum_j |dPsi_ij| R_w,j + sum_j |dG_ij| R_v,j at full signal range (R_w
    the state ranges, R_v the input range and twice the output ranges for the
    innovations). The drift bound of a build is max_i e_i of the full step divided by
    the step (state units per second of flow in full steps), and the worst piece bound
    is max over the power-of-two tables (state units per piece).
    """
    n = t.psi[0].shape[0]
    nx = plant.n_x
    r = plant.ranges
    rw = np.array([r["x"]] * nx + [r["z"]] * (n - nx))
    rv = np.array([r["u"]] * plant.n_u + [2 * r["y_s"]] * plant.n_ys + [2 * r["y_f"]] * plant.n_yf)
    out: dict[str, TableQuantisation] = {}
    for build in ("float32", "fixed"):
        rel, per_piece = 0.0, []
        for k, (p, gg) in enumerate(zip(t.psi, t.g, strict=True)):
            if build == "float32":
                dp = np.abs(p.astype(np.float32).astype(float) - p)
                dg = np.abs(gg.astype(np.float32).astype(float) - gg)
            else:
                scale = 2.0 ** t.q_rows[k][:, None]
                dp = np.abs(t.psi_q[k] / scale - p)
                dg = np.abs(t.g_q[k] / scale - gg)
            mag = np.sum(np.abs(p), axis=1) + np.sum(np.abs(gg), axis=1)
            err = np.sum(dp, axis=1) + np.sum(dg, axis=1)
            with np.errstate(invalid="ignore", divide="ignore"):
                rr = np.where(mag > 0, err / mag, 0.0)
            rel = max(rel, float(np.max(rr)))
            per_piece.append(float(np.max(dp @ rw + dg @ rv)))
        out[build] = TableQuantisation(
            max_rel_row_quant_error=rel,
            drift_bound_per_s=per_piece[-1] / (t.step_us * 1e-6),
            piece_error_bound=max(per_piece[:-1], default=0.0),
        )
    return out


@dataclass(frozen=True)
class FlowConfig:
    """The flow of the generated configuration (design.json ``flow``).

    Attributes
    ----------
    kind : str
        ``"euler"`` or ``"exact"`` (the plant's ``firmware.flow``).
    step_us : int
        ``max_step_us`` of spo_config_t: the largest Euler sub-step, or the exact
        flow's full step.
    n_pow : int
        Power-of-two tables of the exact flow (0 for Euler).
    table_bytes, table_bytes_fixed : int
        Flash of the exact-flow tables in the float32 and the fixed-point build
        (the fixed build adds one format byte per table row); 0 for Euler.
    tables : ExactTables or None
        The tables (exact flow only).
    quantisation : Mapping[str, TableQuantisation] or None
        ``"float32"`` and ``"fixed"``: the tables' quantisation error (exact flow only).
    """

    kind: str
    step_us: int
    n_pow: int = 0
    table_bytes: int = 0
    table_bytes_fixed: int = 0
    tables: ExactTables | None = None
    quantisation: Mapping[str, TableQuantisation] | None = None


def exact_step_us(plant: Plant, tau_miati_f: float) -> int | None:
    """The exact flow's full step in microseconds (None for Euler).

    `firmware.step_us` if given; else the largest power of two of microseconds not above
    tau_miati_f nor SPO_MAX_STEP_LIMIT_US (2^19 us): flows between two packets then take
    at most one full step and a few power-of-two pieces. Accuracy does not depend on it (the flow is
    exact); cost and table flash do (docs/firmware.md, "Flows", "Step").
    """
    if plant.firmware.flow != "exact":
        return None
    if plant.firmware.step_us is not None:
        return plant.firmware.step_us
    us = max(1.0, min(tau_miati_f * 1e6, float(MAX_STEP_US)))
    return 2 ** math.floor(math.log2(us))


def firmware_flow(plant: Plant, arrays: Mapping[str, np.ndarray], step_us: int) -> FlowConfig:
    """The flow part of spo_config_t for ``step_us`` and the figures design.json reports.

    Raises
    ------
    DesignError
        When the exact flow's tables cannot be represented (overflow, a row too large
        for the fixed-point format, a step outside the firmware's limit).
    """
    n = plant.n_x + plant.n_z
    m = plant.n_u + plant.n_ys + plant.n_yf
    if plant.firmware.flow == "euler":
        return FlowConfig("euler", step_us)
    a, mm = flow_matrices(arrays)
    t = exact_tables(a, mm, step_us)
    coefs = (t.n_pow + 1) * n * (n + m)
    return FlowConfig(
        kind="exact",
        step_us=step_us,
        n_pow=t.n_pow,
        table_bytes=4 * coefs,
        table_bytes_fixed=4 * coefs + (t.n_pow + 1) * n,
        tables=t,
        quantisation=_quant_figures(t, plant),
    )


# ------------------------------------------------------------------- C text


def _q(v: float, frac: int) -> int:
    i = int(_fix(v, frac))
    if not -(2**31) <= i < 2**31:
        raise DesignError(f"value {v:g} overflows int32 at {frac} fractional bits")
    return int(i)


def _float_lit(v: float) -> str:
    s = f"{v:.9g}"
    if "e" not in s and "." not in s and "inf" not in s and "nan" not in s:
        s += ".0"
    return s + "f"


def _c_array(sym: str, name: str, values: np.ndarray, fixed: bool, frac: int, ctype: str) -> str:
    flat = values.reshape(-1)
    if fixed:
        items = [str(_q(float(v), frac)) for v in flat]
    else:
        items = [_float_lit(float(v)) for v in flat]
    body = ", ".join(items)
    return f"static const {ctype} {sym}_{name}[{flat.size}] = {{{body}}};\n"


def _c_ints(sym: str, name: str, values: np.ndarray, ctype: str) -> str:
    flat = np.asarray(values).reshape(-1)
    for v in flat:
        if not -(2**31) <= int(v) < 2**31:
            raise DesignError(f"{name}: value {int(v)} overflows int32")
    body = ", ".join(str(int(v)) for v in flat)
    return f"static const {ctype} {sym}_{name}[{flat.size}] = {{{body}}};\n"


def _tables_c(sym: str, t: ExactTables, fixed: bool) -> list[str]:
    """Psi, G (full step) and Psi_pow, G_pow (2^k us) arrays of one build."""
    k_full = t.n_pow
    out = []
    if fixed:
        out.append(_c_ints(sym, "Psi", t.psi_q[k_full], "spo_coef_t"))
        out.append(_c_ints(sym, "G", t.g_q[k_full], "spo_coef_t"))
        if t.n_pow:
            out.append(_c_ints(sym, "Psi_pow", np.concatenate([p.ravel() for p in t.psi_q[:-1]]),
                               "spo_coef_t"))  # fmt: skip
            out.append(_c_ints(sym, "G_pow", np.concatenate([g.ravel() for g in t.g_q[:-1]]),
                               "spo_coef_t"))  # fmt: skip
        out.append(_c_ints(sym, "q_rows", t.q_rows, "uint8_t"))
    else:
        out.append(_c_array(sym, "Psi", t.psi[k_full], False, 0, "spo_coef_t"))
        out.append(_c_array(sym, "G", t.g[k_full], False, 0, "spo_coef_t"))
        if t.n_pow:
            out.append(_c_array(sym, "Psi_pow", np.concatenate([p.ravel() for p in t.psi[:-1]]),
                                False, 0, "spo_coef_t"))  # fmt: skip
            out.append(_c_array(sym, "G_pow", np.concatenate([g.ravel() for g in t.g[:-1]]),
                                False, 0, "spo_coef_t"))  # fmt: skip
    return out


def generate(
    plant: Plant,
    arrays: Mapping[str, np.ndarray],
    fmt: FixedFormat,
    flow: FlowConfig,
    mati_us: tuple[int, int, int],
    json_sha256: str,
    symbol: str = "spo_design",
) -> tuple[str, str]:
    """Return (header, source) text of the firmware configuration; ``arrays`` are
    :func:`config_arrays`, ``fmt`` the :func:`fixed_format` of them and ``flow`` the
    :func:`firmware_flow`. ``symbol`` names the configuration object."""
    guard = f"{symbol.upper()}_H"
    header = f"""/* Generated by host_design from plant '{plant.name}'. Do not edit.
 * Declares the observer configuration `{symbol}` (firmware/include/spo/spo.h).
 * SPO_DESIGN_JSON_SHA256 is the sha256 of the design.json written with it. */
#ifndef {guard}
#define {guard}

#include "spo/spo.h"

#define SPO_DESIGN_NAME "{plant.name}"
#define SPO_DESIGN_JSON_SHA256 "{json_sha256}"
#define SPO_DESIGN_FLOW "{flow.kind}"

#ifdef __cplusplus
extern "C" {{
#endif

extern const spo_config_t {symbol};

#ifdef __cplusplus
}}
#endif

#endif /* {guard} */
"""
    t = flow.tables
    flow_note = (
        " * Flow: explicit Euler sub-steps of at most max_step_us.\n"
        if t is None
        else f" * Flow: exact, full step {t.step_us} us and {t.n_pow} power-of-two tables\n"
        " * (2^k us, k < n_pow); fixed point: one Q format per table row (q_rows).\n"
    )
    r = plant.ranges
    parts = [
        f"""/* Generated by host_design from plant '{plant.name}'. Do not edit.
 *
 * Fixed point (SPO_FIXED=1): coefficients are Q{31 - fmt.q_coef}.{fmt.q_coef}
 * (value = int / 2^{fmt.q_coef}; largest stored coefficient {fmt.coef_max:.6g},
 * largest quantisation error {fmt.max_rel_quant_error:.2e} of it); signals and
 * states are Q{31 - fmt.q_sig}.{fmt.q_sig} (value = int / 2^{fmt.q_sig}), from the
 * largest declared signal range {fmt.sig_range:.6g} with a factor 2 of headroom.
 * Float build: the same values as float32.
 *
 * Fast rows are stored divided by epsilon = {plant.epsilon:.9g} (the `_e` arrays).
 * max_step_us: full flow step; mati_us: certified MATI of the slow,
 * fast and input channels (see design.json, keys flow, euler and timing).
{flow_note} */
#include "{symbol}.h"

""",
        "#if defined(SPO_FIXED) && SPO_FIXED\n",
    ]
    sym = symbol
    for name in ARRAYS:
        parts.append(_c_array(sym, name, arrays[name], True, fmt.q_coef, "spo_coef_t"))
    for nm, vec in (("x0", plant.x0), ("z0", plant.z0)):
        if vec is not None:
            parts.append(_c_array(sym, nm, np.asarray(vec), True, fmt.q_sig, "spo_real_t"))
    if t is not None:
        parts += _tables_c(sym, t, True)
    ranges = [(k, _q(r[v], fmt.q_sig)) for k, v in _RANGES]
    parts.append("#define SPO_DESIGN_RANGE(v, q) (q)\n")
    parts.append("#else\n")
    for name in ARRAYS:
        parts.append(_c_array(sym, name, arrays[name], False, 0, "spo_coef_t"))
    for nm, vec in (("x0", plant.x0), ("z0", plant.z0)):
        if vec is not None:
            parts.append(_c_array(sym, nm, np.asarray(vec), False, 0, "spo_real_t"))
    if t is not None:
        parts += _tables_c(sym, t, False)
    parts.append("#define SPO_DESIGN_RANGE(v, q) (v)\n")
    parts.append("#endif\n\n")
    nodes = ",\n".join(
        f"    {{.channel = (uint8_t){CHANNEL_ENUM[n.channel]}, .first = {n.first}u, "
        f".count = {n.count}u}} /* {n.name} */"
        for n in plant.nodes
    )
    parts.append(f"static const spo_node_cfg_t {sym}_nodes[{len(plant.nodes)}] = {{\n")
    parts.append(nodes + "\n};\n\n")
    fields = [
        ".abi = SPO_ABI_INIT",
        f".n_x = {plant.n_x}u",
        f".n_z = {plant.n_z}u",
        f".n_ys = {plant.n_ys}u",
        f".n_yf = {plant.n_yf}u",
        f".n_u = {plant.n_u}u",
        f".n_nodes = {len(plant.nodes)}u",
        f".nodes = {sym}_nodes",
    ]
    fields += [f".{name} = {sym}_{name}" for name in ARRAYS]
    fields.append(f".x0 = {sym}_x0" if plant.x0 is not None else ".x0 = NULL")
    fields.append(f".z0 = {sym}_z0" if plant.z0 is not None else ".z0 = NULL")
    fields.append(f".max_step_us = {flow.step_us}u")
    fields.append(f".mati_us = {{{mati_us[0]}u, {mati_us[1]}u, {mati_us[2]}u}}")
    fields.append(f".q_sig = {fmt.q_sig}u")
    fields.append(f".q_coef = {fmt.q_coef}u")
    for (k, qv), (_, v) in zip(ranges, _RANGES, strict=True):
        fields.append(f".{k} = SPO_DESIGN_RANGE({_float_lit(r[v])}, {qv})")
    if t is None:
        fields.append(".flow = (uint8_t)SPO_FLOW_EULER")
    else:
        fields.append(".flow = (uint8_t)SPO_FLOW_EXACT")
        fields.append(f".n_pow = {t.n_pow}u")
        fields.append(f".Psi = {sym}_Psi")
        fields.append(f".G = {sym}_G")
        fields.append(f".Psi_pow = {sym}_Psi_pow" if t.n_pow else ".Psi_pow = NULL")
        fields.append(f".G_pow = {sym}_G_pow" if t.n_pow else ".G_pow = NULL")
        parts.append(
            f"#if defined(SPO_FIXED) && SPO_FIXED\n#define {sym.upper()}_Q_ROWS {sym}_q_rows\n"
            f"#else\n#define {sym.upper()}_Q_ROWS NULL\n#endif\n"
        )
        fields.append(f".q_rows = {sym.upper()}_Q_ROWS")
    parts.append(f"const spo_config_t {sym} = {{\n    " + ",\n    ".join(fields) + "\n};\n")
    parts.append(_static_asserts(plant, flow, sym))
    return header, "".join(parts)


def _static_asserts(plant: Plant, flow: FlowConfig, sym: str) -> str:
    """C99 compile-time checks (negative array size on failure) that the configuration
    fits the capacities and limits of the spo.h it is compiled with: an application
    that lowers SPO_MAX_* with -D below this design fails to compile instead of
    failing in spo_init. The exact flow's tables are checked against the table
    limits too (their number and the fixed-point formats of their rows)."""
    checks = [
        ("n_x", f"{plant.n_x}u <= SPO_MAX_NX"),
        ("n_z", f"{plant.n_z}u <= SPO_MAX_NZ"),
        ("n_y", f"{max(plant.n_ys, plant.n_yf)}u <= SPO_MAX_NY"),
        ("n_u", f"{plant.n_u}u <= SPO_MAX_NU"),
        ("nodes", f"{len(plant.nodes)}u <= SPO_MAX_NODES"),
        ("node_len", f"{max(n.count for n in plant.nodes)}u <= SPO_MAX_NODE_LEN"),
        ("max_step", f"{flow.step_us}u <= SPO_MAX_STEP_LIMIT_US"),
    ]
    t = flow.tables
    if t is not None:
        checks.append(("n_pow", f"{t.n_pow}u <= SPO_MAX_POW"))
        checks.append(("q_rows", f"{int(np.max(t.q_rows))}u <= SPO_MAX_Q_TABLE"))
    lines = ["\n/* The configuration fits the capacities of the spo.h it is compiled with. */\n"]
    lines += [f"typedef char {sym}_fits_{n}[({c}) ? 1 : -1];\n" for n, c in checks]
    return "".join(lines)


_RANGES = (("range_x", "x"), ("range_z", "z"), ("range_ys", "y_s"), ("range_yf", "y_f"),
           ("range_u", "u"))  # fmt: skip
