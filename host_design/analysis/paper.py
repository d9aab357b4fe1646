"""The design against the numbers printed in Section 6 of the paper.

Only for the paper's example plant (:func:`is_paper_plant`: its matrices, one
input, three nodes), whatever the plant file is called. Everything here is
computed when the design is made (:func:`compare`); the report only prints it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from host_design.certificates.lmi import block_matrix
from host_design.certificates.matrices import ErrorMatrices, error_matrices
from host_design.certificates.protocol import ProtocolConstants
from host_design.certificates.timing import fall_time, mati_T
from host_design.plant.plant import Plant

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
PAPER_P_F = np.array([[3.5, 0.15], [0.15, 2.7]])
# The paper's gains (n1 = 0.02, n2 = 0.01, n3 = 0.18, L2f = 0): the printed P_s and
# P_f belong to them, whatever the gains of the design being compared are.
PAPER_GAINS = {
    "L1s": np.array([[0.02], [0.0]]),
    "L2s": np.array([[-0.01], [-0.01]]),
    "L1f": np.array([[0.0], [0.18]]),
    "L2f": np.array([[0.0], [0.0]]),
}
# The example's matrices (Section 6; B1, B2 are our choice and not compared): the
# comparison with the printed numbers is made for this plant only, not for any plant
# file whose name happens to start with "paper".
PAPER_MATS = {
    "A11": [[0.001, 0.0], [0.0, -1.2]], "A12": [[0.37, 0.0], [0.0, 0.0]],
    "A21": [[0.0, 0.0], [1.1, 0.0]], "A22": [[-0.37, 0.0], [-0.37, -4.9]],
    "C1s": [[-0.03, 1.9]], "C2s": [[-1.0, 0.0]], "C2f": [[0.0, -1.0]],
}  # fmt: skip
# Inputs of the paper example's plant file: when they agree, they are the paper's values.
CHOICES = ("a_rho_s", "a_rho_f", "lambda_s_star", "lambda_f_star")


def is_paper_plant(plant: Plant) -> bool:
    """True for the paper's example plant (its matrices, one input, the paper's nodes)."""
    same = all(
        plant.mats[k].shape == np.shape(v) and np.array_equal(plant.mats[k], np.array(v))
        for k, v in PAPER_MATS.items()
    )
    return same and plant.n_u == 1 and len(plant.nodes) == 3


@dataclass(frozen=True)
class PaperRow:
    """One printed number of Section 6 beside the computed one."""

    key: str
    printed: str
    computed: float
    agrees: bool
    reason: str  # why it does not agree (or why it agrees: an input); "" otherwise


@dataclass(frozen=True)
class PaperChecks:
    """Checks of the paper's own printed values, independent of this design's gains."""

    P_s: np.ndarray  # printed P_s
    P_s_top_left_max_eig: float  # of Condition 2's top-left block, paper's gains and values
    P_s_max_eig: float  # of Condition 2's whole block matrix
    P_f: np.ndarray  # printed P_f
    P_f_max_eig: float  # of Condition 1 with a_rho_f = 2.5, gamma_f = 1.6
    design_P_f: np.ndarray  # this design's P_f
    T_fast: float  # T(0, 1.6, 0.456)
    T_slow: float  # T(1.85, 3.4, 0)
    fall: float  # fall time of phi_s with (1.85, 3.4, 0.33, 0.7)
    slow_modes_paper: tuple[float, ...]  # eigenvalues of A11^r with the paper's gains
    slow_modes_design: tuple[float, ...]  # ... with this design's gains


@dataclass(frozen=True)
class PaperComparison:
    """The design against Section 6: the table and the checks."""

    rows: tuple[PaperRow, ...]
    checks: PaperChecks


def _agrees(printed: str, value: float) -> bool:
    decimals = len(printed.split(".")[1]) if "." in printed else 0
    return round(value, decimals) == round(float(printed), decimals)


def _reasons(doc: Mapping[str, Any]) -> dict[str, str]:
    ap = doc["appendix"]
    return {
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
        "a_Delta3": "B2 = 0 (our choice) gives H_us = 0: udot does not enter the fast error",
        "a_Delta1": "tiny because the noise budget theta is proportional to the huge X of A9",
        "gamma_v1": "follows our eps*/d chain (tiny d, Lambda11) and the sound comparison "
        "argument of theory.md A10; the paper's constants do not follow from its matrices",
        "gamma_v2": "as gamma_v1",
        "gamma_udot": "as gamma_v1",
    }


def _rows(plant: Plant, doc: Mapping[str, Any]) -> tuple[PaperRow, ...]:
    ours = {**doc["mati"], **doc["lmi"], **doc["appendix"], **doc["diss"]}
    ours["tau_mati_f"] = doc["mati"]["eps_star_T_star"]
    synth = plant.gains.mode == "search"
    params = ", ".join(f"{k} = {v:.4g}" for k, v in doc["gains"]["params"].items())
    derived = "'it can be shown' in the paper; ours is the bound derived in docs/theory.md"
    why = _reasons(doc)
    rows = []
    for key, printed in PAPER.items():
        cv = ours.get(key)
        if cv is None:
            continue
        ok = _agrees(printed, cv)
        reason = "" if ok else why.get(key, derived)
        if key in CHOICES and ok:
            reason = "input (the paper's value, stated in the plant file)"
        if synth and not ok:
            if key in CHOICES:
                reason = "chosen by the tool's grid"
            elif key != "L_s":
                reason = f"a different design point: synthesised gains ({params})"
        rows.append(PaperRow(key, printed, float(cv), ok, reason))
    return tuple(rows)


def _checks(
    plant: Plant,
    ps: ProtocolConstants,
    pf: ProtocolConstants,
    design_P_f: np.ndarray,
    design_matrices: ErrorMatrices,
) -> PaperChecks:
    em = error_matrices(plant, PAPER_GAINS, ps, pf)
    m = block_matrix(PAPER_P_S, em.A11s, em.A12s, em.AHs, 0.14, 3.4, 0.0, ps.a_w, ps.abar_w)
    top = m[: plant.n_x, : plant.n_x]
    mf = block_matrix(PAPER_P_F, em.A11f, em.A12f, em.AHf, 2.5, 1.6, 0.0, pf.a_w, pf.abar_w)
    return PaperChecks(
        P_s=PAPER_P_S,
        P_s_top_left_max_eig=float(np.linalg.eigvalsh(top)[-1]),
        P_s_max_eig=float(np.linalg.eigvalsh(m)[-1]),
        P_f=PAPER_P_F,
        P_f_max_eig=float(np.linalg.eigvalsh(mf)[-1]),
        design_P_f=design_P_f,
        T_fast=mati_T(0.0, 1.6, 0.456),
        T_slow=mati_T(1.85, 3.4, 0.0),
        fall=fall_time(1.85, 3.4, 0.33, 0.7),
        slow_modes_paper=tuple(float(v) for v in np.linalg.eigvals(em.A11r).real),
        slow_modes_design=tuple(float(v) for v in np.linalg.eigvals(design_matrices.A11r).real),
    )


def compare(
    plant: Plant,
    ps: ProtocolConstants,
    pf: ProtocolConstants,
    doc: Mapping[str, Any],
    design_P_f: np.ndarray,
    design_matrices: ErrorMatrices,
) -> PaperComparison:
    """The comparison of a design of the paper's plant with Section 6.

    Takes the design's parts, not the :class:`~host_design.outputs.result.Design`
    (the analysis layer imports nothing of the outputs above it): the caller
    (host_design.api) passes ``design.plant``, ``design.slow_protocol``,
    ``design.fast_protocol``, ``design.json_document()``, ``design.fast.P`` and
    ``design.matrices``.

    Parameters
    ----------
    plant : Plant
        A plant that satisfies :func:`is_paper_plant`.
    ps, pf : ProtocolConstants
        The design's slow and fast protocol constants.
    doc : Mapping
        The design's design.json document.
    design_P_f : numpy.ndarray
        The design's P_f (Condition 1).
    design_matrices : ErrorMatrices
        The design's error-coordinate matrices (for its slow modes).

    Returns
    -------
    PaperComparison
    """
    return PaperComparison(
        rows=_rows(plant, doc),
        checks=_checks(plant, ps, pf, design_P_f, design_matrices),
    )
