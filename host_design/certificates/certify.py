"""The issued certificate: which method certifies the plant, and what it certifies (theory.md A16).

A design point carries up to two sound certificates for the plant's epsilon:
the direct certificate (direct.py) and the repaired singular-perturbation
chain (chain.py). :func:`issued_certificate` picks the one the plant file asks
for (``design.method``: ``direct``, ``singular_perturbation``, or ``auto``,
the default), and with ``auto`` the better of the two: the one that certifies;
when both do, the larger box of MATIs (objective ``mati``) or the smaller sum
of DISS gains (otherwise); a tie goes to the direct certificate. Everything
the firmware's MATI flags and the harness's certified-run checks need is in
the returned object.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from host_design.certificates.design import DesignPoint
from host_design.plant.plant import Plant

METHODS = ("auto", "direct", "singular_perturbation")


@dataclass(frozen=True)
class IssuedCertificate:
    """The certificate a design issues.

    Attributes
    ----------
    method : str
        ``direct``, ``singular_perturbation``, or ``none`` when neither certifies.
    eps : float
        The plant's epsilon the certificate is for.
    certified : bool
        False when ``method`` is ``none``; every number below is then NaN.
    tau_mati_s, tau_mati_f, tau_mati_u : float
        MATIs of the slow, fast and input channels (s) the bound holds for.
    k, rate, gamma_v1, gamma_v2, gamma_udot : float
        |xi(t)|_E <= k |xi(0)|_E e^(-rate t) + gamma_v1 |v1| + gamma_v2 |v2|
        + gamma_udot |u_dot| (`eqn: DISS`, the paper's norm, sup norms over [0, t]).
    reason : str
        Why this method was issued, or why none could be.
    refusals : tuple of (str, str)
        Each method that did not certify, with its reason.
    """

    method: str
    eps: float
    certified: bool
    tau_mati_s: float
    tau_mati_f: float
    tau_mati_u: float
    k: float
    rate: float
    gamma_v1: float
    gamma_v2: float
    gamma_udot: float
    reason: str
    refusals: tuple[tuple[str, str], ...]

    @property
    def needs_miati(self) -> bool:
        """Whether the certificate also needs intervals of at least tau_miati.

        The direct certificate holds for every interval in (0, tau_mati] (theory.md A12);
        the singular-perturbation chain's clock rate is set by tau_miati_s (A15).
        """
        return self.method == "singular_perturbation"


def _candidates(
    plant: Plant, point: DesignPoint
) -> tuple[dict[str, IssuedCertificate], dict[str, str]]:
    out: dict[str, IssuedCertificate] = {}
    why = dict(point.refusals)
    why.pop("direct_max", None)
    d = point.direct
    if d is not None:
        out["direct"] = IssuedCertificate(
            "direct", plant.epsilon, True, d.tau_mati_s, d.tau_mati_f, d.tau_mati_u,
            d.diss.k, d.diss.rate, d.diss.gamma_v1, d.diss.gamma_v2, d.diss.gamma_udot, "", (),
        )  # fmt: skip
    c = point.chain
    if c is not None:
        if c.certified and c.diss is not None:
            out["singular_perturbation"] = IssuedCertificate(
                "singular_perturbation", plant.epsilon, True, c.tau_mati_s, c.tau_mati_f,
                c.tau_mati_s, c.diss.k, c.diss.rate, c.diss.gamma_v1, c.diss.gamma_v2,
                c.diss.gamma_udot, "", (),
            )  # fmt: skip
        else:
            why["singular_perturbation"] = (
                f"epsilon = {plant.epsilon:g} exceeds the repaired chain's eps* = "
                f"{c.eps_star:.4g} (theory.md A15)"
            )
    return out, why


def issued_certificate(
    plant: Plant, point: DesignPoint, method: str | None = None
) -> IssuedCertificate:
    """The certificate issued for ``point`` (after :meth:`Designer.certify`).

    Parameters
    ----------
    plant : Plant
        The plant the point was designed for.
    point : DesignPoint
        A certified design point (``Designer.run()`` certifies it).
    method : str, optional
        ``auto``, ``direct`` or ``singular_perturbation``; default: the plant's
        ``design.method`` (read from the options), else ``auto``.
    """
    method = method or getattr(plant.options, "method", None) or "auto"
    if method not in METHODS:
        raise ValueError(f"design.method must be one of {list(METHODS)}, got {method!r}")
    cands, why = _candidates(plant, point)
    refusals = tuple(sorted((k, v) for k, v in why.items() if k not in cands))
    allowed = list(cands) if method == "auto" else [m for m in cands if m == method]
    if not allowed:
        nan = math.nan
        wanted = "neither method" if method == "auto" else f"method {method}"
        detail = "; ".join(f"{k}: {v}" for k, v in refusals) or "no certificate was computed"
        return IssuedCertificate(
            "none", plant.epsilon, False, nan, nan, nan, nan, nan, nan, nan, nan,
            f"{wanted} certifies epsilon = {plant.epsilon:g}: {detail}", refusals,
        )  # fmt: skip
    if len(allowed) == 1:
        pick = allowed[0]
        if method != "auto":
            reason = f"design.method = {method}"
        else:
            reason = f"only {pick} certifies epsilon = {plant.epsilon:g}"
    else:
        d, c = cands["direct"], cands["singular_perturbation"]
        if plant.options.objective == "mati":
            ratio = min(d.tau_mati_s / c.tau_mati_s, d.tau_mati_f / c.tau_mati_f)
            pick = "direct" if ratio >= 1.0 else "singular_perturbation"
            reason = (
                f"both certify; the {pick} box of MATIs is larger (direct / chain: smaller "
                f"ratio {ratio:.4g})"
            )
        else:
            sd = d.gamma_v1 + d.gamma_v2 + d.gamma_udot
            sc = c.gamma_v1 + c.gamma_v2 + c.gamma_udot
            pick = "direct" if sd <= sc else "singular_perturbation"
            reason = (
                f"both certify; the {pick} DISS gains are smaller (gamma_v1 + gamma_v2 + "
                f"gamma_udot: direct {sd:.4g}, chain {sc:.4g})"
            )
    chosen = cands[pick]
    return IssuedCertificate(
        chosen.method, chosen.eps, True, chosen.tau_mati_s, chosen.tau_mati_f,
        chosen.tau_mati_u, chosen.k, chosen.rate, chosen.gamma_v1, chosen.gamma_v2,
        chosen.gamma_udot, reason, refusals,
    )  # fmt: skip
