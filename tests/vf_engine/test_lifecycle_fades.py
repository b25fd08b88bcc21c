"""The fixture's fades stay continuous through pedal taps and mode switches.

The engine core in closed loop with a rendered master port (5 master ticks of 1 ms per
VF tick), the handle held 4 mm off the fixture (a geometry curve drawn as a half circle
of 5 cm radius in master space, or a pose line). Deterministic; tolerances are stated at
each assertion. Each case once stepped the stiffness: a fade-out restarted at β = 1, an
unengaged pose line rendered while fading out, a tap dropped the fixture to zero.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.slave.teleop_map import TeleopMap
from services.vf_engine.config import EngineConfig
from services.vf_engine.core import VFEngineCore
from services.vf_engine.fixture import FixtureKind
from services.vf_engine.io_types import EngineInputs, EngineOutput, FixtureCommand, Mode
from services.vf_engine.line import LineFixture, fit_line_pose
from services.vf_engine.port import PortMeter, PortSample
from services.vf_engine.render import render_fixture_force

HOLD = np.array([0.0, 0.054, 0.0])  # 4 mm outside the drawn half circle, master [m]
STEP_K = 15.0  # [N/m] per VF tick: more than the fades and (27) move k, far below a step


class Loop:
    """The engine and a rendered master port; :meth:`tick` is one VF tick."""

    def __init__(self, config: EngineConfig | None = None, line: LineFixture | None = None):
        self.core = VFEngineCore(config or EngineConfig(), initial_line=line)
        self.tm = TeleopMap(scale=0.2)
        self.meter = PortMeter()
        self.cmd = FixtureCommand(0.0, np.zeros(3), np.zeros((3, 3)), 0.0, 0.0)
        self.ticks = 0
        self.k: list[float] = []

    def tick(
        self,
        x: np.ndarray,
        mode: Mode,
        coag: bool,
        contact: bool = False,
        tip: np.ndarray | None = None,
        force: np.ndarray | None = None,
        fresh: bool = True,
    ) -> EngineOutput:
        c = self.cmd
        for _ in range(5):
            r = render_fixture_force(
                x, np.zeros(3), c.x_d_m, c.projector, c.stiffness_n_per_m, 1.5,
                self.core.config.limits,
            )  # fmt: skip
            report = self.meter.add(PortSample(x, r.force_n, r.spring_energy_j, 0.0, 0.001))
            self.ticks += 1
        tip = self.tm.to_slave(x) if tip is None else tip
        force = np.array([0.0, 0.0, 1.0]) if force is None else force
        inp = EngineInputs(
            self.ticks * 0.001, mode, coag, report, np.zeros(3), tip, contact, force, self.tm,
            inputs_fresh=fresh,
        )  # fmt: skip
        out = self.core.step(inp)
        self.cmd = out.command
        self.k.append(out.command.stiffness_n_per_m)
        return out

    def draw_and_release(self, settle_ticks: int) -> None:
        for th in np.linspace(0.0, math.pi, 400):
            x = np.array([0.05 * math.cos(th), 0.05 * math.sin(th), 0.0])
            self.tick(x, Mode.GEOMETRY, True, contact=True)
        for _ in range(settle_ticks):
            self.tick(HOLD, Mode.GEOMETRY, False)

    def largest_rise(self, since: int) -> float:
        return float(np.diff(self.k[since:]).max(initial=0.0))


def test_a_fade_out_begun_during_a_fade_in_starts_from_where_it_stood():
    for action in ("press coag", "mode off"):
        loop = Loop()
        loop.draw_and_release(settle_ticks=200)  # 1 s into the 2.5 s fade-in
        k_before = loop.k[-1]
        assert 100.0 < k_before < 400.0
        since = len(loop.k) - 1
        for _ in range(100):
            if action == "press coag":
                loop.tick(HOLD, Mode.GEOMETRY, True)
            else:
                loop.tick(HOLD, Mode.OFF, False)
        assert loop.largest_rise(since) < STEP_K, action
        assert loop.k[-1] < k_before, action  # and it is fading out


def test_switching_off_while_recording_keeps_the_faded_fixture_off():
    loop = Loop()
    loop.draw_and_release(settle_ticks=700)  # fully faded in
    assert loop.k[-1] > 590.0
    for _ in range(600):  # coag held 3 s without contact: the curve fades out to 0
        loop.tick(HOLD, Mode.GEOMETRY, True)
    assert loop.k[-1] == 0.0
    for _ in range(200):  # off with the pedal still held
        loop.tick(HOLD, Mode.OFF, True)
    assert max(loop.k[-200:]) == 0.0


def test_a_coag_tap_keeps_the_fixture_and_does_not_drop_its_force():
    loop = Loop()
    loop.draw_and_release(settle_ticks=700)
    since = len(loop.k) - 1
    out = loop.tick(HOLD, Mode.GEOMETRY, True)  # a one-tick tap: nothing drawn
    for _ in range(50):
        out = loop.tick(HOLD, Mode.GEOMETRY, False)
    assert "a curve needs" in out.state.last_error
    assert out.state.fixture_version == 1
    # Within 1 % of K_max throughout: the fade-out had barely begun, the fade-in resumes.
    assert min(loop.k[since:]) > 594.0


def test_leaving_pose_mode_never_renders_a_line_that_was_not_engaged():
    # The predefined line, 0.8 mm (4 mm at the master) off the tool, never locked on a fit
    # (no contact): stiffness 0 in pose mode, and 0 while it fades out in off mode.
    loop = Loop(line=LineFixture(np.array([0.0008, 0.0, 0.0]), np.eye(3), 0.12))
    for _ in range(600):
        loop.tick(np.zeros(3), Mode.POSE, False)
    for _ in range(200):
        loop.tick(np.zeros(3), Mode.OFF, False)
    assert max(loop.k) == 0.0


def test_a_pose_line_whose_normal_points_into_the_tissue_still_turns_to_its_fit():
    # The predefined line's z is +z; the contact force says the surface normal is −z.
    # The fitted frame keeps the rendered line's normal sign: a target turned by π about
    # the line has no rotation error direction, and the line stayed 30° off its fit.
    phi = math.radians(30.0)
    d = np.array([-math.sin(phi), math.cos(phi), 0.0])
    loop = Loop(EngineConfig(pose_engage_on_fit=False), LineFixture(np.zeros(3), np.eye(3), 0.12))
    for i in range(3000):
        tip = 0.02 * math.sin(2.0 * math.pi * 0.25 * i * 0.005) * d
        x = loop.tm.to_master(tip)
        loop.tick(x, Mode.POSE, False, contact=True, tip=tip, force=np.array([0.0, 0.0, -1.0]))
    direction = loop.core.fixture.geometry.direction
    assert math.degrees(math.acos(min(1.0, abs(float(direction @ d))))) < 0.5


def test_the_fitted_normal_takes_the_sign_of_the_rendered_line():
    pts = np.column_stack([np.zeros(20), np.linspace(-0.01, 0.01, 20), np.zeros(20)])
    _, R = fit_line_pose(pts, [0.0, 0.0, -1.0])
    assert R[2, 2] == -1.0
    _, R = fit_line_pose(pts, [0.0, 0.0, -1.0], previous_normal=[0.0, 0.0, 1.0])
    assert R[2, 2] == 1.0 and np.allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) > 0.0


def test_a_coag_tap_while_pose_mode_is_left_does_not_bring_its_line_back():
    # Review finding: pose → geometry fades the line out with nothing pending; a tap
    # (too few points) "faded the old fixture back in", making the pose line geometry
    # mode's fixture. The switch the press interrupted goes on instead.
    loop = Loop(EngineConfig(pose_engage_on_fit=False), LineFixture(np.zeros(3), np.eye(3), 0.1))
    x = np.array([0.006, 0.0, 0.0])  # 1.2 mm off the line in the slave frame
    for _ in range(1000):
        loop.tick(x, Mode.POSE, False)
    assert loop.k[-1] > 400.0  # rendered stiff
    for _ in range(100):  # 0.5 s into the 2.5 s fade-out
        loop.tick(x, Mode.GEOMETRY, False)
    loop.tick(x, Mode.GEOMETRY, True)
    for _ in range(2000):
        out = loop.tick(x, Mode.GEOMETRY, False)
    assert loop.core.fixture is None and out.state.phase == "no_fixture"
    assert max(loop.k[-1500:]) == 0.0  # the 2.5 s fade-out ended 2 s after the tap
    assert loop.largest_rise(1000) < STEP_K  # the fade-out went on, without a step


def test_a_coag_pedal_held_on_entering_geometry_mode_starts_a_drawing():
    # Review finding: the press, made one tick before the mode arrived, was never seen
    # as a press, so holding the pedal recorded nothing.
    loop = Loop()
    loop.tick(HOLD, Mode.OFF, True)
    for _ in range(199):
        out = loop.tick(HOLD, Mode.GEOMETRY, True, contact=True)
    assert out.state.phase == "recording"


def test_pose_mode_without_a_predefined_line_fits_from_intermittent_contact():
    # Review finding: with no fixture, every contact onset counted as "outside" it and
    # dropped the pose points; a stroke lifting 25 % of the time never gave a first fit.
    loop = Loop()
    for i in range(2000):
        tip = np.array([0.0, -0.03 + i * 3e-5, -0.001])  # 6 mm/s along y [m], slave
        loop.tick(np.zeros(3), Mode.POSE, False, contact=i % 40 < 30, tip=tip)
    assert loop.core.fixture is not None
    assert len(loop.core.life.pose_points) == loop.core.config.pose_points  # a full fit


def test_a_pose_fit_during_a_curves_fade_out_takes_its_sign_from_the_line():
    # Review finding: the sign reference of the first pose fit was the fading curve's
    # Γ'(0) (drawn along −y): the target was the line's 180° twin, and the line, once
    # swapped in, turned the long way round. It now keeps to within 10° of +y.
    th = math.radians(10.0)
    loop = Loop(line=LineFixture(np.zeros(3), np.eye(3), 0.1))
    for y in np.linspace(0.05, -0.05, 300):
        loop.tick(np.array([0.0, y, 0.0]), Mode.GEOMETRY, True, contact=True)
    for _ in range(700):
        loop.tick(np.zeros(3), Mode.GEOMETRY, False)
    assert loop.core.fixture.kind == "curve"
    for u in np.linspace(-0.03, 0.03, 200):
        tip = np.array([u * math.sin(th), u * math.cos(th), -0.001])
        loop.tick(loop.tm.to_master(tip), Mode.POSE, False, contact=True, tip=tip)
    worst = 0.0
    for _ in range(1000):
        loop.tick(np.zeros(3), Mode.POSE, False)
        fx = loop.core.fixture
        if fx is not None and fx.kind == "line":
            worst = max(worst, math.degrees(math.acos(min(1.0, float(fx.geometry.R[1, 1])))))
    assert loop.core.fixture.kind == "line" and worst < 10.5


def test_a_clock_restart_keeps_a_faded_in_fixture_on():
    # Diff review: after a clock set back, the fades' times stayed on the old clock and
    # β_time was 0 until the new clock caught up with them: the fixture went off for as
    # long as the run had lasted. restart_clock moves them with the clock.
    loop = Loop()
    loop.draw_and_release(settle_ticks=700)
    assert loop.k[-1] > 590.0
    t_old = loop.ticks * 0.001
    loop.ticks = 0  # the clock restarts at 0
    loop.core.restart_clock(0.005 - t_old)
    for _ in range(100):
        loop.tick(HOLD, Mode.GEOMETRY, False)
    assert min(loop.k[-100:]) > 590.0


def test_the_tank_a_successor_inherits_is_net_of_the_spring_just_commanded():
    # Review suspicion, confirmed: the tank sent with each command (kept by the master
    # for a restarted engine) was taken before the master reported the spring that
    # command renders, so a successor inherited that energy as well. The committed tank
    # is the tank less the rise from the reported spring to the commanded one.
    # Tolerance 1e-15 J.
    from services.vf_engine.render import spring_energy

    loop = Loop()
    loop.draw_and_release(settle_ticks=200)  # fading in: the stiffness rises every tick
    out = loop.tick(HOLD, Mode.GEOMETRY, False)
    s, c = out.state, out.command
    v_reported = loop.core.tank.last_report.spring_energy_j
    v_new = spring_energy(c.stiffness_n_per_m, s.distance_m, loop.core.config.max_spring_force_n)
    assert v_new > v_reported  # the command raises the spring
    assert s.tank_committed_j == pytest.approx(s.tank_energy_j - (v_new - v_reported), abs=1e-15)


def test_a_fit_scipy_refuses_is_no_new_fixture_and_is_not_retried(monkeypatch):
    # Fuzz finding: SciPy's cho_factor refused the drawing ("array must not contain infs
    # or NaNs"); the ValueError escaped the engine's step on the release and on every tick
    # after it. Now the release fits nothing, says why, and the engine goes on.
    from services.vf_engine import lifecycle

    calls: list[int] = []

    def refuse(*args, **kwargs):  # type: ignore[no-untyped-def]
        calls.append(1)
        raise ValueError("array must not contain infs or NaNs")

    monkeypatch.setattr(lifecycle, "fit_curve", refuse)
    loop = Loop()
    loop.draw_and_release(settle_ticks=50)
    out = loop.tick(HOLD, Mode.GEOMETRY, False)
    assert calls == [1]  # tried once, on the release
    assert "curve fit failed" in out.state.last_error and out.state.fixture_version == 0
    assert max(loop.k) == 0.0  # nothing rendered


@pytest.mark.parametrize("off_at", [100, 210, 250])
def test_off_chosen_during_or_after_a_clutch_never_renders_stiffer_than_when_chosen(off_at):
    # Review finding: the fade-out started from the life cycle's temporal factor alone,
    # while the engagement fade-in (after a clutch: inputs withheld for 1 s) kept rising
    # under it; off chosen during the clutch, or 50 ms after it, climbed to 545–555 N/m
    # in mode off. Now the engagement factor cannot rise while the fixture fades out.
    # Ticks of 5 ms; the clutch is VF ticks 0–199; tolerance 1e-9 N/m.
    loop = Loop()
    loop.draw_and_release(settle_ticks=700)  # fully faded in
    assert loop.k[-1] > 590.0
    k_at_choice = None
    for j in range(800):
        mode = Mode.OFF if j >= off_at else Mode.GEOMETRY
        if j == off_at:
            k_at_choice = loop.k[-1]
        loop.tick(HOLD, mode, False, fresh=not 0 <= j < 200)
    assert k_at_choice is not None
    k_off = loop.k[-(800 - off_at) :]
    assert max(k_off) <= k_at_choice + 1e-9, (k_at_choice, max(k_off))
    assert loop.k[-1] == 0.0


def test_a_resumed_curve_is_published_with_its_own_points():
    # Review finding: a release fits curve 2; a coag tap before it swaps in clears the
    # drawing and fits nothing, and curve 2 resumes; its telemetry then carried the tap's
    # (empty) drawing as its points, and Fig. 5's "fitted curves with their points" lied.
    from services.vf_engine.node import fixture_points

    loop = Loop()
    loop.draw_and_release(settle_ticks=700)  # curve 1, faded in
    for y in np.linspace(0.04, -0.04, 200):  # a second curve, drawn ...
        loop.tick(np.array([0.0, y, 0.01]), Mode.GEOMETRY, True, contact=True)
    loop.tick(HOLD, Mode.GEOMETRY, False)  # ... and released: it waits for the swap
    loop.tick(HOLD, Mode.GEOMETRY, True)  # a one-tick tap, no contact
    for _ in range(700):
        loop.tick(HOLD, Mode.GEOMETRY, False)
    fx = loop.core.fixture
    assert fx is not None and fx.kind is FixtureKind.CURVE
    assert len(loop.core.drawing_points()) == 0  # the tap's drawing
    pts = fixture_points(loop.core, fx)
    assert len(pts) >= 10 and np.array_equal(pts, fx.geometry.points)
    assert np.max(np.abs(pts[:, 0])) < 0.01  # the straight stroke's points, slave frame


def _stroke_tip(i: int, x_m: float) -> np.ndarray:
    """Tool tip (3,) [m], slave frame, of VF tick ``i``: 6 mm/s back and forth along y at
    ``x_m``, 1 mm into the tissue."""
    u = (i % 2000) * 3e-5
    y = -0.03 + u if (i // 2000) % 2 == 0 else 0.03 - u
    return np.array([x_m, y, -0.001])


def test_pose_mode_comes_to_a_new_region_worked_with_brief_lifts():
    # Review finding: each contact onset beyond the line (still at the old region) was
    # read as a new region and threw the points away, so with one 5 ms lift every 200 ms
    # the line never came: 2 points, stiffness 0 for good. Work at x = 20 mm (slave), the
    # predefined line at 0; tolerance 1 mm on where the line ends.
    loop = Loop(line=LineFixture(np.zeros(3), np.eye(3), 0.12))
    for i in range(4000):
        tip = _stroke_tip(i, 0.02)
        loop.tick(loop.tm.to_master(tip), Mode.POSE, False, contact=i % 40 != 39, tip=tip)
    fx = loop.core.fixture
    assert fx is not None and abs(fx.geometry.origin_xyz[0] - 0.02) < 1e-3
    assert max(loop.k) == pytest.approx(600.0)


def test_a_contact_begun_far_from_the_newest_point_and_the_line_restarts_the_fit():
    # The new region of SPEC §3.6 is still one: after work at x = 0, a touch 18 mm away
    # (beyond the line's vanishing radius and the newest point's) starts the fit afresh.
    loop = Loop(line=LineFixture(np.zeros(3), np.eye(3), 0.12))
    for i in range(1500):
        tip = _stroke_tip(i, 0.0)
        loop.tick(loop.tm.to_master(tip), Mode.POSE, False, contact=True, tip=tip)
    assert len(loop.core.life.pose_points) > 20
    away = np.array([0.018, 0.0, 0.0])
    loop.tick(loop.tm.to_master(away), Mode.POSE, False, contact=False, tip=away)  # lifted
    touch = np.array([0.018, 0.0, -0.001])
    loop.tick(loop.tm.to_master(touch), Mode.POSE, False, contact=True, tip=touch)
    assert len(loop.core.life.pose_points) == 1 and loop.core.life.pose_target is None
