"""The MCAP log written by a child process: everything sent is written, failures are said.

No timing: the child is waited for by its own exit (bounded by ``finish_timeout_s``).
"""

from __future__ import annotations

import os
import signal

import pytest
from mcap.reader import make_reader

from hal.crtk import types as ros
from hal.crtk.codec import encode_joint_state
from hal.crtk.types import TYPESTORE
from pvf.affinity import spare_cpus
from pvf.keys import Keys
from pvf.mcap_log_process import McapLogError, McapLogProcess

KEYS = Keys(namespace="logtest")


def _records(n: int, start: int = 0) -> list[tuple[str, bytes, int]]:
    key = KEYS.mtm.measured_js
    return [(key, encode_joint_state(k, [], [float(k)]), 1_000 + k) for k in range(start, n)]


def _write_then_finish(log: McapLogProcess, batches: int) -> None:
    for _ in range(batches):
        log.write(_records(100))
    log.finish()


def _stamps(path) -> list[int]:
    with path.open("rb") as f:
        return [
            TYPESTORE.deserialize_cdr(m.data, ros.JOINT_STATE).header.stamp.nanosec
            for _, _, m in make_reader(f).iter_messages()
        ]


def test_the_child_writes_every_record_in_order_and_counts_unknown_keys(tmp_path):
    path = tmp_path / "log.mcap"
    log = McapLogProcess(path, KEYS, {"note": "test"})
    log.write(_records(1500))
    log.write([("logtest/not/a/topic", b"x", 5)])
    log.write(_records(3000, 1500))
    log.finish()
    log.finish()  # idempotent
    assert (log.count, log.unknown, log.sent) == (3000, 1, 3001)
    assert _stamps(path) == list(range(3000))
    with path.open("rb") as f:
        metadata = list(make_reader(f).iter_metadata())
    assert metadata[0].metadata == {"note": "test"}


def test_a_child_that_cannot_open_its_file_is_reported_with_the_path(tmp_path):
    # The writer waits until its child has the file open (a child still importing left
    # the recorder's drain blocked, and Zenoh's ring overflowed: seen in CI), so a child
    # that cannot open it fails the writer's construction, with the child's reason.
    path = tmp_path / "no" / "such" / "dir" / "log.mcap"
    with pytest.raises(McapLogError, match=r"did not start: FileNotFoundError.*log\.mcap"):
        McapLogProcess(path, KEYS)


def test_the_writer_is_ready_when_it_is_built(tmp_path):
    log = McapLogProcess(tmp_path / "log.mcap", KEYS)
    assert (tmp_path / "log.mcap").exists()  # open before the first batch is sent
    _write_then_finish(log, batches=1)


def test_a_killed_child_fails_the_log(tmp_path):
    log = McapLogProcess(tmp_path / "log.mcap", KEYS)
    log.write(_records(10))
    log._proc.kill()
    log._proc.wait()
    with pytest.raises(McapLogError, match="has gone"):  # the next write breaks the pipe
        _write_then_finish(log, batches=100)


def test_a_parent_gone_without_the_end_marker_still_leaves_a_readable_log(tmp_path):
    path = tmp_path / "log.mcap"
    log = McapLogProcess(path, KEYS)
    log.write(_records(500))
    log._pipe.close()  # as if the parent died: no end marker
    assert log._proc.stdout is not None
    out = log._proc.stdout.read()  # to the child's end
    assert log._proc.wait(timeout=60) == 0
    assert b"went away" in out
    assert _stamps(path) == list(range(500))


def test_the_child_has_a_session_of_its_own_so_a_ctrl_c_does_not_reach_it(tmp_path):
    log = McapLogProcess(tmp_path / "log.mcap", KEYS)
    try:
        assert os.getsid(log._proc.pid) == log._proc.pid != os.getsid(0)
    finally:
        log.finish()


def test_a_child_that_stops_reading_fails_the_log_within_the_timeout(tmp_path):
    log = McapLogProcess(tmp_path / "log.mcap", KEYS, finish_timeout_s=1.0)
    log.write(_records(10))
    os.kill(log._proc.pid, signal.SIGSTOP)  # alive, but reading nothing
    with pytest.raises(McapLogError, match="did not finish within 1 s"):
        log.finish()
    assert log._proc.poll() is not None  # killed and reaped, not left stopped


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity"), reason="Linux affinity API")
def test_spare_cpus_avoid_the_callers_when_it_is_pinned():
    every = set(range(os.cpu_count() or 1))
    before = os.sched_getaffinity(0)
    try:
        os.sched_setaffinity(0, {min(before)})
        spare = spare_cpus()
        assert spare == ((every - {min(before)}) or every)
    finally:
        os.sched_setaffinity(0, before)
    assert spare_cpus() == ((every - before) or every)
