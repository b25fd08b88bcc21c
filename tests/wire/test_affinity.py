"""pvf.affinity: pinning the in-process system's threads to one CPU, one CPU per system."""

from __future__ import annotations

import os
import tempfile
import threading

import pytest

from pvf.affinity import current_cpu, one_free_cpu, pinned

pytestmark = pytest.mark.skipif(
    not hasattr(os, "sched_setaffinity") or current_cpu() is None, reason="Linux affinity only"
)


def test_pinned_holds_the_thread_and_the_threads_it_starts_then_restores() -> None:
    before = os.sched_getaffinity(0)
    cpu = sorted(before)[-1]
    seen: list[set[int]] = []
    with pinned(cpu):
        assert os.sched_getaffinity(0) == {cpu}
        th = threading.Thread(target=lambda: seen.append(os.sched_getaffinity(0)))
        th.start()
        th.join()
    assert seen == [{cpu}]
    assert os.sched_getaffinity(0) == before


def test_two_systems_at_once_take_different_cpus(tmp_path, monkeypatch) -> None:
    if len(os.sched_getaffinity(0)) < 2:
        pytest.skip("needs two CPUs")
    # Lock files of this test only: a system running elsewhere on the machine holds its
    # own CPU's lock in the shared temporary directory.
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    with one_free_cpu() as a, one_free_cpu() as b:
        assert a is not None and b is not None and a != b
        assert os.sched_getaffinity(0) == {b}
    with one_free_cpu() as c:  # both released: the current CPU is free again
        assert c == current_cpu()
