"""The firmware observer inside the harness against independent solutions."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm
from spo_harness.reference import (
    error_coordinates,
    estimate_arrays,
    euler_observer,
    exact_observer,
)


def firmware_states(log):
    return np.array([list(m.x_o) + list(m.z_o) for m in log["SPO_ESTIMATE"]])


@pytest.mark.parametrize(
    ("scenario", "case", "design", "control_channel"),
    [
        ("paper_inputs", "u_t", "paper", 2),
        ("multinode", "tod", "multinode", 0),
        ("profiles", "ramp_delay", "paper", 2),
    ],
)
def test_firmware_matches_exact_observer_within_euler_error(
    harness, scenario, case, design, control_channel
):
    d = harness.design(design)
    run = harness.run(scenario, case)
    log = harness.log(run)
    step_us = int(d.raw["euler"]["recommended_step_s"] * 1e6 + 1e-6)
    fw = firmware_states(log)
    exact = exact_observer(d, log)
    euler = euler_observer(d, log, step_us)
    euler_err = np.max(np.abs(euler.w - exact.w))
    scale = max(1.0, np.max(np.abs(exact.w)))
    # Float32 rounding of the firmware (compensated updates): a few ulps of the state.
    rounding = 16 * np.finfo(np.float32).eps * scale
    assert np.max(np.abs(fw - euler.w)) < rounding
    assert np.max(np.abs(fw - exact.w)) <= 1.5 * euler_err + rounding
    # Negative control: a reference that misses the packets of one channel
    # for half a second (input for the paper design, whose output gains are
    # weak; slow outputs for the multinode design) is far outside that band.
    broken = dict(log)
    broken["SPO_PACKET"] = [
        p
        for p in log["SPO_PACKET"]
        if not (p.channel == control_channel and 1_000_000 <= p.arrival_utime <= 1_500_000)
    ]
    off = np.max(np.abs(fw - exact_observer(d, broken).w))
    assert off > 10 * (1.5 * euler_err + rounding)


def test_error_record_matches_independent_python_coordinates(harness):
    for scenario, case, design in [
        ("paper_noise", "v1_004_sin25", "paper"),
        ("multinode", "round_robin_lossy", "multinode"),
    ]:
        d = harness.design(design)
        log = harness.log(harness.run(scenario, case))
        ref = error_coordinates(d, log["SPO_TRUTH"], estimate_arrays(log["SPO_ESTIMATE"]))
        errs = log["SPO_ERROR"]
        for name in ("delta_x", "e_ys", "e_us", "delta_y", "e_f"):
            got = np.array([getattr(m, name) for m in errs])
            assert np.allclose(got, ref[name], rtol=1e-9, atol=1e-12), name
        assert np.allclose([m.xi_norm for m in errs], ref["xi_norm"], rtol=1e-9, atol=1e-12)


def _plant_reference(d, t_rec, u_fn, udot_fn, x0, z0, breaks=()):
    """eqn: plant integrated with scipy's expm, the input linearised exactly
    on each interval where it is affine (ramps, steps) or by fine sub-steps
    with an exact affine hold for smooth inputs."""
    e = d.eps
    A = np.block([[d.A11, d.A12], [d.A21 / e, d.A22 / e]])
    B = np.vstack([d.B1, d.B2 / e])
    n = A.shape[0]
    M = np.zeros((n + 2, n + 2))
    M[:n, :n] = A
    M[:n, n] = B[:, 0]
    M[n, n + 1] = 1.0
    w = np.concatenate([x0, z0])
    out, t = [], 0.0
    grid = sorted(set(np.round(np.concatenate([t_rec, breaks]), 9)))
    for tk in grid:
        while t < tk - 1e-12:
            h = min(tk - t, 1e-3)
            aug = np.concatenate(
                [w, [u_fn(t + h / 2) - udot_fn(t + h / 2) * h / 2, udot_fn(t + h / 2)]]
            )
            w = (expm(M * h) @ aug)[:n]
            t += h
        if np.isclose(tk, t_rec).any():
            out.append(w.copy())
    return np.array(out)


def test_plant_simulator_matches_scipy_integration(harness):
    d = harness.design("paper")
    x0, z0 = np.array([0.1, 0.1]), np.array([-0.2, -0.2])
    run = harness.run("profiles", "step_uniform")
    # u: rate-limited step 0 -> 2 from t = 1 s at 1.5 /s (corner at 1 + 4/3 s), affine pieces.
    t1, t2 = 1.0, 1.0 + 2.0 / 1.5

    def u_step(t):
        return float(np.clip(1.5 * (t - t1), 0.0, 2.0))

    def du_step(t):
        return 1.5 if t1 <= t < t2 else 0.0

    assert np.allclose(run.columns["u_s_0"], [u_step(t) for t in run.t], atol=1e-12)
    ref = _plant_reference(d, run.t, u_step, du_step, x0, z0, breaks=(t1, t2))
    got = np.hstack([run.block("x_p"), run.block("z_p")])
    assert np.max(np.abs(got - ref)) < 1e-8
    # Sinusoidal input: the midpoint-affine hold is accurate to O(h^2 w^2) with h = 1 ms.
    run = harness.run("profiles", "sine_gauss")

    def u_sin(t):
        return 0.5 + 0.8 * np.sin(3.0 * t + 0.3)

    def du_sin(t):
        return 0.8 * 3.0 * np.cos(3.0 * t + 0.3)

    assert np.allclose(run.columns["u_s_0"], u_sin(run.t), atol=1e-12)
    ref = _plant_reference(d, run.t, u_sin, du_sin, x0, z0)
    got = np.hstack([run.block("x_p"), run.block("z_p")])
    assert np.max(np.abs(got - ref)) < 1e-6


def test_noise_models_stay_within_their_bounds_and_are_seeded(harness):
    log = harness.log(harness.run("profiles", "sine_gauss"))
    slow = np.array([p.noise[0] for p in log["SPO_PACKET"] if p.channel == 0 and p.seq > 0])
    fast = np.array([p.noise[0] for p in log["SPO_PACKET"] if p.channel == 1 and p.seq > 0])
    assert np.all(np.abs(slow) <= 0.02) and np.all(np.abs(fast) <= 0.006)
    # Clipped Gaussian N(0, 0.004^2) clipped to 0.006: its spread matches a
    # large numpy sample of the same law within the sampling error (~3 %).
    law = np.clip(0.004 * np.random.default_rng(0).standard_normal(200_000), -0.006, 0.006)
    assert abs(np.std(fast) / np.std(law) - 1) < 0.1
    assert abs(np.mean(fast)) < 3 * np.std(law) / np.sqrt(len(fast))
    uni = np.array(
        [
            p.noise[0]
            for p in harness.log(harness.run("profiles", "step_uniform"))["SPO_PACKET"]
            if p.channel == 0 and p.seq > 0
        ]
    )
    assert np.all(np.abs(uni) <= 0.01) and np.max(uni) > 0.008 and np.min(uni) < -0.008
