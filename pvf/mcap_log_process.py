"""An :class:`~pvf.mcap_log.McapLog` written by a child process, off the control thread's CPU.

For the in-process system (:mod:`pvf.experiments`): its services and simulator share one
interpreter, so every microsecond the recorder holds the GIL is taken from the 1 kHz loop.
Framing and indexing a message in MCAP costs more (~4 µs) than taking it from Zenoh; so
the recorder only drains its subscriber and hands each batch to this child, which writes
the file on another CPU. Batches cross a pipe pickled (the child is our own, started
here with ``python -m``, never a peer). The child finishes the file whatever happens, so
a parent that dies still leaves a readable log of what it sent.

    python -m pvf.mcap_log_process PATH NAMESPACE MTM PSM METADATA_JSON CPUS
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import subprocess
import sys
from pathlib import Path
from typing import IO, cast

from pvf.affinity import spare_cpus
from pvf.keys import Keys
from pvf.mcap_log import McapLog, Record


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
        )
        self._pipe = cast(IO[bytes], self._proc.stdin)
        self._finished = False

    def write(self, records: list[Record]) -> None:
        """Hand ``records`` to the child (blocks while it is a pipe's worth behind).

        Raises:
            McapLogError: the child has gone (its own report says why, if it made one).
        """
        if not records:
            return
        try:
            pickle.dump(records, self._pipe, protocol=pickle.HIGHEST_PROTOCOL)
            self._pipe.flush()
        except (BrokenPipeError, OSError) as e:
            self._finished = True
            reason = self._collect()
            raise McapLogError(f"the MCAP writer of {self.path} has gone: {reason}") from e
        self.sent += len(records)

    def finish(self) -> None:
        """Let the child finish the file, wait for it, and take its counts (idempotent).

        Raises:
            McapLogError: the child failed, or wrote fewer messages than it was sent.
        """
        if self._finished:
            return
        self._finished = True
        # The end marker (communicate closes the pipe). A child already gone: its report
        # or its exit status says why.
        with contextlib.suppress(BrokenPipeError, OSError):
            pickle.dump(None, self._pipe)
        error = self._collect()
        if error or self.count + self.unknown != self.sent:
            raise McapLogError(
                f"the MCAP writer of {self.path}: {error or 'lost messages'}; wrote "
                f"{self.count} and dropped {self.unknown} of the {self.sent} it was sent"
            )

    def _collect(self) -> str:
        """Wait for the child's end (killing it past the timeout), take its counts; the
        error it reported, or what its exit says."""
        try:
            out, _ = self._proc.communicate(timeout=self._timeout_s)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.communicate()
            return f"it did not finish within {self._timeout_s:g} s"
        try:
            reply = json.loads(out)
            self.count, self.unknown = int(reply["count"]), int(reply["unknown"])
            return str(reply["error"])
        except (ValueError, KeyError, TypeError):
            return f"it made no report (exit status {self._proc.returncode})"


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


def main(argv: list[str]) -> None:
    path, namespace, mtm, psm, metadata, cpus = argv
    if cpus and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {int(c) for c in cpus.split(",")})
    log: McapLog | None = None
    try:
        log = McapLog(Path(path), Keys(namespace, mtm, psm), json.loads(metadata))
        error = _serve(log, sys.stdin.buffer)
    except Exception as e:  # reported to the parent, which raises it
        error = f"{type(e).__name__}: {e}"
    count, unknown = (log.count, log.unknown) if log is not None else (0, 0)
    try:
        sys.stdout.write(json.dumps({"count": count, "unknown": unknown, "error": error}))
        sys.stdout.flush()
    except BrokenPipeError:  # the parent stopped listening: the file is all that is left
        pass


if __name__ == "__main__":
    main(sys.argv[1:])
