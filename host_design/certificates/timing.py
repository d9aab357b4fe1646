"""MATI functions: T of `eqn: function T - Observer` and Lemma `Lemma phi_s`."""

from __future__ import annotations

import math

from scipy.integrate import quad
from scipy.optimize import brentq

from host_design.errors import InfeasibleError


def _atan_over(x: float) -> float:
    """atan(x)/x, exact at and near 0."""
    if abs(x) < 1e-4:
        return 1.0 - x * x / 3.0 + x**4 / 5.0
    return math.atan(x) / x


def _atanh_over(x: float) -> float:
    """atanh(x)/x, exact at and near 0."""
    if abs(x) < 1e-4:
        return 1.0 + x * x / 3.0 + x**4 / 5.0
    return math.atanh(x) / x


def mati_T(L: float, gamma: float, lam: float) -> float:
    """T(L, gamma, lambda) of `eqn: function T - Observer`.

    Written with s = sqrt(|gamma^2 - L^2|) = L r1 and
    r2 = s (1 - lam) / (2 lam (gamma - L)/(1 + lam) + (1 + lam) L), which is the
    paper's r2 multiplied through by L. This form is finite at L = 0 (where it
    equals (atan(1/lam) - atan(lam))/gamma) and, through atan(x)/x and
    atanh(x)/x, continuous across gamma = L, where it equals (1-lam)/((1+lam)L).
    """
    if not (math.isfinite(L) and L >= 0.0):
        raise ValueError(f"T: L must be finite and >= 0, got {L}")
    if not (math.isfinite(gamma) and gamma > 0.0):
        raise ValueError(f"T: gamma must be finite and > 0, got {gamma}")
    if not (0.0 <= lam < 1.0):
        raise ValueError(f"T: lambda must be in [0, 1), got {lam}")
    s = math.sqrt(abs(gamma * gamma - L * L))
    den = 2.0 * lam * (gamma - L) / (1.0 + lam) + (1.0 + lam) * L
    num = s * (1.0 - lam)
    if gamma > L:
        if den > 0.0 and num < 1e-4 * den:
            return (1.0 - lam) / den * _atan_over(num / den)
        return math.atan2(num, den) / s
    if gamma == L:
        return (1.0 - lam) / ((1.0 + lam) * L)
    x = num / den  # den >= L (1 + lam^2)/(1 + lam) > 0 here
    if x >= 1.0:
        raise ValueError(f"T: atanh argument {x} >= 1 (L={L}, gamma={gamma}, lambda={lam})")
    return (1.0 - lam) / den * _atanh_over(x)


def fall_time(L: float, gamma: float, lam_star: float, eta: float) -> float:
    """Time the solution of `eqn: phi_s` takes to fall from 1/lam_star to lam_star.

    phi' = -2 L phi - gamma((1 + eta) phi^2 + 1) is negative for phi > 0, so
    the time is the integral of 1/|phi'| over [lam_star, 1/lam_star].
    """
    if not (0.0 < lam_star < 1.0):
        raise ValueError(f"lambda* must be in (0, 1), got {lam_star}")

    # phi = exp(s): the integrand phi/|phi'| is smooth and bounded on [ln lam*, -ln lam*]
    # however small lam* is (in phi the range spans 1/lam*^2 and quad may not converge).
    def inv(s: float) -> float:
        phi = math.exp(s)
        return phi / (2.0 * L * phi + gamma * ((1.0 + eta) * phi * phi + 1.0))

    a = math.log(lam_star)
    val, _ = quad(inv, a, -a, epsabs=1e-14, epsrel=1e-12, limit=200)
    return float(val)


def lemma_eta(L: float, gamma: float, lam_star: float, tau: float) -> float:
    """eta_s of Lemma `Lemma phi_s`: phi_s(tau) = lam_star exactly.

    The fall time decreases strictly in eta and equals T(L, gamma, lam_star) at
    eta = 0, so a positive root exists iff tau < T(L, gamma, lam_star).
    """
    t0 = mati_T(L, gamma, lam_star)
    if not tau < t0:
        raise InfeasibleError(
            "Lemma phi_s",
            f"tau_mati_s = {tau:.6g} s is not below T(L_s, gamma_s, lambda_s*) = {t0:.6g} s",
        )
    hi = 1.0
    while fall_time(L, gamma, lam_star, hi) > tau:
        hi *= 2.0
        if hi > 1e12:
            raise InfeasibleError("Lemma phi_s", "no eta_s found below 1e12")
    return float(
        brentq(lambda e: fall_time(L, gamma, lam_star, e) - tau, 0.0, hi, xtol=1e-13, rtol=1e-12)
    )


def lambda_max_for(L: float, gamma: float, tau: float, lam_lo: float) -> float:
    """Largest lambda in (lam_lo, 1) with T(L, gamma, lambda) >= tau (T decreases in lambda)."""
    if mati_T(L, gamma, lam_lo) <= tau:
        return lam_lo
    return float(brentq(lambda x: mati_T(L, gamma, x) - tau, lam_lo, 1.0 - 1e-12, xtol=1e-14))
