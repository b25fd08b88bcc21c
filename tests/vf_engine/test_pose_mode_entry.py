"""Entering pose mode: the first pose fit uses only the interaction points recorded in
pose mode, not those of another mode's task."""

import numpy as np

from services.slave.teleop_map import TeleopMap
from services.vf_engine.config import EngineConfig
from services.vf_engine.core import VFEngineCore
from services.vf_engine.io_types import EngineInputs, Mode
from services.vf_engine.line import LineFixture
from services.vf_engine.port import PortMeter, PortSample

STIFF_AT_ONCE = EngineConfig(pose_engage_on_fit=False)


def test_pose_mode_fits_only_the_work_done_in_it():
    # Review finding: points recorded in another mode (up to 50, in `off`) fed the first
    # pose fit after switching to pose mode.
    tm = TeleopMap(scale=0.2)
    line = LineFixture(np.array([0.001, 0.0, 0.0]), np.eye(3), 0.1)
    core = VFEngineCore(STIFF_AT_ONCE, initial_line=line)
    meter = PortMeter()
    f = np.array([0.0, 0.0, 2.0])

    def tick(k: int, mode: Mode) -> None:
        x = np.array([0.0, 0.002 * k, -0.004])  # sliding along the tissue: new points
        report = meter.add(PortSample(x, np.zeros(3), 0.0, 0.0, 0.005))
        core.step(
            EngineInputs(k * 0.005, mode, False, report, np.zeros(3), tm.to_slave(x), True, f, tm)
        )

    for k in range(100):
        tick(k, Mode.OFF)
    assert len(core.life.pose_points) >= 30
    tick(100, Mode.POSE)
    assert len(core.life.pose_points) == 0 and core.life.pose_target is None
    tick(101, Mode.POSE)
    assert len(core.life.pose_points) == 1
