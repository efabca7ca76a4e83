"""TFRecord files and ``tf.train.Example`` protos, read and written without TensorFlow or protobuf.

A TFRecord file is a sequence of records, each framed as::

    uint64 length (little endian) | uint32 masked crc32c(length) | data[length] | uint32 masked crc32c(data)

TFDS stores one RLDS episode per record, as a serialised ``tf.train.Example`` whose feature lists
hold every step of the episode flattened. :class:`TFRecordReader` indexes a file by reading only the
12-byte record headers (seeking over the payloads), so record ``N`` is read with a single seek, and
:func:`parse_example` decodes the protobuf wire format of an ``Example`` into numpy arrays.

The writing half (:func:`encode_example`, :func:`write_tfrecord`) exists so tests can build
fixtures, including deliberately corrupt ones, that the reader must reject.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Collection, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import BinaryIO

import numpy as np

from rebot_lerobot.errors import SourceError

__all__ = [
    "FeatureValue",
    "TFRecordError",
    "TFRecordReader",
    "crc32c",
    "decode_packed_varints",
    "encode_example",
    "encode_record",
    "masked_crc32c",
    "parse_example",
    "write_tfrecord",
]

FeatureValue = list[bytes] | np.ndarray
"""A decoded feature: ``list[bytes]`` (BytesList), float32 array (FloatList) or int64 array (Int64List)."""

_HEADER = struct.Struct("<QI")
_FOOTER = struct.Struct("<I")
_MASK_DELTA = 0xA282EAD8
_U32 = 0xFFFFFFFF


class TFRecordError(SourceError):
    """A TFRecord file is truncated or corrupt, or a record is not a valid ``tf.train.Example``."""


# --------------------------------------------------------------------------------------------------
# CRC32C (Castagnoli)
# --------------------------------------------------------------------------------------------------


def _make_crc32c_table() -> tuple[int, ...]:
    poly = 0x82F63B78  # Castagnoli polynomial, bit-reflected
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ poly if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


_CRC32C_TABLE = _make_crc32c_table()


def crc32c(data: bytes | bytearray | memoryview, crc: int = 0) -> int:
    """CRC-32C (Castagnoli) of ``data``, as TFRecord uses it.

    Pure Python with a 256-entry table: fast enough for the 8-byte length fields that are always
    checked, slow (about 10 MB/s) for payloads, which is why payload checks are opt-in.

    Args:
        data: Bytes to checksum.
        crc: CRC of preceding data, to checksum a stream in pieces.

    Returns:
        The unsigned 32-bit CRC.
    """
    crc ^= _U32
    table = _CRC32C_TABLE
    for byte in bytes(data):
        crc = table[(crc ^ byte) & 0xFF] ^ (crc >> 8)
    return crc ^ _U32


def masked_crc32c(data: bytes | bytearray | memoryview) -> int:
    """The masked CRC-32C TFRecord stores: ``rotate_right(crc, 15) + 0xa282ead8`` modulo 2**32.

    The mask keeps a CRC of data that itself contains CRCs from being trivially predictable.
    """
    crc = crc32c(data)
    return (((crc >> 15) | (crc << 17)) + _MASK_DELTA) & _U32


# --------------------------------------------------------------------------------------------------
# Reading TFRecord files
# --------------------------------------------------------------------------------------------------


class TFRecordReader:
    """Random access to the records of one TFRecord file.

    The offset index is built on first use in one pass that reads each 12-byte header, checks the
    length CRC and seeks over the payload, so indexing a multi-GB shard reads only kilobytes. The
    file is opened per read rather than held open, so readers can be pickled to worker processes.

    Args:
        path: The ``.tfrecord`` file (uncompressed; TFDS does not compress RLDS shards).
        verify_data: Also check each payload's CRC when it is read. Off by default: the pure-Python
            CRC runs at about 10 MB/s, slower than decoding the JPEGs the payload holds.

    Raises:
        TFRecordError: (when indexing or reading) the file is missing, truncated, or a CRC is wrong;
            the message names the file and the record number.
    """

    def __init__(self, path: str | Path, verify_data: bool = False) -> None:
        self.path = Path(path)
        self.verify_data = verify_data
        self._offsets: list[int] | None = None
        self._lengths: list[int] | None = None

    def __repr__(self) -> str:
        return f"TFRecordReader({str(self.path)!r})"

    def _error(self, record: int, message: str) -> TFRecordError:
        return TFRecordError(f"{self.path}: record {record}: {message}")

    def _build_index(self) -> None:
        offsets: list[int] = []
        lengths: list[int] = []
        try:
            with open(self.path, "rb") as handle:
                size = os.fstat(handle.fileno()).st_size
                offset = 0
                while offset < size:
                    record = len(offsets)
                    header = handle.read(_HEADER.size)
                    if len(header) < _HEADER.size:
                        raise self._error(
                            record,
                            f"file truncated: {len(header)}-byte partial header at byte {offset} "
                            f"(file is {size} bytes)",
                        )
                    length, length_crc = _HEADER.unpack(header)
                    if masked_crc32c(header[:8]) != length_crc:
                        raise self._error(
                            record,
                            f"corrupt record header at byte {offset}: length CRC mismatch (not a TFRecord file?)",
                        )
                    end = offset + _HEADER.size + length + _FOOTER.size
                    if end > size:
                        raise self._error(
                            record,
                            f"file truncated: record at byte {offset} needs {length} data bytes, "
                            f"only {max(size - offset - _HEADER.size - _FOOTER.size, 0)} remain",
                        )
                    offsets.append(offset)
                    lengths.append(length)
                    handle.seek(end)
                    offset = end
        except FileNotFoundError as exc:
            raise TFRecordError(f"{self.path}: TFRecord file not found") from exc
        except OSError as exc:
            raise TFRecordError(f"{self.path}: cannot read TFRecord file: {exc}") from exc
        self._offsets, self._lengths = offsets, lengths

    @property
    def offsets(self) -> list[int]:
        """Byte offset of each record's header (builds the index on first use)."""
        if self._offsets is None:
            self._build_index()
        assert self._offsets is not None
        return self._offsets

    def __len__(self) -> int:
        return len(self.offsets)

    def _read_at(self, handle: BinaryIO, index: int) -> bytes:
        assert self._lengths is not None
        offset, length = self.offsets[index], self._lengths[index]
        handle.seek(offset + _HEADER.size)
        blob = handle.read(length + _FOOTER.size)
        if len(blob) < length + _FOOTER.size:
            # The index said the record fits: the file shrank after it was indexed.
            raise self._error(index, f"file truncated while reading {length} data bytes at byte {offset}")
        data = blob[:length]
        if self.verify_data:
            (data_crc,) = _FOOTER.unpack(blob[length:])
            if masked_crc32c(data) != data_crc:
                raise self._error(index, f"corrupt data: CRC mismatch over {length} bytes at byte {offset}")
        return data

    def __getitem__(self, index: int) -> bytes:
        """Payload of record ``index`` (negative indices count from the end)."""
        count = len(self)
        if index < 0:
            index += count
        if not 0 <= index < count:
            raise IndexError(f"{self.path}: record {index} out of range ({count} records)")
        try:
            with open(self.path, "rb") as handle:
                return self._read_at(handle, index)
        except OSError as exc:
            raise self._error(index, f"cannot read: {exc}") from exc

    def __iter__(self) -> Iterator[bytes]:
        count = len(self)
        try:
            with open(self.path, "rb") as handle:
                for index in range(count):
                    yield self._read_at(handle, index)
        except OSError as exc:
            raise TFRecordError(f"{self.path}: cannot read: {exc}") from exc


# --------------------------------------------------------------------------------------------------
# Protobuf wire format: tf.train.Example
# --------------------------------------------------------------------------------------------------

_VARINT, _FIXED64, _LENGTH_DELIMITED, _FIXED32 = 0, 1, 2, 5


class _WireError(ValueError):
    """Malformed protobuf bytes; turned into a :class:`TFRecordError` with context by the caller."""


def _read_varint(buffer: memoryview, pos: int, end: int) -> tuple[int, int]:
    result = 0
    shift = 0
    while True:
        if pos >= end:
            raise _WireError("truncated varint")
        byte = buffer[pos]
        pos += 1
        result |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return result, pos
        shift += 7
        if shift >= 70:
            raise _WireError("varint longer than 10 bytes")


def _fields(buffer: memoryview, start: int, end: int) -> Iterator[tuple[int, int, int, int]]:
    """Yield ``(field_number, wire_type, value, value_end)`` for each field of a message.

    For length-delimited fields ``value`` is the payload's start offset and ``value_end`` its end;
    for varints ``value`` is the integer; for fixed-width fields ``value`` is the start offset.
    """
    pos = start
    while pos < end:
        tag, pos = _read_varint(buffer, pos, end)
        number, wire_type = tag >> 3, tag & 7
        if number == 0:
            raise _WireError("field number 0")
        if wire_type == _VARINT:
            value, pos = _read_varint(buffer, pos, end)
            yield number, wire_type, value, pos
        elif wire_type == _LENGTH_DELIMITED:
            length, pos = _read_varint(buffer, pos, end)
            if pos + length > end:
                raise _WireError(f"field {number}: {length}-byte payload overruns its message")
            yield number, wire_type, pos, pos + length
            pos += length
        elif wire_type in (_FIXED64, _FIXED32):
            width = 8 if wire_type == _FIXED64 else 4
            if pos + width > end:
                raise _WireError(f"field {number}: truncated fixed{width * 8}")
            yield number, wire_type, pos, pos + width
            pos += width
        else:
            # Wire types 3/4 (groups) are deprecated and never appear in tf.train.Example.
            raise _WireError(f"field {number}: unsupported wire type {wire_type}")


def decode_packed_varints(data: bytes | memoryview) -> np.ndarray:
    """Decode a run of packed varints as two's-complement int64, vectorised with numpy.

    Args:
        data: Concatenated varints (the payload of a packed ``repeated int64`` field).

    Returns:
        ``[N]`` int64 array.

    Raises:
        ValueError: The last varint is cut off or a varint is longer than 10 bytes.
    """
    raw = np.frombuffer(data, dtype=np.uint8)
    if raw.size == 0:
        return np.zeros(0, dtype=np.int64)
    if raw[-1] & 0x80:
        raise ValueError("truncated varint at end of packed field")
    ends = np.flatnonzero(raw < 0x80)
    starts = np.concatenate(([0], ends[:-1] + 1))
    sizes = ends - starts + 1
    if sizes.max() > 10:
        raise ValueError("varint longer than 10 bytes")
    # Position of each byte within its varint, so byte k contributes its low 7 bits << 7k.
    within = np.arange(raw.size) - np.repeat(starts, sizes)
    parts = (raw & 0x7F).astype(np.uint64) << (7 * within).astype(np.uint64)
    return np.bitwise_or.reduceat(parts, starts).view(np.int64)


def _decode_feature(buffer: memoryview, start: int, end: int) -> FeatureValue:
    """Decode a ``Feature`` message: the last of bytes_list / float_list / int64_list wins (oneof)."""
    result: FeatureValue = []
    for number, wire_type, value_start, value_end in _fields(buffer, start, end):
        if wire_type != _LENGTH_DELIMITED or number not in (1, 2, 3):
            continue
        if number == 1:  # BytesList { repeated bytes value = 1; }
            result = [
                bytes(buffer[a:b])
                for n, w, a, b in _fields(buffer, value_start, value_end)
                if n == 1 and w == _LENGTH_DELIMITED
            ]
        elif number == 2:  # FloatList { repeated float value = 1 [packed = true]; }
            chunks: list[np.ndarray] = []
            for n, w, a, b in _fields(buffer, value_start, value_end):
                if n != 1:
                    continue
                if w == _LENGTH_DELIMITED:
                    if (b - a) % 4:
                        raise _WireError(f"packed float list of {b - a} bytes is not a multiple of 4")
                    chunks.append(np.frombuffer(buffer[a:b], dtype="<f4"))
                elif w == _FIXED32:
                    chunks.append(np.frombuffer(buffer[a:b], dtype="<f4"))
            result = np.concatenate(chunks).astype(np.float32) if chunks else np.zeros(0, dtype=np.float32)
        else:  # Int64List { repeated int64 value = 1 [packed = true]; }
            chunks = []
            for n, w, a, b in _fields(buffer, value_start, value_end):
                if n != 1:
                    continue
                if w == _LENGTH_DELIMITED:
                    chunks.append(decode_packed_varints(buffer[a:b]))
                elif w == _VARINT:
                    # Unpacked: `a` is the varint itself; reinterpret the 64-bit pattern as signed.
                    chunks.append(np.array([a & 0xFFFFFFFFFFFFFFFF], dtype=np.uint64).view(np.int64))
            result = np.concatenate(chunks) if chunks else np.zeros(0, dtype=np.int64)
    return result


def parse_example(data: bytes | memoryview, keys: Collection[str] | None = None) -> dict[str, FeatureValue]:
    """Decode a serialised ``tf.train.Example``.

    ``Example { Features features = 1; }``, ``Features { map<string, Feature> feature = 1; }``;
    each map entry is a message ``{ string key = 1; Feature value = 2; }``. Packed and unpacked
    repeated numbers are both accepted, unknown fields are skipped, and a key that appears twice
    keeps its last value, as protobuf's own parser does.

    Args:
        data: The serialised proto (one TFRecord payload).
        keys: Decode only these feature keys (others are skipped without copying); ``None`` = all.

    Returns:
        Feature key to its values: ``list[bytes]`` for a BytesList, ``[N]`` float32 array for a
        FloatList, ``[N]`` int64 array for an Int64List. A Feature with no list set decodes as ``[]``.

    Raises:
        TFRecordError: The bytes are not a valid ``Example``.
    """
    buffer = memoryview(data)
    features: dict[str, FeatureValue] = {}
    wanted = None if keys is None else set(keys)
    try:
        for number, wire_type, start, end in _fields(buffer, 0, len(buffer)):
            if number != 1 or wire_type != _LENGTH_DELIMITED:
                continue
            for entry_number, entry_type, entry_start, entry_end in _fields(buffer, start, end):
                if entry_number != 1 or entry_type != _LENGTH_DELIMITED:
                    continue
                key: str | None = None
                value_span: tuple[int, int] | None = None
                for n, w, a, b in _fields(buffer, entry_start, entry_end):
                    if n == 1 and w == _LENGTH_DELIMITED:
                        key = bytes(buffer[a:b]).decode("utf-8")
                    elif n == 2 and w == _LENGTH_DELIMITED:
                        value_span = (a, b)
                if key is None:
                    key = ""  # proto3 default for a map key that was not written
                if wanted is not None and key not in wanted:
                    continue
                features[key] = [] if value_span is None else _decode_feature(buffer, *value_span)
    except (_WireError, ValueError) as exc:
        raise TFRecordError(f"not a valid tf.train.Example: {exc}") from exc
    return features


# --------------------------------------------------------------------------------------------------
# Writing (test fixtures)
# --------------------------------------------------------------------------------------------------


def _varint(value: int) -> bytes:
    value &= 0xFFFFFFFFFFFFFFFF  # negative int64 -> 10-byte two's-complement varint
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def _length_delimited(number: int, payload: bytes) -> bytes:
    return _varint(number << 3 | _LENGTH_DELIMITED) + _varint(len(payload)) + payload


def _encode_feature(value: object, packed: bool) -> bytes:
    if isinstance(value, (bytes, str)):
        value = [value]
    if isinstance(value, np.ndarray):
        array = value.reshape(-1)
    elif isinstance(value, Sequence) and value and all(isinstance(v, (bytes, str)) for v in value):
        items = [v.encode("utf-8") if isinstance(v, str) else v for v in value]
        return _length_delimited(1, b"".join(_length_delimited(1, item) for item in items))
    else:
        array = np.asarray(value)
    if array.dtype.kind == "f":
        floats = array.astype("<f4")
        if packed:
            body = _length_delimited(1, floats.tobytes()) if floats.size else b""
        else:
            body = b"".join(_varint(1 << 3 | _FIXED32) + f.tobytes() for f in floats)
        return _length_delimited(2, body)
    if array.dtype.kind in "iub":
        ints = [int(v) for v in array.astype(np.int64)]
        if packed:
            body = _length_delimited(1, b"".join(_varint(v) for v in ints)) if ints else b""
        else:
            body = b"".join(_varint(1 << 3 | _VARINT) + _varint(v) for v in ints)
        return _length_delimited(3, body)
    if array.size == 0:
        return _length_delimited(1, b"")  # an empty list: encode as an empty BytesList
    raise TypeError(f"cannot encode a feature of dtype {array.dtype}")


def encode_example(features: Mapping[str, object], packed: bool = True) -> bytes:
    """Serialise a ``tf.train.Example`` (the inverse of :func:`parse_example`).

    Args:
        features: Key to values. ``bytes``/``str`` or a sequence of them becomes a BytesList
            (``str`` encoded as UTF-8); floating arrays or lists a FloatList (stored as float32);
            integer or bool arrays an Int64List. Arrays of any shape are flattened C-order.
        packed: Pack repeated numbers (what TensorFlow writes); ``False`` writes one tag per value,
            which readers must also accept.

    Returns:
        The serialised proto.
    """
    entries = b"".join(
        _length_delimited(
            1, _length_delimited(1, key.encode("utf-8")) + _length_delimited(2, _encode_feature(value, packed))
        )
        for key, value in features.items()
    )
    return _length_delimited(1, entries)


def encode_record(data: bytes) -> bytes:
    """Frame ``data`` as one TFRecord record, with both masked CRCs."""
    length = struct.pack("<Q", len(data))
    return length + _FOOTER.pack(masked_crc32c(length)) + data + _FOOTER.pack(masked_crc32c(data))


def write_tfrecord(path: str | Path, records: Iterable[bytes]) -> int:
    """Write ``records`` to a TFRecord file.

    Args:
        path: Output file (overwritten).
        records: Payloads, e.g. from :func:`encode_example`.

    Returns:
        Number of records written.
    """
    count = 0
    with open(path, "wb") as handle:
        for data in records:
            handle.write(encode_record(data))
            count += 1
    return count
