"""MTM core on the pinocchio model as the plant: observer convergence, rendered impedance.

The plant here is pinocchio's own forward dynamics (ABA) with friction off, so the tests
isolate the control law; the MuJoCo plant is exercised in the simulator tests.
"""

import numpy as np
import pinocchio as pin
import pytest

from hal.models.description import load_arm
from services.master.dynamics import ArmDynamics
from services.master.impedance import ImpedanceParams, impedance_torque
from services.master.observer import MomentumObserver

DT = 0.001
Q0 = np.array([0.0, 0.3, -0.1, 0.0, 0.5, 0.0, 0.0])


@pytest.fixture(scope="module")
def mtm():
    return ArmDynamics(load_arm("mtm"))


def plant_step(dyn, q, qd, tau, f_ext):
    """Semi-implicit Euler of ABA with τ + Jᵀ f_ext, armature included."""
    t = dyn.terms(q, qd)
    qdd = pin.aba(dyn.model, dyn.data, q, qd, tau + t.J.T @ f_ext)
    qd = qd + DT * qdd
    return q + DT * qd, qd


def test_observer_converges_to_the_external_torque(mtm):
    # K_I = 100 /s; after 0.2 s the first-order error is e^(−20) of the step. A stiff joint
    # PD keeps the arm near Q0 so τ_ext = Jᵀ f barely changes; tolerance 2e-3 N·m.
    obs = MomentumObserver(100.0, mtm.n)
    q, qd = Q0.copy(), np.zeros(mtm.n)
    f_ext = np.array([0.5, -0.3, 0.8])
    tau = np.zeros(mtm.n)
    for _ in range(200):
        terms = mtm.terms(q, qd)
        r = obs.update(terms, qd, tau, DT)
        tau = terms.g + np.diag(terms.B) * (400.0 * (Q0 - q) - 40.0 * qd)  # ω = 20 rad/s
        q, qd = plant_step(mtm, q, qd, tau, f_ext)
    terms = mtm.terms(q, qd)
    assert np.allclose(r, terms.J.T @ f_ext, atol=2e-3)
    f_hat = MomentumObserver.cartesian_force(terms, r)
    assert np.allclose(f_hat, f_ext, atol=0.02)


def test_rendered_mass_under_a_constant_hand_force(mtm):
    # 1 N on the 1.5 kg rendered mass: ẍ = F/M ≈ 0.667 m/s² along the force once the
    # observer (K_I = 300 /s, lag ≈ 3 ms) has converged; the acceleration is read from a
    # quadratic fit of x(t) over [0.05, 0.15] s. Tolerance 5 %.
    obs = MomentumObserver(300.0, mtm.n)
    params = ImpedanceParams()
    q, qd = Q0.copy(), np.zeros(mtm.n)
    f_h = np.array([1.0, 0.0, 0.0])
    tau = mtm.terms(q, qd).g.copy()
    xs = []
    for _ in range(150):
        terms = mtm.terms(q, qd)
        xs.append(terms.x_m)
        r = obs.update(terms, qd, tau, DT)
        f_hat = MomentumObserver.cartesian_force(terms, r)
        tau = impedance_torque(terms, qd, f_hat, np.zeros(3), params)
        q, qd = plant_step(mtm, q, qd, tau, f_h)
    xs = np.array(xs)
    t = np.arange(150) * DT
    late = t >= 0.05
    acc = [2.0 * np.polyfit(t[late], xs[late, i], 2)[0] for i in range(3)]
    assert acc[0] == pytest.approx(1.0 / 1.5, rel=0.05)
    assert np.linalg.norm(acc[1:]) < 0.05 / 1.5


def test_fixture_force_is_rendered_as_a_spring(mtm):
    # No hand: f_vf = −k x̃ pulls the handle back; with M = 1.5 kg and k = 150 N/m the
    # rendered system oscillates at ω = 10 rad/s: after half a period the offset reverses.
    obs = MomentumObserver(300.0, mtm.n)
    params = ImpedanceParams()
    q, qd = Q0.copy(), np.zeros(mtm.n)
    x_d = mtm.terms(q, qd).x_m + np.array([0.0, 0.005, 0.0])
    tau = mtm.terms(q, qd).g.copy()
    ys = []
    for _ in range(int(np.pi / 10.0 / DT)):
        terms = mtm.terms(q, qd)
        r = obs.update(terms, qd, tau, DT)
        f_hat = MomentumObserver.cartesian_force(terms, r)
        tau = impedance_torque(terms, qd, f_hat, 150.0 * (x_d - terms.x_m), params)
        q, qd = plant_step(mtm, q, qd, tau, np.zeros(3))
        ys.append(terms.x_m[1] - x_d[1])
    assert ys[0] == pytest.approx(-0.005, abs=1e-6)
    assert ys[-1] == pytest.approx(0.005, abs=5e-4)


def test_stale_command_fades_out_and_is_then_ignored():
    from services.master.core import MasterConfig, MasterCore
    from services.vf_engine.io_types import FixtureCommand

    core = MasterCore(load_arm("mtm"), MasterConfig(command_timeout_s=0.03, stale_fade_s=0.2))
    q, qd = Q0.copy(), np.zeros(7)
    x = core.dynamics.terms(q, qd).x_m
    cmd = FixtureCommand(0.0, x + np.array([0.004, 0, 0]), np.eye(3), 500.0, 0.0)
    ks = [core.step(t, q, qd, cmd).stiffness_n_per_m for t in np.arange(0.0, 0.4, 0.001)]
    assert ks[0] == 500.0 and ks[30] == 500.0  # fresh up to the 30 ms watchdog
    assert np.all(np.diff(ks[30:]) <= 0.0)  # then only falls
    assert 0.0 < ks[130] < 500.0
    assert ks[235] == 0.0  # past timeout + fade: ignored
    last = core.step(0.4, q, qd, cmd)
    assert not last.command_fresh and np.all(last.f_vf_n == 0.0)


def test_the_charging_damper_renders_from_a_fresh_command_only_and_bounded():
    # A command at k = 0 with a damping floor (the tank's charging damper): a fresh one
    # damps the constrained axes, a stale one renders nothing at all, and an absurd floor
    # is taken no higher than critical at the largest stiffness. Handle at 1 cm/s along x
    # (set through qd so that J qd has an x part); tolerance 1e-9 N.
    from services.master.core import MasterConfig, MasterCore
    from services.vf_engine.io_types import FixtureCommand
    from services.vf_engine.render import damping_gain

    config = MasterConfig()
    P = np.diag([1.0, 0.0, 0.0])
    for d_cmd, expect_d in ((5.0, 5.0), (1e3, damping_gain(config.max_stiffness_n_per_m, 1.5))):
        core = MasterCore(load_arm("mtm"), config)
        q, qd = Q0.copy(), np.zeros(7)
        terms = core.dynamics.terms(q, qd)
        qd = np.linalg.pinv(terms.J) @ np.array([0.01, 0.0, 0.0])  # (7,)
        xdot = core.dynamics.terms(q, qd).xdot_m_per_s
        cmd = FixtureCommand(0.0, terms.x_m, P, 0.0, d_cmd)
        core.step(0.0, q, qd, None)  # a first tick: nothing computed before it renders
        fresh = core.step(0.001, q, qd, FixtureCommand(0.001, terms.x_m, P, 0.0, d_cmd))
        assert fresh.command_fresh
        assert fresh.f_vf_n[0] == pytest.approx(-expect_d * xdot[0], abs=1e-9)
        assert fresh.f_vf_n[0] < 0.0 and np.all(fresh.f_vf_n[1:] == 0.0)
        stale = core.step(0.2, q, qd, cmd)  # 200 ms old: stale
        assert not stale.command_fresh and np.all(stale.f_vf_n == 0.0)


def test_a_command_stamped_in_the_future_is_never_rendered():
    from services.master.core import MasterCore
    from services.vf_engine.io_types import FixtureCommand

    core = MasterCore(load_arm("mtm"))
    q, qd = Q0.copy(), np.zeros(7)
    x = core.dynamics.terms(q, qd).x_m
    cmd = FixtureCommand(1e6, x + np.array([0.004, 0, 0]), np.eye(3), 500.0, 0.0)
    out = core.step(100.0, q, qd, cmd)
    assert out.stiffness_n_per_m == 0.0 and not out.command_fresh
    assert np.all(out.f_vf_n == 0.0)


def test_decode_command_rejects_what_is_not_a_projector():
    import pytest

    from pvf.messages import FixtureCommandMsg, encode
    from services.master.node import decode_command

    def msg(P):
        return encode(
            FixtureCommandMsg(
                t_s=0.0,
                seq=0,
                x_d_m=(0, 0, 0),
                projector=tuple(np.ravel(P)),
                stiffness_n_per_m=100.0,
                damping_n_s_per_m=1.0,
            )
        )

    assert decode_command(msg(np.diag([1.0, 0.0, 0.0]))).stiffness_n_per_m == 100.0
    with pytest.raises(ValueError, match="projector"):
        decode_command(msg([[0, 1000, 0], [-1000, 0, 0], [0, 0, 1]]))  # skew, huge
    with pytest.raises(ValueError, match="projector"):
        decode_command(msg(2.0 * np.eye(3)))  # not idempotent


def test_the_projector_check_decides_as_numpy_allclose_does():
    # Seed 5: random rank-0..3 projectors (accepted), each perturbed by one entry on a
    # log scale around the tolerances (1e-9 .. 1e-3), symmetrically or not; the plain-
    # float check must decide as np.allclose on P, Pᵀ and P P does, for every one.
    from services.master.node import is_projector

    def reference(P):
        return np.allclose(P, P.T, 1e-5, 1e-6) and np.allclose(P @ P, P, 1e-5, 1e-6)

    rng = np.random.default_rng(5)
    decided = {True: 0, False: 0}
    for _ in range(2000):
        basis = np.linalg.qr(rng.normal(size=(3, 3)))[0][:, : int(rng.integers(0, 4))]
        P = basis @ basis.T
        i, j = rng.integers(0, 3, 2)
        dP = np.zeros((3, 3))
        dP[i, j] = 10.0 ** rng.uniform(-9, -3) * rng.choice([-1.0, 1.0])
        if rng.random() < 0.5:
            dP[j, i] = dP[i, j]
        for Q in (P, P + dP):
            want = reference(Q)
            assert is_projector(tuple(Q.ravel().tolist())) is want
            decided[want] += 1
    assert min(decided.values()) > 100  # both outcomes were exercised
    assert not is_projector((np.nan,) + (0.0,) * 8)


def test_joint_state_decoder_rejects_the_wrong_size():
    import pytest

    from hal.crtk.codec import encode_joint_state
    from pvf.node import joint_state_decoder

    dec = joint_state_decoder(7)
    assert dec(encode_joint_state(1, [], np.zeros(7), np.zeros(7))).position.shape == (7,)
    with pytest.raises(ValueError, match="7 positions"):
        dec(encode_joint_state(1, [], np.zeros(6), np.zeros(6)))
    with pytest.raises(ValueError, match="velocities"):
        dec(encode_joint_state(1, [], np.zeros(7)))  # no velocity


def test_joint_state_decoder_rejects_another_arms_or_reordered_joints():
    # Review finding: positions are read by index, and the names were never looked at:
    # a JointState of the right length with its joints in another order passed.
    import pytest

    from hal.crtk.codec import encode_joint_state
    from pvf.node import joint_state_decoder

    desc = load_arm("mtm")
    dec = joint_state_decoder(7, desc)
    names = list(desc.joint_names)
    assert dec(encode_joint_state(1, names, np.zeros(7), np.zeros(7))).names == tuple(names)
    assert dec(encode_joint_state(1, [], np.zeros(7), np.zeros(7))).names == ()  # by index
    with pytest.raises(ValueError, match=r"JointState names .* expected"):
        dec(encode_joint_state(1, names[::-1], np.zeros(7), np.zeros(7)))
    # A dVRK 2.x console names the PSM's joints outer_yaw, ...: the same arm.
    psm = load_arm("psm")
    dec = joint_state_decoder(6, psm)
    q = np.array([0.0, 0.0, 0.12, 0.0, 0.0, 0.0])
    console = list(psm.console_joint_names or ())
    assert console[0] == "outer_yaw"
    assert dec(encode_joint_state(1, console, q, np.zeros(6))).names == tuple(console)
    with pytest.raises(ValueError, match="outer_yaw"):  # the message names both lists
        dec(encode_joint_state(1, console[::-1], q, np.zeros(6)))


def test_joint_state_decoder_rejects_joints_far_outside_their_limits():
    # MTM shoulder_pitch: limits [−0.31416, 1.13446] rad, range 1.449 rad, margin 10 %:
    # 1.2 rad (past the limit, within the margin) is a measurement; 1.3 rad is a fault.
    from hal.crtk.codec import encode_joint_state
    from pvf.node import joint_state_decoder

    desc = load_arm("mtm")
    dec = joint_state_decoder(7, desc)
    q = np.zeros(7)
    q[1] = 1.2
    assert dec(encode_joint_state(1, [], q, np.zeros(7))).position[1] == 1.2
    q[1] = 1.3
    with pytest.raises(ValueError, match=r"shoulder_pitch = 1\.3 is out of range"):
        dec(encode_joint_state(1, [], q, np.zeros(7)))


@pytest.mark.parametrize("gap_s", [0.001, 0.0034, 0.007, 0.03, 0.2])
def test_after_a_gap_the_observer_neither_overshoots_nor_diverges(mtm, gap_s):
    # A held arm (q̇ = 0) and a 0.1 N·m step of external torque on joint 2, seen first by
    # a measurement that arrives ``gap_s`` late (a missed real-time deadline). r moves
    # towards the truth by min(K_I gap, 1) of the way: forward Euler alone gave 0.1 K_I gap,
    # i.e. 0.9 N·m (9× the truth) at 30 ms. Tolerance 1e-9 N·m.
    k_i = 300.0
    obs = MomentumObserver(k_i, mtm.n)
    q, qd = Q0.copy(), np.zeros(mtm.n)
    terms = mtm.terms(q, qd)
    for _ in range(20):  # at rest, no external torque: r stays 0
        obs.update(terms, qd, terms.g, DT)
    tau = terms.g.copy()
    tau[1] -= 0.1  # the motors hold 0.1 N·m less: the hand supplies it (τ_ext = +0.1)
    r = obs.update(terms, qd, tau, gap_s)
    expected = 0.1 * min(k_i * gap_s, 1.0)
    assert r[1] == pytest.approx(expected, abs=1e-9)
    assert 0.0 < r[1] <= 0.1 + 1e-12


def test_a_saturating_fixture_is_scaled_down_and_metered_as_applied():
    # Seed 0: 200 random MTM poses within the joint limits, the handle at rest 2 cm from
    # the attraction point at 600 N/m (8 N after the force limit) along x, y or z. Where
    # the joints cannot fit the fixture's torque, the master renders α f_vf with α < 1 and
    # reports (and meters) α f_vf: the torque it sends is exactly the free torque (clipped)
    # plus the torque of the reported force. Tolerance 1e-9 N·m.
    from services.master.core import MasterCore
    from services.master.impedance import impedance_torque_split
    from services.vf_engine.io_types import FixtureCommand
    from services.vf_engine.render import render_fixture_force

    desc = load_arm("mtm")
    rng = np.random.default_rng(0)
    qd = np.zeros(desc.n_joints)
    scaled = full = 0
    for _ in range(200):
        q = rng.uniform(desc.qmin, desc.qmax)
        for axis in np.eye(3):
            core = MasterCore(desc)
            x = core.dynamics.terms(q, qd).x_m
            cmd = FixtureCommand(0.0, x + 0.02 * axis, np.eye(3), 600.0, 0.0)
            out = core.step(0.0, q, qd, cmd)
            assert np.all(np.abs(out.tau) <= desc.ftmax + 1e-12)
            terms = core.dynamics.terms(q, qd)
            free, fix = impedance_torque_split(terms, qd, out.f_h_hat_n, out.f_vf_n, core.impedance)
            free = np.clip(free, -desc.ftmax, desc.ftmax)
            assert np.allclose(out.tau, free + fix, atol=1e-9)
            applied = float(np.linalg.norm(out.f_vf_n))
            assert applied <= 8.0 + 1e-9
            # The spring metered and reported is the one rendered, α k (review finding: the
            # whole V was metered, and the tank paid for a spring that was not there).
            whole = render_fixture_force(
                x, np.zeros(3), cmd.x_d_m, cmd.projector, 600.0, 1.5, core.config.limits
            )
            share = out.fixture_share
            assert out.report.spring_energy_j == pytest.approx(share * whole.spring_energy_j)
            assert out.stiffness_n_per_m == pytest.approx(share * 600.0)
            assert applied == pytest.approx(share * np.linalg.norm(whole.force_n), abs=1e-9)
            if applied < 8.0 - 1e-6:
                scaled += 1
            else:
                full += 1
    assert scaled > 0 and full > scaled  # both cases met; saturation is the exception


def test_a_started_master_renders_no_command_computed_before_it_ran():
    # Review finding: a restarted master rendered a command already in flight at full
    # stiffness (6 N at once), from an engine that had not yet seen the new port meter.
    from services.master.core import MasterCore
    from services.vf_engine.io_types import FixtureCommand

    core = MasterCore(load_arm("mtm"))
    q, qd = Q0.copy(), np.zeros(7)
    x = core.dynamics.terms(q, qd).x_m
    early = FixtureCommand(9.995, x + np.array([0.01, 0, 0]), np.eye(3), 600.0, 0.0)
    out = core.step(10.0, q, qd, early)  # fresh by the watchdog (5 ms old), but too early
    assert out.stiffness_n_per_m == 0.0 and not out.command_fresh
    assert np.all(out.f_vf_n == 0.0)
    later = FixtureCommand(10.0, x + np.array([0.01, 0, 0]), np.eye(3), 100.0, 0.0)
    out = core.step(10.001, q, qd, later)  # computed once this master ran: rendered
    assert out.command_fresh and out.stiffness_n_per_m == 100.0


def test_an_absurd_velocity_renders_gravity_only_and_the_observer_recovers():
    # Review finding: one sample with q̇₂ = 1e160 (finite, so decoded) made the torque NaN,
    # reported 1.8 N "applied", and left the observer NaN for good (350 ticks later).
    from services.master.core import MasterCore
    from services.vf_engine.io_types import FixtureCommand

    core = MasterCore(load_arm("mtm"))
    q, qd = Q0.copy(), np.zeros(7)
    x = core.dynamics.terms(q, qd).x_m
    cmd = FixtureCommand(0.0, x + np.array([0.004, 0, 0]), np.eye(3), 500.0, 0.0)
    for k in range(10):
        core.step(k * 1e-3, q, qd, cmd)
    bad = qd.copy()
    bad[1] = 1e160
    with np.errstate(over="ignore", invalid="ignore"):  # the overflow is the point
        out = core.step(0.010, q, bad, cmd)
    g = core.dynamics.terms(q, qd).g
    assert np.allclose(out.tau, np.clip(g, -core._ftmax, core._ftmax), atol=1e-12)  # [N m]
    assert np.all(out.f_vf_n == 0.0) and out.report.spring_energy_j == 0.0
    later = [core.step(0.011 + k * 1e-3, q, qd, cmd) for k in range(20)]
    assert all(np.isfinite(t.tau).all() and np.isfinite(t.f_h_hat_n).all() for t in later)
    assert np.abs(later[-1].f_vf_n).max() > 1.0  # the fixture renders again [N]


def test_a_measured_speed_beyond_any_real_one_is_rejected_by_the_decoder():
    import pytest

    from hal.crtk import codec
    from pvf.node import MEASURED_SPEED_LIMIT, joint_state_decoder

    desc = load_arm("mtm")
    decode = joint_state_decoder(7, desc, MEASURED_SPEED_LIMIT)  # as the master's
    v = np.zeros(7)
    assert decode(codec.encode_joint_state(1, desc.joint_names, Q0, v)).velocity[1] == 0.0
    v[1] = 1.01 * MEASURED_SPEED_LIMIT
    with pytest.raises(ValueError, match="velocity"):
        decode(codec.encode_joint_state(1, desc.joint_names, Q0, v))
    # The slave's decoders do not bound it (it does not compute with q̇; a rejected PSM
    # sample would stall a lockstep tick for nothing).
    assert joint_state_decoder(7, desc)(codec.encode_joint_state(1, desc.joint_names, Q0, v))


def test_a_non_finite_position_leaves_the_port_meter_finite():
    # Final review: the guard zeroed the forces, but metered the tick at a NaN handle
    # position, so the running work stayed NaN for good (the decoders keep such joints
    # out; this is the core guarding itself).
    from services.master.core import MasterCore

    core = MasterCore(load_arm("mtm"))
    q, qd = Q0.copy(), np.zeros(7)
    for k in range(5):
        core.step(k * 1e-3, q, qd, None)
    bad = q.copy()
    bad[0] = np.nan
    with np.errstate(invalid="ignore"):
        out = core.step(0.005, bad, qd, None)
    assert np.isfinite(out.tau).all() and np.isfinite(out.report.work_j)
    later = core.step(0.006, q, qd, None)
    assert np.isfinite(later.report.work_j) and np.isfinite(later.tau).all()
