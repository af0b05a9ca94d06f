"""The TensorBoard event files of `train.tensorboard`, read back with tensorboardX's protocol buffers."""

from __future__ import annotations

import struct

import pytest

from train import tensorboard


def test_crc32c_matches_the_standard_check_value():
    assert tensorboard.crc32c(b"123456789") == 0xE3069283  # CRC-32C's catalogued check value
    assert tensorboard.crc32c(b"") == 0


def _records(data: bytes) -> list[bytes]:
    """The payloads of a TFRecord file, each frame's checksums verified with tensorboardX's masked CRC-32C."""
    from tensorboardX.record_writer import masked_crc32c as masked

    out, offset = [], 0
    while offset < len(data):
        header = data[offset : offset + 8]
        (length,) = struct.unpack("<Q", header)
        assert struct.unpack("<I", data[offset + 8 : offset + 12])[0] == masked(header)
        payload = data[offset + 12 : offset + 12 + length]
        assert struct.unpack("<I", data[offset + 12 + length : offset + 16 + length])[0] == masked(payload)
        out.append(payload)
        offset += 16 + length
    assert offset == len(data)
    return out


def test_event_file_holds_the_scalars_as_tensorboard_reads_them(tmp_path):
    from tensorboardX.proto import event_pb2

    writer = tensorboard.EventWriter(tmp_path / "seed0")
    scalars = [("eval_mean", -3.25, 0), ("eval_mean", -1.5, 40_960), ("train/loss", 1e-3, 2**40)]
    for tag, value, step in scalars:
        writer.add_scalar(tag, value, step)
    writer.close()
    (path,) = (tmp_path / "seed0").glob("events.out.tfevents.*")
    events = [event_pb2.Event.FromString(payload) for payload in _records(path.read_bytes())]
    assert events[0].file_version == "brain.Event:2" and events[0].wall_time > 0
    read = [(e.summary.value[0].tag, e.summary.value[0].simple_value, e.step) for e in events[1:]]
    assert [(tag, step) for tag, _, step in read] == [(tag, step) for tag, _, step in scalars]
    assert [value for _, value, _ in read] == pytest.approx([value for _, value, _ in scalars], rel=1e-7)
    assert all(e.wall_time >= events[0].wall_time for e in events[1:])


def test_negative_steps_round_trip():
    from tensorboardX.proto import event_pb2

    assert event_pb2.Event.FromString(tensorboard.event(1.0, -7, "x", 2.0)).step == -7
