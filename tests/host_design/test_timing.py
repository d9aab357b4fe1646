"""T of `eqn: function T - Observer` and Lemma `Lemma phi_s` against hand values and ODEs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from host_design.certificates.timing import fall_time, lemma_eta, mati_T
from host_design.errors import InfeasibleError


def test_T_at_L_zero_matches_the_paper_T_star():
    # (atan(1/0.456) - atan(0.456)) / 1.6, by hand: (1.142964 - 0.427832) / 1.6
    assert mati_T(0.0, 1.6, 0.456) == pytest.approx((1.142964 - 0.427832) / 1.6, abs=1e-6)
    assert mati_T(0.0, 1.6, 0.456) == pytest.approx(0.447, abs=5e-4)


def test_T_gamma_above_L_branch_matches_hand_value():
    # r1 = sqrt((3.4/1.85)^2 - 1) = 1.541948, r2 = r1 (lambda = 0), T = atan(r2)/(L r1)
    r1 = math.sqrt((3.4 / 1.85) ** 2 - 1.0)
    assert mati_T(1.85, 3.4, 0.0) == pytest.approx(math.atan(r1) / (1.85 * r1), rel=1e-12)
    assert mati_T(1.85, 3.4, 0.0) == pytest.approx(0.349, abs=5e-4)


def test_T_gamma_below_L_branch_matches_hand_value():
    L, g, lam = 2.0, 1.0, 0.2
    r1 = math.sqrt(abs((g / L) ** 2 - 1.0))
    r2 = r1 * (1 - lam) / (2 * lam / (1 + lam) * (g / L - 1) + 1 + lam)
    assert mati_T(L, g, lam) == pytest.approx(math.atanh(r2) / (L * r1), rel=1e-12)


def test_T_gamma_equal_L_branch():
    assert mati_T(1.9, 1.9, 0.3) == pytest.approx((1 - 0.3) / ((1 + 0.3) * 1.9), rel=1e-15)


@pytest.mark.parametrize("delta", [1e-3, 1e-6, 1e-9, 1e-12])
def test_T_is_continuous_across_gamma_equal_L(delta):
    mid = mati_T(1.9, 1.9, 0.3)
    assert mati_T(1.9, 1.9 + delta, 0.3) == pytest.approx(mid, abs=2 * delta)
    assert mati_T(1.9, 1.9 - delta, 0.3) == pytest.approx(mid, abs=2 * delta)
    assert mati_T(1.9, 1.9 + delta, 0.3) < mid < mati_T(1.9, 1.9 - delta, 0.3)


def test_T_tends_to_L_zero_formula_for_small_L():
    assert mati_T(1e-12, 1.6, 0.456) == pytest.approx(mati_T(0.0, 1.6, 0.456), rel=1e-9)


def _ode_fall(L: float, g: float, lam: float, eta: float) -> float:
    """Time for phi' = -2 L phi - g((1+eta) phi^2 + 1) to go from 1/lam to lam."""

    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        return np.array([-2 * L * y[0] - g * ((1 + eta) * y[0] ** 2 + 1)])

    def hit(_t: float, y: np.ndarray) -> float:
        return y[0] - lam

    hit.terminal = True  # type: ignore[attr-defined]
    sol = solve_ivp(rhs, (0, 100), [1 / lam], events=hit, rtol=1e-11, atol=1e-13)
    return float(sol.t_events[0][0])


@pytest.mark.parametrize(("L", "g", "lam"), [(0.0, 1.6, 0.456), (1.85, 3.4, 0.1), (2.0, 1.0, 0.3)])
def test_T_equals_fall_time_of_its_ode(L, g, lam):
    assert mati_T(L, g, lam) == pytest.approx(_ode_fall(L, g, lam, 0.0), rel=1e-7)


def test_lemma_eta_makes_phi_fall_in_exactly_tau_by_ode():
    L, g, lam, tau = 1.9, 3.66, 0.33, 0.15
    eta = lemma_eta(L, g, lam, tau)
    assert eta > 0
    assert _ode_fall(L, g, lam, eta) == pytest.approx(tau, rel=1e-7)
    # and phi stays in [lam, 1/lam] on [0, tau]: it is monotone, checked on a grid
    sol = solve_ivp(
        lambda _t, y: [-2 * L * y[0] - g * ((1 + eta) * y[0] ** 2 + 1)],
        (0, tau), [1 / lam], dense_output=True, rtol=1e-11, atol=1e-13,
    )  # fmt: skip
    phi = sol.sol(np.linspace(0, tau, 200))[0]
    assert np.all(phi >= lam - 1e-9) and np.all(phi <= 1 / lam + 1e-9)


def test_paper_lemma_values_take_0153_s():
    assert fall_time(1.85, 3.4, 0.33, 0.7) == pytest.approx(0.153, abs=5e-4)
    assert _ode_fall(1.85, 3.4, 0.33, 0.7) == pytest.approx(
        fall_time(1.85, 3.4, 0.33, 0.7), rel=1e-7
    )


def test_lemma_rejects_tau_not_below_T():
    with pytest.raises(InfeasibleError, match="Lemma phi_s"):
        lemma_eta(1.9, 3.66, 0.33, mati_T(1.9, 3.66, 0.33) + 1e-9)


@pytest.mark.parametrize(("L", "g", "lam"), [(-1.0, 1.0, 0.1), (1.0, 0.0, 0.1), (1.0, 1.0, 1.0)])
def test_T_rejects_out_of_domain_arguments(L, g, lam):
    with pytest.raises(ValueError):
        mati_T(L, g, lam)
