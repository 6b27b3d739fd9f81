"""A msgpack reader that returns large bin values as memoryviews of the input instead of copies.

``msgpack.unpackb`` copies every bin into a new bytes object; for a multi-MiB rollout chunk that copy (and the page
faults of the fresh memory) costs more than everything else in decoding. ``unpackb_views(buf)`` returns what
``msgpack.unpackb(buf, raw=False, use_list=True, strict_map_key=False, max_str_len=...)`` returns, except that a bin
of ``VIEW_MIN_BIN`` bytes or more is a read-only memoryview slice of ``buf`` (``buf`` must be immutable bytes, so the
views can never change under their readers). Bins used as map keys are always bytes.

Errors raise ``MalformedError`` (the codec turns it into a ``not_msgpack`` rejection). Pure Python, one function
call per msgpack object: worth it for messages of few, large arrays, not for small messages (codec.decode picks).
"""

from __future__ import annotations

import struct
from typing import Any

import msgpack

VIEW_MIN_BIN = 1024  # smaller bins are copied: a view costs more than a copy at that size
MAX_DEPTH = 200  # nesting of arrays and maps (two Python frames per level)

_U16, _U32, _U64 = struct.Struct(">H"), struct.Struct(">I"), struct.Struct(">Q")
_I8, _I16, _I32, _I64 = struct.Struct(">b"), struct.Struct(">h"), struct.Struct(">i"), struct.Struct(">q")
_F32, _F64 = struct.Struct(">f"), struct.Struct(">d")


class MalformedError(ValueError):
    """The input is not one well-formed msgpack object (truncated, extra bytes, bad UTF-8, unhashable key...)."""


class _Reader:
    __slots__ = ("buf", "view", "end", "max_str_len")

    def __init__(self, buf: bytes, max_str_len: int):
        self.buf, self.view, self.end, self.max_str_len = buf, memoryview(buf), len(buf), max_str_len

    def _need(self, pos: int, n: int) -> int:
        if n < 0 or pos + n > self.end:
            raise MalformedError("incomplete input")
        return pos + n

    def _length(self, pos: int, size: int) -> tuple[int, int]:
        end = self._need(pos, size)
        if size == 1:
            return self.buf[pos], end
        return (_U16 if size == 2 else _U32).unpack_from(self.buf, pos)[0], end

    def read(self, pos: int, depth: int) -> tuple[Any, int]:
        """The object starting at ``pos`` and the position after it."""
        if pos >= self.end:
            raise MalformedError("incomplete input")
        b = self.buf[pos]
        pos += 1
        if b <= 0x7F:
            return b, pos
        if b >= 0xE0:
            return b - 0x100, pos
        if 0xA0 <= b <= 0xBF:
            return self._str(pos, b & 0x1F)
        if 0x90 <= b <= 0x9F:
            return self._array(pos, b & 0x0F, depth)
        if 0x80 <= b <= 0x8F:
            return self._map(pos, b & 0x0F, depth)
        if b == 0xC0:
            return None, pos
        if b == 0xC2:
            return False, pos
        if b == 0xC3:
            return True, pos
        if 0xC4 <= b <= 0xC6:
            n, pos = self._length(pos, 1 << (b - 0xC4))
            end = self._need(pos, n)
            return (self.view[pos:end] if n >= VIEW_MIN_BIN else self.buf[pos:end]), end
        if 0xD9 <= b <= 0xDB:
            n, pos = self._length(pos, 1 << (b - 0xD9))
            return self._str(pos, n)
        if b in (0xDC, 0xDD):
            n, pos = self._length(pos, 2 if b == 0xDC else 4)
            return self._array(pos, n, depth)
        if b in (0xDE, 0xDF):
            n, pos = self._length(pos, 2 if b == 0xDE else 4)
            return self._map(pos, n, depth)
        fixed = _FIXED.get(b)
        if fixed is not None:
            fmt, size = fixed
            end = self._need(pos, size)
            return fmt.unpack_from(self.buf, pos)[0], end
        if 0xC7 <= b <= 0xC9 or 0xD4 <= b <= 0xD8:  # ext: rare, let msgpack build the same object it always does
            if b <= 0xC9:
                n, body = self._length(pos, 1 << (b - 0xC7))
            else:
                n, body = 1 << (b - 0xD4), pos
            end = self._need(body, n + 1)
            try:
                return msgpack.unpackb(self.buf[pos - 1:end]), end
            except Exception as err:
                raise MalformedError(f"{type(err).__name__}: {err}") from None
        raise MalformedError(f"byte 0x{b:02x} at {pos - 1} starts no msgpack object")

    def _str(self, pos: int, n: int) -> tuple[str, int]:
        if n > self.max_str_len:
            raise MalformedError(f"{n} exceeds max_str_len({self.max_str_len})")
        end = self._need(pos, n)
        try:
            return str(self.view[pos:end], "utf-8"), end
        except UnicodeDecodeError as err:
            raise MalformedError(f"UnicodeDecodeError: {err.reason}") from None

    def _array(self, pos: int, n: int, depth: int) -> tuple[list, int]:
        if depth >= MAX_DEPTH:
            raise MalformedError(f"nested deeper than {MAX_DEPTH}")
        self._need(pos, n)  # every element takes at least one byte
        out = []
        read = self.read
        for _ in range(n):
            item, pos = read(pos, depth + 1)
            out.append(item)
        return out, pos

    def _map(self, pos: int, n: int, depth: int) -> tuple[dict, int]:
        if depth >= MAX_DEPTH:
            raise MalformedError(f"nested deeper than {MAX_DEPTH}")
        if n == 3 and depth + 2 < MAX_DEPTH and self.buf.startswith(b"\xa5dtype", pos):
            fast = self._array_map(pos + 6)
            if fast is not None:
                return fast
        self._need(pos, 2 * n)
        out: dict = {}
        read = self.read
        for _ in range(n):
            key, pos = read(pos, depth + 1)
            if isinstance(key, memoryview):
                key = key.tobytes()
            value, pos = read(pos, depth + 1)
            try:
                out[key] = value
            except TypeError as err:  # list or dict as a key
                raise MalformedError(f"TypeError: {err}") from None
        return out, pos

    def _array_map(self, pos: int) -> tuple[dict, int] | None:
        """``{"dtype": fixstr, "shape": [small uints], "data": bin}`` as tadpo writes it, read in one go; None means
        "not in that exact form", and the generic reader takes over (and reports any error)."""
        buf = self.buf
        try:
            b = buf[pos]
            if not 0xA0 <= b <= 0xBF:
                return None
            end = pos + 1 + (b & 0x1F)
            dtype = buf[pos + 1:end].decode("ascii")
            if len(dtype) != b & 0x1F or not buf.startswith(b"\xa5shape", end):
                return None
            pos = end + 6
            b = buf[pos]
            if not 0x90 <= b <= 0x9F:
                return None
            pos += 1
            shape = []
            for _ in range(b & 0x0F):
                c = buf[pos]
                if c <= 0x7F:
                    shape.append(c)
                    pos += 1
                elif c == 0xCC:
                    shape.append(buf[pos + 1])
                    pos += 2
                elif c == 0xCD:
                    shape.append(_U16.unpack_from(buf, pos + 1)[0])
                    pos += 3
                elif c == 0xCE:
                    shape.append(_U32.unpack_from(buf, pos + 1)[0])
                    pos += 5
                else:
                    return None
            if not buf.startswith(b"\xa4data", pos):
                return None
            b = buf[pos + 5]
            if not 0xC4 <= b <= 0xC6:
                return None
            n, pos = self._length(pos + 6, 1 << (b - 0xC4))
            end = self._need(pos, n)
        except (IndexError, UnicodeDecodeError, struct.error, MalformedError):
            return None
        data = self.view[pos:end] if n >= VIEW_MIN_BIN else buf[pos:end]
        return {"dtype": dtype, "shape": shape, "data": data}, end


_FIXED = {
    0xCA: (_F32, 4), 0xCB: (_F64, 8),
    0xCC: (struct.Struct(">B"), 1), 0xCD: (_U16, 2), 0xCE: (_U32, 4), 0xCF: (_U64, 8),
    0xD0: (_I8, 1), 0xD1: (_I16, 2), 0xD2: (_I32, 4), 0xD3: (_I64, 8),
}


def unpackb_views(buf: bytes, max_str_len: int = 1 << 20) -> Any:
    """Unpack one msgpack object from ``buf`` (bytes); large bins come back as memoryviews of ``buf``."""
    if not isinstance(buf, bytes):
        raise TypeError("unpackb_views needs bytes (immutable), not " + type(buf).__name__)
    reader = _Reader(buf, max_str_len)
    obj, pos = reader.read(0, 0)
    if pos != len(buf):
        raise MalformedError("ExtraData: unpack(b) received extra data.")
    return obj
