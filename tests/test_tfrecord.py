"""Tests of the TensorFlow-free TFRecord reader/writer and tf.train.Example codec."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from rebot_lerobot.errors import SourceError
from rebot_lerobot.sources.tfrecord import (
    TFRecordError,
    TFRecordReader,
    crc32c,
    decode_packed_varints,
    encode_example,
    encode_record,
    masked_crc32c,
    parse_example,
    write_tfrecord,
)

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
BRIDGE_SHARD = SHARED / "data/bridge_rlds_debug/bridge_dataset/1.0.0/bridge_dataset-train.tfrecord-00000-of-00001"


def _records(count: int = 4) -> list[bytes]:
    return [bytes([i]) * (100 + 37 * i) for i in range(count)]


def test_crc32c_check_value() -> None:
    # The standard CRC-32C check value (RFC 3720, iSCSI).
    assert crc32c(b"123456789") == 0xE3069283
    assert crc32c(b"") == 0
    assert crc32c(b"6789", crc32c(b"12345")) == 0xE3069283


def test_masked_crc_matches_tensorflow_written_file() -> None:
    if not BRIDGE_SHARD.is_file():
        pytest.skip(f"shared Bridge RLDS sample not found at {BRIDGE_SHARD}")
    reader = TFRecordReader(BRIDGE_SHARD, verify_data=True)
    assert len(reader) == 25
    # Checks both CRCs of a record TensorFlow wrote: proves the table, the mask and the framing.
    assert parse_example(reader[3])


def test_write_then_read_random_access(tmp_path: Path) -> None:
    path = tmp_path / "a.tfrecord"
    records = _records()
    assert write_tfrecord(path, records) == 4
    reader = TFRecordReader(path, verify_data=True)
    assert len(reader) == 4
    assert reader[2] == records[2]
    assert reader[-1] == records[-1]
    assert list(reader) == records
    assert reader.offsets[1] == 12 + len(records[0]) + 4
    with pytest.raises(IndexError, match="out of range"):
        reader[4]


def test_empty_file_has_no_records(tmp_path: Path) -> None:
    path = tmp_path / "empty.tfrecord"
    path.write_bytes(b"")
    assert len(TFRecordReader(path)) == 0


@pytest.mark.parametrize("cut", [5, 12 + 50])  # inside the header of record 2; inside its data
def test_truncated_file_names_file_and_record(tmp_path: Path, cut: int) -> None:
    path = tmp_path / "cut.tfrecord"
    records = _records()
    write_tfrecord(path, records)
    start_of_record_2 = sum(12 + len(r) + 4 for r in records[:2])
    path.write_bytes(path.read_bytes()[: start_of_record_2 + cut])
    with pytest.raises(TFRecordError, match=r"cut\.tfrecord: record 2: file truncated") as info:
        len(TFRecordReader(path))
    assert isinstance(info.value, SourceError)


def test_bad_length_crc(tmp_path: Path) -> None:
    path = tmp_path / "bad.tfrecord"
    records = _records()
    blob = bytearray(b"".join(encode_record(r) for r in records))
    offset = 12 + len(records[0]) + 4
    blob[offset + 8] ^= 0xFF  # the length CRC of record 1
    path.write_bytes(bytes(blob))
    with pytest.raises(TFRecordError, match=r"bad\.tfrecord: record 1: corrupt record header"):
        TFRecordReader(path)[0]


def test_not_a_tfrecord_file(tmp_path: Path) -> None:
    path = tmp_path / "notes.txt"
    path.write_text("hello, this is plainly not a TFRecord file\n")
    with pytest.raises(TFRecordError, match="record 0: corrupt record header"):
        len(TFRecordReader(path))


def test_data_crc_only_checked_when_asked(tmp_path: Path) -> None:
    path = tmp_path / "flip.tfrecord"
    records = _records()
    blob = bytearray(b"".join(encode_record(r) for r in records))
    blob[12 + 10] ^= 0x01  # a payload byte of record 0
    path.write_bytes(bytes(blob))
    assert TFRecordReader(path)[0] != records[0]
    with pytest.raises(TFRecordError, match=r"record 0: corrupt data: CRC mismatch"):
        TFRecordReader(path, verify_data=True)[0]


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(TFRecordError, match=r"nope\.tfrecord: TFRecord file not found"):
        len(TFRecordReader(tmp_path / "nope.tfrecord"))


def test_framing_layout() -> None:
    record = encode_record(b"abc")
    length, length_crc = struct.unpack("<QI", record[:12])
    assert length == 3 and length_crc == masked_crc32c(record[:8])
    assert record[12:15] == b"abc"
    assert struct.unpack("<I", record[15:])[0] == masked_crc32c(b"abc")


@pytest.mark.parametrize("packed", [True, False])
def test_example_roundtrip(packed: bool) -> None:
    floats = np.array([[0.5, -1.25, 3e-8], [1e30, 0.0, -0.0]], dtype=np.float32)
    ints = np.array([0, 1, -1, 127, 128, -(2**63), 2**63 - 1, 300], dtype=np.int64)
    features = {
        "steps/image": [b"\xff\xd8jpeg", b"", b"\x00" * 300],
        "steps/text": ["hé", "world"],
        "steps/floats": floats,
        "steps/ints": ints,
        "steps/bools": np.array([True, False]),
        "meta/path": b"/some/file",
    }
    parsed = parse_example(encode_example(features, packed=packed))
    assert parsed["steps/image"] == features["steps/image"]
    assert parsed["steps/text"] == ["hé".encode(), b"world"]
    np.testing.assert_array_equal(parsed["steps/floats"], floats.reshape(-1))
    assert parsed["steps/floats"].dtype == np.float32
    np.testing.assert_array_equal(parsed["steps/ints"], ints)
    assert parsed["steps/ints"].dtype == np.int64
    np.testing.assert_array_equal(parsed["steps/bools"], [1, 0])
    assert parsed["meta/path"] == [b"/some/file"]


def test_parse_selected_keys() -> None:
    data = encode_example({"a": [1.0], "b": [b"x"], "c": np.arange(3)})
    assert set(parse_example(data, keys={"b", "c", "absent"})) == {"b", "c"}


def test_packed_varints_match_scalar_decoding() -> None:
    rng = np.random.default_rng(0)
    values = np.concatenate(
        [rng.integers(-(2**63), 2**63 - 1, 200, dtype=np.int64), np.array([0, -1, 1, 2**62], dtype=np.int64)]
    )
    encoded = encode_example({"v": values})
    np.testing.assert_array_equal(parse_example(encoded)["v"], values)
    assert decode_packed_varints(b"").size == 0
    with pytest.raises(ValueError, match="truncated"):
        decode_packed_varints(b"\x80")


def test_garbage_is_not_an_example() -> None:
    with pytest.raises(TFRecordError, match=r"not a valid tf\.train\.Example"):
        parse_example(b"\x0a\xff\xff\xff\x0f")  # field 1 claiming a 4 GB payload


def test_cross_check_with_protobuf() -> None:
    """Our encoder and decoder agree with Google's protobuf runtime (a dev-only dependency here)."""
    descriptor_pb2 = pytest.importorskip("google.protobuf.descriptor_pb2")
    from google.protobuf import descriptor_pool, message_factory

    kinds = descriptor_pb2.FieldDescriptorProto
    proto = descriptor_pb2.FileDescriptorProto(name="rebot_example.proto", package="rebot_test", syntax="proto3")
    for name, field_type in (
        ("BytesList", kinds.TYPE_BYTES),
        ("FloatList", kinds.TYPE_FLOAT),
        ("Int64List", kinds.TYPE_INT64),
    ):
        proto.message_type.add(name=name).field.add(name="value", number=1, type=field_type, label=kinds.LABEL_REPEATED)
    feature = proto.message_type.add(name="Feature")
    feature.oneof_decl.add(name="kind")
    for number, (name, type_name) in enumerate(
        (("bytes_list", "BytesList"), ("float_list", "FloatList"), ("int64_list", "Int64List")), start=1
    ):
        feature.field.add(
            name=name,
            number=number,
            type=kinds.TYPE_MESSAGE,
            label=kinds.LABEL_OPTIONAL,
            type_name=f".rebot_test.{type_name}",
            oneof_index=0,
        )
    features = proto.message_type.add(name="Features")
    entry = features.nested_type.add(name="FeatureEntry")
    entry.options.map_entry = True
    entry.field.add(name="key", number=1, type=kinds.TYPE_STRING, label=kinds.LABEL_OPTIONAL)
    entry.field.add(
        name="value", number=2, type=kinds.TYPE_MESSAGE, label=kinds.LABEL_OPTIONAL, type_name=".rebot_test.Feature"
    )
    features.field.add(
        name="feature",
        number=1,
        type=kinds.TYPE_MESSAGE,
        label=kinds.LABEL_REPEATED,
        type_name=".rebot_test.Features.FeatureEntry",
    )
    proto.message_type.add(name="Example").field.add(
        name="features", number=1, type=kinds.TYPE_MESSAGE, label=kinds.LABEL_OPTIONAL, type_name=".rebot_test.Features"
    )
    pool = descriptor_pool.DescriptorPool()
    pool.Add(proto)
    example_class = message_factory.GetMessageClass(pool.FindMessageTypeByName("rebot_test.Example"))

    theirs = example_class()
    theirs.features.feature["b"].bytes_list.value.extend([b"x", b"", b"yz"])
    theirs.features.feature["f"].float_list.value.extend([1.5, -2.0, 1e-3])
    theirs.features.feature["i"].int64_list.value.extend([1, -5, 2**62, -(2**63)])
    parsed = parse_example(theirs.SerializeToString())
    assert parsed["b"] == [b"x", b"", b"yz"]
    np.testing.assert_array_equal(parsed["f"], np.array([1.5, -2.0, 1e-3], dtype=np.float32))
    np.testing.assert_array_equal(parsed["i"], [1, -5, 2**62, -(2**63)])

    for packed in (True, False):
        ours = example_class()
        ours.ParseFromString(encode_example({"b": [b"q"], "f": [0.25], "i": np.array([-3, 7])}, packed=packed))
        assert list(ours.features.feature["b"].bytes_list.value) == [b"q"]
        assert list(ours.features.feature["f"].float_list.value) == [0.25]
        assert list(ours.features.feature["i"].int64_list.value) == [-3, 7]
