"""Typed errors of the wire layer (CRTK CDR codec, rmw_zenoh helpers).

A decoder never returns garbage: bytes that are not the claimed message, or a message whose
fields are inconsistent or non-finite, raise one of these. Messages say what was wrong and
what is valid.
"""

from __future__ import annotations


class WireError(ValueError):
    """Base class of every error raised while encoding or decoding wire data."""


class MalformedMessageError(WireError):
    """The bytes are not a valid encoding of the claimed type.

    Truncated or trailing bytes, a bad CDR encapsulation header, an impossible sequence
    length, a string without terminator or invalid UTF-8, a bad rmw_zenoh attachment.
    """


class InvalidFieldError(WireError):
    """A field has a value outside its valid set.

    Array lengths that disagree, a wrong shape, a non-unit quaternion, a non-orthonormal
    rotation, an unknown operating state, a time stamp out of range. Raised by encoders for
    bad inputs and by decoders for well-formed bytes carrying such values.
    """


class NonFiniteError(InvalidFieldError):
    """A floating-point field is NaN or infinite (or overflows float32 where the type is)."""
