"""passive-vf: passively adapted guidance virtual fixtures for the dVRK."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("passive-vf")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+source"
