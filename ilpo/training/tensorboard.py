"""TensorBoard's event files, written and read without TensorFlow or TensorBoard.

An event file is a sequence of TFRecords: a little-endian uint64 length, its masked CRC-32C,
the payload, the payload's masked CRC-32C. Each payload is an ``Event`` protocol buffer; the
first holds ``file_version`` ("brain.Event:2"), each after it a ``Summary`` of scalar values
(``simple_value``, float32), as ``torch.utils.tensorboard``'s ``add_scalar`` writes them. Only
the fields written here are encoded and decoded (protobuf's wire format, by hand: a few
dozen lines instead of a protobuf dependency).
"""

from __future__ import annotations

import os
import socket
import struct
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from itertools import count
from pathlib import Path
from typing import IO

FILE_VERSION = "brain.Event:2"


def _crc32c_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x82F63B78 if crc & 1 else crc >> 1  # Castagnoli, reflected
        table.append(crc)
    return table


_TABLE = _crc32c_table()


def crc32c(data: bytes) -> int:
    crc = 0xFFFFFFFF
    for byte in data:
        crc = _TABLE[(crc ^ byte) & 0xFF] ^ (crc >> 8)
    return crc ^ 0xFFFFFFFF


def masked_crc32c(data: bytes) -> int:
    """TFRecord's masked CRC: a CRC of data holding CRCs stays informative."""
    crc = crc32c(data)
    return (((crc >> 15) | (crc << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def frame(payload: bytes) -> bytes:
    """One TFRecord."""
    header = struct.pack("<Q", len(payload))
    return (
        header
        + struct.pack("<I", masked_crc32c(header))
        + payload
        + struct.pack("<I", masked_crc32c(payload))
    )


# ---------------------------------------------------------------- protobuf wire format

_VARINT, _FIXED64, _BYTES, _FIXED32 = 0, 1, 2, 5


def _varint(value: int) -> bytes:
    value &= (1 << 64) - 1  # negative int64 as protobuf writes it: ten bytes
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


def _key(number: int, wire: int) -> bytes:
    return _varint(number << 3 | wire)


def _bytes_field(number: int, data: bytes) -> bytes:
    return _key(number, _BYTES) + _varint(len(data)) + data


def scalar_value(tag: str, value: float) -> bytes:
    """A ``Summary.Value`` with ``tag`` (1) and ``simple_value`` (2, float32)."""
    return _bytes_field(1, tag.encode()) + _key(2, _FIXED32) + struct.pack("<f", value)


def event(
    wall_time: float, step: int, scalars: Mapping[str, float] | None = None, version: str = ""
) -> bytes:
    """An ``Event``: wall_time (1, double), step (2, int64), then file_version (3) or a
    summary (5) holding one value (1) per scalar."""
    out = _key(1, _FIXED64) + struct.pack("<d", wall_time) + _key(2, _VARINT) + _varint(step)
    if version:
        out += _bytes_field(3, version.encode())
    if scalars is not None:
        summary = b"".join(_bytes_field(1, scalar_value(k, v)) for k, v in scalars.items())
        out += _bytes_field(5, summary)
    return out


def _fields(data: bytes) -> Iterator[tuple[int, int, int | bytes]]:
    """(field number, wire type, value) of a message: ints for varint and fixed, bytes for
    length-delimited fields."""
    pos = 0

    def varint() -> int:
        nonlocal pos
        shift = result = 0
        while True:
            byte = data[pos]
            pos += 1
            result |= (byte & 0x7F) << shift
            shift += 7
            if not byte & 0x80:
                return result

    while pos < len(data):
        key = varint()
        number, wire = key >> 3, key & 7
        if wire == _VARINT:
            yield number, wire, varint()
        elif wire == _FIXED64:
            yield number, wire, int.from_bytes(data[pos : pos + 8], "little")
            pos += 8
        elif wire == _FIXED32:
            yield number, wire, int.from_bytes(data[pos : pos + 4], "little")
            pos += 4
        elif wire == _BYTES:
            size = varint()
            yield number, wire, data[pos : pos + size]
            pos += size
        else:
            raise ValueError(f"unsupported protobuf wire type {wire}")


@dataclass
class Event:
    wall_time: float = 0.0
    step: int = 0
    file_version: str | None = None
    scalars: dict[str, float] = field(default_factory=dict)


def parse_event(data: bytes) -> Event:
    parsed = Event()
    for number, wire, value in _fields(data):
        if number == 1 and wire == _FIXED64:
            assert isinstance(value, int)
            parsed.wall_time = struct.unpack("<d", value.to_bytes(8, "little"))[0]
        elif number == 2 and wire == _VARINT:
            assert isinstance(value, int)
            parsed.step = value - (1 << 64) if value >> 63 else value
        elif number == 3 and isinstance(value, bytes):
            parsed.file_version = value.decode()
        elif number == 5 and isinstance(value, bytes):
            for n, _, item in _fields(value):
                if n == 1 and isinstance(item, bytes):
                    tag, scalar = "", None
                    for m, w, v in _fields(item):
                        if m == 1 and isinstance(v, bytes):
                            tag = v.decode()
                        elif m == 2 and w == _FIXED32 and isinstance(v, int):
                            scalar = struct.unpack("<f", v.to_bytes(4, "little"))[0]
                    if scalar is not None:
                        parsed.scalars[tag] = scalar
    return parsed


def read_records(path: str | Path) -> Iterator[bytes]:
    """The payloads of a TFRecord file, each CRC checked (ValueError on a corrupt record; a
    record cut short at the end, as by a writer still running, ends the iteration)."""
    with open(path, "rb") as fh:
        while header := fh.read(8):
            rest = fh.read(4)
            if len(header) < 8 or len(rest) < 4:
                return
            if struct.unpack("<I", rest)[0] != masked_crc32c(header):
                raise ValueError(f"{path}: corrupt record length")
            (size,) = struct.unpack("<Q", header)
            payload, crc = fh.read(size), fh.read(4)
            if len(payload) < size or len(crc) < 4:
                return
            if struct.unpack("<I", crc)[0] != masked_crc32c(payload):
                raise ValueError(f"{path}: corrupt record")
            yield payload


def read_events(path: str | Path) -> list[Event]:
    """Every event of one event file."""
    return [parse_event(record) for record in read_records(path)]


def read_scalars(directory: str | Path) -> dict[str, list[tuple[int, float]]]:
    """Each tag's (step, value) points from every event file in ``directory``, in order."""
    series: dict[str, list[tuple[int, float]]] = {}
    for path in sorted(Path(directory).glob("events.out.tfevents.*")):
        for ev in read_events(path):
            for tag, value in ev.scalars.items():
                series.setdefault(tag, []).append((ev.step, value))
    return series


_serial = count()


class TensorBoardSink:
    """Writes every point as TensorBoard scalars under the metrics' own names
    (``latent/loss_min``...: TensorBoard groups them by phase), into a new event file in
    ``directory`` (``tensorboard --logdir DIRECTORY`` shows them while the run goes on)."""

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        name = (
            f"events.out.tfevents.{int(time.time())}.{socket.gethostname()}"
            f".{os.getpid()}.{next(_serial)}"
        )
        self.path = self.directory / name
        self._fh: IO[bytes] = open(self.path, "wb")  # noqa: SIM115
        self._fh.write(frame(event(time.time(), 0, version=FILE_VERSION)))
        self._fh.flush()

    def write(self, step: int, metrics: Mapping[str, float]) -> None:
        if not metrics:
            return
        scalars = {k: float(v) for k, v in metrics.items()}
        self._fh.write(frame(event(time.time(), int(step), scalars)))
        self._fh.flush()  # a reader sees each point as it comes

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()
