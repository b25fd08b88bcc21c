"""The PSM IK's arithmetic, compiled (numba): one Newton iteration, and the tick's limits.

:mod:`services.slave.ik` keeps the kinematics (pinocchio) and the logic's description;
this module holds the small-matrix algebra it runs twice per 1 kHz tick. Written with
numpy it cost ~45 µs per solve, almost all of it numpy's per-call dispatch on 3- and
6-vectors; compiled, the same arithmetic takes a few µs. The functions take float64
arrays and write their results into arrays they are handed, so that nothing but
numbers crosses the boundary. Compiled on first use and cached (:mod:`services.compiled`);
:class:`~services.slave.ik.PsmIK` calls them once when it is built, so a 1 kHz loop
never waits for the compiler.
"""

from __future__ import annotations

import math

import numpy as np

from services.compiled import kernel
from services.rotation_log import relative_log3
from services.small_linalg import cho_solve3, cholesky3, gram3, norm3

# The PSM's positioning joints (outer yaw, outer pitch, insertion) come first.
N_POSITIONING = 3


@kernel
def newton_step(J, e_p, e_o, free, position_free, damping, cap_rad, damping_o):  # type: ignore[no-untyped-def]
    """Joint step (n,) for task errors ``e_p`` (3,) [m], ``e_o`` (3,) [rad] with the
    Jacobian ``J`` (6, n) (position rows first, LOCAL_WORLD_ALIGNED): the position by the
    ``position_free`` joints, damped by ``damping`` [m²]; the orientation, its error capped
    at ``cap_rad`` and damped by ``damping_o`` [rad²], in the null space of the position;
    only the ``free`` joints move (a joint that is not free has a zero column).

    With Jp⁺ = Jpᵀ (Jp Jpᵀ + λ I)⁻¹ and N = I − Jp⁺ Jp (the motions that leave the
    position): dq = Jp⁺ e_p + N (Jo N)ᵀ (Jo N (Jo N)ᵀ + λ_o I)⁻¹ r, r = e_o − Jo Jp⁺ e_p.
    Loops rather than numpy calls: at 3 × 6 the dispatch of a call costs more than its
    arithmetic, and they compile in a fraction of the time.
    """
    n = J.shape[1]
    Jp = np.zeros((3, n))
    Jo = np.zeros((3, n))
    for j in range(n):
        if free[j]:
            for i in range(3):
                Jo[i, j] = J[i + 3, j]
                if position_free[j]:
                    Jp[i, j] = J[i, j]
    A = np.empty((3, 3))
    L = np.empty((3, 3))
    gram3(Jp, damping, A)
    cholesky3(A, L)
    # X = (Jp Jpᵀ + λ I)⁻¹ [e_p | Jp], column by column; Jp⁺ e_p = Jpᵀ X[:, 0].
    col = np.empty(3)
    sol = np.empty(3)
    cho_solve3(L, e_p, sol)
    dq = np.zeros(n)
    for j in range(n):
        dq[j] = Jp[0, j] * sol[0] + Jp[1, j] * sol[1] + Jp[2, j] * sol[2]
    X = np.empty((3, n))
    for j in range(n):
        col[0], col[1], col[2] = Jp[0, j], Jp[1, j], Jp[2, j]
        cho_solve3(L, col, sol)
        X[0, j], X[1, j], X[2, j] = sol[0], sol[1], sol[2]
    N = np.empty((n, n))  # I − Jpᵀ X
    for a in range(n):
        for b in range(n):
            N[a, b] = (1.0 if a == b else 0.0) - (
                Jp[0, a] * X[0, b] + Jp[1, a] * X[1, b] + Jp[2, a] * X[2, b]
            )
    JoN = np.zeros((3, n))
    r = np.empty(3)
    for i in range(3):
        for b in range(n):
            acc = 0.0
            for a in range(n):
                acc += Jo[i, a] * N[a, b]
            JoN[i, b] = acc
        acc = 0.0
        for a in range(n):
            acc += Jo[i, a] * dq[a]
        r[i] = e_o[i] - acc  # what the position step left of the orientation error
    norm_r = norm3(r)
    if norm_r > cap_rad:
        for i in range(3):
            r[i] = r[i] * (cap_rad / norm_r)
    gram3(JoN, damping_o, A)
    cholesky3(A, L)
    cho_solve3(L, r, sol)
    w = np.empty(n)  # (Jo N)ᵀ y
    for a in range(n):
        w[a] = JoN[0, a] * sol[0] + JoN[1, a] * sol[1] + JoN[2, a] * sol[2]
    for a in range(n):
        if free[a]:
            acc = 0.0
            for b in range(n):
                acc += N[a, b] * w[b]
            dq[a] += acc
        else:
            dq[a] = 0.0
    return dq


@kernel
def iterate(  # type: ignore[no-untyped-def]
    J, p, R, R_target, p_target, q, free, qmin, qmax, damping, tol_m, tol_rad, cap_rad,
    damping_o, errors,
):  # fmt: skip
    """One Newton iteration at ``q`` (n,), in place; True if ``q`` already reaches the
    target (then nothing changes). ``errors`` (2,) gets the pose errors at ``q`` before
    the step (position [m], angle [rad]).

    ``p`` (3,) [m] and ``R`` (3, 3) are the tip's pose at ``q``, ``J`` (6, n) the tip
    Jacobian there. A joint stepping past a limit
    is clamped to it and marked not ``free`` (n,) for the rest of the solve. A
    positioning joint at its stop leaves the tip target out of reach: the wrist (a lever
    of millimetres) must then not chase it, since, swung to its own stops, it flipped the
    jaws by up to 2.4 rad for a few mm of tip position. Withdrawn to its stop, the tip is
    at the remote centre, where yaw and pitch have no lever either: nothing chases the
    position then, and the wrist keeps the orientation.
    """
    n = q.shape[0]
    e_p = p_target - p
    log = np.empty(3)
    errors[1] = relative_log3(R, R_target, log)
    errors[0] = norm3(e_p)
    if errors[0] < tol_m and errors[1] < tol_rad:
        return True
    e_o = R @ log  # the error as a base-frame rotation vector
    positioning_free = True
    for j in range(N_POSITIONING):
        positioning_free = positioning_free and free[j]
    position_free = np.empty(n, dtype=np.bool_)
    at_remote_centre = (not free[2]) and q[2] <= qmin[2]
    for j in range(n):
        if positioning_free:
            position_free[j] = free[j]
        elif at_remote_centre:
            position_free[j] = False
        else:
            position_free[j] = free[j] and j < N_POSITIONING
    dq = newton_step(J, e_p, e_o, free, position_free, damping, cap_rad, damping_o)
    for j in range(n):
        qj = q[j] + dq[j]
        if qj < qmin[j] or qj > qmax[j]:
            # Frozen at the limit for the rest of this solve: the next steps solve the
            # position with the joints that can still move.
            free[j] = False
            qj = min(max(qj, qmin[j]), qmax[j])
        q[j] = qj
    return False


@kernel
def pose_errors(p, R, p_target, R_target, errors):  # type: ignore[no-untyped-def]
    """``errors`` (2,) ← (‖p_target − p‖ [m], angle of Rᵀ R_target [rad])."""
    log = np.empty(3)
    errors[1] = relative_log3(R, R_target, log)
    errors[0] = math.sqrt(
        (p_target[0] - p[0]) ** 2 + (p_target[1] - p[1]) ** 2 + (p_target[2] - p[2]) ** 2
    )


@kernel
def limit_tick(q_current, q, step_max, qmin, qmax, q_out):  # type: ignore[no-untyped-def]
    """The tick's motion from ``q_current`` toward ``q`` (n,), shortened as a whole (its
    direction kept) so that no joint moves more than ``step_max`` (n,), then kept within
    the joint limits, into ``q_out`` (n,). A joint that starts beyond a limit is only kept
    from going further out: clamping it onto the limit would move it there in one tick,
    past its rate limit (a measured 1.8 rad yaw, 0.21 rad beyond, jumped back 106 times
    the rate limit); it walks back at the rate limit instead.

    Returns (all finite, the largest |q_out − q|)."""
    n = q.shape[0]
    ratio = 0.0
    for j in range(n):
        ratio = max(ratio, abs(q[j] - q_current[j]) / step_max[j])
    finite = True
    moved = 0.0
    for j in range(n):
        dq = q[j] - q_current[j]
        qj = q_current[j] + (dq if ratio <= 1.0 else dq / ratio)
        # Tested before the clamp too: min and max would turn ±inf into a finite limit.
        finite = finite and math.isfinite(qj)
        qj = min(max(qj, min(qmin[j], q_current[j])), max(qmax[j], q_current[j]))
        q_out[j] = qj
        finite = finite and math.isfinite(qj)
        moved = max(moved, abs(qj - q[j]))
    return finite, moved
