"""TensorBoard scalar event files, written directly: a TFRecord file of `Event` protocol buffers.

tensorboardX (which brax requires) imports torch wherever torch is installed, 1.6 s of every trainer command in an
environment with the `sb3` extra; a run logs scalars only, and these few lines write them as TensorBoard reads them.
"""

from __future__ import annotations

import os
import pathlib
import socket
import struct
import time

FILE_VERSION = b"brain.Event:2"  # the first event of every file, as TensorFlow's writers start theirs


def _crc32c_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x82F63B78 if crc & 1 else crc >> 1  # Castagnoli's polynomial, reflected
        table.append(crc)
    return tuple(table)


_CRC32C_TABLE = _crc32c_table()


def crc32c(data: bytes) -> int:
    """The CRC-32C (Castagnoli) checksum of `data`, which TFRecord frames carry."""
    crc = 0xFFFFFFFF
    for byte in data:
        crc = _CRC32C_TABLE[(crc ^ byte) & 0xFF] ^ (crc >> 8)
    return crc ^ 0xFFFFFFFF


def masked_crc32c(data: bytes) -> int:
    """TFRecord's masked checksum: the CRC rotated right by 15 bits plus a constant."""
    crc = crc32c(data)
    return (((crc >> 15) | (crc << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def record(data: bytes) -> bytes:
    """`data` framed as one TFRecord: its length, the length's masked CRC, the data, the data's masked CRC."""
    length = struct.pack("<Q", len(data))
    return length + struct.pack("<I", masked_crc32c(length)) + data + struct.pack("<I", masked_crc32c(data))


def _varint(value: int) -> bytes:
    value &= (1 << 64) - 1  # a negative int64 as its two's complement
    out = bytearray()
    while True:
        low, value = value & 0x7F, value >> 7
        out.append(low | (0x80 if value else 0))
        if not value:
            return bytes(out)


def _length_delimited(field: int, payload: bytes) -> bytes:
    return _varint(field << 3 | 2) + _varint(len(payload)) + payload


def event(wall_time: float, step: int = 0, tag: str | None = None, value: float = 0.0) -> bytes:
    """One serialised `Event`: a scalar summary `tag` = `value` at `step`, or the file-version event without a tag."""
    out = _varint(1 << 3 | 1) + struct.pack("<d", wall_time) + _varint(2 << 3 | 0) + _varint(step)
    if tag is None:
        return out + _length_delimited(3, FILE_VERSION)
    summary_value = _length_delimited(1, tag.encode()) + _varint(2 << 3 | 5) + struct.pack("<f", value)
    return out + _length_delimited(5, _length_delimited(1, summary_value))


class EventWriter:
    """Appends scalars to `<folder>/events.out.tfevents.<time>.<host>.<pid>`, TensorBoard's file of one run."""

    def __init__(self, folder: str | pathlib.Path):
        folder = pathlib.Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        now = time.time()
        self.path = folder / f"events.out.tfevents.{int(now):010d}.{socket.gethostname()}.{os.getpid()}"
        self._file = open(self.path, "ab")  # noqa: SIM115 - held open until close
        self._file.write(record(event(now)))

    def add_scalar(self, tag: str, value: float, step: int) -> None:
        """Appends `tag` = `value` at `step`."""
        self._file.write(record(event(time.time(), int(step), tag, float(value))))

    def flush(self) -> None:
        """Writes what is buffered to the file."""
        self._file.flush()

    def close(self) -> None:
        """Flushes and closes the file."""
        self._file.close()
