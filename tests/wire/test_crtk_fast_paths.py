"""The codec's fast paths accept exactly what its full checks accept (seed 501), and the
in-process memory of encoded payloads decodes to what parsing would (hal.crtk.recent)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, seed, settings
from hypothesis import strategies as st

from hal.crtk import checks, recent
from hal.crtk import codec as c
from hal.crtk.errors import InvalidFieldError, MalformedMessageError, NonFiniteError, WireError

SPECIAL = [np.nan, np.inf, -np.inf, 1e308, -1e308, 0.0, -0.0, 5e-324]
floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(SPECIAL))
vectors = st.lists(floats, max_size=8)


def _full(values: list[list[float]]) -> list[np.ndarray] | None:
    try:
        return [checks.vector(v, n) for v, n in zip(values, ("p", "v", "e"), strict=False)]
    except WireError:
        return None


@seed(501)
@settings(max_examples=400, deadline=None, derandomize=True)
@given(st.lists(vectors, min_size=3, max_size=3), st.booleans())
def test_fast_vector_checks_never_accept_what_the_full_checks_reject(
    values: list[list[float]], as_arrays: bool
) -> None:
    inputs = [np.array(v, dtype=np.float64) for v in values] if as_arrays else values
    full = _full(values)
    fast = checks.vectors_to_send(inputs)
    if fast is not None:  # accepted: the full checks accept the very same numbers
        assert full is not None
        arrays, lists = fast
        for a, floats, b in zip(arrays, lists, full, strict=True):
            assert np.array_equal(a, b) and np.array_equal(np.signbit(a), np.signbit(b))
            assert floats == b.tolist()  # the floats packed are the values checked
    elif full is not None:  # refused only because a sum overflowed: all finite, some huge
        assert max(abs(x) for v in values for x in v) > 1e300
    frozen = [checks.readonly(np.array(v, dtype=np.float64)) for v in values]
    received = checks.received_vectors(frozen)
    assert (received is not None) <= (full is not None)


@seed(502)
@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.lists(floats, min_size=3, max_size=3))
def test_fast_xyz_is_the_full_check(v: list[float]) -> None:
    try:
        expected = tuple(checks.vector(v, "f", 3).tolist())
    except NonFiniteError:
        with pytest.raises(NonFiniteError):
            checks.xyz(np.array(v), "f")
        return
    assert checks.xyz(np.array(v), "f") == expected


def test_remembered_name_lists_do_not_let_bad_names_through() -> None:
    assert checks.strings(("a", "b"), "names") == ("a", "b")
    assert checks.strings(["a", "b"], "names") == ("a", "b")  # remembered, equal tuple
    for bad in (("a\x00", "b"), ("a", 1), ("a", ["b"])):
        with pytest.raises(InvalidFieldError):
            checks.strings(bad, "names")  # type: ignore[arg-type]


def test_a_joint_state_decodes_from_memory_as_it_parses() -> None:
    q = np.array([0.1, -0.2, 0.3])
    with recent.sharing():
        payload = c.encode_joint_state(1_234_567_891, ["a", "b", "c"], q, 2 * q, [], frame_id="f")
        q[:] = 9.0  # the caller reuses its array: the remembered value must not change
        known = c.decode_joint_state(payload)
        parsed = c.decode_joint_state(bytearray(payload))  # not bytes: parsed by rosbags
    assert known is not parsed
    for name in ("stamp_ns", "names", "frame_id"):
        assert getattr(known, name) == getattr(parsed, name)
    for name in ("position", "velocity", "effort"):
        a, b = getattr(known, name), getattr(parsed, name)
        assert np.array_equal(a, b) and a.dtype == b.dtype and not a.flags.writeable
    assert np.array_equal(known.position, [0.1, -0.2, 0.3])


def test_a_wrench_decodes_from_memory_as_it_parses() -> None:
    f, tau = np.array([0.5, -1.25, 3.0]), np.array([1e-3, 0.0, -2e-3])
    with recent.sharing():
        payload = c.encode_wrench(42, f, tau, frame_id="PSM1")
        f[:] = 9.0  # the caller reuses its array: the remembered value must not change
        known = c.decode_wrench(payload)
        parsed = c.decode_wrench(bytearray(payload))  # not bytes: parsed by rosbags
    assert known is not parsed and known.stamp_ns == parsed.stamp_ns == 42
    assert known.frame_id == parsed.frame_id == "PSM1"
    for name in ("force", "torque"):
        a, b = getattr(known, name), getattr(parsed, name)
        assert np.array_equal(a, b) and a.dtype == b.dtype and not a.flags.writeable
    assert np.array_equal(known.force, [0.5, -1.25, 3.0])


def test_while_sharing_other_bytes_are_still_parsed_and_rejected() -> None:
    with recent.sharing():
        payload = c.encode_wrench(7, [0.0, 0.0, 1.25], [0.0, 0.0, 0.0])
        assert c.decode_wrench(payload) is c.decode_wrench(payload)  # from memory
        with pytest.raises(MalformedMessageError):
            c.decode_wrench(payload[:-9])
        bad = payload.replace(np.float64(1.25).tobytes(), np.float64(np.nan).tobytes())
        with pytest.raises(NonFiniteError):
            c.decode_wrench(bad)
    # Outside sharing nothing is recalled: the same bytes are parsed again.
    assert c.decode_wrench(payload) is not c.decode_wrench(payload)
