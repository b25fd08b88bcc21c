"""An :class:`~pvf.mcap_log.McapLog` written by a child process, off the control thread's CPU.

For the in-process system (:mod:`pvf.experiments`): its services and simulator share one
interpreter, so every microsecond the recorder holds the GIL is taken from the 1 kHz loop.
Framing and indexing a message in MCAP costs more (~4 µs) than taking it from Zenoh; so
the recorder only drains its subscriber and hands each batch to this child, which writes
the file on another CPU, under the normal scheduler. Batches cross a pipe pickled (the
child is our own, started here with ``python -m``, never a peer).

The child runs in a session of its own, so a Ctrl-C or a signal to the parent's process
group does not reach it: the parent finishes the log as it unwinds. If the parent dies,
the child reads the end of its pipe and finishes the file with what it was sent. A child
that is killed, fails, or stops keeping up fails the log (:class:`McapLogError`) with
the last line it wrote to stderr.

    python -m pvf.mcap_log_process PATH NAMESPACE MTM PSM METADATA_JSON CPUS
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import select
import subprocess
import sys
from pathlib import Path
from typing import IO, cast

from pvf.affinity import spare_cpus
from pvf.keys import Keys
from pvf.mcap_log import McapLog, Record

REPORT_PREFIX = "pvf-mcap-log-report "  # the report is the stdout line that starts so
READY_LINE = b"pvf-mcap-log-ready\n"  # the child's first line, once its file is open


class McapLogError(RuntimeError):
    """The child writing the log failed; some messages may be missing from it."""


class McapLogProcess:
    """The writing end of a log at ``path`` written by a child process.

    Attributes:
        count: Messages the child wrote (known after :meth:`finish`).
        unknown: Messages it dropped for an unknown key (after :meth:`finish`).
        sent: Messages handed to the child so far.
    """

    def __init__(
        self,
        path: Path,
        keys: Keys,
        metadata: dict[str, str] | None = None,
        finish_timeout_s: float = 120.0,
    ):
        self.path = Path(path)
        self.count = self.unknown = self.sent = 0
        self._timeout_s = finish_timeout_s
        cpus = ",".join(str(c) for c in sorted(spare_cpus()))
        args = (str(self.path), keys.namespace, keys.mtm_name, keys.psm_name)
        self._proc = subprocess.Popen(
            [sys.executable, "-m", __name__, *args, json.dumps(metadata or {}), cpus],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            start_new_session=True,
        )
        self._pipe = cast(IO[bytes], self._proc.stdin)
        self._finished = False
        self._await_ready(finish_timeout_s)

    def _await_ready(self, timeout_s: float) -> None:
        """Wait until the child has its file open: a child still importing (a fresh
        clone compiles its modules first) left the recorder's drain blocked on a full
        pipe, and Zenoh's ring of samples behind it overflowed (seen in CI: "the
        recorder's queue filled 1 times"). Read byte by byte from the descriptor, so
        that nothing of the final report is buffered away from :meth:`_collect`.

        Raises:
            McapLogError: the child failed before it was ready, or took over ``timeout_s``.
        """
        fd, line = cast(IO[bytes], self._proc.stdout).fileno(), b""
        while not line.endswith(b"\n"):
            readable, _, _ = select.select([fd], [], [], timeout_s)
            chunk = os.read(fd, 1) if readable else b""
            if not chunk:
                break
            line += chunk
        if line != READY_LINE:
            self._finished = True
            if not readable:
                self.abort()
            reason = self._collect()
            raise McapLogError(f"the MCAP writer of {self.path} did not start: {reason}")

    def write(self, records: list[Record]) -> None:
        """Hand ``records`` to the child (blocks while it is a pipe's worth behind; see
        :meth:`abort`).

        Raises:
            McapLogError: the child has gone (its own report says why, if it made one).
        """
        if not records:
            return
        try:
            pickle.dump(records, self._pipe, protocol=pickle.HIGHEST_PROTOCOL)
            self._pipe.flush()
        except (BrokenPipeError, OSError, ValueError) as e:  # ValueError: pipe closed here
            self._finished = True
            reason = self._collect()
            raise McapLogError(f"the MCAP writer of {self.path} has gone: {reason}") from e
        self.sent += len(records)

    def abort(self) -> None:
        """Kill the child (one that stopped keeping up): a :meth:`write` blocked on it
        then fails, and :meth:`finish` reports the log as incomplete."""
        with contextlib.suppress(ProcessLookupError):
            self._proc.kill()

    def finish(self) -> None:
        """Let the child finish the file, wait for it, and take its counts (idempotent).

        Raises:
            McapLogError: the child failed, or wrote fewer messages than it was sent.
        """
        if self._finished:
            return
        self._finished = True
        # The end marker (communicate then closes the pipe), if the pipe takes it at once:
        # a few bytes fit whenever it has room; a child with a full pipe is not reading.
        with contextlib.suppress(BrokenPipeError, OSError, ValueError):
            _, writable, _ = select.select([], [self._pipe], [], self._timeout_s)
            if not writable:
                self.abort()
            else:
                pickle.dump(None, self._pipe)
                self._pipe.flush()
        error = self._collect()
        if error or self.count + self.unknown != self.sent:
            raise McapLogError(
                f"the MCAP writer of {self.path}: {error or 'lost messages'}; wrote "
                f"{self.count} and dropped {self.unknown} of the {self.sent} it was sent"
            )

    def _collect(self) -> str:
        """Wait for the child's end (killing it past the timeout), take its counts; the
        error it reported, or what its exit and its stderr say."""
        try:
            out, err = self._proc.communicate(timeout=self._timeout_s)
        except subprocess.TimeoutExpired:
            self.abort()
            self._proc.communicate()
            return f"it did not finish within {self._timeout_s:g} s"
        for line in reversed(out.decode(errors="replace").splitlines()):
            if line.startswith(REPORT_PREFIX):
                reply = json.loads(line[len(REPORT_PREFIX) :])
                self.count, self.unknown = int(reply["count"]), int(reply["unknown"])
                return str(reply["error"])
        lines = err.decode(errors="replace").strip().splitlines()
        said = f": {lines[-1]}" if lines else ""
        return f"it made no report (exit status {self._proc.returncode}){said}"


def _serve(log: McapLog, pipe: IO[bytes]) -> str:
    """Write every batch from ``pipe`` until the end marker or the pipe's end; the error."""
    try:
        while (records := pickle.load(pipe)) is not None:
            log.write(records)
        return ""
    except EOFError:
        return "the recorder went away before the end of the log"
    finally:
        log.finish()


def _leave_the_control_cpus(cpus: str) -> None:
    """Normal scheduling on the CPUs given (those the recorder's process does not use);
    where that is not allowed (a cpuset, no real-time policy), as inherited."""
    with contextlib.suppress(AttributeError, OSError):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    if cpus:
        with contextlib.suppress(AttributeError, OSError):
            os.sched_setaffinity(0, {int(c) for c in cpus.split(",")})


def main(argv: list[str]) -> None:
    path, namespace, mtm, psm, metadata, cpus = argv
    log: McapLog | None = None
    try:
        _leave_the_control_cpus(cpus)
        log = McapLog(Path(path), Keys(namespace, mtm, psm), json.loads(metadata))
        sys.stdout.buffer.write(READY_LINE)
        sys.stdout.flush()
        error = _serve(log, sys.stdin.buffer)
    except BaseException as e:  # reported to the parent, which raises it
        error = f"{type(e).__name__}: {e}"
    count, unknown = (log.count, log.unknown) if log is not None else (0, 0)
    report = json.dumps({"count": count, "unknown": unknown, "error": error})
    with contextlib.suppress(BrokenPipeError):  # a parent gone: the file is what is left
        sys.stdout.write(f"\n{REPORT_PREFIX}{report}\n")
        sys.stdout.flush()


if __name__ == "__main__":
    main(sys.argv[1:])
