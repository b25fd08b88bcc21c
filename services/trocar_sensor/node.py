"""Trocar sensor service: raw WrenchStamped in, filtered force and contact state out."""

from __future__ import annotations

import threading

import numpy as np
import zenoh

from hal.crtk.codec import WrenchData, decode_wrench
from pvf.keys import Keys
from pvf.messages import TrocarState, encode, vec3
from pvf.node import Node, crtk_stamp_s, on_state_tick
from pvf.zenoh_session import ZenohSettings
from services.trocar_sensor.core import TrocarConfig, TrocarCore, TrocarOutput

SERVICE = "trocar_sensor"


def run_trocar(
    settings: ZenohSettings,
    keys: Keys,
    stop: threading.Event,
    config: TrocarConfig | None = None,
    lockstep: bool = False,
    ready: threading.Event | None = None,
    session: zenoh.Session | None = None,
) -> None:
    """Serve until ``stop`` is set (on ``session`` if given, else on its own session).
    Tares at start (the first ``tare_samples`` samples)."""
    core = TrocarCore(config or TrocarConfig())
    core.tare()
    with Node(SERVICE, settings, keys, session=session) as node:
        # FIFO: the filter and the contact debounce must see every sample, in order.
        raw = node.inbox(keys.trocar.measured_cf, decode_wrench, crtk_stamp_s, fifo=True)
        tare = node.inbox(keys.pvf.trocar_tare, lambda b: b)
        pub = node.control_publisher(keys.pvf.trocar_state, lockstep)
        last_t = -1.0
        seq = 0
        node.announce()
        if ready is not None:
            ready.set()
        while not stop.is_set():
            w: WrenchData | None = raw.wait_newer(last_t, timeout_s=0.1)
            if w is None:
                continue
            last_t = crtk_stamp_s(w)
            if tare.poll() is not None:
                tare.value = None
                core.tare()
            t = w.stamp_ns * 1e-9
            out = core.update(t, np.asarray(w.force))
            if not on_state_tick(t):
                continue
            if out is None:
                # A rejected sample on a state tick still gets a state, saying "no
                # contact": the engine waits for this tick's state in lockstep.
                out = TrocarOutput(t, np.zeros(3), 0.0, False, False)
            msg = TrocarState(
                t_s=out.t_s,
                seq=seq,
                force_n=vec3(out.force_n),
                norm_n=out.norm_n,
                contact=out.contact,
                taring=out.taring,
                rejected=core.rejected + node.rejected_total(),
            )
            pub.put(encode(msg))
            seq += 1
