"""Decompression of blocks whose uncompressed size is a field of the file, bounded before any allocation.

A chunk of an MCAP file or a ROS 1 bag declares its uncompressed size. That field is checked against
the most the compression format can expand the compressed bytes to (:data:`MAX_RATIO`) before
anything is decompressed, and the data is then decompressed in pieces of at most :data:`PIECE` bytes,
stopping one byte past the declared size: a bogus size field never becomes an allocation, and a block
never grows past what it declares. Sizes are in bytes.
"""

from __future__ import annotations

import bz2
import io
from typing import IO, Any

import lz4.frame
import zstandard

PIECE = 1 << 16
"""Bytes decompressed per step (64 KiB): what precedes a damaged block comes out before the damage."""

MAX_RATIO = {"zstd": 32_768, "lz4": 256, "bz2": 1 << 21}
"""Most uncompressed bytes one compressed byte can give: zstd's RLE blocks (128 KiB from 4 bytes),
LZ4's 255-byte length runs, bzip2's run-length stages (~1.6 million to 1 on a run of one byte)."""

SLACK = 4096
"""Bytes allowed beyond the ratio for frame headers of tiny blocks."""

PASSTHROUGH = ("", "none")
"""Names of "no compression" (MCAP ``""``, ROS 1 ``none``)."""

_INPUT = 4096
"""Compressed bytes taken per step: the blocks before a damaged one come out before it fails."""

_ERRORS = (zstandard.ZstdError, RuntimeError, OSError, EOFError, ValueError)


def max_uncompressed(compression: str, compressed: int) -> int:
    """The most bytes ``compressed`` bytes of ``compression`` can decompress to.

    Raises:
        LookupError: the compression is not supported.
    """
    if compression in PASSTHROUGH:
        return compressed
    if compression not in MAX_RATIO:
        raise LookupError(compression)
    return MAX_RATIO[compression] * compressed + SLACK


def _drain_zstd(source: IO[bytes], limit: int) -> tuple[bytes, str]:
    pieces: list[bytes] = []
    total = 0
    reader = zstandard.ZstdDecompressor().stream_reader(source, read_size=_INPUT)
    try:
        while total < limit:
            piece = reader.read(min(PIECE, limit - total))
            if not piece:
                break
            pieces.append(piece)
            total += len(piece)
    except _ERRORS as exc:
        return b"".join(pieces), f"zstd data does not decompress: {exc}"
    return b"".join(pieces), ""


def _drain_object(compression: str, data: bytes, limit: int) -> tuple[bytes, str]:
    """bz2 and LZ4 through their decompressor objects, fed :data:`_INPUT` bytes at a time, at most
    ``limit`` bytes out."""
    decoder: Any = bz2.BZ2Decompressor() if compression == "bz2" else lz4.frame.LZ4FrameDecompressor()
    pieces: list[bytes] = []
    total = at = 0
    try:
        while total < limit and not decoder.eof:
            feed = b""
            if decoder.needs_input:
                if at >= len(data):
                    return b"".join(pieces), f"{compression} data ends before the end of its stream"
                feed, at = data[at : at + _INPUT], at + _INPUT
            piece = decoder.decompress(feed, max_length=min(PIECE, limit - total))
            pieces.append(piece)
            total += len(piece)
    except _ERRORS as exc:
        return b"".join(pieces), f"{compression} data does not decompress: {exc}"
    return b"".join(pieces), ""


def _drain(compression: str, source: IO[bytes], limit: int) -> tuple[bytes, str]:
    """Up to ``limit`` bytes decompressed, and what went wrong (``""``: nothing) where it stopped."""
    if compression == "zstd":
        return _drain_zstd(source, limit)
    if compression in ("bz2", "lz4"):
        return _drain_object(compression, source.read(), limit)
    raise LookupError(compression)


def decompress(compression: str, data: bytes | memoryview, declared_size: int) -> bytes:
    """The block decompressed, exactly ``declared_size`` bytes (bytes after the compressed stream are
    ignored).

    Raises:
        LookupError: the compression is not supported.
        ValueError: the declared size is more than the format can give from ``len(data)`` bytes, the
            data does not decompress, or it gives another size than declared.
    """
    data = bytes(data)
    bound = max_uncompressed(compression, len(data))
    if declared_size > bound:
        raise ValueError(
            f"declares {declared_size} bytes uncompressed, more than {compression or 'uncompressed'} "
            f"data of {len(data)} bytes can hold ({bound})"
        )
    if compression in PASSTHROUGH:
        out, error = data, ""
    else:
        out, error = _drain(compression, io.BytesIO(data), declared_size + 1)
    if len(out) == declared_size:
        return out
    if error:
        raise ValueError(error)
    if len(out) > declared_size:
        raise ValueError(f"holds more than the {declared_size} bytes declared")
    raise ValueError(f"holds {len(out)} bytes instead of the {declared_size} declared")


def decompress_prefix(compression: str, data: bytes | memoryview, limit: int) -> bytes:
    """As much of a cut or damaged block as decompresses before the damage, at most ``limit`` bytes."""
    data = bytes(data)
    if compression in PASSTHROUGH:
        return data[:limit]
    if compression not in MAX_RATIO:
        return b""
    bound = min(limit, max_uncompressed(compression, len(data)))
    return _drain(compression, io.BytesIO(data), bound)[0]


def decompress_stream(compression: str, source: IO[bytes], compressed_size: int, what: str) -> bytes:
    """A whole compressed stream of ``compressed_size`` bytes that declares no size of its own (a
    zstd-compressed storage file, one compressed message): its output is bounded by the format's
    ratio times ``compressed_size``.

    Raises:
        LookupError: the compression is not supported.
        ValueError: the data does not decompress (``what`` names it in the message).
    """
    limit = max_uncompressed(compression, compressed_size)
    out, error = _drain(compression, source, limit + 1)
    if error:
        raise ValueError(f"{what}: {error}")
    if len(out) > limit:
        raise ValueError(f"{what} decompresses to more than {limit} bytes")
    return out
