"""SCHED_FIFO for a service process (``--rt-priority``): range, effect, and refusal.

The effect is checked in a child process, so this test process keeps its own scheduling.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from pvf.cli.main import app
from pvf.realtime import RealtimeError, set_realtime_priority

CHILD = """
import os, threading
from pvf.realtime import RealtimeError, set_realtime_priority
try:
    set_realtime_priority(7)
except RealtimeError as e:
    print("refused:", e)
else:
    seen = []
    t = threading.Thread(target=lambda: seen.append(os.sched_getscheduler(0)))
    t.start(); t.join()
    print("policy", os.sched_getscheduler(0) == os.SCHED_FIFO, seen[0] == os.SCHED_FIFO,
          os.sched_getparam(0).sched_priority)
"""


@pytest.mark.parametrize("priority", [0, 100, -5])
def test_a_priority_out_of_range_is_refused_with_the_range(priority: int) -> None:
    with pytest.raises(RealtimeError, match="valid: 1 to 99"):
        set_realtime_priority(priority)


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="POSIX scheduling API")
def test_the_priority_applies_to_the_process_and_the_threads_it_starts_later() -> None:
    out = subprocess.run(
        [sys.executable, "-c", CHILD], capture_output=True, text=True, timeout=60, check=True
    ).stdout.strip()
    if out.startswith("refused:"):  # not root, no rtprio limit: the message says what to do
        assert "CAP_SYS_NICE" in out and "ulimit -r" in out
    else:
        assert out == "policy True True 7"


def test_the_cli_refuses_an_out_of_range_priority_without_starting() -> None:
    res = CliRunner().invoke(app, ["master", "--rt-priority", "100"])
    assert res.exit_code != 0
    assert "--rt-priority" in res.output and "99" in res.output
    assert "Traceback" not in res.output


def test_a_refused_priority_says_what_is_needed(monkeypatch) -> None:
    def refuse(*args: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    with pytest.raises(RealtimeError, match=r"CAP_SYS_NICE.*ulimit -r"):
        set_realtime_priority(10)
    res = CliRunner().invoke(app, ["master", "--rt-priority", "10"])
    assert res.exit_code == 2  # the CLI's code for an expected error (pvf/cli/errors.py)
    assert "CAP_SYS_NICE" in res.output and "Traceback" not in res.output


LOG_CHILD = """
import os, sys
from pathlib import Path
from pvf.keys import Keys
from pvf.mcap_log_process import McapLogProcess
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(5))
except PermissionError:
    pass
log = McapLogProcess(Path(sys.argv[1]), Keys())
from pvf.zenoh_session import wait_until
print(wait_until(lambda: os.sched_getscheduler(log._proc.pid) == os.SCHED_OTHER, 30.0))
log.finish()
"""


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="POSIX scheduling API")
def test_the_log_writer_of_a_real_time_process_runs_under_the_normal_scheduler(tmp_path):
    out = subprocess.run(
        [sys.executable, "-c", LOG_CHILD, str(tmp_path / "log.mcap")],
        capture_output=True,
        text=True,
        timeout=90,
        check=True,
    ).stdout.strip()
    assert out == "True"
