"""The compiled impedance law against the same law written in numpy (its former form)."""

from __future__ import annotations

import numpy as np
import pytest

from hal.models.description import load_arm
from services.master.dynamics import ArmDynamics
from services.master.impedance import ImpedanceParams, impedance_torque_split


def _reference(terms, qd, f_h, f_vf, p: ImpedanceParams):
    J = terms.J
    J_pinv = J.T @ np.linalg.inv(J @ J.T + p.pinv_damping * np.eye(3))
    null = np.eye(J.shape[1]) - J_pinv @ J
    a_free = (f_h - p.damping_n_s_per_m * terms.xdot_m_per_s) / p.mass_kg
    v = J_pinv @ (a_free - terms.Jdot_qd) + null @ (-p.null_damping_per_s * qd)
    tau_free = terms.B @ v + terms.nle - J.T @ f_h
    return tau_free, terms.B @ (J_pinv @ (f_vf / p.mass_kg))


@pytest.mark.parametrize("seed", range(3))
def test_the_compiled_law_equals_the_numpy_law(seed):
    # Random MTM states within the joint limits, forces up to 10 N, both rendered masses
    # and dampings. Tolerance: 1e-12 of the torque's size plus 1e-15 N m (inverse against
    # Cholesky, and the null-space projector against its rearranged form: round-off;
    # measured at most 1.0e-14 over 4000 states, seeds 0–19).
    desc = load_arm("mtm")
    dyn = ArmDynamics(desc)
    rng = np.random.default_rng(seed)
    for _ in range(100):
        q = rng.uniform(desc.qmin, desc.qmax)
        qd = rng.normal(scale=0.5, size=dyn.n)
        terms = dyn.terms(q, qd)
        f_h, f_vf = rng.normal(scale=5.0, size=3), rng.normal(scale=5.0, size=3)
        p = ImpedanceParams(mass_kg=rng.uniform(0.5, 3.0), damping_n_s_per_m=rng.uniform(0.0, 10.0))
        got = impedance_torque_split(terms, qd, f_h, f_vf, p)
        want = _reference(terms, qd, f_h, f_vf, p)
        for g, w in zip(got, want, strict=True):
            assert np.abs(g - w).max() <= 1e-12 * np.abs(w).max() + 1e-15, (g, w)


@pytest.mark.parametrize("bad", ["qd", "f_h", "f_vf"])
def test_wrong_shapes_are_refused_before_the_kernel_indexes_them(bad):
    dyn = ArmDynamics(load_arm("mtm"))
    terms = dyn.terms(np.zeros(dyn.n), np.zeros(dyn.n))
    args = {"qd": np.zeros(dyn.n), "f_h": np.zeros(3), "f_vf": np.zeros(3)}
    args[bad] = np.zeros(2)
    with pytest.raises(ValueError, match="expected"):
        impedance_torque_split(terms, args["qd"], args["f_h"], args["f_vf"], ImpedanceParams())
