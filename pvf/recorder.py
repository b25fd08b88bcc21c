"""Record every message under a namespace into MCAP, readable by Foxglove and the mcap CLI.

CRTK topics are written as their CDR bytes unchanged with ``ros2msg`` schemas from the
rosbags type store; the project's own topics as JSON with their JSON Schemas. The Zenoh
callback only appends to a queue; a writer thread owns the file and empties the queue in
batches (every ``flush_s``), so a slow disk never stalls Zenoh and the writer wakes tens
of times a second, not once per message.
"""

from __future__ import annotations

import json
import threading
import time
from collections import deque
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO

import zenoh
from mcap.writer import Writer

from hal.crtk.types import TYPESTORE
from hal.lifecycle import Lifecycle
from pvf.keys import Keys
from pvf.topics import TopicType, topic_types

# Direct recording: samples the ring holds between two drains (~25 MB at most): at the
# lockstep's pace, over 2 s of every stream; the writer drains it every flush_s.
RING_CAPACITY = 1 << 16


class McapRecorder(Lifecycle):
    """Subscribe to ``<ns>/**`` on an open session and write an MCAP file until closed;
    use it as a context manager (``connect`` opens the file, ``close`` finishes it)."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        path: Path,
        metadata: dict[str, str] | None = None,
        *,
        direct: bool = False,
        flush_s: float = 0.05,
    ):
        """``direct``: for a session shared with in-process publishers: the samples go to
        Zenoh's own ring buffer (no Python callback per sample) and the writer drains it
        every ``flush_s`` [s]; their log time is then when the writer took them (their
        own stamps carry the system's clock). Otherwise a callback queues each sample
        with its arrival time."""
        self.path = Path(path)
        self.keys = keys
        self.types = topic_types(keys)
        self.count = 0
        self.unknown = 0
        self._session = session
        self._metadata = metadata
        self._direct = direct
        self._flush_s = flush_s
        # append/popleft: thread-safe. Unbounded, so that nothing is dropped: a writer
        # that could not keep up would grow memory (it writes ~4 µs per message, several
        # times the rate of the lockstep system).
        self._queue: deque[tuple[str, bytes, int]] = deque()
        self._stop = threading.Event()
        self.overflows = 0  # direct: drains that found the ring full (samples may be lost)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._file: BinaryIO | None = None

    def connect(self) -> None:
        """Open the file, start the writer thread, subscribe to ``<ns>/**``."""
        self._file = self.path.open("wb")
        self._writer = Writer(self._file)
        self._writer.start(profile="ros2", library="passive-vf")
        if self._metadata:
            self._writer.add_metadata("passive-vf", self._metadata)
        keys = self.keys
        selector = f"{keys.namespace}/**" if keys.namespace else "**"
        if self._direct:
            ring: zenoh.handlers.RingChannel[zenoh.Sample] = zenoh.handlers.RingChannel(
                RING_CAPACITY
            )
            self._ring = self._session.declare_subscriber(selector, ring)
            self._sub: zenoh.Subscriber[Any] = self._ring
        else:
            self._sub = self._session.declare_subscriber(selector, self._on_sample)
        self._thread = threading.Thread(target=self._drain, name="pvf-recorder", daemon=True)
        self._thread.start()

    def _on_sample(self, sample: zenoh.Sample) -> None:
        self._queue.append((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))

    def _drain(self) -> None:
        while not self._stop.wait(self._flush_s):
            self._write_queued()
        self._write_queued()

    def _write_queued(self) -> None:
        for key, payload, t_ns in self._ring_samples() if self._direct else self._queued():
            channel = self._channel(key)
            if channel is None:
                self.unknown += 1
                continue
            self._writer.add_message(channel, log_time=t_ns, data=payload, publish_time=t_ns)
            self.count += 1

    def _queued(self) -> Iterator[tuple[str, bytes, int]]:
        """What the callback queued, oldest first."""
        queue = self._queue
        while queue:
            yield queue.popleft()

    def _ring_samples(self) -> Iterator[tuple[str, bytes, int]]:
        """What the ring holds, stamped now (direct recording); a full ring is counted."""
        t_ns, taken, ring = time.time_ns(), 0, self._ring
        while (sample := ring.try_recv()) is not None:
            taken += 1
            yield str(sample.key_expr), sample.payload.to_bytes(), t_ns
        if taken >= RING_CAPACITY:
            self.overflows += 1

    def _channel(self, key: str) -> int | None:
        if key in self._channels:
            return self._channels[key]
        tt = self.types.get(key)
        if tt is None:
            return None
        sid = self._schema(tt)
        cid = self._writer.register_channel(
            topic="/" + key, message_encoding=tt.encoding, schema_id=sid
        )
        self._channels[key] = cid
        return cid

    def _schema(self, tt: TopicType) -> int:
        if tt.type_name in self._schemas:
            return self._schemas[tt.type_name]
        if tt.encoding == "cdr":
            text, _ = TYPESTORE.generate_msgdef(tt.type_name, ros_version=2)
            sid = self._writer.register_schema(tt.type_name, "ros2msg", text.encode())
        else:
            schema = {} if tt.model is None else tt.model.model_json_schema()
            sid = self._writer.register_schema(
                tt.type_name, "jsonschema", json.dumps(schema).encode()
            )
        self._schemas[tt.type_name] = sid
        return sid

    def close(self) -> None:
        """Stop subscribing, write what is queued, finish the file (idempotent)."""
        if self._file is None or self._file.closed:
            return
        if self._direct:  # the last drain reads the ring: still subscribed
            self._stop.set()
            self._thread.join()
            self._sub.undeclare()
        else:
            self._sub.undeclare()
            self._stop.set()
            self._thread.join()
        self._writer.finish()
        self._file.close()
