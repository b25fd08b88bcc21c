"""Trocar sensor service: raw WrenchStamped in, filtered force and contact state out."""

from __future__ import annotations

import math

import numpy as np

from hal.crtk.codec import WrenchData, decode_wrench
from pvf.messages import MAX_ERROR_CHARS, TareCommand, TrocarState, decode, encode, vec3
from pvf.node import Node, crtk_stamp_s
from pvf.state_pacer import StatePacer
from services.trocar_sensor.config import TrocarConfig
from services.trocar_sensor.core import TrocarCore, TrocarOutput

SERVICE = "trocar_sensor"


class TrocarService:
    """The trocar sensor's loop body on an open node: :meth:`step` serves one sample.
    Tares at start (the first ``tare_samples`` steady samples), unless it replaces one that
    ran (``TrocarConfig.restarted``: then no contact until a commanded tare). Its input is the
    simulator's raw wrench only, so it never waits for another stream (``wait_s`` is not
    used)."""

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
        if not self.core.config.restarted:  # (restarted: the tool may be in tissue)
            self.core.tare()
        # FIFO: the filter and the contact debounce must see every sample, in order.
        self.raw = node.inbox(keys.trocar.measured_cf, decode_wrench, crtk_stamp_s, fifo=True)
        # Validated like every input: a payload that is not a TareCommand is rejected and
        # counted, never taken as one.
        self.tare = node.inbox(keys.pvf.trocar_tare, lambda b: decode(TareCommand, b))
        self.pub = node.control_publisher(keys.pvf.trocar_state, lockstep)
        self.pacer = StatePacer(lockstep)
        self.last_t, self.seq = -1.0, 0
        self._served: WrenchData | None = None
        self.last_error = ""  # the newest rejection's reason
        self._inbox_rejected = 0  # rejections by the inboxes named so far
        self._t_first = math.nan  # stamp of the first sample served [s]
        self._accepted: TrocarOutput | None = None  # the core's last output

    def step(self, wait_s: float) -> bool:
        """Filter the next raw wrench, waiting up to ``wait_s`` [s] for one; return whether
        one was served."""
        # Every sample in order, whatever its stamp: the core decides what an old or a
        # jumped stamp means (an inbox keyed on "newer than the last" would silently drop
        # every sample after one stamped in the future, or after a clock reset).
        served = self._served
        w: WrenchData | None = self.raw.wait(lambda v: v is not served, timeout_s=wait_s)
        if w is None:
            return False
        self._served = w
        self.last_t = t = crtk_stamp_s(w)
        if math.isnan(self._t_first):
            self._t_first = t
        core = self.core
        if self.tare.poll() is not None:
            self.tare.value = None
            core.tare()
        out = core.update(t, np.asarray(w.force), w.frame_id)
        if out is None:
            self.last_error = core.last_error[:MAX_ERROR_CHARS]
        self._note_inbox_rejections()
        if out is not None:
            self._accepted = out
        if not self.pacer.due(t):
            return True
        # A rejected sample on a state tick (the engine waits for this tick's state in
        # lockstep) carries the core's last output with that output's own time: the
        # engine's watchdog ages it, so one bad sample holds the contact state and a run
        # of them ends it, instead of a fresh "no contact" that reads as a lift-off.
        held = self._accepted
        if held is None:
            # Nothing accepted yet (every sample rejected, e.g. all in a wrong frame):
            # "no force" as of the first sample, which the engine's watchdog ages, not
            # a fresh "no contact" for as long as the rejections last.
            held = TrocarOutput(self._t_first, np.zeros(3), 0.0, False, core.taring)
        msg = TrocarState(
            t_s=t,
            seq=self.seq,
            sample_t_s=held.t_s,
            force_n=vec3(held.force_n),
            norm_n=held.norm_n,
            contact=held.contact,
            taring=held.taring,
            untared=core.untared,
            rejected=core.rejected + self._inbox_rejected,
            tares_taken=core.tares_taken,
            tares_refused=core.tares_refused,
            tares_aborted=core.tares_aborted,
            clock_restarts=core.clock_restarts,
            future_stamps=core.future_stamps,
            wrong_frame=core.wrong_frame,
            last_error=self.last_error,
            inputs_dropped=self.raw.dropped,
        )
        self.pub.put(encode(msg))
        self.seq += 1
        return True

    def _note_inbox_rejections(self) -> None:
        """Name the newest payload an inbox rejected (a raw wrench or a tare command that
        did not parse) as the last error, once per new rejection."""
        n = self.raw.rejected + self.tare.rejected
        if n != self._inbox_rejected:  # (the 1 kHz case: nothing new)
            self._inbox_rejected = n
            self.last_error = self.node.input_health().last_error
