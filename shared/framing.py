"""The servers' TCP framing: a 4-byte big-endian unsigned length, then that many bytes.

Both SimSpark and rcssservermj use it on the agent and the monitor ports.
:func:`read_frame` checks the length against a limit *before* reading the
body, so a corrupt or hostile prefix (2 GB, say) is refused without
allocating it.
"""

from __future__ import annotations

import asyncio
import struct

__all__ = ["FrameError", "read_frame", "write_frame", "frame", "DEFAULT_MAX_FRAME"]

#: Largest frame accepted by default (bytes). A full 11-v-11 SimSpark perception is ~6 KB.
DEFAULT_MAX_FRAME = 1 << 20

_HEADER = struct.Struct(">I")


class FrameError(ValueError):
    """A frame that cannot be accepted: oversized length prefix, or the stream ended mid-frame."""

    def __init__(self, reason: str, length: int | None = None) -> None:
        self.reason = reason
        self.length = length
        super().__init__(reason)


def frame(payload: bytes) -> bytes:
    """``payload`` with its length prefix."""
    return _HEADER.pack(len(payload)) + payload


async def read_frame(reader: asyncio.StreamReader, max_bytes: int = DEFAULT_MAX_FRAME) -> bytes | None:
    """The next frame's body, or None at a clean end of stream (between frames).

    Raises :class:`FrameError` for a length above ``max_bytes`` (nothing of
    the body is read) or a stream that ends inside a frame.
    """
    try:
        header = await reader.readexactly(4)
    except asyncio.IncompleteReadError as exc:
        if not exc.partial:
            return None
        raise FrameError("stream ended inside a length prefix") from None
    (length,) = _HEADER.unpack(header)
    if length > max_bytes:
        raise FrameError(f"frame of {length} bytes exceeds the limit of {max_bytes}", length)
    try:
        return await reader.readexactly(length)
    except asyncio.IncompleteReadError as exc:
        raise FrameError(
            f"stream ended after {len(exc.partial)} of {length} bytes of a frame", length
        ) from None


def write_frame(writer: asyncio.StreamWriter, payload: bytes) -> None:
    """Queue one frame on ``writer`` (the caller awaits ``drain()`` when it wants back-pressure)."""
    writer.write(_HEADER.pack(len(payload)) + payload)
