"""A 1 kHz loop never waits for numba: the cores compile every kernel specialisation they
use when they are built, whatever arrays (read-only message views, F-ordered) their
callers then pass."""

from __future__ import annotations

import numpy as np

from hal.models.description import load_arm
from services import small_linalg
from services.master import core as master_core
from services.master import dynamics, impedance, observer
from services.slave import ik_kernel
from services.vf_engine import newton_projection, render, so3
from services.vf_engine.curve import fit_curve
from services.vf_engine.io_types import FixtureCommand

# The kernels called from Python (those called only by other kernels compile into them).
KERNELS = (
    small_linalg.damped_solve_of,
    ik_kernel.iterate,
    ik_kernel.limit_tick,
    ik_kernel.pose_errors,
    impedance._torque_split,
    dynamics._joint_terms,
    observer._observer_step,
    master_core._saturate,
    render._render,
    newton_projection._newton,
    so3.track_pose_xyz,
    so3.exp_so3_xyz,
    so3.orientation_error_xyz,
    so3.orthonormalize_xyz,
)


def _signatures() -> dict[str, int]:
    return {k.py_func.__qualname__: len(k.signatures) for k in KERNELS}


def _read_only(a) -> np.ndarray:
    out = np.array(a, dtype=np.float64)
    out.flags.writeable = False
    return out


def test_no_kernel_compiles_after_the_cores_are_built():
    from services.master.core import MasterCore
    from services.slave.ik import PsmIK
    from services.vf_engine.core import VFEngineCore

    mtm, psm = load_arm("mtm"), load_arm("psm")
    master, ik = MasterCore(mtm), PsmIK(psm, max_joint_speed=np.full(6, 2.0))
    VFEngineCore()
    before = _signatures()
    assert all(n >= 1 for n in before.values()), before  # each was compiled at build
    rng = np.random.default_rng(3)
    q_psm = np.array([0.1, -0.1, 0.12, 0.1, 0.1, 0.1])
    for k in range(20):
        q = np.clip(rng.normal(scale=0.3, size=7), mtm.qmin, mtm.qmax)
        x = master.dynamics.terms(q, np.zeros(7)).x_m
        projector = np.asfortranarray(np.diag([1.0, 1.0, 0.0]))
        command = FixtureCommand(k * 1e-3, _read_only(x + 2e-3), _read_only(projector), 600.0, 0.0)
        flavour = (_read_only, np.asfortranarray, np.ascontiguousarray)[k % 3]
        master.step(k * 1e-3, flavour(q), flavour(rng.normal(scale=0.2, size=7)), command)
        p, R = ik.forward(q_psm)
        res = ik.solve(
            flavour(q_psm), flavour(p + rng.normal(scale=1e-3, size=3)), flavour(R), 1e-3
        )
        q_psm = res.q
    # A curve fitted after the engine was built: its nearest-point queries (Newton) too.
    y = np.linspace(-0.015, 0.015, 60)
    curve = fit_curve(np.column_stack([0.004 * np.sin(np.pi * y / 0.015), y, np.zeros_like(y)]))
    near = None
    for x in rng.normal(scale=0.01, size=(50, 3)).tolist():
        _, _, near = curve.closest_xyz((x[0], x[1], x[2]), near)
    _run_pose_mode()
    assert _signatures() == before


def _run_pose_mode() -> None:
    """A pose-mode engine, 2 s in contact along a line: the line is refitted and tracked
    (the pose kernels, with the tuples the engine passes them)."""
    from services.slave.teleop_map import TeleopMap
    from services.vf_engine.core import VFEngineCore
    from services.vf_engine.io_types import Mode
    from services.vf_engine.line import LineFixture
    from services.vf_engine.synthetic import PlanPoint, run_synthetic

    line = LineFixture(np.array([0.001, 0.0, 0.0]), np.eye(3), 0.1)
    core = VFEngineCore(initial_line=line)
    tracked = []

    def plan(t: float) -> PlanPoint:
        tracked.append(core.fixture)
        return PlanPoint(np.array([0.01, -0.05 + 0.05 * t, -0.01]), Mode.POSE, False)

    run_synthetic(core, plan, 2.0, seed=5, teleop=TeleopMap(scale=0.2))
    assert core.life.pose_target is not None  # refitted ...
    assert len({id(f.geometry) for f in tracked if f is not None}) > 100  # ... and tracked
    # The array wrappers convert what they are given (here ints) to the kernels' floats.
    eye = np.eye(3, dtype=int)
    so3.track_pose(np.zeros(3, dtype=int), eye, np.ones(3, dtype=int), eye, 1, 1, 1)
    so3.orientation_error(eye, eye)
    so3.orthonormalize(eye)
    so3.exp_so3(np.array([0, 0, 1]))


def test_integer_parameters_compile_nothing_either():
    # Ints where floats are meant (a stiffness of 600, a damping of 1) are converted at
    # the kernels' boundary: another numba specialisation would compile at that call.
    from services.master.dynamics import ArmDynamics
    from services.master.impedance import ImpedanceParams, impedance_torque_split
    from services.master.observer import MomentumObserver
    from services.slave.ik import PsmIK
    from services.vf_engine.render import SpringLimits, render_fixture_force

    mtm, psm = load_arm("mtm"), load_arm("psm")
    ik, dyn = PsmIK(psm, max_joint_speed=np.full(6, 2.0)), ArmDynamics(mtm)
    terms = dyn.terms(np.zeros(7), np.zeros(7))
    zero = np.zeros(3)
    MomentumObserver(300.0, 7).update(terms, np.zeros(7), np.zeros(7), 1e-3)
    impedance_torque_split(terms, np.zeros(7), zero, zero, ImpedanceParams())
    render_fixture_force(zero, zero, zero + 1e-3, np.eye(3), 600.0, 1.5, SpringLimits())
    before = _signatures()
    q = np.array([0.1, -0.1, 0.12, 0.1, 0.1, 0.1])
    p, R = ik.forward(q)
    ik.solve(q, p, R, 1e-3, damping=1, tolerance_m=0, tolerance_rad=0)
    MomentumObserver(300, 7).update(terms, np.zeros(7), np.zeros(7), 1)
    impedance_torque_split(terms, np.zeros(7), zero, zero, ImpedanceParams(2, 0, 20, 1))
    render_fixture_force(zero, zero, zero + 1e-3, np.eye(3), 600, 2, SpringLimits(8, 4, 800))
    assert _signatures() == before
