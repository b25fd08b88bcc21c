"""numba's compiler for the cores' kernels, with a cache that any change to them invalidates.

The 1 kHz cores compile their small-matrix arithmetic with numba (`small_linalg.py`,
`slave/ik_kernel.py`, `master/impedance.py`, ...). numba caches a compiled function
keyed by its own source file only: a kernel that calls one from another file (ours call
:mod:`services.small_linalg`) keeps running the old machine code after that file changes
(numba/numba#1833; seen here: an edited Cholesky reached its own module's callers, not
the IK's or the impedance law's). So the cache lives in a directory named by a hash of
every source file of ``services/`` with numba's and Python's versions: a change anywhere
gives a fresh cache, and the old one is simply never read again.

The directory is the first writable of ``$NUMBA_CACHE_DIR``, ``services/__pycache__``,
``~/.cache`` and the temporary directory; with none, the kernels compile at every start
(a few seconds, never wrong). Older caches next to it are pruned to the
:data:`KEEP_STALE` most recently written (about 1 MB each; one for the sources before an
edit, so that switching back is not a compile).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

F = TypeVar("F", bound=Callable[..., object])

_ROOT = Path(__file__).resolve().parent  # services/
_PREFIX = "passive-vf-numba-"
KEEP_STALE = 2  # caches of other sources kept beside the current one


def _sources_key() -> str:
    """Hash of every ``services/**.py`` (path and bytes), numba's and Python's versions."""
    h = hashlib.sha256(f"{numba.__version__} {sys.version}".encode())
    for path in sorted(_ROOT.rglob("*.py")):
        h.update(path.relative_to(_ROOT).as_posix().encode() + b"\0" + path.read_bytes())
    return h.hexdigest()[:16]


def _writable_cache_dir(key: str) -> Path | None:
    """The first base directory where ``passive-vf-numba-<key>`` can be made and written."""
    bases = [Path(p) for p in (os.environ.get("NUMBA_CACHE_DIR"),) if p]
    bases += [_ROOT / "__pycache__", Path.home() / ".cache", Path(tempfile.gettempdir())]
    for base in bases:
        path = base / f"{_PREFIX}{key}"
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(path, os.W_OK | os.X_OK):
            return path
    return None


def prune_stale_caches(current: Path, keep: int = KEEP_STALE) -> list[Path]:
    """Remove the caches beside ``current`` but the ``keep`` most recently written;
    return those removed. A process still running on one it removed keeps its loaded
    code (numba reads a cache only when a kernel is first used); one starting on it
    compiles again."""
    others = [p for p in current.parent.glob(f"{_PREFIX}*") if p.is_dir() and p != current]
    others.sort(key=lambda p: p.stat().st_mtime, reverse=True)
    removed = others[keep:]
    for path in removed:
        shutil.rmtree(path, ignore_errors=True)
    return removed


CACHE_DIR = _writable_cache_dir(_sources_key())
if CACHE_DIR is not None:
    with contextlib.suppress(OSError):  # a cache left behind is only a few MB
        prune_stale_caches(CACHE_DIR)
    # Read by numba when a function is decorated, so before any kernel module's import.
    numba.config.CACHE_DIR = str(CACHE_DIR)  # type: ignore[attr-defined]


def kernel(fn: F) -> F:
    """``numba.njit`` for a core's kernel, cached in :data:`CACHE_DIR` when there is one."""
    return numba.njit(cache=CACHE_DIR is not None)(fn)  # type: ignore[return-value]


def kernel_array(value: ArrayLike) -> NDArray[np.float64]:
    """``value`` as a writable C-ordered float64 copy, the one array type the kernels are
    compiled for: a caller's read-only view of a message, or an F-ordered array, is
    another numba type, which would be compiled in the first 1 kHz tick."""
    return np.array(value, dtype=np.float64, order="C")
