"""After a joint-limit cut, the engine's ceiling is the stiffness the master rendered.

Review finding: the master reported the cut as a share α (rendered over asked), and the
engine's SaturationCap multiplied it by its own newest stiffness, which it had already
lowered after the first report of the cut: one partial cut became α² at the next report
(250 N/m asked where 354 rendered). The master now reports the stiffness it rendered on
the cut ticks. Lockstep schedule emulated on the pure cores: the master at 1 kHz, a report
every 5 ticks carrying the least since the last, the engine's command in hand from its
report's tick + 2 (``required_command_tick``). Tolerance 1e-9 N/m.
"""

from __future__ import annotations

import math

import numpy as np

from hal.models.description import load_arm
from services.master.core import MasterCore
from services.master.node import required_command_tick
from services.vf_engine.io_types import FixtureCommand
from services.vf_engine.saturation_cap import SaturationCap

Q = np.array([0.0, 0.3, -0.1, 0.0, 0.5, 0.0, 0.0])


def test_one_partial_cut_lowers_the_engine_to_what_the_master_renders_not_below() -> None:
    master = MasterCore(load_arm("mtm"))
    x = master.dynamics.terms(Q, np.zeros(7)).x_m
    x_d, P = x + np.array([0.006, 0.0, 0.0]), np.eye(3)
    cap, k_engine, commands = SaturationCap(), 500.0, {}
    cut_min, rendered, asked = math.inf, {}, {}
    for n in range(0, 160):
        t = n * 1e-3
        cmd = commands.get(required_command_tick(n)) if n >= 2 else None
        qd = np.zeros(7)
        if n == 103:
            qd[1] = 0.29  # [rad/s]: the shoulder's free torque fills part of its limit
        tick = master.step(t, Q, qd, cmd)
        rendered[n] = tick.stiffness_n_per_m
        cut_min = min(cut_min, tick.cut_stiffness_n_per_m)
        if n % 5 == 0:
            k_engine = cap.limit(t, cut_min, 500.0)
            asked[n] = k_engine
            commands[n] = FixtureCommand(t, x_d, P, k_engine, 0.0)
            cut_min = math.inf
    assert 0.1 * 500.0 < rendered[103] < 0.9 * 500.0  # a partial cut
    assert all(abs(rendered[n] - rendered[103]) < 1e-9 for n in range(103, 112))  # capped
    # The engine asks what the master rendered, report after report, while its cap holds.
    assert abs(asked[105] - rendered[103]) < 1e-9 and abs(asked[110] - rendered[103]) < 1e-9
    assert all(
        abs(asked[n] - rendered[103]) < 1e-9 for n in range(105, 200, 5) if n in asked and n < 200
    )
