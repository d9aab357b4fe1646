"""Serialisation of a :class:`~host_design.outputs.result.Design`: design.json, report.md and the
firmware configuration's text.

Pure formatting: every number printed here is a field of the Design (computed
when the design was assembled); nothing is computed or re-run here.
"""

from __future__ import annotations

import json
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from host_design.analysis.conservatism import FIGURE_NAME
from host_design.outputs.codegen import generate
from host_design.outputs.schema import FALSIFIED_BOXES, MEASURED_BOXES
from host_design.plant.plant import MATRICES
from host_design.version import __version__

if TYPE_CHECKING:
    from host_design.analysis.paper import PaperComparison
    from host_design.outputs.codegen import FlowConfig
    from host_design.outputs.result import Certificate, Design, InitialComparison


def _rows(m: np.ndarray) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.atleast_2d(m)]


def _clean(obj: Any) -> Any:
    """JSON-safe copy: arrays to lists of rows, non-finite floats to None."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(_rows(obj)) if obj.ndim == 2 else _clean([float(v) for v in obj])
    if isinstance(obj, float | np.floating):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def design_document(d: Design) -> dict[str, Any]:
    """design.json as a dict (keys documented in docs/design.md, read by
    host_design.outputs.schema)."""
    plant, em, app, cert, tm = d.plant, d.matrices, d.appendix, d.certificate, d.timing
    iss = d.issued
    doc: dict[str, Any] = {
        "name": plant.name,
        "tool": {"name": "host_design", "version": __version__},
        "note": plant.note,
        "plant": {"epsilon": plant.epsilon, **{k: plant.mats[k] for k in MATRICES}},
        "nodes": [
            {"name": n.name, "channel": n.channel, "first": n.first, "count": n.count}
            for n in plant.nodes
        ],
        "protocol": {"slow": d.slow_protocol.as_dict(), "fast": d.fast_protocol.as_dict()},
        "gains": {**d.gains, "params": dict(d.params), "mode": plant.gains.mode},
        "lmi": {
            "P_s": d.slow.P, "P_f": d.fast.P, "gamma_s": d.slow.gamma,
            "gamma_f": d.fast.gamma, "a_rho_s": d.slow.a_rho, "a_rho_f": d.fast.a_rho,
            "eta_1": d.slow.eta_1,
        },
        "mati": {
            "L_s": em.L_s, "L_f": em.L_f, "T_s": d.T_s, "tau_mati_s": plant.tau_mati_s,
            "lambda_s_star": d.lambda_s_star, "eta_s": d.eta_s, "T_star": d.T_star,
            "lambda_f_star": d.lambda_f_star, "eps_star": app.eps_star,
            "tau_mati_f": plant.epsilon * d.T_star, "eps_star_T_star": app.eps_star * d.T_star,
        },
        "timing": {
            "tau_mati_s": tm.tau_mati_s, "tau_miati_s": tm.tau_miati_s,
            "tau_mati_f": tm.tau_mati_f, "tau_miati_f": tm.tau_miati_f,
            "tau_mati_u": tm.tau_mati_u, "a": tm.a, "input_with_slow": tm.input_with_slow,
        },
        "certificate": {
            "method": iss.method, "eps": iss.eps, "certified": iss.certified,
            "needs_miati": iss.needs_miati, "tau_mati_s": iss.tau_mati_s,
            "tau_mati_f": iss.tau_mati_f, "tau_mati_u": iss.tau_mati_u,
            "k": iss.k, "rate": iss.rate,
            "gamma_v1": iss.gamma_v1, "gamma_v2": iss.gamma_v2, "gamma_udot": iss.gamma_udot,
            "reason": iss.reason,
            "refusals": {m: c.reason for m, c in d.certificates.items()},
        },
        "eps_certified": cert.certified,
        "diss": {
            "gamma_v1": cert.gamma_v1, "gamma_v2": cert.gamma_v2,
            "gamma_udot": cert.gamma_udot, "k": cert.k, "rate": cert.rate,
            "certified": cert.certified, "assumes_v2_zero": cert.assumes_v2_zero,
        },
        "appendix": app.as_dict(),
        "coords": {"Hx": em.Hx, "Hys": em.Hys, "Hus": em.Hus, "Hv2": em.Hv2},
        "matrices": {
            "A11f": em.A11f, "D": em.D, "A11r": em.A11r, "A12r": em.A12r, "A13r": em.A13r,
            "A15r": em.A15r, "A12s": em.A12s, "A21s": em.A21s, "A22s": em.A22s,
            "AHs": em.AHs, "AHf": em.AHf,
        },
        "certificates": {
            "condition_1": {
                "lambda_max": d.fast.lam_max, "margin": d.fast.margin,
                "solver": d.fast.solver, "P_min_eig": app.a_Vf,
            },
            "condition_2": {
                "lambda_max": d.slow.lam_max, "margin": d.slow.margin,
                "solver": d.slow.solver, "P_min_eig": app.a_Vs,
            },
            "lemma_phi_s": {"fall_time": d.fall_time, "tau_mati_s": plant.tau_mati_s,
                            "residual": d.fall_time - plant.tau_mati_s},
            "tau_mati_s_below_T_s": bool(plant.tau_mati_s < d.T_s),
            "A11f_max_real_eig": d.a11f_max_real_eig,
            **{m: _method_section(c) for m, c in d.certificates.items()},
        },
        "conservatism": _conservatism_section(d),
        "euler": {"max_stable_step_s": d.euler.max_stable_step_s,
                  "recommended_step_s": d.euler.recommended_step_s},
        "fixed": {
            "q_sig": d.fixed.q_sig, "q_coef": d.fixed.q_coef, "sig_range": d.fixed.sig_range,
            "coef_max": d.fixed.coef_max, "max_rel_quant_error": d.fixed.max_rel_quant_error,
        },
        "flow": _flow_section(d.flow),
        "ranges": dict(plant.ranges),
        "search": {"evaluations": d.search.evaluations, "objective": d.search.objective,
                   "score": d.search.score},
    }  # fmt: skip
    cleaned: dict[str, Any] = _clean(doc)
    return cleaned


def _method_section(c: Certificate) -> dict[str, Any]:
    """design.json ``certificates.<method>``: what the method certifies and its numbers."""
    return {
        "certified": c.certified, "eps_star": c.eps_star, "tau_mati_s": c.tau_mati_s,
        "tau_mati_f": c.tau_mati_f, "tau_mati_u": c.tau_mati_u, "k": c.k, "rate": c.rate,
        "gamma_v1": c.gamma_v1, "gamma_v2": c.gamma_v2, "gamma_udot": c.gamma_udot,
        "assumes_v2_zero": c.assumes_v2_zero, "reason": c.reason, **dict(c.constants),
    }  # fmt: skip


def _conservatism_section(d: Design) -> dict[str, Any]:
    """design.json ``conservatism``; ``measured`` false (and every number null) when it
    was not asked for or no method certified a box."""
    m = d.measured
    nan = math.nan
    boxes: dict[str, Any] = {}
    for key in MEASURED_BOXES:
        e = m.edge(key) if m is not None else None
        if e is None:
            boxes[key] = {"measured": False, "tau_s": nan, "tau_f": nan, "h_s_max": nan,
                          "h_f_max": nan, "s_open": False, "f_open": False, "ratio_s": nan,
                          "ratio_f": nan, "box_stable": False}  # fmt: skip
        else:
            boxes[key] = {"measured": True, "tau_s": e.box.tau_s, "tau_f": e.box.tau_f,
                          "h_s_max": e.h_s_max, "h_f_max": e.h_f_max, "s_open": e.s_open,
                          "f_open": e.f_open, "ratio_s": e.ratio_s, "ratio_f": e.ratio_f,
                          "box_stable": e.box_stable}  # fmt: skip
    fals: dict[str, Any] = {}
    for key in FALSIFIED_BOXES:
        f = m.falsification.get(key) if m is not None else None
        if f is None:
            fals[key] = {"measured": False, "holds": False, "flow_excess": nan,
                         "jump_excess": nan, "growth_margin": nan, "worst_growth": nan,
                         "steps": 0}  # fmt: skip
        else:
            fals[key] = {"measured": True, "holds": f.holds, "flow_excess": f.flow_excess,
                         "jump_excess": f.jump_excess, "growth_margin": f.growth_margin,
                         "worst_growth": f.worst_growth, "steps": f.steps}  # fmt: skip
    c = m.conservatism if m is not None else None
    return {
        "measured": m is not None,
        "exact": bool(c.exact) if c is not None else False,
        "figure": FIGURE_NAME if m is not None else "",
        "grid_points": len(c.h_s) if c is not None else 0,
        "h_s_min": c.h_s[0] if c is not None else nan,
        "h_s_max": c.h_s[-1] if c is not None else nan,
        "h_f_min": c.h_f[0] if c is not None else nan,
        "h_f_max": c.h_f[-1] if c is not None else nan,
        "stable_fraction": m.stable_fraction if m is not None else nan,
        "boxes": boxes,
        "falsification": fals,
    }


_NO_TABLES: dict[str, float | None] = {
    "max_rel_row_quant_error": None,
    "drift_bound_per_s": None,
    "piece_error_bound": None,
}


def _flow_section(flow: FlowConfig) -> dict[str, Any]:
    """design.json ``flow``: the same keys for both flows; the Euler flow has no tables,
    so its table sizes are 0 and its table quantisation figures null."""
    q = flow.quantisation

    def figures(build: str) -> dict[str, float | None]:
        if q is None:
            return dict(_NO_TABLES)
        return {
            "max_rel_row_quant_error": q[build].max_rel_row_quant_error,
            "drift_bound_per_s": q[build].drift_bound_per_s,
            "piece_error_bound": q[build].piece_error_bound,
        }

    return {
        "kind": flow.kind,
        "step_us": flow.step_us,
        "n_pow": flow.n_pow,
        "table_bytes": flow.table_bytes,
        "table_bytes_fixed": flow.table_bytes_fixed,
        "quantisation": {build: figures(build) for build in ("float32", "fixed")},
    }


def design_json(d: Design) -> str:
    """The text of design.json."""
    return json.dumps(design_document(d), indent=2, allow_nan=False) + "\n"


def firmware_sources(d: Design) -> dict[str, str]:
    """spo_design.h and spo_design.c (host_design.outputs.codegen) of a design."""
    header, source = generate(
        d.plant, d.config, d.fixed, d.flow, d.firmware.mati_us, d.json_sha256()
    )
    return {"spo_design.h": header, "spo_design.c": source}


def _fmt(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _paper_lines(cmp: PaperComparison, d: Design) -> list[str]:
    rows = ["| quantity | paper | computed | agrees | why not |", "|---|---|---|---|---|"]
    for r in cmp.rows:
        rows.append(
            f"| {r.key} | {r.printed} | {_fmt(r.computed)} | {'yes' if r.agrees else 'no'} "
            f"| {r.reason} |"
        )
    c = cmp.checks
    checks = [
        f"- Printed P_s = {c.P_s.tolist()} in Condition 2 with the paper's gains, "
        f"a_rho_s = 0.14, gamma_s = 3.4, eta_1 = 0: largest eigenvalue of the top-left block "
        f"{c.P_s_top_left_max_eig:+.4f}, of the whole matrix "
        f"{c.P_s_max_eig:+.4f} (must be <= 0): **fails**.",
        f"- Printed P_f = {c.P_f.tolist()} in Condition 1 with a_rho_f = 2.5, gamma_f = 1.6: "
        f"largest eigenvalue {c.P_f_max_eig:+.4f} (the printed entries are "
        f"rounded); this design's P_f is {np.round(c.design_P_f, 4).tolist()} "
        "(with L2f = 0 and a_rho_f = 2.5 it is the Lyapunov solution).",
        f"- T(0, 1.6, 0.456) = {c.T_fast:.4f} (paper T* = 0.45); "
        f"T(1.85, 3.4, 0) = {c.T_slow:.4f} > 0.15 s; "
        "fall time of phi_s with (1.85, 3.4, 0.33, 0.7) = "
        f"{c.fall:.4f} s; "
        f"0.016 · 0.45 = {0.016 * 0.45 * 1e3:.2f} ms.",
        f"- Slow error modes (eigenvalues of A11^r) with the paper's gains: "
        f"{np.round(np.array(c.slow_modes_paper), 5).tolist()}; with this design's gains: "
        f"{np.round(np.array(c.slow_modes_design), 5).tolist()}.",
    ]
    lines = ["", "## Against the paper (Section 6)", "", *rows, "", "Checks:", "", *checks]
    if d.initial is not None:
        lines += ["", "## Synthesis against the paper's gains", "", *_initial_lines(d.initial, d)]
    else:
        lines += [
            "",
            "The synthesis with the paper's parametrisation (objective max eps*·T*) is "
            "`host_design/examples/paper_synth.toml`; its report carries the same table.",
        ]
    return lines


def _initial_lines(cmp: InitialComparison, d: Design) -> list[str]:
    init = dict(cmp.initial)
    if not cmp.complete:
        return ["(no complete `gains.initial` point to compare with)"]
    ref = cmp.point
    if ref is None:
        return [f"- initial point {init}: no certified design ({cmp.error})"]
    eps_star = d.certificate.eps_star
    rows = ["| | initial point (paper's gains) | synthesis |", "|---|---|---|"]
    rows.append(f"| parameters | {init} | {dict(d.params)} |")
    for label, a, b in (
        ("eps*·T* (s)", ref.app.eps_star * ref.T_star, eps_star * d.T_star),
        ("eps*", ref.app.eps_star, eps_star),
        ("T*", ref.T_star, d.T_star),
        ("gamma_s", ref.slow.gamma, d.slow.gamma),
        ("gamma_f", ref.fast.gamma, d.fast.gamma),
        ("T(L_s, gamma_s, lambda_s) (s)", ref.T_s, d.T_s),
        ("a_rho_s / a_rho_f", f"{ref.slow.a_rho:g} / {ref.fast.a_rho:g}",
         f"{d.slow.a_rho:g} / {d.fast.a_rho:g}"),
    ):  # fmt: skip
        rows.append(f"| {label} | {_fmt(a)} | {_fmt(b)} |")
    return [
        "Both columns use this file's free choices (a_rho, lambda* grids); the initial "
        "point is the paper's gains.",
        "",
        *rows,
    ]


def _flow_lines(flow: FlowConfig) -> list[str]:
    q = flow.quantisation
    if flow.tables is None or q is None:
        return [f"- flow: Euler sub-steps of {flow.step_us} us"]
    qf, qq = q["float32"], q["fixed"]
    return [
        f"- flow: exact, step {flow.step_us} us, {flow.n_pow} power-of-two tables, "
        f"{flow.table_bytes} B of tables (fixed point {flow.table_bytes_fixed} B)",
        f"- table quantisation: largest relative row error {qf.max_rel_row_quant_error:.2e} "
        f"(float32), {qq.max_rel_row_quant_error:.2e} (fixed); state drift bound at full "
        f"range {qf.drift_bound_per_s:.2e} / {qq.drift_bound_per_s:.2e} per s",
    ]


_METHOD_NAMES = {
    "direct": "direct, at the reference / required pair (theory.md A12-A14)",
    "direct_max": "direct, largest box (theory.md A13)",
    "singular_perturbation": "repaired singular-perturbation chain (theory.md A15)",
    "paper_chain": "the paper's chain, made sound (theory.md A5-A10)",
}


def _num(v: float | None, unit: str = "") -> str:
    return "—" if v is None or not math.isfinite(v) else f"{v:.4g}{unit}"


def _certificate_lines(d: Design) -> list[str]:
    """The opening of report.md: the issued certificate, the methods, the refusals."""
    iss, eps = d.issued, d.plant.epsilon
    out = ["## The issued certificate", ""]
    if iss.certified:
        out += [
            f"**Certified by the {iss.method} method at epsilon = {eps:g}** "
            f"(theory.md A16: {iss.reason}).",
            "",
            f"- MATIs: slow {iss.tau_mati_s:.6g} s, fast {iss.tau_mati_f:.6g} s, input "
            f"{iss.tau_mati_u:.6g} s (the firmware's MATI flags: "
            f"{', '.join(str(u) for u in d.firmware.mati_us)} us)",
            f"- decay: k = {iss.k:.4g}, rate = {iss.rate:.4g} 1/s",
            f"- DISS gains (`eqn: DISS`, the paper's norm |xi|_E): gamma_v1 = "
            f"{iss.gamma_v1:.4g}, gamma_v2 = {iss.gamma_v2:.4g}, gamma_udot = "
            f"{iss.gamma_udot:.4g}",
            "",
        ]
    else:
        req = d.timing
        out += [
            f"> **WARNING: NOTHING CERTIFIES THIS PLANT at epsilon = {eps:g}.** {iss.reason}",
            "> No bound of `eqn: DISS` is guaranteed. The firmware configuration is still "
            "written; its MATI flags use the requested MATIs (slow "
            f"{req.tau_mati_s:.6g} s, fast {req.tau_mati_f:.6g} s), which nothing certifies.",
            "",
        ]
    out += [
        "## Certificates by method",
        "",
        "| method | certifies eps | eps* | tau_mati_s (s) | tau_mati_f (s) | k | rate (1/s) "
        "| gamma_v1 | gamma_v2 | gamma_udot |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m, c in d.certificates.items():
        out.append(
            f"| {_METHOD_NAMES[m]} | {'yes' if c.certified else 'no'} | {_num(c.eps_star)} | "
            f"{_num(c.tau_mati_s)} | {_num(c.tau_mati_f)} | {_num(c.k)} | {_num(c.rate)} | "
            f"{_num(c.gamma_v1)} | {_num(c.gamma_v2)} | {_num(c.gamma_udot)} |"
        )
    if d.paper is not None:
        out.append(
            "| the paper's printed numbers (Section 6) | yes (printed) | 0.016 | 0.15 | "
            "0.0072 | — | — | — | — | — |"
        )
    out.append("")
    refused = [(m, c.reason) for m, c in d.certificates.items() if not c.certified]
    if refused:
        out += ["Refusals (which inequality fails, and by how much):", ""]
        out += [f"- {m}: {why}" for m, why in refused]
        out.append("")
    out += _measured_lines(d)
    return out


def _measured_lines(d: Design) -> list[str]:
    m = d.measured
    out = ["## Measured conservatism", ""]
    if m is None:
        return [
            *out,
            "(not measured: run the command line without --no-conservatism, or "
            "`host_design.design(plant, conservatism=True)`)",
            "",
        ]
    c = m.conservatism
    kind = "exact monodromy" if c.exact else "empirical growth (try-once-discard node order)"
    out += [
        f"Periodic sampling with periods (h_s, h_f) on a {len(c.h_s)} x {len(c.h_f)} log grid, "
        f"h_s in [{c.h_s[0]:.3g}, {c.h_s[-1]:.3g}] s, h_f in [{c.h_f[0]:.3g}, "
        f"{c.h_f[-1]:.3g}] s, the protocols' node orders ({kind}, theory.md A17, A19): "
        f"the error converges on {100 * m.stable_fraction:.0f} % of the grid. Along each "
        "certified box's edges, the largest period of one channel that still converges with "
        "the other at its certified MATI (periodic sampling is one admissible sequence, so "
        "each ratio bounds the conservatism from above; '>=' where the scan stopped open):",
        "",
        "| box | tau_s (s) | tau_f (s) | largest h_s (s) | largest h_f (s) | "
        "empirical / certified, slow | fast | corner converges |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for e in c.edges:
        ls, lf = (">= " if e.s_open else ""), (">= " if e.f_open else "")
        out.append(
            f"| {e.box.label} | {e.box.tau_s:.4g} | {e.box.tau_f:.4g} | {e.h_s_max:.4g} | "
            f"{e.h_f_max:.4g} | {ls}{e.ratio_s:.4g} | {lf}{e.ratio_f:.4g} | "
            f"{'yes' if e.box_stable else '**NO**'} |"
        )
    out += [
        "",
        "Falsification inside the certified direct boxes (theory.md A18: random and "
        "adversarial aperiodic sequences, and periodic schedules within the MATIs):",
        "",
    ]
    for key, f in m.falsification.items():
        verdict = "no counterexample" if f.holds else "**COUNTEREXAMPLE: the certificate is wrong**"
        out.append(
            f"- {key}: {verdict} ({f.steps} transmissions; largest flow excess "
            f"{f.flow_excess:.3g}, jump excess {f.jump_excess:.3g}, periodic margin "
            f"{f.growth_margin:.3g})"
        )
    out += ["", f"![certified boxes against the empirical region]({FIGURE_NAME})", ""]
    return out


def report_md(d: Design) -> str:
    """The text of report.md."""
    plant = d.plant
    doc = d.json_document()
    mt, lm, ds, tm = doc["mati"], doc["lmi"], doc["diss"], doc["timing"]
    cert = doc["certificates"]
    pc = cert["paper_chain"]
    lines = [f"# Design report: {plant.name}", ""]
    if plant.note:
        lines += [plant.note, ""]
    lines += _certificate_lines(d)
    if ds["assumes_v2_zero"]:
        lines += ["> L2f != 0: the DISS bound is derived for v2 = 0 only (docs/theory.md).", ""]
    lines += [
        "## Gains",
        "",
        f"mode: {plant.gains.mode}; parameters: {dict(d.params) or '—'}",
        "",
    ]
    for g in ("L1s", "L1f", "L2s", "L2f"):
        lines.append(f"- {g} = {np.round(d.gains[g], 6).tolist()}")
    lines += [
        "",
        "## Conditions (re-verified in numpy)",
        "",
        f"- Condition 1: gamma_f = {lm['gamma_f']:.6g}, a_rho_f = {lm['a_rho_f']:.6g}, "
        f"P_f = {np.round(d.fast.P, 5).tolist()}; largest eigenvalue "
        f"{cert['condition_1']['lambda_max']:.3e} ({cert['condition_1']['solver']})",
        f"- Condition 2: gamma_s = {lm['gamma_s']:.6g}, a_rho_s = {lm['a_rho_s']:.6g}, "
        f"eta_1 = {lm['eta_1']:.4g}, P_s = {np.round(d.slow.P, 5).tolist()}; largest "
        f"eigenvalue {cert['condition_2']['lambda_max']:.3e} ({cert['condition_2']['solver']})",
        "",
        "## MATI",
        "",
        f"- L_s = {mt['L_s']:.6g}, L_f = {mt['L_f']:.6g}; protocols: slow "
        f"{doc['protocol']['slow']['kind']} (lambda_s = {doc['protocol']['slow']['lambda']:.4g}),"
        f" fast {doc['protocol']['fast']['kind']} "
        f"(lambda_f = {doc['protocol']['fast']['lambda']:.4g})",
        f"- T(L_s, gamma_s, lambda_s) = {mt['T_s']:.6g} s > tau_mati_s = {mt['tau_mati_s']:g} s",
        f"- Lemma phi_s: lambda_s* = {mt['lambda_s_star']:.4g}, eta_s = {mt['eta_s']:.6g}",
        f"- T* = T(L_f, gamma_f, lambda_f*) = {mt['T_star']:.6g} (lambda_f* = "
        f"{mt['lambda_f_star']:.4g})",
        f"- the paper's chain: eps* = {mt['eps_star']:.4g}, eps*·T* = "
        f"{mt['eps_star_T_star']:.4g} s, eps·T* = {mt['tau_mati_f']:.6g} s",
        f"- timing (of the issued certificate): tau_mati_s = {tm['tau_mati_s']:.6g} s, "
        f"tau_miati_s = {tm['tau_miati_s']:.6g} s, tau_mati_f = {tm['tau_mati_f']:.6g} s, "
        f"tau_miati_f = {tm['tau_miati_f']:.6g} s, tau_mati_u = {tm['tau_mati_u']:.6g} s;"
        " the input is sent with every slow transmission",
        "",
        "## DISS bound of the paper's chain (`eqn: DISS`, for epsilon <= its eps*)",
        "",
        f"- k = {pc['k']:.4g}, rate = {pc['rate']:.4g} 1/s (sharper, also valid: k = "
        f"{pc['k_sharp']:.4g}, rate = {pc['rate_sharp']:.4g})",
        f"- gamma_v1 = {pc['gamma_v1']:.4g}, gamma_v2 = {pc['gamma_v2']:.4g}, "
        f"gamma_udot = {pc['gamma_udot']:.4g}",
        "",
        "## Firmware configuration",
        "",
        f"- Euler: largest stable step {doc['euler']['max_stable_step_s']:.4g} s, recommended "
        f"{doc['euler']['recommended_step_s']:.4g} s",
        f"- fixed point: q_sig = {doc['fixed']['q_sig']}, q_coef = {doc['fixed']['q_coef']} "
        f"(largest coefficient {doc['fixed']['coef_max']:.4g})",
        *_flow_lines(d.flow),
        "",
        "## Appendix constants",
        "",
        "| constant | value |",
        "|---|---|",
    ]
    lines += [f"| {k} | {_fmt(v)} |" for k, v in doc["appendix"].items()]
    if d.paper is not None:
        lines += _paper_lines(d.paper, d)
    return "\n".join(lines) + "\n"
