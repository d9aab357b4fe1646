"""The paper's simulation section (scenarios (i) and (ii)) reproduced by the harness.

The paper design's slowest error mode is near -0.0022 /s (docs/harness.md), so every
comparison is made between cases of the same 40 s run, not against an
absolute final value."""

from __future__ import annotations

import numpy as np
from spo_harness.reference import error_coordinates, exact_observer, reference_arrays

PARTS = ("delta_x", "e_ys", "e_us", "delta_y", "e_f")


def error_vector(run):
    return np.hstack([run.block(p) for p in PARTS])


def test_constant_inputs_100_and_0_give_the_same_error_trajectory(harness):
    d = harness.design("paper")
    r100 = harness.run("paper_inputs", "u_100")
    r0 = harness.run("paper_inputs", "u_0")
    rt = harness.run("paper_inputs", "u_t")
    assert np.array_equal(r100.t, r0.t)
    # The observer of eqn: observer, solved exactly between the same packets,
    # gives the same |xi|_E for u_s = 100 and u_s = 0 (e_us = 0 throughout).
    xi_exact = []
    for run in (r100, r0):
        log = harness.log(run)
        ref = exact_observer(d, log)
        xi_exact.append(error_coordinates(d, log["SPO_TRUTH"], reference_arrays(d, ref))["xi_norm"])
    assert np.max(np.abs(xi_exact[0] - xi_exact[1])) < 1e-9 * np.max(xi_exact[1]) + 1e-12
    # The firmware's Euler flow tracks states of size ~83 for u_s = 100; its
    # step error (h = 653 us) leaves the two trajectories equal within 2 %.
    scale = r0.xi.max()
    diff = np.max(np.abs(r100.xi - r0.xi))
    assert diff < 0.02 * scale
    assert abs(r100.ultimate_bound() - r0.ultimate_bound()) < 0.01 * r0.ultimate_bound()
    # ...while an input with a derivative changes the trajectory visibly.
    assert np.max(np.abs(rt.xi - r0.xi)) > 5 * 0.02 * scale
    assert np.all(r100.block("e_us") == 0.0)


def test_steeper_ramp_ends_above_larger_but_flatter_input(harness):
    ub = {
        c: harness.run("paper_inputs", c).ultimate_bound() for c in ("u_t", "u_half_t_100", "u_0")
    }
    # eqn: DISS: the ultimate bound grows with |du_s/dt|, not with |u_s|.
    assert ub["u_t"] > 1.3 * ub["u_half_t_100"]
    assert ub["u_half_t_100"] > 1.1 * ub["u_0"]
    # The input error is the sawtooth of a held ramp: |e_us| <= |du/dt| tau_mati_s.
    assert np.max(np.abs(harness.run("paper_inputs", "u_t").block("e_us"))) <= 1.0 * 0.15 + 1e-9
    half = np.max(np.abs(harness.run("paper_inputs", "u_half_t_100").block("e_us")))
    assert 0.9 * 0.5 * 0.15 < half <= 0.5 * 0.15 + 1e-9


def test_larger_noise_amplitude_ends_above_smaller(harness):
    big = harness.run("paper_noise", "v1_004_sin25")
    small = harness.run("paper_noise", "v1_002_sin50")
    none = harness.run("paper_noise", "v1_0")
    assert big.ultimate_bound() > small.ultimate_bound()
    # The error is linear in the noise: subtracting the noise-free run leaves
    # the noise-driven part, whose ultimate bound orders clearly with the
    # amplitude although both noises have the same derivative amplitude.
    t = big.t
    last = t >= 0.8 * t[-1]
    part_big = np.linalg.norm(error_vector(big) - error_vector(none), axis=1)[last].max()
    part_small = np.linalg.norm(error_vector(small) - error_vector(none), axis=1)[last].max()
    assert part_big > 2.0 * part_small > 0
    # The noise really is the paper's: v1 = 0.04 sin(25 t) at the recording instants.
    assert np.allclose(big.columns["v1_0"], 0.04 * np.sin(25 * t), atol=1e-9)
