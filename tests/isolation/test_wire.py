"""The data-only wire (bbverify._wire): frames round-trip, and nothing but a valid
frame decodes."""

from __future__ import annotations

import os
import struct

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from bbverify import CommandSequence, _wire


def _decode(data: bytes) -> _wire.Frame:
    header = _wire.parse_header(data[: _wire.HEADER.size])
    return _wire.decode_frame(header, data[_wire.HEADER.size :])


@given(hnp.arrays(np.float64, hnp.array_shapes(min_dims=0, max_dims=2, min_side=0, max_side=5)),
       st.integers(0, 2**32 - 1))
def test_arrays_round_trip_as_fresh_read_only_float64(arr, seq):
    frame = _decode(_wire.encode_value(arr, seq))
    assert frame.status == _wire.STATUS_OK
    assert frame.seq == seq
    assert frame.array is not None
    assert frame.array.dtype == np.float64
    assert frame.array.shape == arr.shape
    assert frame.array.flags.owndata
    assert not frame.array.flags.writeable
    np.testing.assert_array_equal(frame.array, arr)


def test_a_command_sequence_crosses_as_its_commands():
    seq = CommandSequence([[1.0, 2.0], [3.0, 4.0]])
    frame = _decode(_wire.encode_value(seq, 7))
    assert frame.array is not None
    np.testing.assert_array_equal(frame.array, seq.commands)
    assert type(frame.array) is np.ndarray


@pytest.mark.parametrize("value", [object(), np.zeros((2, 2, 2)), "abc", [[1.0], [1.0, 2.0]]])
def test_unconvertible_values_become_unreadable_frames(value):
    frame = _decode(_wire.encode_value(value, 1))
    assert frame.status == _wire.STATUS_UNREADABLE
    assert frame.array is None
    assert frame.message


def test_error_messages_are_bounded():
    frame = _decode(_wire.encode_error("x" * 100_000, 3))
    assert frame.status == _wire.STATUS_RAISED
    assert len(frame.message) == _wire.MAX_MESSAGE


def _header(**kw):
    fields = {"magic": _wire.MAGIC, "version": 1, "status": 0, "dtype": 1, "ndim": 1, "seq": 0,
              "d0": 2, "d1": 0, "length": 16}
    fields.update(kw)
    return _wire.HEADER.pack(*fields.values())


@pytest.mark.parametrize("fields", [
    {"magic": b"XXXX"}, {"version": 2}, {"status": 9}, {"dtype": 2}, {"ndim": 3},
    {"d1": 5}, {"length": 8}, {"length": 2**62}, {"d0": 2**40, "length": 2**43},
    {"status": 1, "dtype": 0, "ndim": 0, "d0": 0, "length": _wire.MAX_MESSAGE + 1},
    {"status": 1},
])
def test_malformed_headers_are_rejected(fields):
    with pytest.raises(_wire.MalformedFrame):
        _wire.parse_header(_header(**fields))


@given(st.binary(min_size=_wire.HEADER.size, max_size=_wire.HEADER.size))
def test_random_headers_are_rejected_or_bounded(data):
    try:
        header = _wire.parse_header(data)
    except _wire.MalformedFrame:
        return
    assert header.length <= _wire.MAX_PAYLOAD


def test_a_partial_frame_times_out_and_a_closed_pipe_ends_the_frame():
    import time

    r, w = os.pipe()
    try:
        os.write(w, _header()[:10])
        with pytest.raises(_wire.FrameTimeout):
            _wire.read_frame(r, time.monotonic() + 0.05)
        os.write(w, _header()[10:] + struct.pack("<d", 1.0))  # half the payload
        os.close(w)
        w = -1
        with pytest.raises(_wire.FrameClosed):
            _wire.read_frame(r, time.monotonic() + 5.0)
    finally:
        os.close(r)
        if w >= 0:
            os.close(w)
