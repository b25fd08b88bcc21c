"""The kernels' cache directory: stale caches beside it are pruned, the newest kept."""

from __future__ import annotations

import os
from pathlib import Path

from services.compiled import CACHE_DIR, KEEP_STALE, prune_stale_caches


def test_only_the_newest_stale_caches_are_kept(tmp_path: Path) -> None:
    current = tmp_path / "passive-vf-numba-current"
    current.mkdir()
    stale = []
    for age_s in range(5):  # 0: the newest
        d = tmp_path / f"passive-vf-numba-old{age_s}"
        d.mkdir()
        (d / "index.nbi").write_bytes(b"x")
        os.utime(d, (1e9 - age_s * 100, 1e9 - age_s * 100))
        stale.append(d)
    unrelated = tmp_path / "something-else"
    unrelated.mkdir()
    removed = prune_stale_caches(current, keep=KEEP_STALE)
    assert sorted(removed) == sorted(stale[KEEP_STALE:])
    assert all(d.is_dir() for d in stale[:KEEP_STALE])
    assert not any(d.exists() for d in stale[KEEP_STALE:])
    assert current.is_dir() and unrelated.is_dir()


def test_this_process_uses_a_cache_it_can_write() -> None:
    # The test environment has a writable checkout: the kernels must be cached somewhere.
    assert CACHE_DIR is not None and os.access(CACHE_DIR, os.W_OK)
