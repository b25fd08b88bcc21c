"""What ``pvf status`` samples and prints."""

from __future__ import annotations

import threading
import time
from collections import defaultdict

import zenoh

from pvf.keys import Keys
from pvf.messages import MasterState, MessageError, SlaveState, TrocarState, VFState, decode
from pvf.stamp_latency import StampLatency, sample_stamp_ns
from pvf.topics import topic_types


class StatusProbe:
    """Counts messages per key, times each stream after the MTM joint state with the same
    sample stamp (see :mod:`pvf.stamp_latency`), and keeps each service's newest state."""

    def __init__(self, session: zenoh.Session, keys: Keys):
        self.keys = keys
        self._lock = threading.Lock()
        self._counts: dict[str, int] = defaultdict(int)
        # The newest state of each service in the window, by its key.
        self._states: dict[str, bytes] = {}
        p = keys.pvf
        self._state_keys = frozenset((p.master_state, p.slave_state, p.vf_state, p.trocar_state))
        self._types = topic_types(keys)
        self._latency = StampLatency(keys.mtm.measured_js)
        selector = f"{keys.namespace}/**" if keys.namespace else "**"
        self._sub = session.declare_subscriber(selector, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        arrival_ns = time.monotonic_ns()
        key = str(sample.key_expr)
        tt = self._types.get(key)
        payload = sample.payload.to_bytes()
        stamp = None if tt is None else sample_stamp_ns(payload, tt)
        with self._lock:
            self._counts[key] += 1
            if stamp is not None:
                self._latency.add(key, stamp, arrival_ns)
            if key in self._state_keys:
                self._states[key] = payload

    def reset(self) -> None:
        """Start a new window: counts, latencies and the states shown are of it only (a
        state kept from an earlier window showed services that had gone as running)."""
        with self._lock:
            self._counts.clear()
            self._latency.clear()
            self._states.clear()

    def close(self) -> None:
        self._sub.undeclare()

    def render(self, endpoint: str, alive: list[str], window_s: float) -> str:
        """A plain-text snapshot of the last window."""
        with self._lock:
            counts = dict(self._counts)
            states = dict(self._states)
            lat = {k: self._latency.percentiles_s(k) for k in counts}
        lines = [
            f"passive-vf at {endpoint}: services alive: {', '.join(alive) or 'none'}",
            f"  {'stream':<34} {'rate':>8}    latency after {self.keys.mtm.measured_js} "
            "(same stamp), p50 / p99",
        ]
        for key in sorted(counts):
            pq = lat[key]
            tail = "" if pq is None else f"    {pq[0] * 1e3:7.2f} / {pq[1] * 1e3:7.2f} ms"
            lines.append(f"  {key:<34} {counts[key] / window_s:6.1f} Hz{tail}")
        expected = [self.keys.mtm.measured_js, self.keys.pvf.master_state, self.keys.pvf.vf_command]
        stale = [k for k in expected if counts.get(k, 0) == 0]
        lines.append(f"  stale streams: {', '.join(stale) or 'none'}")
        p = self.keys.pvf
        vf_raw, trocar_raw = states.get(p.vf_state), states.get(p.trocar_state)
        if vf_raw is not None:
            try:
                s = decode(VFState, vf_raw)
                lines.append(
                    f"  mode {s.mode}, phase {s.phase}, k {s.k_n_per_m:.0f} N/m "
                    f"(desired {s.k_desired_n_per_m:.0f}), tank {s.tank_energy_j * 1e3:.2f} mJ, "
                    f"held {s.stiffness_held}, points {s.n_points}"
                    + (f", error: {s.last_error}" if s.last_error else "")
                )
            except MessageError as exc:
                lines.append(f"  VF state unreadable: {exc}")
        if p.master_state in states:
            lines.append(_master_line(states[p.master_state]))
        if p.slave_state in states:
            lines.append(_slave_line(states[p.slave_state]))
        if trocar_raw is not None:
            lines.append(_trocar_line(trocar_raw))
        services = (
            ("master", MasterState, p.master_state),
            ("slave", SlaveState, p.slave_state),
            ("vf", VFState, p.vf_state),
        )
        inputs = [(name, model, states[key]) for name, model, key in services if key in states]
        if inputs:
            lines.append(_inputs_line(inputs))
        return "\n".join(lines)


def _master_line(raw: bytes) -> str:
    """The fixture the master renders, and whether the MTM takes its commands."""
    try:
        s = decode(MasterState, raw)
    except MessageError as exc:
        return f"  master state unreadable: {exc}"
    arm = "MTM ready" if s.arm_ready else "MTM not ready (operating state): not commanded"
    fresh = "fresh" if s.command_fresh else "stale or none"
    return f"  master: {arm}, k {s.stiffness_n_per_m:.0f} N/m, fixture command {fresh}"


def _slave_line(raw: bytes) -> str:
    """The teleoperation's state, and whether the PSM takes the slave's commands."""
    try:
        s = decode(SlaveState, raw)
    except MessageError as exc:
        return f"  slave state unreadable: {exc}"
    arm = "PSM ready" if s.arm_ready else "PSM not ready (operating state): not commanded"
    return f"  slave: teleop {s.teleop_state}, {arm}"


def _trocar_line(raw: bytes) -> str:
    """The trocar sensor's contact, force and what it rejected, on one line."""
    try:
        s = decode(TrocarState, raw)
    except MessageError as exc:
        return f"  trocar state unreadable: {exc}"
    age_ms = 0.0 if s.sample_t_s is None else (s.t_s - s.sample_t_s) * 1e3
    return (
        f"  trocar: contact {s.contact}, |f| {s.norm_n:.2f} N"
        + (", taring" if s.taring else "")
        + (", untared (no contact until `pvf tare`)" if s.untared else "")
        + (f", values {age_ms:.0f} ms old" if age_ms != 0.0 else "")  # < 0: another clock
        + f", rejected {s.rejected}"
        + (f" ({s.wrong_frame} in a wrong frame)" if s.wrong_frame else "")
        + (f", {s.inputs_dropped} dropped unread" if s.inputs_dropped else "")
        + (f", {s.future_stamps} stamped ahead" if s.future_stamps else "")
        + (f", last: {s.last_error}" if s.last_error else "")
    )


def _inputs_line(
    states: list[tuple[str, type[MasterState] | type[SlaveState] | type[VFState], bytes]],
) -> str:
    """What each service's inboxes rejected and dropped, and the newest reason, one line;
    ``states``: (service, its state's model, the payload)."""
    parts, reasons = [], []
    for service, model, raw in states:
        try:
            s = decode(model, raw)
        except MessageError as exc:
            parts.append(f"{service} unreadable ({exc})")
            continue
        parts.append(
            f"{service} {s.inputs_rejected}"
            + (f" (+{s.inputs_dropped} dropped)" if s.inputs_dropped else "")
        )
        if s.inputs_last_error:
            reasons.append(f"{service}: {s.inputs_last_error}")
    last = f"; last: {' | '.join(reasons)}" if reasons else ""
    return f"  inputs rejected: {', '.join(parts)}{last}"
