"""CDR encoding (ROS 2, little endian) of many messages of one type at once.

A message type whose strings are the same in every message (a constant ``frame_id``) has one fixed
layout: every field at the same offset of every message. The messages are then rows of a numpy
structured array with that layout, filled column by column, and each row's bytes is one message's
CDR payload, byte for byte what a per-message CDR serializer writes (the 4-byte encapsulation
header, each primitive aligned to its size from the end of that header, no trailing padding).

Columns are nested dicts with the message's field names: a sub-message is a dict, a field is an
array of one value per message or a constant (a number, a string, or a sequence for a fixed-size
array field).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys.store import Typestore

ENCAPSULATION_CDR_LE = (0, 1, 0, 0)  # CDR, little endian, no options
_HEADER_BYTES = len(ENCAPSULATION_CDR_LE)
_STRING_LENGTH = np.dtype("<u4")

Columns = dict[str, Any]


def _align(offset: int, size: int) -> int:
    return offset + (-offset % size)


class _Layout:
    """Fields of the structured dtype: name, numpy format, offset from the start of the row, value."""

    def __init__(self) -> None:
        self.names: list[str] = ["#encapsulation"]
        self.formats: list[object] = [(np.uint8, (_HEADER_BYTES,))]
        self.offsets: list[int] = [0]
        self.values: list[object] = [ENCAPSULATION_CDR_LE]
        self.body_bytes = 0  # bytes after the encapsulation header, the origin of CDR alignment

    def add(self, path: str, fmt: object, size: int, value: object) -> None:
        self.names.append(path)
        self.formats.append(fmt)
        self.offsets.append(_HEADER_BYTES + self.body_bytes)
        self.values.append(value)
        self.body_bytes += size


def _add_string(layout: _Layout, path: str, value: object) -> None:
    if not isinstance(value, str):
        raise ValueError(f"{path}: only a string constant across messages has a fixed CDR layout")
    data = value.encode() + b"\0"
    layout.body_bytes = _align(layout.body_bytes, _STRING_LENGTH.itemsize)
    layout.add(f"{path}#length", _STRING_LENGTH, _STRING_LENGTH.itemsize, len(data))
    layout.add(path, f"S{len(data)}", len(data), data)


def _add_fields(typestore: Typestore, msgtype: str, columns: Columns, layout: _Layout, prefix: str) -> None:
    _, fields = typestore.fielddefs[msgtype]
    for name, (node, spec) in fields:
        path, value = prefix + name, columns[name]
        if node == Nodetype.NAME:
            _add_fields(typestore, spec, value, layout, path + ".")
        elif node == Nodetype.BASE and spec[0] == "string":
            _add_string(layout, path, value)
        elif node == Nodetype.BASE:
            dtype = np.dtype(spec[0]).newbyteorder("<")
            layout.body_bytes = _align(layout.body_bytes, dtype.itemsize)
            layout.add(path, dtype, dtype.itemsize, value)
        elif node == Nodetype.ARRAY and spec[0][0] == Nodetype.BASE and spec[0][1][0] != "string":
            dtype, count = np.dtype(spec[0][1][0]).newbyteorder("<"), spec[1]
            layout.body_bytes = _align(layout.body_bytes, dtype.itemsize)
            layout.add(path, (dtype, (count,)), dtype.itemsize * count, value)
        else:
            raise ValueError(
                f"{msgtype}.{name}: no fixed CDR layout for this field (sequence or string array)"
            )


def encode_cdr(typestore: Typestore, msgtype: str, columns: Columns, count: int) -> list[bytes]:
    """CDR payloads of ``count`` messages of ``msgtype`` (a ROS 2 type of ``typestore``), one per row
    of ``columns``; raises ``ValueError`` for a type or value without a fixed layout."""
    layout = _Layout()
    _add_fields(typestore, msgtype, columns, layout, "")
    row_bytes = _HEADER_BYTES + layout.body_bytes
    dtype = np.dtype(
        {"names": layout.names, "formats": layout.formats, "offsets": layout.offsets, "itemsize": row_bytes}
    )
    rows = np.zeros(count, dtype=dtype)
    for name, value in zip(layout.names, layout.values, strict=True):
        rows[name] = value
    flat = rows.tobytes()
    return [flat[i : i + row_bytes] for i in range(0, len(flat), row_bytes)]
