"""Typed errors of the VF engine core.

Every message says what was wrong and what is valid, so a caller (or a surgeon reading a
log line) can fix the input without reading the code.
"""

from __future__ import annotations


class VFError(Exception):
    """Base class of every error raised by the VF engine core."""


class InvalidInputError(VFError, ValueError):
    """An argument has the wrong shape, a non-finite value, or is out of its valid range."""


class NotEnoughPointsError(InvalidInputError):
    """Too few distinct interaction points to fit the requested geometry."""


class DegenerateGeometryError(InvalidInputError):
    """The points do not define the geometry (e.g. all coincident, no principal direction)."""
