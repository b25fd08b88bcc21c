"""The core's 200 Hz float path agrees with the array formulas it replaces (SPEC §3.2–3.4).

The engine renders a fixture in master space and steps a line's pose on plain floats
(``candidate.py``, ``so3.py``, the ``*_xyz`` geometry methods). These tests hold them to
the straightforward numpy forms of the same math, to round-off.
"""

import dataclasses
import math
import pickle

import numpy as np
import pytest

from services.slave.teleop_map import TeleopMap
from services.vf_engine.candidate import render_candidate
from services.vf_engine.config import EngineConfig
from services.vf_engine.core import VFEngineCore
from services.vf_engine.curve import fit_curve
from services.vf_engine.errors import InvalidInputError
from services.vf_engine.fixture import Fixture, FixtureKind
from services.vf_engine.io_types import EngineInputs, EngineState, Mode
from services.vf_engine.line import LineFixture
from services.vf_engine.port import PortMeter, PortReport, PortSample
from services.vf_engine.so3 import exp_so3, orthonormalize, track_pose

TOL = 1e-14  # a few ulps of the O(1) and O(0.1 m) quantities involved
# The predefined line rendered at once, so these pose runs exercise a stiff moving line.
STIFF_AT_ONCE = EngineConfig(pose_engage_on_fit=False)


def _rotation(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def _curve():
    t = np.linspace(0.0, np.pi, 60)
    pts = np.stack([0.03 * np.cos(t), 0.03 * np.sin(t), 0.002 * t], axis=1)
    return fit_curve(pts)


def _fixtures(rng):
    line = LineFixture(np.array([0.003, -0.002, 0.001]), _rotation(rng), 0.1)
    normal = np.array([0.1, -0.2, 1.0]) / np.linalg.norm([0.1, -0.2, 1.0])
    for free in (True, False):
        yield Fixture(FixtureKind.LINE, line, line.R[:, 2], free)
        yield Fixture(FixtureKind.CURVE, _curve(), normal, free)


def _reference(fx, x_m, tm):
    """The array form: map to the slave, project, map back (the engine before floats)."""
    near = fx.geometry.nearest(tm.to_slave(x_m))
    R = tm.rotation_slave_from_master
    P = R.T @ fx.constrained_projector(near.s) @ R
    x_d = tm.to_master(near.point)
    return near.s, x_d, P, float(np.linalg.norm(P @ (x_d - x_m)))


def test_rendered_candidate_matches_the_array_formulas():
    rng = np.random.default_rng(5)
    maps = [
        TeleopMap(scale=0.2),
        TeleopMap(0.35, _rotation(rng), rng.normal(scale=0.02, size=3), rng.normal(size=3) * 1e-3),
    ]
    for fx in _fixtures(rng):
        for tm in maps:
            for _ in range(20):
                x_m = rng.normal(scale=0.05, size=3)
                s, x_d, P, rho = _reference(fx, x_m, tm)
                cand = render_candidate(fx, tuple(x_m.tolist()), tm, None)
                assert cand.s == pytest.approx(s, abs=TOL)
                assert np.allclose(cand.x_d_m, x_d, rtol=0, atol=TOL)
                assert np.allclose(np.reshape(cand.projector, (3, 3)), P, rtol=0, atol=TOL)
                assert cand.rho_m == pytest.approx(rho, abs=TOL)


def test_float_geometry_matches_the_array_geometry():
    rng = np.random.default_rng(6)
    curve = _curve()
    line = LineFixture(np.array([0.001, 0.0, 0.0]), _rotation(rng), 0.08)
    for s in np.linspace(0.0, 1.0, 41).tolist():
        assert curve.d1_xyz(s) == tuple(curve.d1(s).tolist())  # same operations, same bits
        assert line.d1_xyz(s) == tuple(line.d1(s).tolist())
    for _ in range(50):
        x = rng.normal(scale=0.04, size=3)
        for g in (curve, line):
            near = g.nearest(x)
            s, p, warm = g.closest_xyz(tuple(x.tolist()))
            assert s == near.s and p == tuple(near.point.tolist())
            assert warm is None if g is line else warm.certificate is not None
    with pytest.raises(InvalidInputError, match="finite"):
        curve.closest_xyz((0.0, float("nan"), 0.0))


def test_projector_of_a_tangent_along_the_normal_constrains_both_axes():
    line = LineFixture(np.zeros(3), np.eye(3), 0.1)  # direction y
    fx = Fixture(FixtureKind.LINE, line, np.array([0.0, 1.0, 0.0]))  # normal along it
    assert np.allclose(fx.constrained_projector(0.5), np.diag([1.0, 0.0, 1.0]), atol=1e-15)


def test_pose_step_matches_the_array_formulas():
    """track_pose against eqs. (16), (17) written with numpy: Rodrigues, then Gram–Schmidt."""
    rng = np.random.default_rng(7)
    for _ in range(50):
        R, R_d = _rotation(rng), _rotation(rng)
        o, o_d = rng.normal(size=3) * 0.01, rng.normal(size=3) * 0.01
        gp, go, dt = 1.5, 2.0, 0.005 * rng.uniform(0.0, 1.0)
        e_o = 0.5 * sum(np.cross(R[:, i], R_d[:, i]) for i in range(3))
        w = go * e_o * dt
        theta = np.linalg.norm(w)
        W = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
        E = np.eye(3) + np.sin(theta) / theta * W + (1 - np.cos(theta)) / theta**2 * (W @ W)
        x = (E @ R)[:, 0] / np.linalg.norm((E @ R)[:, 0])
        y = (E @ R)[:, 1] - (x @ (E @ R)[:, 1]) * x
        y = y / np.linalg.norm(y)
        o_new, R_new = track_pose(o, R, o_d, R_d, gp, go, dt)
        assert np.allclose(o_new, o + (1 - np.exp(-gp * dt)) * (o_d - o), rtol=0, atol=TOL)
        assert np.allclose(R_new, np.column_stack([x, y, np.cross(x, y)]), rtol=0, atol=TOL)
        assert np.allclose(orthonormalize(R_new), R_new, rtol=0, atol=TOL)
    assert np.allclose(exp_so3(np.array([1e-12, 0.0, 0.0])), np.eye(3), atol=1e-12)


def test_a_non_finite_handle_position_gives_a_withheld_zero_command():
    core = VFEngineCore(STIFF_AT_ONCE, initial_line=LineFixture(np.zeros(3), np.eye(3), 0.1))
    tm = TeleopMap()
    meter = PortMeter()
    args = (np.zeros(3), np.zeros(3), False, np.zeros(3), tm)
    s = PortSample(np.zeros(3), np.zeros(3), 0.0, 0.0, 0.001)
    for i in range(1000):
        out = core.step(EngineInputs(i * 0.005, Mode.POSE, False, meter.add(s), *args))
    assert out.command.stiffness_n_per_m > 0.0
    bad = PortSample(np.array([0.0, np.nan, 0.0]), np.zeros(3), 0.0, 0.0, 0.001)
    out = core.step(EngineInputs(5.0, Mode.POSE, False, meter.add(bad), *args))
    assert out.state.last_error == "non-finite input"
    assert out.command.stiffness_n_per_m == 0.0 and not out.command.projector.any()
    assert np.isfinite(core.tank.energy_j)  # the report never reached the tank


@pytest.mark.parametrize("where", ["tip", "force", "velocity", "work"])
def test_any_non_finite_input_gives_a_zero_command_and_leaves_the_tank_finite(where):
    # One NaN in the port's running sums would otherwise leave the tank NaN for good (and
    # a NaN budget gates nothing); a NaN tip would enter the recorded points.
    core = VFEngineCore(STIFF_AT_ONCE, initial_line=LineFixture(np.zeros(3), np.eye(3), 0.1))
    tm, meter = TeleopMap(), PortMeter()
    s = PortSample(np.zeros(3), np.zeros(3), 0.0, 0.0, 0.001)
    for i in range(200):
        out = core.step(
            EngineInputs(i * 0.005, Mode.POSE, False, meter.add(s), np.zeros(3), np.zeros(3),
                         True, np.array([0.0, 0.0, 1.0]), tm)
        )  # fmt: skip
    assert out.command.stiffness_n_per_m > 0.0
    nan3 = np.array([0.0, np.nan, 0.0])
    report = meter.add(s)
    if where == "work":
        report = PortReport(report.ticks, report.x_m, 0.0, np.nan, 0.0, report.meter_id)
    inp = EngineInputs(
        1.0, Mode.POSE, False, report,
        nan3 if where == "velocity" else np.zeros(3),
        nan3 if where == "tip" else np.zeros(3),
        True,
        nan3 if where == "force" else np.array([0.0, 0.0, 1.0]),
        tm,
    )  # fmt: skip
    out = core.step(inp)
    assert out.command.stiffness_n_per_m == 0.0 and out.state.last_error == "non-finite input"
    assert np.isfinite(core.tank.energy_j)
    assert np.all(np.isfinite(core.life.pose_points.points()))


def test_a_non_finite_clock_is_an_error_naming_the_field():
    core = VFEngineCore(STIFF_AT_ONCE)
    inp = EngineInputs(
        math.nan, Mode.OFF, False, PortMeter().add(PortSample(np.zeros(3), np.zeros(3), 0.0,
        0.0, 0.001)), np.zeros(3), np.zeros(3), False, np.zeros(3), TeleopMap(),
    )  # fmt: skip
    with pytest.raises(InvalidInputError, match="t_s"):
        core.step(inp)


def _states_of_a_pose_run(n):
    core = VFEngineCore(
        STIFF_AT_ONCE, initial_line=LineFixture(np.array([0.001, 0.0, 0.0]), np.eye(3), 0.1)
    )
    tm, meter, states = TeleopMap(scale=0.2), PortMeter(), []
    for i in range(n):
        x = np.array([0.004 * np.sin(i / 50), -0.02 + 0.00003 * i, -0.01])
        tip = tm.to_slave(x)
        s = PortSample(x, np.zeros(3), 0.0, 0.0, 0.001)
        f = np.array([0.0, 0.0, 1.0])
        inp = EngineInputs(i * 0.005, Mode.POSE, False, meter.add(s), np.zeros(3), tip, True, f, tm)
        states.append(core.step(inp).state)
    return states


def test_engine_state_from_fields_is_the_constructed_state():
    states = _states_of_a_pose_run(600)
    assert states[-1].fixture_origin_m is not None and states[-1].k_n_per_m > 0.0
    names = [f.name for f in dataclasses.fields(EngineState)]
    for st in states[::50]:
        assert sorted(vars(st)) == sorted(names)  # every field, nothing else
        ref = EngineState(**{n: getattr(st, n) for n in names})
        for n in names:
            a, b = getattr(st, n), getattr(ref, n)
            assert (
                np.array_equal(a, b, equal_nan=True)
                if isinstance(a, np.ndarray)
                else (a == b or (a != a and b != b))
            )
        with pytest.raises(dataclasses.FrozenInstanceError):
            st.k_n_per_m = 0.0  # type: ignore[misc]


def test_line_fixture_is_immutable_and_its_floats_mirror_its_arrays():
    rng = np.random.default_rng(8)
    o, R = rng.normal(size=3), _rotation(rng)
    line = LineFixture(o, R, 0.1)
    o[0] += 1.0  # the caller's array is copied, not adopted
    assert line.origin_xyz[0] == line.origin_m[0] == o[0] - 1.0
    assert np.array_equal(line.R, R) and line.rotation_xyz == tuple(R.ravel().tolist())
    with pytest.raises(ValueError, match="read-only"):
        line.origin_m[0] = 0.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        line.length_m = 1.0  # type: ignore[misc]
    same = LineFixture.from_xyz(line.origin_xyz, line.rotation_xyz, 0.1)
    back = pickle.loads(pickle.dumps(same))
    for other in (same, back):
        assert np.array_equal(other.origin_m, line.origin_m) and np.array_equal(other.R, R)
        assert other.rotation_xyz == line.rotation_xyz and other.length_m == 0.1
    assert "LineFixture(origin_m=" in repr(back)


def test_the_pose_step_follows_a_new_target_at_once():
    """The target's floats are cached per target: a new fit must be used at the next tick."""
    rng = np.random.default_rng(9)
    line = LineFixture(np.zeros(3), np.eye(3), 0.1)
    core = VFEngineCore(STIFF_AT_ONCE, initial_line=line)
    fx = Fixture(FixtureKind.LINE, line, line.R[:, 2], True, 1)
    c = core.config
    for _ in range(3):
        target = (rng.normal(size=3) * 0.01, _rotation(rng))
        core.life.pose_target = target
        moved = core.pose.stepped(fx, core.life.pose_target, core._dt).geometry
        gains = (c.pose_gain_position_per_s, c.pose_gain_orientation_per_s)
        o, R = track_pose(line.origin_m, line.R, *target, *gains, core._dt)
        assert np.array_equal(moved.origin_m, o) and np.array_equal(moved.R, R)


def test_a_stiffness_on_its_desired_value_stays_on_it_and_an_error_decays_as_in_27():
    # Eq. (27), K̇ = Λ (K_d − K) + K̇_d, makes the error e = K − K_d obey ė = −Λ e, whatever
    # K_d does. Its forward-Euler form keeps e(n+1) = (1 − Λ dt) e(n): a stiffness that
    # starts on K_d follows it exactly (no tank gating here: the tracking law alone). With
    # the new K_d in the proportional term, a rising K_d was overshot by up to Λ dt
    # (math review finding). Seed 7; tolerance 1e-9 N/m.
    core = VFEngineCore(STIFF_AT_ONCE)
    k_max, dt = core.config.k_max_n_per_m, 0.005
    gain = core.config.stiffness_gain_per_s * dt
    rng = np.random.default_rng(7)
    k_d_seq = np.clip(np.cumsum(rng.normal(0.0, 60.0, 200)), 0.0, k_max)
    core._k = core._k_d_prev = 0.0
    for k_d in k_d_seq:
        core._k = core._track_stiffness(float(k_d), dt)
        assert abs(core._k - k_d) < 1e-9
        core._k_d_prev = float(k_d)
    core._k, core._k_d_prev = 100.0, 300.0  # 200 N/m below, K_d then still
    for n in range(1, 6):
        core._k = core._track_stiffness(300.0, dt)
        assert abs((core._k - 300.0) - (-200.0) * (1.0 - gain) ** n) < 1e-9


def test_a_fixture_point_beyond_the_wire_bound_is_withheld_not_sent():
    # Fuzz finding: a slave state of scale 1e-150 (or an anchor far off) put the fixture's
    # point in master space at 1e150 m; building the wire's command (bounded at
    # ±POSITION_LIMIT_M) then raised and stopped the engine. Now the core withholds it.
    from services.config_types import POSITION_LIMIT_M

    core = VFEngineCore(STIFF_AT_ONCE, initial_line=LineFixture(np.zeros(3), np.eye(3), 0.1))
    meter = PortMeter()
    far = TeleopMap(0.2, np.eye(3), np.zeros(3), np.array([-3.0, 0.0, 0.0]))  # x_d ≈ 15 m
    for i in range(20):
        report = meter.add(PortSample(np.zeros(3), np.zeros(3), 0.0, 0.0, 0.005))
        inp = EngineInputs(
            0.005 * (i + 1), Mode.POSE, False, report, np.zeros(3), np.zeros(3), True,
            np.array([0.0, 0.0, 1.0]), far,
        )  # fmt: skip
        out = core.step(inp)
        assert out.command.stiffness_n_per_m == 0.0
        assert max(map(abs, out.command.x_d_m)) <= POSITION_LIMIT_M
    assert "far-off" in out.state.last_error


def test_a_fixture_reaching_past_the_wire_bound_is_not_published_and_stops_nothing():
    # Review finding: tips within the wire's ±10 m gave a pose line whose end lay at
    # 10.02 m; building its FixtureGeometry then raised and stopped the engine. Telemetry
    # beyond the bound is left out (the engine node's publisher, on a stub).
    import types

    from services.vf_engine.config import EngineConfig
    from services.vf_engine.node import EngineService

    core = VFEngineCore(EngineConfig())
    meter, tm = PortMeter(), TeleopMap(scale=0.2)
    for i in range(80):
        tip = np.array([9.95 + 0.0006 * i, 0.0, 0.0])  # [m], within the bound
        report = meter.add(PortSample(np.zeros(3), np.zeros(3), 0.0, 0.0, 0.005))
        inp = EngineInputs(
            0.005 * (i + 1), Mode.POSE, False, report, np.zeros(3), tip, True,
            np.array([0.0, 0.0, 2.0]), tm,
        )  # fmt: skip
        core.step(inp)
    assert core.fixture is not None
    assert abs(np.asarray(core.fixture.geometry.position(1.0))).max() > 10.0
    sent: list[bytes] = []
    stub = types.SimpleNamespace(
        core=core, _published=None, _t_published=0.0, _geom_seq=0,
        cfg=types.SimpleNamespace(geometry_samples=50),
        geom_pub=types.SimpleNamespace(put=sent.append),
    )  # fmt: skip
    EngineService._publish_new_fixture(stub, 0.4)  # type: ignore[arg-type]
    assert sent == [] and stub._published is core.fixture
