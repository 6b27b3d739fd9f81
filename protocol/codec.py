"""msgpack codec with validation.

Wire envelope: one msgpack map ``{"v": SCHEMA_VERSION, "kind": str, ...fields}``; every numpy array is a map
``{"dtype": str, "shape": [int, ...], "data": bin}`` in C order, little-endian. Nothing is pickled.

Encoding packs arrays through byte memoryviews (no ``tobytes`` copy) and copies each array's bytes once, into the
message; ``MessageEncoder`` reuses one buffer for a publisher that sends big messages in a loop. Decoding turns each
array into a read-only ``np.frombuffer`` view: of the payload itself for bytes payloads of ``VIEWS_MIN_BYTES`` or
more (``protocol.msgview``), of the bin copies msgpack makes for smaller ones. It then validates the message against
``protocol.schema``: a bad message raises ``DecodeError`` with a short reason code and a one-line detail.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import msgpack
import numpy as np

from protocol.msgview import MalformedError, unpackb_views
from protocol.schema import ALLOWED_DTYPES, KINDS, SCHEMA_VERSION, Field

REASONS = (
    "too_large",  # message bytes over Limits.max_message_bytes
    "not_msgpack",  # not decodable as msgpack
    "not_a_map",  # top level is not a map, or a map field is not a map
    "bad_version",  # `v` missing or not SCHEMA_VERSION
    "unknown_kind",  # `kind` missing or not in protocol.schema.KINDS
    "missing_field",  # a required field is absent
    "bad_type",  # a field has the wrong type
    "bad_array",  # an array map is malformed (keys, shape, byte count)
    "bad_dtype",  # dtype not in the field's allow-list
    "too_many_elements",  # an array over Limits.max_array_elements
    "shape_mismatch",  # shapes disagree with the field's pattern or with each other
    "non_finite",  # NaN or inf where the consumer needs finite numbers
    "bad_value",  # a value outside its allowed set or range
)


class DecodeError(ValueError):
    """A message that must be rejected. ``reason`` is one of REASONS; ``str(err)`` is one line."""

    def __init__(self, reason: str, detail: str):
        assert reason in REASONS, reason
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


@dataclass(frozen=True)
class Limits:
    """Decoding limits. Unknown keys are rejected by ``from_dict``."""

    max_message_bytes: int = 256 * 2**20  # a whole message, before unpacking
    max_array_elements: int = 64 * 2**20  # one array
    max_str_len: int = 4096  # one string field
    max_map_len: int = 4096  # entries of one map field (params of a big network fit)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Limits:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown Limits keys: {sorted(unknown)}")
        return cls(**d)


DEFAULT_LIMITS = Limits()
VIEWS_MIN_BYTES = 64 * 1024  # bytes messages this big decode with protocol.msgview: array data is not copied


@dataclass
class Message:
    """A decoded message: its kind and its fields (arrays are read-only numpy views)."""

    kind: str
    body: dict[str, Any]
    nbytes: int = 0

    def __getitem__(self, key: str) -> Any:
        return self.body[key]

    def get(self, key: str, default: Any = None) -> Any:
        return self.body.get(key, default)

    def __contains__(self, key: object) -> bool:
        return key in self.body


# --- encoding -------------------------------------------------------------------------------------------------


# wire dtype -> its name; on a little-endian host these are the native dtypes, so the lookup is the whole check
_WIRE_NAMES = {np.dtype(name).newbyteorder("<"): name for name in ALLOWED_DTYPES}


def _pack_array(arr: np.ndarray) -> dict[str, Any]:
    name = _WIRE_NAMES.get(arr.dtype)
    if name is None:
        name = arr.dtype.name
        if name not in ALLOWED_DTYPES:
            raise TypeError(f"dtype {arr.dtype} is not allowed on the wire (allowed: {', '.join(ALLOWED_DTYPES)})")
        arr = arr.astype(arr.dtype.newbyteorder("<"))  # big-endian data (or a big-endian host)
    shape = list(arr.shape)
    if not arr.flags.c_contiguous:
        arr = np.ascontiguousarray(arr)  # never on a 0-d array: ascontiguousarray would make it 1-d
    data = memoryview(arr).cast("B") if arr.size else b""
    return {"dtype": name, "shape": shape, "data": data}


def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return _pack_array(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot encode {type(obj).__name__}")


def _bin_header(n: int) -> bytes:
    if n < 0x100:
        return b"\xc4" + n.to_bytes(1, "big")
    if n < 0x10000:
        return b"\xc5" + n.to_bytes(2, "big")
    return b"\xc6" + n.to_bytes(4, "big")


def _map_header(n: int) -> bytes:
    if n < 16:
        return bytes((0x80 | n,))
    if n < 0x10000:
        return b"\xde" + n.to_bytes(2, "big")
    return b"\xdf" + n.to_bytes(4, "big")


def _packb(value: Any) -> bytes:
    return msgpack.packb(value, default=_default, use_bin_type=True)


def _append(value: Any, parts: list) -> None:
    """Append the msgpack encoding of ``value`` to ``parts``; array data goes in as memoryviews, uncopied."""
    if isinstance(value, np.ndarray):
        arr = _pack_array(value)
        data = arr["data"]
        parts.append(b"\x83\xa5dtype" + _packb(arr["dtype"]) + b"\xa5shape" + _packb(arr["shape"])
                     + b"\xa4data" + _bin_header(len(data)))
        parts.append(data)
    elif type(value) is dict and all(type(k) is str for k in value):
        parts.append(_map_header(len(value)))
        for key, item in value.items():
            parts.append(_packb(key))
            _append(item, parts)
    else:
        parts.append(_packb(value))


def encode(kind: str, **body: Any) -> bytes:
    """Encode one message. Arrays go through memoryviews; shapes are checked on decode, not here.

    The bytes equal ``msgpack.packb(msg, use_bin_type=True)`` with each array as its map, but array data is copied
    once, straight into the result (msgpack's own packer grows its buffer and copies the result once more).
    """
    return b"".join(_parts(kind, body))


def _parts(kind: str, body: dict[str, Any]) -> list:
    if kind not in KINDS:
        raise ValueError(f"unknown kind {kind!r}")
    msg = {"v": SCHEMA_VERSION, "kind": kind}
    msg.update(body)
    parts: list = []
    _append(msg, parts)
    return parts


class MessageEncoder:
    """Encodes into one reusable buffer, for a publisher that sends big messages in a loop (rollout chunks).

    A fresh multi-MiB bytes object per message costs page faults that dwarf the copy itself (see docs/BENCHMARKS.md);
    reusing one buffer avoids them. The returned bytearray is overwritten by the next ``encode``: put it first
    (Zenoh copies a bytearray payload during ``put``) and do not keep it. Not thread-safe: one per sending thread.
    """

    def __init__(self) -> None:
        self._buf = bytearray()

    def encode(self, kind: str, **body: Any) -> bytearray:
        parts = _parts(kind, body)
        total = sum(len(p) for p in parts)
        buf = self._buf
        if total > len(buf):
            buf.extend(bytes(total - len(buf)))
        else:
            del buf[total:]  # keeps the allocation
        with memoryview(buf) as view:
            pos = 0
            for p in parts:
                n = len(p)
                view[pos:pos + n] = p
                pos += n
        return buf


# --- decoding -------------------------------------------------------------------------------------------------


_ARRAY_KEYS = frozenset(("dtype", "shape", "data"))
_WIRE_DTYPES = {name: np.dtype(name).newbyteorder("<") for name in ALLOWED_DTYPES}


def _unpack_array(name: str, obj: Any, limits: Limits, allowed: tuple[str, ...] = ALLOWED_DTYPES) -> np.ndarray:
    """One array map -> a read-only view of its data bytes. ``allowed``: the field's dtype allow-list."""
    if type(obj) is not dict or obj.keys() != _ARRAY_KEYS:
        raise DecodeError("bad_array", f"{name}: an array is a map with exactly dtype, shape, data")
    dtype, shape, data = obj["dtype"], obj["shape"], obj["data"]
    if type(dtype) is not str or dtype not in _WIRE_DTYPES:
        raise DecodeError("bad_dtype", f"{name}: dtype {dtype!r} not allowed")
    if dtype not in allowed:
        raise DecodeError("bad_dtype", f"{name}: dtype {dtype} not in {', '.join(allowed)}")
    if type(shape) is not list or len(shape) > 8 or not all(type(s) is int and s >= 0 for s in shape):
        raise DecodeError("bad_array", f"{name}: shape must be a list of at most 8 non-negative ints")
    if not isinstance(data, bytes | bytearray | memoryview):
        raise DecodeError("bad_array", f"{name}: data must be bin")
    if any(s > limits.max_array_elements for s in shape):  # also guards reshape when another dimension is 0
        raise DecodeError("too_many_elements", f"{name}: dimension {max(shape)} > {limits.max_array_elements}")
    count = math.prod(shape)
    if count > limits.max_array_elements:
        raise DecodeError("too_many_elements", f"{name}: {count} elements > {limits.max_array_elements}")
    wire = _WIRE_DTYPES[dtype]
    if count * wire.itemsize != len(data):
        raise DecodeError("bad_array", f"{name}: shape {shape} x {wire.itemsize} B != {len(data)} data bytes")
    if dtype == "bool" and count and np.frombuffer(data, dtype=np.uint8).max() > 1:
        raise DecodeError("bad_value", f"{name}: bool bytes must be 0 or 1")
    return np.frombuffer(data, dtype=wire).reshape(shape)


def _check_shape(name: str, arr: np.ndarray, pattern: tuple[str, ...], dims: dict[str, int]) -> None:
    if not pattern or pattern == ("...",):
        return
    fixed = pattern[:-1] if pattern[-1] == "..." else pattern
    if pattern[-1] == "..." and arr.ndim < len(fixed) or pattern[-1] != "..." and arr.ndim != len(fixed):
        raise DecodeError("shape_mismatch", f"{name}: shape {list(arr.shape)} does not match {list(pattern)}")
    for dim_name, size in zip(fixed, arr.shape):
        bound = dims.setdefault(dim_name, size)
        if bound != size:
            raise DecodeError(
                "shape_mismatch", f"{name}: {dim_name}={size} but another field has {dim_name}={bound}"
            )


def _check_finite(name: str, arr: np.ndarray) -> None:
    if arr.dtype.kind == "f" and arr.size and not np.isfinite(arr).all():
        raise DecodeError("non_finite", f"{name}: contains NaN or inf")


def _tn(x: Any) -> str:
    """Type name for messages: a zero-copy bin (memoryview) is reported as the bytes it stands for."""
    return "bytes" if isinstance(x, memoryview) else type(x).__name__


def _short(x: Any) -> str:
    if isinstance(x, memoryview):
        x = x.tobytes()
    text = repr(x)
    return text if len(text) <= 40 else text[:37] + "..."


def _plain(x: Any) -> Any:
    """Free-form values: zero-copy bins become bytes, so a "map" field never holds views of the payload."""
    if isinstance(x, memoryview):
        return x.tobytes()
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_plain(v) for v in x]
    return x


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _check_scalar(f: Field, value: Any, limits: Limits) -> Any:
    if f.type == "int":
        if not _is_int(value):
            raise DecodeError("bad_type", f"{f.name}: expected int, got {_tn(value)}")
    elif f.type == "float":
        if not (_is_int(value) or isinstance(value, float)):
            raise DecodeError("bad_type", f"{f.name}: expected float, got {_tn(value)}")
        value = float(value)
        if not math.isfinite(value):
            raise DecodeError("non_finite", f"{f.name}: {value}")
    elif f.type == "bool":
        if not isinstance(value, bool):
            raise DecodeError("bad_type", f"{f.name}: expected bool, got {_tn(value)}")
    elif f.type == "str":
        if not isinstance(value, str):
            raise DecodeError("bad_type", f"{f.name}: expected str, got {_tn(value)}")
        if len(value) > limits.max_str_len:
            raise DecodeError("bad_value", f"{f.name}: string of {len(value)} chars > {limits.max_str_len}")
        if f.choices and value not in f.choices:
            raise DecodeError("bad_value", f"{f.name}: {value!r} not one of {', '.join(f.choices)}")
    return value


def _check_map(f: Field, value: Any, limits: Limits) -> dict:
    if not isinstance(value, dict):
        raise DecodeError("not_a_map", f"{f.name}: expected a map, got {_tn(value)}")
    if len(value) > limits.max_map_len:
        raise DecodeError("bad_value", f"{f.name}: {len(value)} entries > {limits.max_map_len}")
    for key in value:
        if not isinstance(key, str):
            raise DecodeError("bad_type", f"{f.name}: map keys must be str")
    return value


def _check_field(f: Field, value: Any, limits: Limits, dims: dict[str, int]) -> Any:
    if f.type in ("int", "float", "bool", "str"):
        return _check_scalar(f, value, limits)
    if f.type == "array":
        arr = _unpack_array(f.name, value, limits, f.dtypes)
        _check_shape(f.name, arr, f.shape, dims)
        if f.finite:
            _check_finite(f.name, arr)
        return arr
    value = _check_map(f, value, limits)
    if f.type == "arrays":
        out = {}
        for key, item in value.items():
            name = f"{f.name}.{key}"
            arr = _unpack_array(name, item, limits, f.dtypes)
            _check_shape(name, arr, f.shape, dims)
            if f.finite:
                _check_finite(name, arr)
            out[key] = arr
        return out
    if f.type == "floats":
        for key, item in value.items():
            if not (_is_int(item) or isinstance(item, float)):
                raise DecodeError("bad_type", f"{f.name}.{key}: expected a number")
        return {k: float(x) for k, x in value.items()}
    if f.type == "scalars":
        for key, item in value.items():
            if not isinstance(item, int | float | str | bool):
                raise DecodeError("bad_type", f"{f.name}.{key}: expected int, float, str or bool")
            if isinstance(item, float) and not math.isfinite(item):
                raise DecodeError("non_finite", f"{f.name}.{key}: {item}")
        return value
    return _plain(value)  # "map": free-form plain values


def decode(buf: bytes | bytearray | memoryview, limits: Limits = DEFAULT_LIMITS,
           kinds: tuple[str, ...] | None = None) -> Message:
    """Decode and validate one message, or raise DecodeError. ``kinds`` restricts the accepted kinds."""
    nbytes = len(buf)
    if nbytes > limits.max_message_bytes:
        raise DecodeError("too_large", f"{nbytes} bytes > {limits.max_message_bytes}")
    max_str_len = max(limits.max_str_len, 1 << 16)
    try:
        if type(buf) is bytes and nbytes >= VIEWS_MIN_BYTES:
            raw = unpackb_views(buf, max_str_len)  # array data stays in ``buf``: no copy
        else:
            raw = msgpack.unpackb(buf, raw=False, use_list=True, strict_map_key=False,
                                  max_str_len=max_str_len)  # other max_*_len default to len(buf)
    except MalformedError as err:
        raise DecodeError("not_msgpack", " ".join(str(err).split())[:120]) from None
    except Exception as err:  # msgpack raises several types (ExtraData, ValueError, FormatError, ...)
        text = " ".join(str(err).split())[:120] or "malformed data"
        raise DecodeError("not_msgpack", f"{type(err).__name__}: {text}") from None
    if not isinstance(raw, dict):
        raise DecodeError("not_a_map", f"top level is {_tn(raw)}")
    version = raw.get("v")
    if not _is_int(version) or version != SCHEMA_VERSION:
        raise DecodeError("bad_version", f"v={_short(version)}, this decoder speaks v={SCHEMA_VERSION}")
    kind = raw.get("kind")
    if not isinstance(kind, str) or kind not in KINDS or (kinds is not None and kind not in kinds):
        allowed = kinds if kinds is not None else tuple(KINDS)
        raise DecodeError("unknown_kind", f"kind={_short(kind)}, expected one of {', '.join(allowed)}")
    body: dict[str, Any] = {}
    dims: dict[str, int] = {}
    for f in KINDS[kind]:
        if f.name not in raw:
            if f.required:
                raise DecodeError("missing_field", f"{kind}.{f.name}")
            continue
        body[f.name] = _check_field(f, raw[f.name], limits, dims)
    _check_semantics(kind, body, dims)
    return Message(kind=kind, body=body, nbytes=nbytes)


def _check_semantics(kind: str, body: dict[str, Any], dims: dict[str, int]) -> None:
    """Checks across fields that the per-field table cannot express."""
    if kind in ("rollout", "teacher"):
        if not body["obs"]:
            raise DecodeError("bad_value", f"{kind}.obs: no observation fields")
        if dims.get("T", 0) < 1 or dims.get("E", 0) < 1 or dims.get("A", 0) < 1:
            raise DecodeError("shape_mismatch", f"{kind}: T, E and A must be >= 1, got {dims}")
        if body["version"] < 0 or body["seq"] < 0:
            raise DecodeError("bad_value", f"{kind}: version and seq must be >= 0")
    if kind == "teacher" and not (body["mu_std"] > 0).all():
        raise DecodeError("bad_value", "teacher.mu_std: must be > 0")
    if kind == "weights" and body["version"] < 0:
        raise DecodeError("bad_value", "weights.version: must be >= 0")
