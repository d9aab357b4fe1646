"""design.json, report.md and the firmware configuration in the output directory."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from host_design import __version__
from host_design.codegen import (
    FixedFormat,
    config_arrays,
    exact_step_us,
    firmware_flow,
    fixed_format,
    generate,
)
from host_design.design import Designer, DesignPoint
from host_design.errors import DesignError
from host_design.lmi import block_matrix
from host_design.matrices import error_matrices
from host_design.plant import MATRICES, Plant
from host_design.timing import fall_time, mati_T

# Numbers printed in Section 6 of the paper, as printed (the printed precision
# decides agreement: the computed value rounded to as many decimals agrees).
PAPER = {
    "L_s": "1.85", "L_f": "0", "gamma_s": "3.4", "a_rho_s": "0.14", "gamma_f": "1.6",
    "a_rho_f": "2.5", "T_star": "0.45", "lambda_s_star": "0.33", "eta_s": "0.7",
    "lambda_f_star": "0.456", "lambda1": "0.0025", "lambda2": "0.11", "lambda3": "0.01",
    "lambda4": "0.23", "lambda5": "0.01", "b1": "14", "b2": "0.21", "b3_0": "2.8", "b3": "2.8",
    "a_Delta1": "0.036", "a_Delta2": "0", "a_Delta3": "0.056", "eps_star": "0.016",
    "tau_mati_f": "0.007", "gamma_v1": "8.4", "gamma_v2": "8.0", "gamma_udot": "10.0",
}  # fmt: skip
PAPER_P_S = np.array([[0.14, -0.55], [-0.55, 2.8]])
# The example's matrices (Section 6; B1, B2 are our choice and not compared): the
# comparison with the printed numbers is made for this plant only, not for any plant
# file whose name happens to start with "paper".
PAPER_MATS = {
    "A11": [[0.001, 0.0], [0.0, -1.2]], "A12": [[0.37, 0.0], [0.0, 0.0]],
    "A21": [[0.0, 0.0], [1.1, 0.0]], "A22": [[-0.37, 0.0], [-0.37, -4.9]],
    "C1s": [[-0.03, 1.9]], "C2s": [[-1.0, 0.0]], "C2f": [[0.0, -1.0]],
}  # fmt: skip


def is_paper_plant(plant: Plant) -> bool:
    """True for the paper's example plant (its matrices, one input, the paper's nodes)."""
    same = all(
        plant.mats[k].shape == np.shape(v) and np.array_equal(plant.mats[k], np.array(v))
        for k, v in PAPER_MATS.items()
    )
    return same and plant.n_u == 1 and len(plant.nodes) == 3


PAPER_P_F = np.array([[3.5, 0.15], [0.15, 2.7]])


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


def euler_steps(plant: Plant, tau_miati_f: float) -> tuple[float, float]:
    """Largest stable Euler step of the flow matrix and the recommended step.

    M = [[A11, A12], [A21/eps, A22/eps]]; for a mode mu with Re mu < 0,
    |1 + h mu| <= 1 iff h <= -2 Re(mu)/|mu|^2. Modes with Re mu >= 0 are not
    made stable by any step and are left out. Recommended: min(h_max/10,
    tau_miati_f/2).
    """
    m, e = plant.mats, plant.epsilon
    flow = np.block([[m["A11"], m["A12"]], [m["A21"] / e, m["A22"] / e]])
    eig = np.linalg.eigvals(flow)
    stable = [mu for mu in eig if mu.real < 0.0]
    # -2 Re(mu) / |mu| / |mu|: |mu|^2 would overflow for a tiny epsilon
    h_max = min((-2.0 * mu.real / abs(mu) / abs(mu) for mu in stable), default=math.inf)
    rec = min(h_max / 10.0, tau_miati_f / 2.0)
    return h_max, rec


def build_json(plant: Plant, dz: Designer, pt: DesignPoint, fmt: FixedFormat) -> dict[str, Any]:
    em, app = pt.em, pt.app
    eps = plant.epsilon
    tau_mati_f = eps * pt.T_star
    tau_miati_f = plant.a_fast * tau_mati_f
    h_max, h_rec = euler_steps(plant, tau_miati_f)
    phi_end = fall_time(em.L_s, pt.slow.gamma, pt.lambda_s_star, pt.eta_s)
    l2f_zero = bool(np.all(pt.gains["L2f"] == 0.0))
    eps_ok = bool(eps <= app.eps_star)
    doc: dict[str, Any] = {
        "name": plant.name,
        "tool": {"name": "host_design", "version": __version__},
        "note": plant.note,
        "plant": {"epsilon": eps, **{k: plant.mats[k] for k in MATRICES}},
        "nodes": [
            {"name": n.name, "channel": n.channel, "first": n.first, "count": n.count}
            for n in plant.nodes
        ],
        "protocol": {"slow": dz.ps.as_dict(), "fast": dz.pf.as_dict()},
        "gains": {**pt.gains, "params": pt.params, "mode": plant.gains.mode},
        "lmi": {
            "P_s": pt.slow.P, "P_f": pt.fast.P, "gamma_s": pt.slow.gamma,
            "gamma_f": pt.fast.gamma, "a_rho_s": pt.slow.a_rho, "a_rho_f": pt.fast.a_rho,
            "eta_1": pt.slow.eta_1,
        },
        "mati": {
            "L_s": em.L_s, "L_f": em.L_f, "T_s": pt.T_s, "tau_mati_s": plant.tau_mati_s,
            "lambda_s_star": pt.lambda_s_star, "eta_s": pt.eta_s, "T_star": pt.T_star,
            "lambda_f_star": pt.lambda_f_star, "eps_star": app.eps_star,
            "tau_mati_f": tau_mati_f, "eps_star_T_star": app.eps_star * pt.T_star,
        },
        "timing": {
            "tau_mati_s": plant.tau_mati_s, "tau_miati_s": plant.tau_miati_s,
            "tau_mati_f": tau_mati_f, "tau_miati_f": tau_miati_f,
            "tau_mati_u": plant.tau_mati_s, "a": plant.a_fast,
            "input_with_slow": True,
        },
        "eps_star": app.eps_star,
        "eps_certified": eps_ok,
        "diss": {
            "gamma_v1": app.gamma_v1, "gamma_v2": app.gamma_v2, "gamma_udot": app.gamma_udot,
            "k": app.k, "rate": app.rate, "k_sharp": app.k_sharp, "rate_sharp": app.rate_sharp,
            "certified": eps_ok, "assumes_v2_zero": not l2f_zero,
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
                "lambda_max": pt.fast.lam_max, "margin": pt.fast.margin,
                "solver": pt.fast.solver, "P_min_eig": app.a_Vf,
            },
            "condition_2": {
                "lambda_max": pt.slow.lam_max, "margin": pt.slow.margin,
                "solver": pt.slow.solver, "P_min_eig": app.a_Vs,
            },
            "lemma_phi_s": {"fall_time": phi_end, "tau_mati_s": plant.tau_mati_s,
                            "residual": phi_end - plant.tau_mati_s},
            "tau_mati_s_below_T_s": bool(plant.tau_mati_s < pt.T_s),
            "A11f_max_real_eig": float(np.max(np.linalg.eigvals(em.A11f).real)),
        },
        "euler": {"max_stable_step_s": h_max, "recommended_step_s": h_rec},
        "fixed": {
            "q_sig": fmt.q_sig, "q_coef": fmt.q_coef, "sig_range": fmt.sig_range,
            "coef_max": fmt.coef_max, "max_rel_quant_error": fmt.max_rel_quant_error,
        },
        "ranges": plant.ranges,
        "search": {"evaluations": pt.evaluations, "objective": plant.options.objective,
                   "score": pt.score},
    }  # fmt: skip
    return _clean(doc)


def _fmt(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _agrees(printed: str, value: float) -> bool:
    decimals = len(printed.split(".")[1]) if "." in printed else 0
    return round(value, decimals) == round(float(printed), decimals)


def _paper_table(plant: Plant, doc: dict[str, Any]) -> list[str]:
    ours = {**doc["mati"], **doc["lmi"], **doc["appendix"], **doc["diss"]}
    ours["tau_mati_f"] = doc["mati"]["eps_star_T_star"]
    ap = doc["appendix"]
    synth = plant.gains.mode == "search"
    params = ", ".join(f"{k} = {v:.4g}" for k, v in doc["gains"]["params"].items())
    derived = "'it can be shown' in the paper; ours is the bound derived in docs/theory.md"
    why = {
        "L_s": "B1 = (0,1)^T is our choice (not printed); L_s = |A22^s| includes |C1s B1| = 1.9",
        "gamma_s": "minimum feasible gamma_s of Condition 2 at a_rho_s = 0.14; the printed "
        "P_s is not feasible at gamma_s = 3.4 (see below)",
        "eta_s": "solved so that phi_s falls from 1/0.33 to 0.33 in exactly 0.15 s with our "
        "L_s and gamma_s; the paper's (1.85, 3.4, 0.7) gives 0.153 s",
        "eps_star": "sound bounds (docs/theory.md A9) give a far smaller eps*: the slow error "
        "mode -0.0022 makes Lambda11 = a_s/abar_Us tiny and the slow jumps of delta_y force "
        "a tiny d",
        "tau_mati_f": "eps*·T* with our eps*",
        "lambda2": "lambda2 = 2 sqrt(lambda1) by the derivation (0.100 also from the paper's "
        "own lambda1)",
        "lambda3": f"the paper folds |nu| <= 2|v1hat| into lambda3..5: in its convention "
        f"4·lambda3 = {4 * ap['lambda3']:.4f}",
        "lambda4": f"in the paper's convention 2·lambda4 = {2 * ap['lambda4']:.4f}",
        "lambda5": f"in the paper's convention 2·lambda5 = {2 * ap['lambda5']:.4f}",
        "b3": "b3 includes the completion-of-squares budget theta of the noise terms "
        "(theory.md A7); b3_0 is without it",
        "b3_0": derived,
        "a_Delta3": "B2 = 0 (our choice) gives H_us = 0: udot does not enter the fast error",
        "a_Delta1": "tiny because the noise budget theta is proportional to the huge X of A9",
        "gamma_v1": "follows our eps*/d chain (tiny d, Lambda11) and the sound comparison "
        "argument of theory.md A10; the paper's constants do not follow from its matrices",
        "gamma_v2": "as gamma_v1",
        "gamma_udot": "as gamma_v1",
    }
    rows = [
        "| quantity | paper | computed | agrees | why not |",
        "|---|---|---|---|---|",
    ]
    for key, printed in PAPER.items():
        cv = ours.get(key)
        if cv is None:
            continue
        ok = _agrees(printed, cv)
        reason = "" if ok else why.get(key, derived)
        choices = ("a_rho_s", "a_rho_f", "lambda_s_star", "lambda_f_star")
        if key in choices and ok:
            reason = "input (the paper's value, stated in the plant file)"
        if synth and not ok:
            if key in choices:
                reason = "chosen by the tool's grid"
            elif key != "L_s":
                reason = f"a different design point: synthesised gains ({params})"
        rows.append(f"| {key} | {printed} | {_fmt(cv)} | {'yes' if ok else 'no'} | {reason} |")
    return rows


def _paper_checks(plant: Plant, dz: Designer, pt: DesignPoint) -> list[str]:
    # The printed P_s and P_f belong to the paper's gains, whatever this design's are.
    paper_gains = {
        "L1s": np.array([[0.02], [0.0]]),
        "L2s": np.array([[-0.01], [-0.01]]),
        "L1f": np.array([[0.0], [0.18]]),
        "L2f": np.array([[0.0], [0.0]]),
    }
    em = error_matrices(plant, paper_gains, dz.ps, dz.pf)
    out = []
    m = block_matrix(PAPER_P_S, em.A11s, em.A12s, em.AHs, 0.14, 3.4, 0.0, dz.ps.a_w, dz.ps.abar_w)
    top = m[: plant.n_x, : plant.n_x]
    out.append(
        f"- Printed P_s = {PAPER_P_S.tolist()} in Condition 2 with the paper's gains, "
        f"a_rho_s = 0.14, gamma_s = 3.4, eta_1 = 0: largest eigenvalue of the top-left block "
        f"{np.linalg.eigvalsh(top)[-1]:+.4f}, of the whole matrix "
        f"{np.linalg.eigvalsh(m)[-1]:+.4f} (must be <= 0): **fails**."
    )
    mf = block_matrix(PAPER_P_F, em.A11f, em.A12f, em.AHf, 2.5, 1.6, 0.0, dz.pf.a_w, dz.pf.abar_w)
    out.append(
        f"- Printed P_f = {PAPER_P_F.tolist()} in Condition 1 with a_rho_f = 2.5, gamma_f = 1.6: "
        f"largest eigenvalue {np.linalg.eigvalsh(mf)[-1]:+.4f} (the printed entries are "
        f"rounded); this design's P_f is {np.round(pt.fast.P, 4).tolist()} "
        "(with L2f = 0 and a_rho_f = 2.5 it is the Lyapunov solution)."
    )
    out.append(
        f"- T(0, 1.6, 0.456) = {mati_T(0.0, 1.6, 0.456):.4f} (paper T* = 0.45); "
        f"T(1.85, 3.4, 0) = {mati_T(1.85, 3.4, 0.0):.4f} > 0.15 s; "
        "fall time of phi_s with (1.85, 3.4, 0.33, 0.7) = "
        f"{fall_time(1.85, 3.4, 0.33, 0.7):.4f} s; "
        f"0.016 · 0.45 = {0.016 * 0.45 * 1e3:.2f} ms."
    )
    out.append(
        f"- Slow error modes (eigenvalues of A11^r) with the paper's gains: "
        f"{np.round(np.linalg.eigvals(em.A11r).real, 5).tolist()}; with this design's gains: "
        f"{np.round(np.linalg.eigvals(pt.em.A11r).real, 5).tolist()}."
    )
    return out


def _synth_vs_initial(plant: Plant, dz: Designer, pt: DesignPoint) -> list[str]:
    init = plant.gains.initial
    if set(init) != set(plant.gains.params):
        return ["(no complete `gains.initial` point to compare with)"]
    try:
        ref = dz.evaluate(init, coarse=False)
    except (DesignError, np.linalg.LinAlgError, ArithmeticError, RuntimeWarning) as exc:
        return [f"- initial point {init}: no certified design ({exc})"]
    rows = ["| | initial point (paper's gains) | synthesis |", "|---|---|---|"]
    rows.append(f"| parameters | {init} | {pt.params} |")
    for label, a, b in (
        ("eps*·T* (s)", ref.app.eps_star * ref.T_star, pt.app.eps_star * pt.T_star),
        ("eps*", ref.app.eps_star, pt.app.eps_star),
        ("T*", ref.T_star, pt.T_star),
        ("gamma_s", ref.slow.gamma, pt.slow.gamma),
        ("gamma_f", ref.fast.gamma, pt.fast.gamma),
        ("T(L_s, gamma_s, lambda_s) (s)", ref.T_s, pt.T_s),
        ("a_rho_s / a_rho_f", f"{ref.slow.a_rho:g} / {ref.fast.a_rho:g}",
         f"{pt.slow.a_rho:g} / {pt.fast.a_rho:g}"),
    ):  # fmt: skip
        rows.append(f"| {label} | {_fmt(a)} | {_fmt(b)} |")
    return [
        "Both columns use this file's free choices (a_rho, lambda* grids); the initial "
        "point is the paper's gains.",
        "",
        *rows,
    ]


def report_md(plant: Plant, dz: Designer, pt: DesignPoint, doc: dict[str, Any]) -> str:
    mt, lm, ds, tm = doc["mati"], doc["lmi"], doc["diss"], doc["timing"]
    cert = doc["certificates"]
    lines = [f"# Design report: {plant.name}", ""]
    if plant.note:
        lines += [plant.note, ""]
    if not doc["eps_certified"]:
        lines += [
            "> **WARNING: epsilon is NOT certified.** The plant's epsilon = "
            f"{plant.epsilon:g} exceeds the certified eps* = {mt['eps_star']:.4g}. "
            "Theorem `Theorem H - Observer` then guarantees nothing for this plant; the DISS "
            "constants below hold only for epsilon <= eps*.",
            "",
        ]
    else:
        lines += [f"epsilon = {plant.epsilon:g} <= eps* = {mt['eps_star']:.4g}: certified.", ""]
    if ds["assumes_v2_zero"]:
        lines += ["> L2f != 0: the DISS bound is derived for v2 = 0 only (docs/theory.md).", ""]
    lines += [
        "## Gains",
        "",
        f"mode: {plant.gains.mode}; parameters: {pt.params or '—'}",
        "",
    ]
    for g in ("L1s", "L1f", "L2s", "L2f"):
        lines.append(f"- {g} = {np.round(pt.gains[g], 6).tolist()}")
    lines += [
        "",
        "## Conditions (re-verified in numpy)",
        "",
        f"- Condition 1: gamma_f = {lm['gamma_f']:.6g}, a_rho_f = {lm['a_rho_f']:.6g}, "
        f"P_f = {np.round(pt.fast.P, 5).tolist()}; largest eigenvalue "
        f"{cert['condition_1']['lambda_max']:.3e} ({cert['condition_1']['solver']})",
        f"- Condition 2: gamma_s = {lm['gamma_s']:.6g}, a_rho_s = {lm['a_rho_s']:.6g}, "
        f"eta_1 = {lm['eta_1']:.4g}, P_s = {np.round(pt.slow.P, 5).tolist()}; largest "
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
        f"- eps* = {mt['eps_star']:.4g}, eps*·T* = {mt['eps_star_T_star']:.4g} s",
        f"- timing: tau_mati_s = {tm['tau_mati_s']:g} s, tau_miati_s = {tm['tau_miati_s']:g} s, "
        f"tau_mati_f = eps·T* = {tm['tau_mati_f']:.6g} s, tau_miati_f = {tm['tau_miati_f']:.6g} s;"
        " the input is sent with every slow transmission",
        "",
        "## DISS bound (`eqn: DISS`)",
        "",
        "|xi(t)|_E <= k |xi(0)|_E exp(-rate t) + gamma_v1 ||v1|| + gamma_v2 ||v2|| + "
        "gamma_udot ||udot||",
        "",
        f"- k = {ds['k']:.4g}, rate = {ds['rate']:.4g} 1/s (sharper, also valid: k = "
        f"{ds['k_sharp']:.4g}, rate = {ds['rate_sharp']:.4g})",
        f"- gamma_v1 = {ds['gamma_v1']:.4g}, gamma_v2 = {ds['gamma_v2']:.4g}, "
        f"gamma_udot = {ds['gamma_udot']:.4g}",
        "",
        "## Firmware configuration",
        "",
        f"- Euler: largest stable step {doc['euler']['max_stable_step_s']:.4g} s, recommended "
        f"{doc['euler']['recommended_step_s']:.4g} s",
        f"- fixed point: q_sig = {doc['fixed']['q_sig']}, q_coef = {doc['fixed']['q_coef']} "
        f"(largest coefficient {doc['fixed']['coef_max']:.4g})",
        *_flow_lines(doc.get("flow")),
        "",
        "## Appendix constants",
        "",
        "| constant | value |",
        "|---|---|",
    ]
    lines += [f"| {k} | {_fmt(v)} |" for k, v in doc["appendix"].items()]
    if is_paper_plant(plant):
        lines += ["", "## Against the paper (Section 6)", ""]
        lines += _paper_table(plant, doc)
        lines += ["", "Checks:", ""]
        lines += _paper_checks(plant, dz, pt)
        if plant.gains.mode == "search":
            lines += ["", "## Synthesis against the paper's gains", ""]
            lines += _synth_vs_initial(plant, dz, pt)
        else:
            lines += [
                "",
                "The synthesis with the paper's parametrisation (objective max eps*·T*) is "
                "`host_design/examples/paper_synth.toml`; its report carries the same table.",
            ]
    return "\n".join(lines) + "\n"


UINT32_MAX = 2**32 - 1
MAX_STEP_US = 1_000_000  # firmware/src/spo.c SPO_MAX_STEP_LIMIT_US


def _flow_lines(flow: dict[str, Any] | None) -> list[str]:
    if not flow or flow["kind"] != "exact":
        return [f"- flow: Euler sub-steps of {flow['step_us'] if flow else '—'} us"]
    qf, qq = flow["quantisation"]["float32"], flow["quantisation"]["fixed"]
    return [
        f"- flow: exact, step {flow['step_us']} us, {flow['n_pow']} power-of-two tables, "
        f"{flow['table_bytes']} B of tables (fixed point {flow['table_bytes_fixed']} B)",
        f"- table quantisation: largest relative row error {qf['max_rel_row_quant_error']:.2e} "
        f"(float32), {qq['max_rel_row_quant_error']:.2e} (fixed); state drift bound at full "
        f"range {qf['drift_bound_per_s']:.2e} / {qq['drift_bound_per_s']:.2e} per s",
    ]


def firmware_timing(
    doc: dict[str, Any], step_us: int | None = None
) -> tuple[int, tuple[int, int, int]]:
    """max_step_us and mati_us of spo_config_t, checked against what the firmware accepts.

    The firmware counts microseconds in uint32 and rejects max_step_us outside
    1..1e6 and a zero MATI (firmware/src/spo.c). A recommended step above 1 s is
    lowered to 1 s (a smaller Euler step stays stable); a step or a MATI below
    1 us cannot be represented and is an error rather than a silently rounded
    (unstable, or rejected) configuration. ``step_us`` replaces the Euler step (the
    exact flow's step, codegen.exact_step_us).
    """
    tm, eu = doc["timing"], doc["euler"]
    mati: list[int] = []
    for key in ("tau_mati_s", "tau_mati_f", "tau_mati_u"):
        us = math.floor(tm[key] * 1e6)
        if us < 1:
            raise DesignError(
                f"timing.{key} = {tm[key]:.3g} s is below the firmware's 1 us timer "
                "resolution (raise epsilon or the MATI)"
            )
        if us > UINT32_MAX:
            raise DesignError(
                f"timing.{key} = {tm[key]:.6g} s exceeds the firmware's uint32 microsecond "
                f"counter ({UINT32_MAX} us)"
            )
        mati.append(us)
    if step_us is not None:
        return step_us, (mati[0], mati[1], mati[2])
    step = eu["recommended_step_s"]
    step_us = math.floor(step * 1e6) if math.isfinite(step) else MAX_STEP_US
    if step_us < 1:
        raise DesignError(
            f"euler.recommended_step_s = {step:.3g} s is below the firmware's 1 us step "
            f"(largest stable Euler step {eu['max_stable_step_s']:.3g} s): the plant is too "
            "stiff or tau_miati_f too short for the firmware's Euler flow"
        )
    return min(step_us, MAX_STEP_US), (mati[0], mati[1], mati[2])


def render_outputs(plant: Plant, dz: Designer, pt: DesignPoint) -> dict[str, bytes]:
    """Every output file (relative path -> bytes), computed before anything is written,
    so that an error in any of them leaves the output directory untouched."""
    arrays = config_arrays(plant, pt.gains)
    fmt = fixed_format(plant, arrays)
    doc = build_json(plant, dz, pt, fmt)
    step_us, mati_us = firmware_timing(doc, exact_step_us(plant, doc["timing"]["tau_miati_f"]))
    flow = firmware_flow(plant, arrays, step_us)
    doc["flow"] = _clean(flow.summary)
    text = json.dumps(doc, indent=2, allow_nan=False) + "\n"
    data = text.encode("utf-8")
    sha = hashlib.sha256(data).hexdigest()
    header, source = generate(plant, arrays, fmt, flow, mati_us, sha)
    return {
        "design.json": data,
        "firmware/spo_design.h": header.encode("utf-8"),
        "firmware/spo_design.c": source.encode("utf-8"),
        "report.md": report_md(plant, dz, pt, doc).encode("utf-8"),
    }


def write_files(files: dict[str, bytes], out: Path) -> dict[str, Any]:
    """Write the files of :func:`render_outputs` under ``out``; return the JSON document."""
    (out / "firmware").mkdir(parents=True, exist_ok=True)
    for rel, data in files.items():
        (out / rel).write_bytes(data)
    doc: dict[str, Any] = json.loads(files["design.json"])
    return doc


def write_outputs(plant: Plant, dz: Designer, pt: DesignPoint, out: Path) -> dict[str, Any]:
    """Write design.json, report.md, firmware/spo_design.{h,c}; return the JSON document."""
    return write_files(render_outputs(plant, dz, pt), out)
