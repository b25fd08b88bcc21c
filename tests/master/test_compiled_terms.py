"""The compiled joint terms and observer step against the numpy forms they replaced."""

from __future__ import annotations

import gc

import numpy as np
import pinocchio as pin
import pytest

from hal.models.description import load_arm
from services.master.dynamics import ArmDynamics
from services.master.observer import MomentumObserver

# Round-off only: the kernels sum in another order than numpy's matrix products, and
# pinocchio's separate algorithms round otherwise than computeAllTerms.
RTOL = 1e-13


def _close(actual, desired):
    """Equal to RTOL of the largest entry (entries near 0 carry their neighbours' error)."""
    np.testing.assert_allclose(actual, desired, rtol=RTOL, atol=RTOL * np.abs(desired).max())


@pytest.mark.parametrize("seed", range(3))
def test_joint_terms_equal_pinocchio_and_numpy(seed):
    desc = load_arm("mtm")
    dyn = ArmDynamics(desc)
    rng = np.random.default_rng(seed)
    for _ in range(50):
        q = rng.uniform(desc.qmin, desc.qmax)
        qd = rng.normal(scale=1.5, size=dyn.n)
        terms = dyn.terms(q, qd)
        m, d = dyn.model, pin.Data(dyn.model)
        B = pin.crba(m, d, q)
        B = np.triu(B) + np.triu(B, 1).T
        C = pin.computeCoriolisMatrix(m, d, q, qd)
        _close(terms.B, B)
        np.testing.assert_array_equal(terms.B, terms.B.T)  # mirrored, hence exactly
        _close(terms.coriolis_T_qd, C.T @ qd)
        _close(terms.nle, pin.nonLinearEffects(m, d, q, qd))
        _close(terms.g, pin.computeGeneralizedGravity(m, d, q))
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        J6 = pin.getFrameJacobian(m, d, dyn.tool_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        np.testing.assert_array_equal(terms.J, J6[:3])
        tool = d.oMf[dyn.tool_id]  # fresh data: the cached view must agree with it
        _close(terms.x_m, tool.translation)
        _close(terms.R, tool.rotation)
        # Fresh arrays: a later evaluation must not change these.
        fields = (terms.B, terms.nle, terms.g, terms.coriolis_T_qd, terms.J, terms.x_m, terms.R)
        before = [a.copy() for a in fields]
        dyn.terms(q + 0.1, qd)
        for a, b in zip(before, fields, strict=True):
            np.testing.assert_array_equal(a, b)


def _observer_reference(gain, terms_seq, qd_seq, tau_seq, dt):
    r, p_prev, out = np.zeros(len(qd_seq[0])), None, []
    for terms, qd, tau in zip(terms_seq, qd_seq, tau_seq, strict=True):
        p = terms.B @ qd
        if p_prev is not None:
            shown = (p - p_prev) / dt - (tau + terms.coriolis_T_qd - terms.g)
            r = r + min(gain * dt, 1.0) * (shown - r)
        p_prev = p
        out.append(r)
    return out


@pytest.mark.parametrize("seed", range(3))
def test_the_compiled_observer_equals_the_numpy_observer(seed):
    desc = load_arm("mtm")
    dyn = ArmDynamics(desc)
    rng = np.random.default_rng(seed)
    qs = [rng.uniform(desc.qmin, desc.qmax) for _ in range(40)]
    qds = [rng.normal(scale=1.0, size=dyn.n) for _ in range(40)]
    taus = [rng.normal(scale=0.5, size=dyn.n) for _ in range(40)]
    terms = [dyn.terms(q, qd) for q, qd in zip(qs, qds, strict=True)]
    for gain, dt in ((300.0, 1e-3), (300.0, 5e-3)):  # α < 1 and α clipped at 1
        obs = MomentumObserver(gain, dyn.n)
        got = [
            obs.update(t, qd, tau, dt).copy() for t, qd, tau in zip(terms, qds, taus, strict=True)
        ]
        want = _observer_reference(gain, terms, qds, taus, dt)
        for g, w in zip(got, want, strict=True):
            # Δp / Δt turns round-off in p into 1/Δt as much in r: 1e-13 of the
            # residual's size, at least 1 N m (measured ≤ 4.6e-15 over seeds 0–19).
            scale = max(1.0, float(np.abs(w).max()))
            np.testing.assert_allclose(g, w, rtol=RTOL, atol=RTOL * scale)


def test_the_handle_velocity_and_bias_acceleration_outlive_later_evaluations():
    # They are views into the Motions pinocchio returned (no copy): each must keep its
    # own Motion's memory, however many evaluations and allocations follow.
    dyn = ArmDynamics(load_arm("mtm"))
    first = dyn.terms(np.full(dyn.n, 0.1), np.full(dyn.n, 0.5))
    kept = first.Jdot_qd.copy(), first.xdot_m_per_s.copy()
    for k in range(200):
        dyn.terms(np.full(dyn.n, 0.2 + 1e-3 * k), np.full(dyn.n, -0.4))
        if k % 50 == 0:
            gc.collect()  # (a full collection takes ~30 ms here)
    np.testing.assert_array_equal(first.Jdot_qd, kept[0])
    np.testing.assert_array_equal(first.xdot_m_per_s, kept[1])
    assert not np.array_equal(first.Jdot_qd, first.xdot_m_per_s)


def test_the_observer_refuses_wrong_shapes():
    # Its kernel indexes without bounds checks: a wrong length must be an error, not a
    # read past the end of an array.
    dyn = ArmDynamics(load_arm("mtm"))
    terms = dyn.terms(np.zeros(dyn.n), np.zeros(dyn.n))
    obs = MomentumObserver(300.0, dyn.n)
    for qd, tau in ((np.zeros(dyn.n), np.zeros(3)), (np.zeros(5), np.zeros(dyn.n))):
        with pytest.raises(ValueError, match="expected"):
            obs.update(terms, qd, tau, 1e-3)
    assert np.array_equal(
        obs.update(terms, np.zeros(dyn.n), np.zeros(dyn.n), 1e-3), np.zeros(dyn.n)
    )
