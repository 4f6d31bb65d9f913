"""A small ULog writer (file format of PX4's logger, as pyulog reads it), for the ULog tests.

Layout: 16-byte header (magic, version, start time in us), then messages of (u16 size, u8 type,
payload): one flag-bits 'B', one format 'F' per message type, one subscription 'A' per instance
and the data 'D' records (u16 msg_id, then the fields packed little endian).
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

MAGIC = b"ULog\x01\x12\x35"
_TYPES = {"uint64_t": "Q", "float": "f", "int32_t": "i", "uint32_t": "I", "uint8_t": "B"}


def _message(kind: bytes, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), kind[0]) + payload


def _fields(spec: str) -> list[tuple[str, str, int]]:
    """'uint64_t timestamp;float[3] gyro_rad' -> [(type, name, count)]."""
    out = []
    for item in spec.split(";"):
        typ, name = item.split(" ")
        count = 1
        if "[" in typ:
            typ, n = typ[:-1].split("[")
            count = int(n)
        out.append((typ, name, count))
    return out


def write_ulog(path: Path, messages: dict[str, str], data: list[tuple[str, int, dict]]) -> Path:
    """Write a ULog.

    messages: message name -> field spec ("uint64_t timestamp;float[3] gyro_rad;...").
    data: (message name, instance, {field: value or sequence}) records, written in order.
    """
    out = bytearray(MAGIC + b"\x01" + struct.pack("<Q", 0))
    out += _message(b"B", bytes(16) + struct.pack("<3Q", 0, 0, 0))
    for name, spec in messages.items():
        out += _message(b"F", f"{name}:{spec};".encode())
    ids: dict[tuple[str, int], int] = {}
    for name, instance, _ in data:
        if (name, instance) not in ids:
            ids[(name, instance)] = len(ids)
            out += _message(
                b"A", struct.pack("<BH", instance, ids[(name, instance)]) + name.encode()
            )
    layouts = {name: _fields(spec) for name, spec in messages.items()}
    for name, instance, values in data:
        payload = bytearray(struct.pack("<H", ids[(name, instance)]))
        for typ, field, count in layouts[name]:
            value = np.atleast_1d(np.asarray(values.get(field, 0)))
            payload += struct.pack(f"<{count}{_TYPES[typ]}", *value.tolist())
        out += _message(b"D", bytes(payload))
    path.write_bytes(bytes(out))
    return path
