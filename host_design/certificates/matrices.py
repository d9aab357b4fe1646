"""Error-coordinate matrices of the paper for given gains.

Everything in section "Boundary-layer system and reduced system" that depends
on the gains: A^f blocks, D, the A^r and A^s blocks, the quasi-steady state
H-bar, A_Hs, A_Hf, L_s (`eqn: reduced system Ws dot`) and L_f
(`eqn: boundary-layer system Wf dot`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from host_design.certificates.protocol import ProtocolConstants
from host_design.errors import InfeasibleError
from host_design.plant.plant import Plant


def norm2(m: np.ndarray) -> float:
    """Spectral norm (largest singular value); 0 for an empty matrix."""
    return float(np.linalg.norm(m, 2)) if m.size else 0.0


@dataclass
class ErrorMatrices:
    """Matrices of the error dynamics for one choice of gains."""

    A11f: np.ndarray  # `eqn: A11f - Observer`: A22 - L2f C2f
    A12f: np.ndarray  # L2f
    A21f: np.ndarray  # C2f A11f
    A22f: np.ndarray  # C2f L2f
    D: np.ndarray  # (A12 - L1f C2f) A11f^{-1}
    A11r: np.ndarray
    A12r: np.ndarray
    A13r: np.ndarray
    A14r: np.ndarray
    A15r: np.ndarray
    A11s: np.ndarray
    A12s: np.ndarray  # [A12r A13r]
    A21s: np.ndarray  # [C1s A11r; 0]
    A22s: np.ndarray  # [[C1s A12r, C1s A13r], [0, 0]]
    AHs: np.ndarray  # M_s A21s
    AHf: np.ndarray  # M_f A21f
    L_s: float
    L_f: float
    a_w_s_v1: float  # a_{w_s}^{v_1} = M_s |A24r|
    a_w_s_v2: float  # a_{w_s}^{v_2} = M_s |A25r|
    Hx: np.ndarray  # dHbar/d delta_x
    Hys: np.ndarray  # dHbar/d e_ys (= dHbar/d v1hat)
    Hus: np.ndarray  # dHbar/d e_us
    Hv2: np.ndarray  # dHbar/d v2hat
    E: np.ndarray  # [A12 - L1f C2f, L1f]: f_dx(delta_y, e_f) - f_dx(0, 0)
    S: np.ndarray  # [A11s, A12s]: f_dx on (delta_x, e_s)


@dataclass(frozen=True)
class QuasiSteady:
    """H-bar = Hx delta_x + Hys (e_ys + v1_hat) + Hv2 v2_hat + Hus e_us (theory.md A0)."""

    Hx: np.ndarray
    Hys: np.ndarray
    Hus: np.ndarray
    Hv2: np.ndarray


def quasi_steady(plant: Plant, gains: dict[str, np.ndarray]) -> QuasiSteady:
    """The quasi-steady state of delta_z, the solution of g_delta_z(..., H-bar, e_f = 0) = 0.

    Needs A11^f = A22 - L2f C2f invertible (Hurwitz in the paper's setting).
    """
    m = plant.mats
    inv = np.linalg.inv(m["A22"] - gains["L2f"] @ m["C2f"])
    gx = m["A21"] - gains["L2s"] @ m["C1s"] - gains["L2f"] @ m["C2s"]
    return QuasiSteady(
        Hx=-inv @ gx, Hys=-inv @ gains["L2s"], Hus=-inv @ m["B2"], Hv2=-inv @ gains["L2f"]
    )


def error_matrices(
    plant: Plant,
    gains: dict[str, np.ndarray],
    ps: ProtocolConstants,
    pf: ProtocolConstants,
) -> ErrorMatrices:
    """Compute the error-coordinate matrices for gains L1s, L1f, L2s, L2f."""
    m = plant.mats
    a11, a12, a21, a22 = m["A11"], m["A12"], m["A21"], m["A22"]
    b1, b2, c1s, c2s, c2f = m["B1"], m["B2"], m["C1s"], m["C2s"], m["C2f"]
    l1s, l1f, l2s, l2f = gains["L1s"], gains["L1f"], gains["L2s"], gains["L2f"]
    nx, nu, nys = plant.n_x, plant.n_u, plant.n_ys
    a11f = a22 - l2f @ c2f
    if np.any(np.linalg.eigvals(a11f).real >= 0.0):
        raise InfeasibleError(
            "Condition 1 (eqn: LMI BL)", "A11^f = A22 - L2f C2f is not Hurwitz for these gains"
        )
    inv = np.linalg.inv(a11f)
    d = (a12 - l1f @ c2f) @ inv
    a11r = (a11 - l1s @ c1s - l1f @ c2s) - d @ (a21 - l2s @ c1s - l2f @ c2s)
    a12r = l1s - d @ l2s
    ev = np.linalg.eigvals(a11r)
    if np.any(ev.real >= 0.0):
        # P A + A^T P < 0 in the top-left block of `eqn: LMI reduced` needs A11^r Hurwitz
        raise InfeasibleError(
            "Condition 2 (eqn: LMI reduced)",
            f"A11^r is not Hurwitz for these gains (eigenvalue {max(ev.real):.3g}); "
            "the slow gains L1s, L1f must stabilise the reduced error dynamics",
        )
    a13r = b1 - d @ b2
    a14r = a12r
    a15r = l1f - d @ l2f
    nes = nys + nu
    qs = quasi_steady(plant, gains)
    a21s = np.vstack([c1s @ a11r, np.zeros((nu, nx))])
    a22s = np.zeros((nes, nes))
    a22s[:nys, :nys] = c1s @ a12r
    a22s[:nys, nys:] = c1s @ a13r
    a21f = c2f @ a11f
    a22f = c2f @ l2f
    return ErrorMatrices(
        A11f=a11f,
        A12f=l2f,
        A21f=a21f,
        A22f=a22f,
        D=d,
        A11r=a11r,
        A12r=a12r,
        A13r=a13r,
        A14r=a14r,
        A15r=a15r,
        A11s=a11r,
        A12s=np.hstack([a12r, a13r]),
        A21s=a21s,
        A22s=a22s,
        AHs=ps.m * a21s,
        AHf=pf.m * a21f,
        L_s=ps.m * norm2(a22s) / ps.a_w,
        L_f=pf.m * norm2(a22f) / pf.a_w,
        a_w_s_v1=ps.m * norm2(c1s @ a14r),
        a_w_s_v2=ps.m * norm2(c1s @ a15r),
        Hx=qs.Hx,
        Hys=qs.Hys,
        Hus=qs.Hus,
        Hv2=qs.Hv2,
        E=np.hstack([a12 - l1f @ c2f, l1f]),
        S=np.hstack([a11r, a12r, a13r]),
    )
