"""Pipeline latencies seen by one observer, with no clock shared between hosts.

Every stream of the system is stamped with the sample time of the simulator (or robot)
tick it was computed from: the MTM joint state of tick k, the master's torque for it, its
state report, the slave's set-point, the VF command. So the latency of a stream is the time
between the arrival of the reference sample (the MTM's measured_js) stamped t and the
arrival of that stream's sample stamped t, both measured on this observer's monotonic
clock. Streams that never share a stamp with the reference (pedals) show no latency.
"""

from __future__ import annotations

import json
from collections import OrderedDict, defaultdict, deque

import numpy as np
from rosbags.serde import SerdeError

from hal.crtk.types import TYPESTORE
from pvf.topics import TopicType

STAMP_RESOLUTION_NS = 1000  # JSON t_s [s] is a float: match stamps to the microsecond
_REF_CAPACITY = 20_000  # reference stamps kept (20 s at 1 kHz)
_SAMPLES_PER_KEY = 5000


def sample_stamp_ns(payload: bytes, tt: TopicType) -> int | None:
    """Sample time in [ns] of one message, rounded to :data:`STAMP_RESOLUTION_NS`, or
    ``None`` if the message has no stamp or does not parse."""
    try:
        if tt.encoding == "json":
            t_s = json.loads(payload).get("t_s")
            if not isinstance(t_s, (int, float)):
                return None
            stamp = round(float(t_s) * 1e9)
        else:
            header = getattr(TYPESTORE.deserialize_cdr(payload, tt.type_name), "header", None)
            if header is None:
                return None
            stamp = int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
    except (
        SerdeError,
        ValueError,
        TypeError,
        KeyError,
        IndexError,
        OverflowError,
        AttributeError,
        RecursionError,  # JSON nested beyond the parser's depth (review finding)
    ):
        return None
    return round(stamp / STAMP_RESOLUTION_NS) * STAMP_RESOLUTION_NS


class StampLatency:
    """Latency of each stream after the reference stream, by matching sample stamps.

    Args:
        reference_key: The stream every other one is timed against.
    """

    def __init__(self, reference_key: str) -> None:
        self.reference_key = reference_key
        self._ref: OrderedDict[int, int] = OrderedDict()  # stamp → arrival [ns]
        self._lat: dict[str, deque[float]] = defaultdict(lambda: deque(maxlen=_SAMPLES_PER_KEY))

    def add(self, key: str, stamp_ns: int, arrival_ns: int) -> None:
        """One sample of ``key`` stamped ``stamp_ns`` arrived at ``arrival_ns`` (monotonic)."""
        if key == self.reference_key:
            self._ref.setdefault(stamp_ns, arrival_ns)
            while len(self._ref) > _REF_CAPACITY:
                self._ref.popitem(last=False)
            return
        ref = self._ref.get(stamp_ns)
        if ref is not None:
            self._lat[key].append((arrival_ns - ref) * 1e-9)

    def clear(self) -> None:
        """Forget the latencies (keep the reference stamps: they may still be matched)."""
        self._lat.clear()

    def percentiles_s(self, key: str) -> tuple[float, float] | None:
        """(p50, p99) in [s] of ``key`` since the last :meth:`clear`, or ``None``."""
        samples = self._lat.get(key)
        if not samples:
            return None
        arr = np.fromiter(samples, dtype=np.float64)
        return float(np.percentile(arr, 50)), float(np.percentile(arr, 99))
