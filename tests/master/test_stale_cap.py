"""A command that has stopped coming only ever fades, whatever the master rendered last.

Review findings: the cap of a stale command was the stiffness asked for at the previous
tick, not the one rendered, so after a tick the joints' limits cut (share 0) or a tick
the core could not evaluate (gravity only), the stale command stepped back up to its
faded stiffness: a rise no tank gated (0 → 491 N/m, the tank at −5.6 mJ). And a clock
restart kept the command in hand, which then looked fresh on the new clock and ended the
stale episode at full stiffness. Pure master core (pinocchio MTM), deterministic.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from hal.models.description import load_arm
from services.master.core import MasterCore
from services.vf_engine.io_types import FixtureCommand

Q = np.array([0.0, 0.3, -0.1, 0.0, 0.5, 0.0, 0.0])
DT = 0.001


def _master_pulled_4_mm() -> tuple[MasterCore, FixtureCommand, float]:
    """A master rendering 500 N/m, 4 mm from the line, its command fresh until t = 0.04 s."""
    master = MasterCore(load_arm("mtm"))
    x = master.dynamics.terms(Q, np.zeros(7)).x_m
    cmd = FixtureCommand(0.0, x + np.array([0.004, 0.0, 0.0]), np.diag([1.0, 0.0, 0.0]), 500.0, 0.0)
    t = 0.0
    for _ in range(41):
        cmd = FixtureCommand(t, cmd.x_d_m, cmd.projector, cmd.stiffness_n_per_m, 0.0)
        master.step(t, Q, np.zeros(7), cmd)
        t += DT
    return master, cmd, t


def _glitch(kind: str) -> np.ndarray:
    qd = np.zeros(7)
    if kind == "joint_cut":
        qd[1] = 1.0  # [rad/s] on the shoulder: the free torque fills its limit
    else:
        qd[0] = np.inf  # a state the model cannot evaluate: gravity only
    return qd


@pytest.mark.parametrize("kind", ["joint_cut", "non_finite"])
def test_a_stale_command_never_renders_stiffer_than_the_tick_before(kind: str) -> None:
    master, cmd, t = _master_pulled_4_mm()
    rendered = []
    for i in range(120):  # the command stops coming: stale after 30 ms, then it fades
        qd = _glitch(kind) if i == 50 else np.zeros(7)
        tick = master.step(t, Q, qd, cmd)
        rendered.append(tick.stiffness_n_per_m)
        t += DT
    assert not tick.command_fresh
    assert rendered[50] < 0.5 * rendered[49]  # the glitch did cut the fixture that tick
    # Non-increasing through the whole episode (tolerance: 0, the cap is a min()).
    assert all(b <= a for a, b in itertools.pairwise(rendered)), rendered[48:56]


def test_a_command_from_before_a_clock_restart_does_not_end_the_new_stale_episode() -> None:
    master, cmd, t = _master_pulled_4_mm()
    for _ in range(300):  # stale, faded out (30 ms watchdog + the fade)
        tick = master.step(t, Q, np.zeros(7), cmd)
        t += DT
    assert tick.stiffness_n_per_m == 0.0
    master.restart_clock()
    t_new = cmd.t_s - 0.01  # the new clock lands just before the old command's stamp
    for _ in range(20):  # the same command, now only 10 ms "old" or younger
        tick = master.step(t_new, Q, np.zeros(7), cmd)
        assert tick.stiffness_n_per_m == 0.0 and not tick.command_fresh
        t_new += DT
    # A command computed on the new clock ends the episode as usual.
    new = FixtureCommand(t_new, cmd.x_d_m, cmd.projector, cmd.stiffness_n_per_m, 0.0)
    tick = master.step(t_new, Q, np.zeros(7), new)
    assert tick.command_fresh and tick.stiffness_n_per_m == pytest.approx(500.0)


@pytest.mark.parametrize("field", ["stiffness", "stamp"])
def test_a_non_finite_command_is_no_command_and_leaves_the_cap_in_force(field: str) -> None:
    # Review finding: min(max(nan, 0), k_max) is NaN; kept as the last rendered stiffness
    # it disabled the cap (min(k, nan) is k), and the stale command stepped back to its
    # full stiffness with no tank check. The wire keeps NaN out; the core guards itself.
    master, cmd, t = _master_pulled_4_mm()
    for _ in range(60):  # stale (30 ms), then fading
        master.step(t, Q, np.zeros(7), cmd)
        t += DT
    bad = FixtureCommand(
        math.nan if field == "stamp" else t,
        cmd.x_d_m,
        cmd.projector,
        math.nan if field == "stiffness" else 500.0,
        0.0,
    )
    glitch = master.step(t, Q, np.zeros(7), bad)
    after = master.step(t + DT, Q, np.zeros(7), cmd)
    assert glitch.stiffness_n_per_m == 0.0 and not glitch.command_fresh
    assert np.all(glitch.f_vf_n == 0.0)
    assert after.stiffness_n_per_m == 0.0  # the stale command may not step back up


def test_a_non_finite_command_leaves_no_stamp_to_give_the_next_a_fresh_arrival() -> None:
    # Review finding: the guard returned "no command" but the NaN had already been kept as
    # the newest stamp, so the next command, a future-stamped one held at the stale cap,
    # got a new arrival time and ended the stale episode at full stiffness (0 → 500 N/m).
    master, cmd, t = _master_pulled_4_mm()
    for _ in range(60):  # stale (30 ms), fading
        master.step(t, Q, np.zeros(7), cmd)
        t += DT
    ahead = FixtureCommand(t + 0.02, cmd.x_d_m, cmd.projector, 500.0, 0.0)  # 20 ms ahead
    rendered = []
    for i in range(40):
        c = FixtureCommand(math.nan, cmd.x_d_m, cmd.projector, 500.0, 0.0) if i == 30 else ahead
        rendered.append(master.step(t, Q, np.zeros(7), c).stiffness_n_per_m)
        t += DT
    # Non-increasing throughout (tolerance 0: the cap is a min()).
    assert all(b <= a for a, b in itertools.pairwise(rendered)), rendered[25:]


@pytest.mark.parametrize("lead_s", [0.0, 0.0025])
def test_after_a_joint_cut_a_fresh_command_renders_no_stiffer_until_one_computed_after_it(
    lead_s: float,
) -> None:
    # Review finding: the joints cut the fixture for one tick (share 0), and on the next,
    # under the same fresh command, α was back at 1: a rise no tank gated; counted as
    # released at the cut's report, the spring's 20 mJ came back on the hand, the tank at
    # −10.3 mJ. Now, until a command stamped at or after the cut arrives (the engine's,
    # computed from the report that carries the cut), no tick renders stiffer than the
    # tick before, though the command in hand stays fresh. Tolerance: 0 (a min()).
    master, cmd, t = _master_pulled_4_mm()
    t_cut = t + 2 * DT
    rendered, fresh, shares = [], [], []
    for i in range(12):
        if i >= 3:  # commands computed before the cut, still arriving (a slow engine)
            cmd = FixtureCommand(t_cut - 0.001 + 1e-5 * i, cmd.x_d_m, cmd.projector, 500.0, 0.0)
        tick = master.step(t, Q, _glitch("joint_cut") if i == 2 else np.zeros(7), cmd)
        rendered.append(tick.stiffness_n_per_m)
        fresh.append(tick.command_fresh)
        shares.append(tick.fixture_share)
        t += DT
    assert rendered[2] < 0.5 * rendered[1] and all(fresh)  # cut, the command still fresh
    assert all(b <= a for a, b in itertools.pairwise(rendered[2:])), rendered
    # The share reported is the stiffness rendered over the one asked, the cap included:
    # told 1 while the cap held it down, the engine asked more than rendered (its own k
    # at 578 N/m where 512 rendered), a rise it would never have budgeted.
    assert all(abs(sh * 500.0 - k) < 1e-9 for sh, k in zip(shares[3:], rendered[3:], strict=True))
    after = FixtureCommand(t_cut + lead_s, cmd.x_d_m, cmd.projector, 500.0, 0.0)
    assert master.step(t, Q, np.zeros(7), after).stiffness_n_per_m == 500.0
