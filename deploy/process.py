"""One child process in its own process group, so that stopping it stops everything it
started, and it never outlives the supervisor.

- ``start_new_session``: the child leads a new session and group; Ctrl-C in the terminal
  reaches the supervisor only, which then stops the children in order.
- A child that exits is reaped only after its group got SIGKILL (:func:`reap`): until
  then it is a zombie holding its pid, which is the group's id, so the signal cannot hit
  an unrelated process that reused the id.
- Linux ``PR_SET_PDEATHSIG``: if the supervisor itself is killed (SIGKILL, OOM), the
  kernel sends SIGTERM to each child. It is tied to the *thread* that forked, so children
  are always spawned from the supervisor's main loop.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
from collections.abc import Callable, Mapping, Sequence

_PR_SET_PDEATHSIG = 1


def _death_signal_hook() -> Callable[[], None] | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl  # resolved now, not in the child
    except (OSError, AttributeError):
        return None
    parent = os.getpid()

    def hook() -> None:  # runs in the child between fork and exec: keep it minimal
        prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        if os.getppid() != parent:  # the parent died before prctl took effect
            os.kill(os.getpid(), signal.SIGTERM)

    return hook


def spawn(argv: Sequence[str], env: Mapping[str, str]) -> subprocess.Popen[bytes]:
    """Start ``argv`` in a new process group, stdout and stderr piped, stdin closed.

    Raises:
        OSError: if the executable cannot be started (not found, not executable).
    """
    return subprocess.Popen(
        list(argv),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=dict(env),
        start_new_session=True,
        preexec_fn=_death_signal_hook(),  # see the module docstring
    )


def has_exited(popen: subprocess.Popen[bytes]) -> bool:
    """Whether the child has exited, *without* reaping it: while it is a zombie its pid,
    which is also its process group's id, cannot be reused, so the group can still be
    signalled safely (:func:`reap`)."""
    if popen.returncode is not None:
        return True
    try:
        info = os.waitid(os.P_PID, popen.pid, os.WEXITED | os.WNOHANG | os.WNOWAIT)
    except ChildProcessError:  # reaped by someone else already
        return True
    return info is not None and info.si_pid != 0


def reap(popen: subprocess.Popen[bytes]) -> int:
    """Kill whatever is left in the child's process group, then reap the child (waiting
    for it if it has not exited yet); returns its exit code (-N: killed by signal N)."""
    if popen.returncode is None:
        signal_group(popen.pid, signal.SIGKILL)  # only leftovers: the leader is ours still
    return popen.wait()


def signal_group(pgid: int, signum: int) -> bool:
    """Send ``signum`` to process group ``pgid``; False if the group no longer exists."""
    try:
        os.killpg(pgid, signum)
    except ProcessLookupError:
        return False
    except PermissionError:  # a reused id we do not own: not ours to signal
        return False
    return True


def describe_exit(code: int) -> str:
    """``exit code 2`` or ``killed by SIGKILL`` (Popen gives -N for signal N)."""
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def shell_code(code: int) -> int:
    """The exit status a shell would report: ``128 + N`` for a child killed by signal N."""
    return 128 - code if code < 0 else code
