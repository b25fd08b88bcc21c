"""The interruption a stop signal raises, so that library code unwinds as for Ctrl-C."""

from __future__ import annotations


class Terminated(KeyboardInterrupt):
    """Stopped by a signal other than Ctrl-C (SIGTERM, SIGHUP), raised where the stop
    must unwind like Ctrl-C does; the exit code is then 128 + the signal's number, as a
    shell reports a process that signal ended (143 for SIGTERM)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum
