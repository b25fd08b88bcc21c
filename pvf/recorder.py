"""Record every message under a namespace into MCAP, readable by Foxglove and the mcap CLI.

The file itself is :class:`pvf.mcap_log.McapLog`. Here: the subscription, and a writer
thread that takes what arrived every ``flush_s`` and hands it to the log in one batch, so
a slow disk never stalls Zenoh and the writer wakes tens of times a second, not once per
message. Two ways in:

- a callback queues each sample with its arrival time, and the thread writes the file
  (``pvf record``: a process of its own);
- ``direct``, on a session shared with in-process publishers (the experiments): the
  samples wait in Zenoh's own ring buffer (no Python callback per sample), and the thread
  drains it and hands each batch to a child process that writes the file
  (:mod:`pvf.mcap_log_process`), so the system's interpreter only pays for the draining.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

import zenoh

from hal.lifecycle import Lifecycle
from pvf.keys import Keys
from pvf.mcap_log import McapLog, Record
from pvf.mcap_log_process import McapLogError, McapLogProcess
from pvf.topics import topic_types

# Direct recording: samples the ring holds between two drains (~25 MB at most): at the
# lockstep's pace, over 2 s of every stream; the writer drains it every flush_s.
RING_CAPACITY = 1 << 16


class McapRecorder(Lifecycle):
    """Subscribe to ``<ns>/**`` on an open session and write an MCAP file until closed;
    use it as a context manager (``connect`` opens the file, ``close`` finishes it).

    Attributes:
        count: Messages handed to the file.
        unknown: Messages on keys of no known type (not written).
        overflows: Direct: drains that found the ring full (samples may be lost).
        error: Why the log is incomplete (its writer failed), or "".
    """

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        path: Path,
        metadata: dict[str, str] | None = None,
        *,
        direct: bool = False,
        flush_s: float = 0.05,
        join_timeout_s: float = 60.0,
    ):
        """``direct``: for a session shared with in-process publishers (see the module);
        the samples' log time is then when the writer took them (their own stamps carry
        the system's clock). Otherwise a callback queues each sample with its arrival
        time. ``flush_s``: the writer's period, in [s]; ``join_timeout_s``: how long
        :meth:`close` waits for its last write, in [s]."""
        self.path = Path(path)
        self.keys = keys
        self.count = 0
        self.unknown = 0
        self.overflows = 0
        self.error = ""
        self._known = frozenset(topic_types(keys))
        self._session = session
        self._metadata = metadata
        self._direct = direct
        self._flush_s = flush_s
        self._join_timeout_s = join_timeout_s
        # append/popleft: thread-safe. Unbounded, so that nothing is dropped.
        self._queue: deque[Record] = deque()
        self._stop = threading.Event()
        self._log: McapLog | McapLogProcess | None = None

    def connect(self) -> None:
        """Open the file, start the writer thread, subscribe to ``<ns>/**``."""
        keys = self.keys
        selector = f"{keys.namespace}/**" if keys.namespace else "**"
        if self._direct:
            self._log = McapLogProcess(self.path, keys, self._metadata)
            ring: zenoh.handlers.RingChannel[zenoh.Sample] = zenoh.handlers.RingChannel(
                RING_CAPACITY
            )
            self._ring = self._session.declare_subscriber(selector, ring)
            self._sub: zenoh.Subscriber[Any] = self._ring
        else:
            self._log = McapLog(self.path, keys, self._metadata)
            self._sub = self._session.declare_subscriber(selector, self._on_sample)
        self._thread = threading.Thread(target=self._drain, name="pvf-recorder", daemon=True)
        self._thread.start()

    def _on_sample(self, sample: zenoh.Sample) -> None:
        if self.error:  # the writer has stopped: do not grow the queue for nobody
            return
        self._queue.append((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))

    def _drain(self) -> None:
        try:
            while not self._stop.wait(self._flush_s):
                self._write_arrived()
            self._write_arrived()
        except McapLogError as e:
            self.error = str(e)
        except Exception as e:  # e.g. the disk is full: the log ends here, and says so
            self.error = f"the recorder of {self.path} stopped: {type(e).__name__}: {e}"

    def _write_arrived(self) -> None:
        records = self._ring_records() if self._direct else self._queued()
        known = [r for r in records if r[0] in self._known]
        self.unknown += len(records) - len(known)
        if self._log is not None and known:
            self._log.write(known)
            self.count += len(known)

    def _queued(self) -> list[Record]:
        """What the callback queued, oldest first."""
        queue, out = self._queue, []
        while queue:
            out.append(queue.popleft())
        return out

    def _ring_records(self) -> list[Record]:
        """What the ring holds, stamped now (direct recording); a full ring is counted."""
        t_ns, ring, out = time.time_ns(), self._ring, []
        while (sample := ring.try_recv()) is not None:
            out.append((str(sample.key_expr), sample.payload.to_bytes(), t_ns))
        if len(out) >= RING_CAPACITY:
            self.overflows += 1
        return out

    def close(self) -> None:
        """Stop subscribing, write what arrived, finish the file (idempotent).

        Raises:
            McapLogError: the log's writer failed (also kept in :attr:`error`).
        """
        log = self._log
        if log is None:
            return
        if self._direct:  # the last drain reads the ring: still subscribed
            self._stop.set()
            self._join(log)
            self._sub.undeclare()
        else:
            self._sub.undeclare()
            self._stop.set()
            self._join(log)
        self._log = None
        try:
            if not self._thread.is_alive():  # else the thread still owns the file
                log.finish()
        except (McapLogError, OSError) as e:
            self.error = self.error or str(e)
        if self.error:
            raise McapLogError(self.error)

    def _join(self, log: McapLog | McapLogProcess) -> None:
        """Wait for the writer thread's last drain; one blocked on a writer process that
        stopped reading is freed by killing that process (the log then fails)."""
        self._thread.join(self._join_timeout_s)
        if self._thread.is_alive() and isinstance(log, McapLogProcess):
            log.abort()
            self._thread.join(self._join_timeout_s)
        if self._thread.is_alive():
            self.error = self.error or f"the recorder of {self.path} did not stop writing"
