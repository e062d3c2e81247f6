"""The data-only wire between a controller worker process and the decision module.

A worker's reply to one call is one fixed binary *frame*: a 36-byte header, then a
payload. Nothing in a frame is executable: the parent reads bytes with ``os.read``
(bounded by one deadline for the whole frame), checks the header field by field and
builds a fresh float64 array with :func:`numpy.frombuffer` over bytes it owns. No
pickle, no hook of any object the controller made, runs in the parent.

Header (little-endian, :data:`HEADER`)::

    magic    4s  b"BBW1"
    version  B   1
    status   B   0 ok (payload: float64 array) | 1 raised | 2 unreadable value
    dtype    B   1 float64 little-endian (ok frames) | 0 (error frames)
    ndim     B   0, 1 or 2 (ok frames) | 0 (error frames)
    seq      I   the call number this frame answers
    shape    QQ  the array's shape, unused dimensions 0
    length   Q   payload bytes: 8 * prod(shape) (ok) | <= MAX_MESSAGE (error)

Error payloads are UTF-8 text (invalid sequences replaced on decode).

The encoding side (:func:`encode_value`, :func:`encode_error`) runs in the worker,
where converting the controller's return value (its ``__array__``, ``__len__``,
``__float__``, ``__iter__`` ...) can do no harm to the decision module; the decoding
side (:func:`parse_header`, :func:`decode_frame`, :func:`read_frame`) is trusted
code and executes nothing it receives.
"""

from __future__ import annotations

import os
import select
import struct
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "HEADER",
    "MAGIC",
    "MAX_MESSAGE",
    "MAX_PAYLOAD",
    "STATUS_OK",
    "STATUS_RAISED",
    "STATUS_UNREADABLE",
    "VERSION",
    "Frame",
    "FrameClosed",
    "FrameTimeout",
    "MalformedFrame",
    "WireError",
    "decode_frame",
    "describe_exception",
    "encode_error",
    "encode_value",
    "parse_header",
    "read_frame",
    "write_all",
]

MAGIC = b"BBW1"
VERSION = 1
STATUS_OK = 0
STATUS_RAISED = 1
STATUS_UNREADABLE = 2
DTYPE_NONE = 0
DTYPE_FLOAT64 = 1
HEADER = struct.Struct("<4sBBBBIQQQ")
"""The frame header: magic, version, status, dtype, ndim, seq, shape[0], shape[1], length."""
MAX_MESSAGE = 1024
"""Bytes of an error frame's message (longer messages are cut by the encoder)."""
MAX_PAYLOAD = 64 * 1024 * 1024
"""Bytes of an array payload: a larger announced length is a malformed frame."""
_CHUNK = 1 << 20


class WireError(Exception):
    """A reply that could not be read as a frame."""


class FrameTimeout(WireError):
    """The whole frame did not arrive before the deadline."""


class FrameClosed(WireError):
    """The worker closed its end (it died) before the frame was complete."""


class MalformedFrame(WireError):
    """The bytes read are not a valid frame."""


@dataclass(frozen=True)
class Frame:
    """A decoded reply: ``status``, the call number ``seq``, and its content.

    ``array`` is a fresh, read-only, C-contiguous float64 array owning its data
    (ok frames, else None); ``message`` the error text (error frames, else "").
    """

    status: int
    seq: int
    array: NDArray[np.float64] | None
    message: str


@dataclass(frozen=True)
class _Header:
    status: int
    seq: int
    shape: tuple[int, ...]
    length: int


# --------------------------------------------------------------------- encoding (worker)


def _pack(status: int, seq: int, dtype: int, shape: tuple[int, ...], payload: bytes) -> bytes:
    dims = (*shape, 0, 0)[:2]
    return HEADER.pack(MAGIC, VERSION, status, dtype, len(shape), seq & 0xFFFFFFFF, dims[0], dims[1], len(payload)) + payload


def encode_error(message: str, seq: int, status: int = STATUS_RAISED) -> bytes:
    """An error frame carrying at most :data:`MAX_MESSAGE` bytes of ``message``."""
    if status not in (STATUS_RAISED, STATUS_UNREADABLE):
        raise ValueError(f"status: expected STATUS_RAISED or STATUS_UNREADABLE, got {status!r}")
    data = str(message).encode("utf-8", "replace")[:MAX_MESSAGE]
    return _pack(status, seq, DTYPE_NONE, (), data)


def describe_exception(exc: BaseException) -> str:
    try:
        return f"{type(exc).__name__}: {exc}"
    except BaseException:  # a hostile __str__: its name is enough
        return type(exc).__name__


def encode_value(value: Any, seq: int) -> bytes:
    """The frame of a controller's return value (runs in the worker).

    The value is converted to a float64 array here (a ``CommandSequence`` by its
    ``commands``); a value that cannot be converted, has more than two dimensions
    or more than :data:`MAX_PAYLOAD` bytes becomes a ``STATUS_UNREADABLE`` frame.
    Non-finite entries are sent as they are (the decision module rejects them).
    """
    try:
        from bbverify.sequence import CommandSequence

        if isinstance(value, CommandSequence):
            value = value.commands
        arr = np.array(value, dtype=np.float64, copy=True, order="C")
        if arr.ndim > 2:
            return encode_error(f"{arr.ndim}-dimensional value (at most 2 dimensions cross the wire)", seq, STATUS_UNREADABLE)
        if arr.nbytes > MAX_PAYLOAD:
            return encode_error(f"value of {arr.nbytes} bytes (at most {MAX_PAYLOAD} cross the wire)", seq, STATUS_UNREADABLE)
        payload = arr.astype("<f8", copy=False).tobytes(order="C")
        shape = tuple(int(n) for n in arr.shape)
    except BaseException as exc:  # anything the value does while converting is its fault
        return encode_error(describe_exception(exc), seq, STATUS_UNREADABLE)
    return _pack(STATUS_OK, seq, DTYPE_FLOAT64, shape, payload)


# --------------------------------------------------------------------- decoding (parent)


def parse_header(data: bytes | bytearray | memoryview) -> _Header:
    """Check a frame header field by field.

    Raises
    ------
    MalformedFrame
        On a wrong size, magic or version, an unknown status or dtype, an
        inconsistent shape, or a payload length that does not match the shape or
        exceeds the bounds.
    """
    if len(data) != HEADER.size:
        raise MalformedFrame(f"header of {len(data)} bytes, expected {HEADER.size}")
    magic, version, status, dtype, ndim, seq, d0, d1, length = HEADER.unpack(bytes(data))
    if magic != MAGIC:
        raise MalformedFrame(f"bad magic {magic!r}")
    if version != VERSION:
        raise MalformedFrame(f"unsupported version {version}")
    if status == STATUS_OK:
        if dtype != DTYPE_FLOAT64:
            raise MalformedFrame(f"unsupported dtype code {dtype}")
        if ndim > 2:
            raise MalformedFrame(f"ndim {ndim} > 2")
        dims = (d0, d1)
        if any(d != 0 for d in dims[ndim:]):
            raise MalformedFrame("nonzero unused shape dimension")
        shape = tuple(int(d) for d in dims[:ndim])
        if any(d > MAX_PAYLOAD for d in shape):
            raise MalformedFrame(f"shape {shape} out of bounds")
        count = 1
        for d in shape:
            count *= d
        if length != 8 * count or length > MAX_PAYLOAD:
            raise MalformedFrame(f"payload length {length} does not fit shape {shape} (or exceeds {MAX_PAYLOAD})")
        return _Header(status, int(seq), shape, int(length))
    if status in (STATUS_RAISED, STATUS_UNREADABLE):
        if dtype != DTYPE_NONE or ndim != 0 or d0 != 0 or d1 != 0:
            raise MalformedFrame("error frame with an array description")
        if length > MAX_MESSAGE:
            raise MalformedFrame(f"error message of {length} bytes exceeds {MAX_MESSAGE}")
        return _Header(status, int(seq), (), int(length))
    raise MalformedFrame(f"unknown status {status}")


def decode_frame(header: _Header, payload: bytes | bytearray | memoryview) -> Frame:
    """Build the frame's value from bytes already read (nothing is executed).

    Raises
    ------
    MalformedFrame
        If ``payload`` does not have the announced length.
    """
    if len(payload) != header.length:
        raise MalformedFrame(f"payload of {len(payload)} bytes, header announced {header.length}")
    if header.status != STATUS_OK:
        return Frame(header.status, header.seq, None, bytes(payload).decode("utf-8", "replace"))
    count = header.length // 8
    view = np.frombuffer(payload, dtype="<f8", count=count)
    arr: NDArray[np.float64] = np.array(view.reshape(header.shape), dtype=np.float64, copy=True, order="C")
    arr.setflags(write=False)
    return Frame(STATUS_OK, header.seq, arr, "")


def _wait(fd: int, events: int, deadline_at: float | None) -> None:
    """Block until ``fd`` is ready or ``deadline_at`` (``time.monotonic``) passes."""
    while True:
        if deadline_at is None:
            timeout_ms: int | None = None
        else:
            remaining = deadline_at - time.monotonic()
            if remaining <= 0:
                raise FrameTimeout("deadline passed")
            # Round up: a zero timeout on a positive remainder would spin.
            timeout_ms = max(1, int(remaining * 1000.0 + 0.999))
        poller = select.poll()
        poller.register(fd, events)
        if poller.poll(timeout_ms):
            return


def _read_exact(fd: int, n: int, deadline_at: float | None) -> bytearray:
    buf = bytearray(n)
    view = memoryview(buf)
    got = 0
    while got < n:
        _wait(fd, select.POLLIN, deadline_at)
        try:
            k = os.readv(fd, [view[got : got + min(n - got, _CHUNK)]])
        except InterruptedError:  # pragma: no cover - retried by Python already
            continue
        if k == 0:
            raise FrameClosed(f"end of stream after {got} of {n} bytes")
        got += k
    return buf


def read_frame(fd: int, deadline_at: float | None) -> Frame:
    """Read and decode one frame from the pipe ``fd`` before ``deadline_at``.

    ``deadline_at`` is a :func:`time.monotonic` instant bounding the *whole* frame
    (a worker that sends part of a frame and stalls times out like one that sends
    nothing); None waits as long as it takes.

    Raises
    ------
    FrameTimeout, FrameClosed, MalformedFrame
    """
    header = parse_header(_read_exact(fd, HEADER.size, deadline_at))
    payload = _read_exact(fd, header.length, deadline_at) if header.length else bytearray()
    return decode_frame(header, payload)


def write_all(fd: int, data: bytes, deadline_at: float | None) -> None:
    """Write all of ``data`` to the pipe ``fd`` before ``deadline_at``.

    For the deadline to hold, ``fd`` must be non-blocking (a blocking write of more
    than the pipe's free space waits for the reader, whatever the deadline).

    Raises
    ------
    FrameTimeout
        If the reader does not take the bytes in time.
    FrameClosed
        If the reader has gone (broken pipe).
    """
    view = memoryview(data)
    sent = 0
    while sent < len(view):
        _wait(fd, select.POLLOUT, deadline_at)
        try:
            sent += os.write(fd, view[sent : sent + _CHUNK])
        except BlockingIOError:  # a non-blocking pipe that filled up again: wait
            continue
        except BrokenPipeError as exc:
            raise FrameClosed(f"reader closed the pipe ({exc})") from None
