"""The compiled IK arithmetic against the same law written in numpy (its former form)."""

from __future__ import annotations

import numpy as np
import pytest

from services.slave import ik_kernel as kernel

CAP_RAD, DAMPING_O = 0.05, 1e-3


def _reference_step(J, e_p, e_o, free, position_free, damping):
    """Position first with the ``position_free`` joints, then the capped, damped
    orientation in the position's null space; only ``free`` joints move (numpy)."""
    Jf = J[:, free]
    Jp, Jo = Jf[:3].copy(), Jf[3:]
    Jp *= position_free[free]
    Jp_pinv = Jp.T @ np.linalg.inv(Jp @ Jp.T + damping * np.eye(3))
    dq = Jp_pinv @ e_p
    N = np.eye(Jf.shape[1]) - Jp_pinv @ Jp
    JoN = Jo @ N
    r = e_o - Jo @ dq
    if np.linalg.norm(r) > CAP_RAD:
        r = r * (CAP_RAD / np.linalg.norm(r))
    dq = dq + N @ (JoN.T @ np.linalg.solve(JoN @ JoN.T + DAMPING_O * np.eye(3), r))
    out = np.zeros(J.shape[1])
    out[free] = dq
    return out


@pytest.mark.parametrize("seed", range(5))
def test_newton_step_equals_the_numpy_law(seed):
    # PSM Jacobians at random joints, and random ones (F-ordered too); errors up to and
    # past the orientation cap; random frozen and position-free joints. Cholesky against
    # inverse-and-solve differ by round-off, scaled by the conditioning of the damped
    # position system (λ = 1e-6 m² against Jacobian entries of 0.01–1 m: cond up to ~1e6).
    # Tolerance: 1e-11 · cond of the step's size; measured at most 2.9e-12 · cond over
    # 8000 cases (seeds 0–19), where a fixed 1e-8 was exceeded (2.3e-8).
    import pinocchio as pin

    from hal.models.description import load_arm
    from services.slave.ik import LWA, PsmIK

    ik = PsmIK(load_arm("psm"))
    rng = np.random.default_rng(seed)
    for k in range(100):
        if k % 2:
            J = np.asfortranarray(rng.normal(size=(6, 6)) * rng.uniform(0.01, 1.0))
        else:
            q = rng.uniform(ik.qmin, ik.qmax)
            q[2] = rng.uniform(0.02, ik.qmax[2])  # off the remote centre
            J = pin.computeFrameJacobian(ik.model, ik.data, q, ik.tool_id, LWA)
        e_p = rng.normal(size=3) * 10.0 ** rng.uniform(-7, -2)
        e_o = rng.normal(size=3) * 10.0 ** rng.uniform(-6, 0)
        free = rng.random(6) > 0.2
        free[rng.integers(6)] = True
        position_free = free & (rng.random(6) > 0.3)
        damping = 1e-6 if k % 2 == 0 else 10.0 ** rng.uniform(-8, -4)
        got = kernel.newton_step(J, e_p, e_o, free, position_free, damping, CAP_RAD, DAMPING_O)
        want = _reference_step(J, e_p, e_o, free, position_free, damping)
        Jp = J[:3] * (free & position_free)
        cond = np.linalg.cond(Jp @ Jp.T + damping * np.eye(3))
        assert np.abs(got - want).max() <= 1e-11 * cond * np.abs(want).max(), (got, want)
        assert np.all(got[~free] == 0.0)


def test_limit_tick_scales_the_step_as_a_whole_and_clamps():
    q0 = np.zeros(3)
    step_max = np.array([0.1, 0.1, 1.0])
    lo, hi = np.full(3, -1.0), np.full(3, 0.25)
    out = np.empty(3)
    finite, moved = kernel.limit_tick(q0, np.array([0.4, -0.2, 0.3]), step_max, lo, hi, out)
    # ratio 4: every joint moves a quarter of its way (the direction is kept)
    assert finite and np.allclose(out, [0.1, -0.05, 0.075], rtol=0, atol=1e-15)
    assert moved == pytest.approx(0.3, abs=1e-15)
    finite, _ = kernel.limit_tick(q0, np.array([0.05, 0.0, 0.3]), step_max, lo, hi, out)
    assert finite and out[2] == 0.25  # within the rate, beyond the limit: clamped


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_limit_tick_reports_a_non_finite_step(bad):
    out = np.empty(2)
    finite, _ = kernel.limit_tick(
        np.zeros(2), np.array([bad, 0.0]), np.ones(2), -np.ones(2), np.ones(2), out
    )
    assert not finite
