"""Pose mode renders its line only once the line sits on a fit of the surgeon's points.

Deterministic (no randomness); tolerances stated where a number is compared.
"""

import numpy as np
import pytest

from services.slave.teleop_map import TeleopMap
from services.vf_engine.config import EngineConfig
from services.vf_engine.core import VFEngineCore
from services.vf_engine.io_types import EngineInputs, Mode
from services.vf_engine.line import LineFixture
from services.vf_engine.port import PortMeter, PortSample
from services.vf_engine.pose_lock import PoseLock, lateral_gap_m, point_on_line_near, retrace_m

VF_DT = 0.005


def test_lateral_gap_counts_only_the_constrained_axes():
    R = np.eye(3).ravel().tolist()  # lateral x, along y, normal z (row-major)
    p, o = (0.002, 0.05, 0.003), (0.0, 0.0, 0.0)
    assert lateral_gap_m(p, o, R, free_normal=True) == pytest.approx(0.002, abs=1e-15)
    assert lateral_gap_m(p, o, R, free_normal=False) == pytest.approx(
        np.hypot(0.002, 0.003), abs=1e-15
    )
    # A line along x through (0, 1 mm, 0): R's columns (y, x, −z) in row-major order.
    Rx = np.column_stack([[0, 1, 0], [1, 0, 0], [0, 0, -1]]).ravel().tolist()
    gap = lateral_gap_m((0.5, 0.0015, 0.2), (0.0, 0.001, 0.0), Rx, free_normal=True)
    assert gap == pytest.approx(0.0005, abs=1e-15)


def test_the_foot_of_the_perpendicular_is_on_the_line_and_orthogonal():
    rng = np.random.default_rng(3)  # seed 3; tolerance: round-off of O(0.1 m) values
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    o, x = rng.normal(scale=0.05, size=3), rng.normal(scale=0.05, size=3)
    q = np.array(point_on_line_near(x.tolist(), o.tolist(), R.ravel().tolist()))
    d = R[:, 1]
    assert np.linalg.norm(np.cross(q - o, d)) < 1e-15  # on the line
    assert abs((x - q) @ d) < 1e-15  # the offset is perpendicular to it


def test_lock_has_hysteresis_and_needs_the_span():
    lock = PoseLock(on_m=2.5e-4, off_m=1.5e-3, span_m=0.02)
    assert not lock.update(1e-4, 0.019)  # close, but the fit covers too little
    assert lock.update(1e-4, 0.021)
    assert lock.update(1.0e-3, 0.021)  # between the gaps: stays engaged
    assert not lock.update(1.6e-3, 0.021)
    assert not lock.update(1.0e-3, 0.021)  # between the gaps: stays released
    lock.update(1e-4, 0.03)
    lock.release()
    assert not lock.locked


def test_config_rejects_an_inverted_hysteresis():
    with pytest.raises(ValueError, match="pose_lock_on_m"):
        EngineConfig(pose_lock_on_m=2e-3, pose_lock_off_m=1e-3)


class Operator:
    """Draws along slave y at a given x; the master follows the teleop image of the tip
    (so it sits on the line the points describe). Time runs on across calls."""

    def __init__(self, core):
        self.core, self.tm, self.meter, self.k = core, TeleopMap(scale=0.2), PortMeter(), 0

    def sweep(
        self, n_ticks, tip_x_m=0.0, contact=True, y0_m=-0.015, speed_m_per_s=0.006, fresh=True
    ):
        states = []
        for _ in range(n_ticks):
            t = self.k * VF_DT
            self.k += 1
            tip = np.array([tip_x_m, y0_m + speed_m_per_s * t, -0.001])
            x_m = self.tm.to_master(tip)
            report = self.meter.add(PortSample(x_m, np.zeros(3), 0.0, 0.0, VF_DT))
            f = np.array([0.0, 0.0, 1.0 if contact else 0.0])
            inp = EngineInputs(
                t, Mode.POSE, False, report, np.zeros(3), tip, contact, f, self.tm, fresh
            )
            states.append(self.core.step(inp).state)
        return states


def test_the_line_waits_for_a_converged_fit_then_reaches_k_max():
    # Predefined line 1 mm off the drawn path; the first 20 mm of drawing take 3.3 s.
    line = LineFixture(np.array([0.001, 0.0, 0.0]), np.eye(3), 0.1)
    core = VFEngineCore(EngineConfig(pose_lock_retrace_m=0.0), initial_line=line)  # one stroke
    states = Operator(core).sweep(1600)
    k = np.array([s.k_n_per_m for s in states])
    t = np.array([s.t_s for s in states])
    assert k[t < 3.0].max() == 0.0  # not before the points span 20 mm
    assert k.max() >= 0.99 * core.config.k_max_n_per_m
    engaged = core.fixture.geometry.origin_m[0]
    assert abs(engaged) < 2.5e-4  # it engaged on the drawn path, not the predefined line


def test_without_waiting_the_predefined_line_engages_at_once():
    line = LineFixture(np.array([0.001, 0.0, 0.0]), np.eye(3), 0.1)
    core = VFEngineCore(EngineConfig(pose_engage_on_fit=False), initial_line=line)
    states = Operator(core).sweep(400)
    assert max(s.k_n_per_m for s in states[:200]) > 100.0  # within the first second


def test_a_contact_that_starts_outside_the_fixture_restarts_the_fit():
    line = LineFixture(np.array([0.0, 0.0, 0.0]), np.eye(3), 0.1)
    core = VFEngineCore(EngineConfig(), initial_line=line)
    op = Operator(core)
    op.sweep(600)
    assert len(core.life.pose_points) > 10
    # Lifted, moved 10 mm (slave) sideways: beyond l = 20 mm master = 4 mm slave.
    op.sweep(2, tip_x_m=0.010, contact=False)
    states = op.sweep(1, tip_x_m=0.010, contact=True)
    assert states[-1].n_points == 1  # only the point of the new region


def test_with_a_retrace_the_line_waits_for_the_stroke_to_turn_back():
    # 30 mm forward in 5 s, then back: the span is reached after 3.3 s, but the line
    # may engage only once the stroke has retraced 5 mm of itself (after ≥ 0.8 s back).
    line = LineFixture(np.array([0.001, 0.0, 0.0]), np.eye(3), 0.1)
    core = VFEngineCore(EngineConfig(pose_lock_retrace_m=0.005), initial_line=line)
    op = Operator(core)
    forward = op.sweep(1000)
    assert max(s.k_n_per_m for s in forward) == 0.0
    t0 = op.k * VF_DT
    back = op.sweep(1000, y0_m=-0.015 + 0.030 + 0.006 * t0, speed_m_per_s=-0.006)
    k = np.array([s.k_n_per_m for s in back])
    t = np.array([s.t_s for s in back]) - t0
    assert k[t < 0.8].max() == 0.0
    assert k.max() >= 0.99 * core.config.k_max_n_per_m


@pytest.mark.parametrize("fade_s", [0.0, 0.5])
def test_an_engaging_line_fades_in_over_engage_fade_s(fade_s):
    # Same drawing as above: once the line engages, its stiffness follows the fade-in
    # (19) from that tick (0: at once), so the hand is never pulled by a stiffness step.
    line = LineFixture(np.array([0.001, 0.0, 0.0]), np.eye(3), 0.1)
    cfg = EngineConfig(pose_lock_retrace_m=0.0, engage_fade_s=fade_s)
    core = VFEngineCore(cfg, initial_line=line)
    states = Operator(core).sweep(1600)
    k = np.array([s.k_n_per_m for s in states])
    t = np.array([s.t_s for s in states])
    k_max = cfg.k_max_n_per_m
    first = int(np.argmax(k > 0.0))
    if fade_s == 0.0:
        assert k[first] >= 0.99 * k_max  # a step
        return
    t0 = t[first] - VF_DT  # the engaging tick: the fade is 0 there
    during = (t >= t0) & (t < t0 + fade_s - VF_DT)
    expected = k_max * 0.5 * (1.0 - np.cos(np.pi * (t[during] - t0) / fade_s))
    k_d = np.array([s.k_desired_n_per_m for s in states])
    np.testing.assert_allclose(k_d[during], expected, rtol=1e-9, atol=1e-9)  # the fade
    # The rendered stiffness tracks it by (27) (a slight lead from its feed-forward): it
    # rises without a step, within 10 % of the fade.
    assert np.all(np.diff(k[during]) >= 0.0)  # (clipped at K_max near the end)
    np.testing.assert_allclose(k[during][1:], expected[1:], rtol=0.1)
    assert k[t >= t0 + fade_s].min() >= 0.99 * k_max


def test_a_line_resuming_after_stale_inputs_fades_in_again():
    # E.g. a clutch or a lost operator: the engine withholds the fixture (zero command);
    # when the inputs are fresh again the line must not come back as a stiffness step.
    line = LineFixture(np.array([0.001, 0.0, 0.0]), np.eye(3), 0.1)
    cfg = EngineConfig(pose_lock_retrace_m=0.0, engage_fade_s=0.5)
    core = VFEngineCore(cfg, initial_line=line)
    op = Operator(core)
    states = op.sweep(1200)
    assert states[-1].k_n_per_m >= 0.99 * cfg.k_max_n_per_m  # engaged and faded in
    stale = op.sweep(10, fresh=False)
    assert max(s.k_n_per_m for s in stale) == 0.0
    resumed = op.sweep(150)
    k = np.array([s.k_n_per_m for s in resumed])
    assert k[0] == 0.0 and k[1] < 0.01 * cfg.k_max_n_per_m  # no step
    assert np.all(np.diff(k[:90]) >= 0.0) and k[-1] >= 0.99 * cfg.k_max_n_per_m


def test_retrace_counts_a_turn_back_not_jitter_along_the_line():
    rng = np.random.default_rng(3)  # seed of the jitter
    one_way = np.linspace(0.0, 0.024, 25)  # 1 mm apart, like the pose points
    jittery = one_way + rng.uniform(-4e-4, 4e-4, one_way.size)  # ±0.4 mm along the line
    assert retrace_m(one_way) == 0.0 and retrace_m(one_way[::-1]) == 0.0
    assert retrace_m(jittery) < 1e-3  # never near the 2 mm default
    there_and_back = np.concatenate([one_way, 0.024 - np.linspace(0.001, 0.005, 5)])
    assert retrace_m(there_and_back) == pytest.approx(0.005, abs=1e-12)
    assert retrace_m(there_and_back[::-1]) == pytest.approx(0.005, abs=1e-12)
