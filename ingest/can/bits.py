"""Vectorised bit-field extraction from CAN payloads.

The kernels work on a 2-D ``uint8`` payload matrix (one row per frame, zero-padded on the right
to a common width) and pull one signal out of every row at once with an unaligned 8-byte view,
shifts and masks, the way asammdf's ``bus_logging_utils.extract_signal`` does. Bit numbering
follows the DBC format: little-endian (Intel) signals give the position of their least
significant bit, counted from bit 0 of byte 0 upwards; big-endian (Motorola) signals give the
position of their most significant bit in the same "sawtooth" numbering.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

#: Bytes a matrix row must hold past a signal's first byte, so an 8-byte view never leaves the row.
WORD_BYTES = 8


def binary_parts(array: pa.Array | pa.ChunkedArray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where each payload of a binary array lies: ``(starts, lengths, values)``.

    ``starts`` and ``lengths`` are int64 byte counts and ``values`` the array's data buffer as
    ``uint8``, so that row ``i`` is ``values[starts[i]:starts[i] + lengths[i]]``. Null values count
    as empty payloads. No per-row Python work: the Arrow offsets buffer is read as numpy.
    """
    if isinstance(array, pa.ChunkedArray):
        array = array.combine_chunks() if array.num_chunks else pa.array([], pa.binary())
    if not (pa.types.is_binary(array.type) or pa.types.is_large_binary(array.type)):
        array = array.cast(pa.binary())
    n = len(array)
    _, offsets_buffer, data_buffer = array.buffers()
    if n == 0 or offsets_buffer is None:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.uint8)
    offset_type = np.dtype(np.int64 if pa.types.is_large_binary(array.type) else np.int32)
    offsets = np.frombuffer(
        offsets_buffer, dtype=offset_type, count=n + 1, offset=array.offset * offset_type.itemsize
    ).astype(np.int64)
    values = np.zeros(0, np.uint8) if data_buffer is None else np.frombuffer(data_buffer, dtype=np.uint8)
    lengths = np.diff(offsets)
    if array.null_count:
        lengths[~np.asarray(array.is_valid())] = 0
    return offsets[:-1], lengths, values


def padded_values(values: np.ndarray, max_bytes: int) -> np.ndarray:
    """A copy of a payload buffer with enough zero bytes after it to read ``max_bytes`` from any start."""
    words = -(-max_bytes // WORD_BYTES)
    padded = np.zeros(len(values) + (words + 1) * WORD_BYTES, dtype=np.uint8)
    padded[: len(values)] = values
    return padded


_BYTE_MASKS = np.array([(1 << (8 * kept)) - 1 for kept in range(WORD_BYTES + 1)], dtype=np.uint64)


def payload_matrix(
    starts: np.ndarray, lengths: np.ndarray, padded: np.ndarray, copy_bytes: int, width: int
) -> np.ndarray:
    """Copy payloads into a C-contiguous ``(len(starts), width)`` uint8 matrix, zero-padded on the right.

    ``padded`` is the payload buffer from :func:`padded_values` (read at least ``copy_bytes`` past
    any start). At most ``copy_bytes`` bytes of each payload are copied (``width`` is rounded up to
    whole 8-byte words and must be at least ``copy_bytes``). Vectorised: one gather of unaligned
    little-endian 8-byte words per 8 payload bytes, masked to each payload's length.
    """
    rows = len(starts)
    words = -(-max(width, copy_bytes) // WORD_BYTES)
    out = np.zeros((rows, words * WORD_BYTES), dtype=np.uint8)
    if rows == 0 or copy_bytes == 0:
        return out
    window = np.ndarray((len(padded) - WORD_BYTES + 1,), dtype="<u8", buffer=padded, strides=(1,))
    take = np.minimum(lengths, copy_bytes)
    out_words = out.view("<u8")
    for word in range(-(-copy_bytes // WORD_BYTES)):
        remaining = np.clip(take - word * WORD_BYTES, 0, WORD_BYTES)
        if not remaining.any():
            break
        out_words[:, word] = window[starts + word * WORD_BYTES] & _BYTE_MASKS[remaining]
    return out


def _word(matrix: np.ndarray, byte: int, dtype: str) -> np.ndarray:
    """An unaligned 8-byte view of every row starting at ``byte`` (needs ``byte + 8 <= width``)."""
    rows, width = matrix.shape
    if byte + WORD_BYTES > width:
        raise ValueError(f"an 8-byte word at byte {byte} does not fit a row of {width} bytes")
    view = np.ndarray((rows,), dtype=dtype, buffer=matrix, offset=byte, strides=(width,))
    return view.astype(np.uint64)


def network_msb(start: int) -> int:
    """Position of a big-endian signal's most significant bit counted from the MSB of byte 0."""
    return 8 * (start // 8) + 7 - start % 8


def bits_needed(start: int, length: int, big_endian: bool) -> int:
    """How many payload bits (from the start of byte 0) a frame needs to carry the whole signal."""
    if big_endian:
        return network_msb(start) + length
    return start + length


def extract_unsigned(matrix: np.ndarray, start: int, length: int, big_endian: bool) -> np.ndarray:
    """The raw unsigned value (uint64) of a signal of ``length`` bits (1..64) in every row.

    ``start`` is the DBC start bit. The matrix must be C-contiguous with at least 8 bytes (9 where
    the field straddles them) from the signal's first byte to the end of each row.
    """
    if not 1 <= length <= 64:
        raise ValueError(f"signal length {length} is outside 1..64 bits")
    mask = np.uint64((1 << length) - 1)
    if big_endian:
        msb = network_msb(start)
        byte, skip = divmod(msb, 8)
        word = _word(matrix, byte, ">u8")
        if skip + length <= 64:
            value = word >> np.uint64(64 - skip - length)
        else:
            spill = matrix[:, byte + 8].astype(np.uint64) >> np.uint64(8 - skip)
            value = ((word << np.uint64(skip)) | spill) >> np.uint64(64 - length)
    else:
        byte, skip = divmod(start, 8)
        word = _word(matrix, byte, "<u8")
        value = word >> np.uint64(skip)
        if skip + length > 64:
            value |= matrix[:, byte + 8].astype(np.uint64) << np.uint64(64 - skip)
    if length < 64:
        value &= mask
    return value


def to_signed(raw: np.ndarray, length: int) -> np.ndarray:
    """Two's complement reading (int64) of ``length``-bit raw values held in uint64."""
    if length >= 64:
        return raw.view(np.int64)
    sign = np.uint64(1 << (length - 1))
    return ((raw ^ sign) - sign).view(np.int64)


def to_float(raw: np.ndarray, length: int) -> np.ndarray:
    """IEEE 754 reading (float64) of 16-, 32- or 64-bit raw values held in uint64."""
    if length == 64:
        return raw.view(np.float64)
    narrow = {32: (np.uint32, np.float32), 16: (np.uint16, np.float16)}.get(length)
    if narrow is None:
        raise ValueError(f"no IEEE float type has {length} bits")
    with np.errstate(invalid="ignore"):  # signalling NaNs widen to quiet NaNs, as in Python's struct
        return raw.astype(narrow[0]).view(narrow[1]).astype(np.float64)
