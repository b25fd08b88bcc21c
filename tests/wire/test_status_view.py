"""`pvf status`'s probe: each window shows what arrived in it, not what arrived before."""

from __future__ import annotations

from pvf.cli.status_view import StatusProbe
from pvf.keys import Keys
from pvf.messages import VFState, encode
from pvf.zenoh_session import (
    free_loopback_port,
    loopback_router_settings,
    open_session,
    wait_until,
)

TIMEOUT_S = 10.0


def test_a_new_window_forgets_the_states_of_the_last_one():
    # Review finding: reset() cleared the counts but kept the last VF state, so a watch
    # showed "services alive: none" over "mode geometry, ... k 600 N/m".
    keys = Keys(namespace="test_status_probe")
    state = VFState(
        t_s=1.0, seq=0, mode="geometry", phase="active", fixture_version=1, beta_space=1.0,
        beta_time=1.0, k_desired_n_per_m=600.0, k_n_per_m=600.0, stiffness_held=False,
        motion_scale=1.0, tank_energy_j=0.01, tank_underflows=0, n_points=0,
    )  # fmt: skip
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        probe = StatusProbe(session, keys)
        try:
            session.put(keys.pvf.vf_state, encode(state))
            assert wait_until(lambda: "mode geometry" in probe.render("x", [], 1.0), TIMEOUT_S)
            probe.reset()
            assert "mode geometry" not in probe.render("x", [], 1.0)
        finally:
            probe.close()
