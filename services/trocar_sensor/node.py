"""Trocar sensor service: raw WrenchStamped in, filtered force and contact state out."""

from __future__ import annotations

import numpy as np

from hal.crtk.codec import WrenchData, decode_wrench
from pvf.messages import TareCommand, TrocarState, decode, encode, vec3
from pvf.node import Node, crtk_stamp_s, on_state_tick
from services.trocar_sensor.core import TrocarConfig, TrocarCore, TrocarOutput

SERVICE = "trocar_sensor"


class TrocarService:
    """The trocar sensor's loop body on an open node: :meth:`step` serves one sample.
    Tares at start (the first ``tare_samples`` samples). Its input is the simulator's
    raw wrench only, so it never waits for another stream (``wait_s`` is not used)."""

    NAME = SERVICE

    def __init__(
        self,
        node: Node,
        config: TrocarConfig | None = None,
        lockstep: bool = False,
        wait_s: float = 2.0,
    ) -> None:
        keys = node.keys
        self.node = node
        self.core = TrocarCore(config or TrocarConfig())
        self.core.tare()
        # FIFO: the filter and the contact debounce must see every sample, in order.
        self.raw = node.inbox(keys.trocar.measured_cf, decode_wrench, crtk_stamp_s, fifo=True)
        # Validated like every input: a payload that is not a TareCommand is rejected and
        # counted, never taken as one.
        self.tare = node.inbox(keys.pvf.trocar_tare, lambda b: decode(TareCommand, b))
        self.tares_refused = 0  # tare commands that came while the tool was in contact
        self.pub = node.control_publisher(keys.pvf.trocar_state, lockstep)
        self.last_t, self.seq = -1.0, 0

    def step(self, wait_s: float) -> bool:
        """Filter the next raw wrench, waiting up to ``wait_s`` [s] for one; return whether
        one was served."""
        w: WrenchData | None = self.raw.wait_newer(self.last_t, timeout_s=wait_s)
        if w is None:
            return False
        self.last_t = crtk_stamp_s(w)
        core = self.core
        if self.tare.poll() is not None:
            self.tare.value = None
            if not core.tare():
                self.tares_refused += 1
        t = w.stamp_ns * 1e-9
        out = core.update(t, np.asarray(w.force))
        if not on_state_tick(t):
            return True
        if out is None:
            # A rejected sample on a state tick still gets a state, saying "no contact":
            # the engine waits for this tick's state in lockstep.
            out = TrocarOutput(t, np.zeros(3), 0.0, False, False)
        msg = TrocarState(
            t_s=out.t_s,
            seq=self.seq,
            force_n=vec3(out.force_n),
            norm_n=out.norm_n,
            contact=out.contact,
            taring=out.taring,
            rejected=core.rejected + self.node.rejected_total(),
        )
        self.pub.put(encode(msg))
        self.seq += 1
        return True
