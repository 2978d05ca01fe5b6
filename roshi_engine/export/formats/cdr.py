"""Vectorised CDR (ROS 2 message) encoding for messages whose byte layout is the same every time.

ROS 2 serialises messages as XCDR1 little-endian: a 4-byte encapsulation header `00 01 00 00`,
then the fields in order, each primitive aligned to its own size counted from the end of that
header, strings as a uint32 length (NUL included) + bytes + NUL, sequences as a uint32 count +
elements. When every string and sequence length is fixed (the frame ids of one topic, 22 joints
per frame), each message of a topic has the same layout, so a `CdrLayout` is built once (constant
bytes + the offsets of the numeric fields) and N messages are encoded at once from (N, k)
arrays with numpy. The tests check the bytes against mcap-ros2-support's own encoder.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np

__all__ = ["CdrLayout"]

_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian


@dataclass
class CdrLayout:
    """A fixed message layout: append fields in message order, then `encode`."""

    _buf: bytearray = field(default_factory=bytearray)
    _fields: list[tuple[str, int, np.dtype, int]] = field(default_factory=list)

    def _align(self, n: int) -> None:
        self._buf += b"\x00" * ((-len(self._buf)) % n)

    def uint32(self, value: int) -> CdrLayout:
        """A constant uint32 (a sequence count, a constant field)."""
        self._align(4)
        self._buf += struct.pack("<I", int(value))
        return self

    def string(self, text: str) -> CdrLayout:
        """A constant string."""
        data = text.encode("utf-8") + b"\x00"
        self.uint32(len(data))
        self._buf += data
        return self

    def var(self, name: str, dtype: str, count: int = 1) -> CdrLayout:
        """`count` values of `dtype` ("<i4", "<u4", "<f4", "<f8") filled from `encode(name=...)`;
        the same name may appear again (its columns continue where the last left off)."""
        dt = np.dtype(dtype)
        self._align(dt.itemsize)
        self._fields.append((name, len(self._buf), dt, int(count)))
        self._buf += b"\x00" * (dt.itemsize * int(count))
        return self

    def stamp(self, name: str = "t_ns") -> CdrLayout:
        """A builtin_interfaces/Time (int32 sec, uint32 nanosec) from int64 ns `name`."""
        return self.var(f"{name}/sec", "<i4").var(f"{name}/nanosec", "<u4")

    @property
    def size(self) -> int:
        """Bytes per message, encapsulation header included."""
        return len(_ENCAPSULATION) + len(self._buf)

    def encode(self, n: int, **columns: np.ndarray) -> list[bytes]:
        """`n` messages; each `var` name gets an (n, total count) array (all of that name's
        `var`s, in order), each `stamp` name an (n,) int64 ns array."""
        out = np.empty((n, self.size), np.uint8)
        out[:] = np.frombuffer(_ENCAPSULATION + bytes(self._buf), np.uint8)
        body = out[:, len(_ENCAPSULATION):]
        used: dict[str, int] = {}
        for name, offset, dt, count in self._fields:
            base, _, part = name.partition("/")
            if part in ("sec", "nanosec"):
                t = np.asarray(columns[base], np.int64).reshape(n, 1)
                vals = t // 1_000_000_000 if part == "sec" else t % 1_000_000_000
            else:
                col = np.asarray(columns[name]).reshape(n, -1)
                start = used.get(name, 0)
                vals = col[:, start:start + count]
                used[name] = start + count
            body[:, offset:offset + dt.itemsize * count] = (
                np.ascontiguousarray(vals, dtype=dt).view(np.uint8).reshape(n, -1))
        return [row.tobytes() for row in out]
