"""passive-vf: passively adapted guidance virtual fixtures for the dVRK."""

import os
from importlib.metadata import PackageNotFoundError, version

# Multi-threaded OpenBLAS makes the small dense solves of a 1 kHz loop 5-10x slower and
# jittery on a 2-core machine; it must be set before numpy is first imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

try:
    __version__ = version("passive-vf")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+source"
