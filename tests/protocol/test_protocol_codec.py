"""Codec: round trip of every kind (property-based), every rejection reason, and fuzzing."""

from __future__ import annotations

import math
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from wire_samples import BODIES

from protocol import codec, msgview, schema
from protocol.codec import REASONS, DecodeError, Limits, Message, decode, encode

FAST = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# --- strategies -----------------------------------------------------------------------------------------------


def _elements(dtype: str, positive: bool = False) -> st.SearchStrategy:
    if dtype in schema.FLOAT_DTYPES:
        width = np.dtype(dtype).itemsize * 8
        lo = 0.5 if positive else -1e3
        return st.floats(lo, 1e3, width=width, allow_nan=False, allow_infinity=False)
    return hnp.from_dtype(np.dtype(dtype))


def _array(dtype: str, shape: tuple[int, ...], positive: bool = False) -> st.SearchStrategy[np.ndarray]:
    return hnp.arrays(np.dtype(dtype), shape, elements=_elements(dtype, positive))


_names = st.from_regex(r"[a-z][a-z0-9_.]{0,12}", fullmatch=True)
_text = st.text(max_size=24)
_small_int = st.integers(0, 2**62)
_finite = st.floats(-1e12, 1e12, allow_nan=False)
_trailing = st.lists(st.integers(0, 3), max_size=2).map(tuple)


@st.composite
def _obs(draw: st.DrawFn, T: int, E: int) -> dict[str, np.ndarray]:
    names = draw(st.lists(_names, min_size=1, max_size=3, unique=True))
    return {n: draw(_array(draw(st.sampled_from(schema._OBS_DTYPES)), (T, E, *draw(_trailing)))) for n in names}


@st.composite
def chunk_bodies(draw: st.DrawFn, kind: str) -> dict[str, Any]:
    """A valid rollout or teacher body with random T, E, A and observation fields of every allowed dtype."""
    T, E, A = draw(st.integers(1, 4)), draw(st.integers(1, 3)), draw(st.integers(1, 3))
    dims = {"T": T, "E": E, "A": A}
    body: dict[str, Any] = {"actor": draw(_text), "seq": draw(_small_int), "version": draw(_small_int),
                            "obs": draw(_obs(T, E))}
    for f in schema.KINDS[kind]:
        if f.type != "array" or (not f.required and draw(st.booleans())):
            continue
        shape = tuple(dims[d] for d in f.shape)
        body[f.name] = draw(_array(f.dtypes[0], shape, positive=f.name == "mu_std"))
    return body


@st.composite
def weights_bodies(draw: st.DrawFn) -> dict[str, Any]:
    names = draw(st.lists(_names, min_size=0, max_size=4, unique=True))
    params = {}
    for n in names:
        dtype = draw(st.sampled_from(schema.FLOAT_DTYPES + schema.INT_DTYPES))
        shape = tuple(draw(st.lists(st.integers(0, 4), max_size=3)))  # includes 0-d buffers
        params[n] = draw(_array(dtype, shape))
    plain = st.recursive(st.none() | st.booleans() | _small_int | _finite | _text,
                         lambda inner: st.lists(inner, max_size=3) | st.dictionaries(_names, inner, max_size=3),
                         max_leaves=8)
    return {"version": draw(_small_int), "params": params, "spec": draw(st.dictionaries(_names, plain, max_size=4)),
            "net": draw(st.dictionaries(_names, plain, max_size=4)), "algo": draw(_text), "time": draw(_finite)}


def _scalar_bodies(kind: str) -> st.SearchStrategy[dict[str, Any]]:
    by_type = {
        "int": _small_int, "float": _finite, "str": _text, "bool": st.booleans(),
        "floats": st.dictionaries(_text, _finite, max_size=5),
        "scalars": st.dictionaries(_text, st.booleans() | _small_int | _finite | _text, max_size=5),
    }
    return st.fixed_dictionaries(
        {f.name: st.sampled_from(f.choices) if f.choices else by_type[f.type] for f in schema.KINDS[kind]}
    )


# --- round trip -----------------------------------------------------------------------------------------------


def _assert_same(sent: Any, got: Any, path: str = "") -> None:
    if isinstance(sent, np.ndarray):
        assert isinstance(got, np.ndarray), path
        assert got.dtype == sent.dtype and got.shape == sent.shape, path
        np.testing.assert_array_equal(got, sent, err_msg=path)
        assert not got.flags.writeable and not got.flags.owndata, f"{path}: expected a read-only view"
    elif isinstance(sent, dict):
        assert isinstance(got, dict) and set(got) == set(sent), path
        for key in sent:
            _assert_same(sent[key], got[key], f"{path}.{key}")
    elif isinstance(sent, float):
        assert got == sent, path
    else:
        assert got == sent and type(got) is type(sent), path


def _round_trip(kind: str, body: dict[str, Any]) -> Message:
    buf = encode(kind, **body)
    msg = decode(buf)
    assert msg.kind == kind and msg.nbytes == len(buf)
    _assert_same(body, msg.body, kind)
    return msg


@pytest.mark.parametrize("kind", sorted(schema.KINDS))
def test_fixed_sample_of_every_kind_round_trips(kind: str) -> None:
    _round_trip(kind, BODIES[kind]())


@st.composite
def act_bodies(draw: st.DrawFn) -> dict[str, Any]:
    names = draw(st.lists(_names, min_size=1, max_size=3, unique=True))
    return {"obs": {n: draw(_array(draw(st.sampled_from(schema._OBS_DTYPES)), draw(_trailing))) for n in names}}


@st.composite
def action_bodies(draw: st.DrawFn) -> dict[str, Any]:
    return {"action": draw(_array("float32", (draw(st.integers(1, 3)),))), "version": draw(_small_int),
            "infer_ms": draw(_finite)}


def test_every_kind_has_a_round_trip_strategy() -> None:
    assert set(schema.KINDS) == {"rollout", "teacher", "weights", "stats", "episode", "control", "act", "action"}


@FAST
@given(body=act_bodies())
def test_act_round_trip(body: dict[str, Any]) -> None:
    _round_trip("act", body)


@FAST
@given(body=action_bodies())
def test_action_round_trip(body: dict[str, Any]) -> None:
    _round_trip("action", body)


@FAST
@given(body=chunk_bodies("rollout"))
def test_rollout_round_trip(body: dict[str, Any]) -> None:
    _round_trip("rollout", body)


@FAST
@given(body=chunk_bodies("teacher"))
def test_teacher_round_trip(body: dict[str, Any]) -> None:
    _round_trip("teacher", body)


@FAST
@given(body=weights_bodies())
def test_weights_round_trip(body: dict[str, Any]) -> None:
    _round_trip("weights", body)


@FAST
@given(data=st.data(), kind=st.sampled_from(["stats", "episode", "control"]))
def test_event_round_trip(data: st.DataObject, kind: str) -> None:
    _round_trip(kind, data.draw(_scalar_bodies(kind)))


def test_every_allowed_dtype_is_covered_by_the_strategies() -> None:
    covered = set(schema._OBS_DTYPES) | set(schema.FLOAT_DTYPES) | set(schema.INT_DTYPES)
    assert covered == set(schema.ALLOWED_DTYPES)


def test_non_contiguous_and_big_endian_arrays_encode_as_little_endian_c_order() -> None:
    body = BODIES["weights"]()
    base = np.arange(24, dtype=">f4").reshape(4, 6)
    body["params"] = {"strided": base[:, ::2], "big": base, "scalar": np.array(2.5, ">f8")}
    msg = decode(encode("weights", **body))
    np.testing.assert_array_equal(msg["params"]["strided"], base[:, ::2])
    np.testing.assert_array_equal(msg["params"]["big"], base)
    assert msg["params"]["scalar"].shape == () and msg["params"]["scalar"] == 2.5
    raw = msgpack.unpackb(encode("weights", **body))
    assert raw["params"]["big"]["data"][:4] == np.float32(0).tobytes() and raw["params"]["big"]["shape"] == [4, 6]
    assert raw["params"]["big"]["data"][4:8] == b"\x00\x00\x80\x3f"  # 1.0f little-endian


def test_encode_refuses_what_the_wire_cannot_carry() -> None:
    with pytest.raises(ValueError, match="unknown kind"):
        encode("nope")
    with pytest.raises(TypeError, match="not allowed on the wire"):
        encode("stats", x=np.zeros(2, np.complex64))
    with pytest.raises(TypeError):
        encode("stats", x=object())


def test_kinds_filter_rejects_other_kinds() -> None:
    buf = encode("stats", **BODIES["stats"]())
    assert decode(buf, kinds=("stats",)).kind == "stats"
    with pytest.raises(DecodeError, match="^unknown_kind: kind='stats', expected one of weights$"):
        decode(buf, kinds=("weights",))


def test_limits_from_dict_rejects_unknown_keys() -> None:
    assert Limits.from_dict({"max_str_len": 10}).max_str_len == 10
    with pytest.raises(ValueError, match="unknown Limits keys"):
        Limits.from_dict({"max_bytes": 1})


# --- every rejection reason -----------------------------------------------------------------------------------


def _raw(kind_: str, **changes: Any) -> dict[str, Any]:
    """A valid message as plain msgpack-able data, with fields changed (None deletes)."""
    raw = msgpack.unpackb(encode(kind_, **BODIES[kind_]()))
    for key, value in changes.items():
        if value is None:
            del raw[key]
        else:
            raw[key] = value
    return raw


def _arr(dtype: str, shape: list[int], data: bytes | None = None) -> dict[str, Any]:
    if data is None:
        data = np.zeros(shape, dtype).tobytes()
    return {"dtype": dtype, "shape": shape, "data": data}


def _pack(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


_STATS = encode("stats", **BODIES["stats"]())
_NAN_REWARDS = _arr("float32", [3, 2], np.full((3, 2), np.nan, np.float32).tobytes())

# reason -> list of (wire bytes, limits, the exact one-line message)
REJECTS: dict[str, list[tuple[bytes, Limits, str]]] = {
    "too_large": [(_STATS, Limits(max_message_bytes=10), f"too_large: {len(_STATS)} bytes > 10")],
    "not_msgpack": [
        (b"\xc1", Limits(), "not_msgpack: FormatError: malformed data"),  # 0xc1 is never used
        (_pack({"v": 1}) + b"\x00", Limits(), "not_msgpack: ExtraData: unpack(b) received extra data."),
        (b"\x92\x01", Limits(), "not_msgpack: ValueError: Unpack failed: incomplete input"),
    ],
    "not_a_map": [
        (_pack([1, "rollout"]), Limits(), "not_a_map: top level is list"),
        (_pack(_raw("rollout", obs=[1])), Limits(), "not_a_map: obs: expected a map, got list"),
    ],
    "bad_version": [
        (_pack(_raw("stats", v=2)), Limits(), "bad_version: v=2, this decoder speaks v=1"),
        (_pack(_raw("stats", v=None)), Limits(), "bad_version: v=None, this decoder speaks v=1"),
        (_pack(_raw("stats", v=True)), Limits(), "bad_version: v=True, this decoder speaks v=1"),
    ],
    "unknown_kind": [
        (_pack(_raw("stats", kind="gossip")), Limits(),
         "unknown_kind: kind='gossip', expected one of rollout, teacher, weights, stats, episode, control, act, "
         "action"),
    ],
    "missing_field": [(_pack(_raw("rollout", logp=None)), Limits(), "missing_field: rollout.logp")],
    "bad_type": [
        (_pack(_raw("rollout", seq="4")), Limits(), "bad_type: seq: expected int, got str"),
        (_pack(_raw("stats", time="now")), Limits(), "bad_type: time: expected float, got str"),
        (_pack(_raw("episode", terminated=1)), Limits(), "bad_type: terminated: expected bool, got int"),
        (_pack(_raw("stats", role=3)), Limits(), "bad_type: role: expected str, got int"),
        (_pack(_raw("stats", values={"x": "1"})), Limits(), "bad_type: values.x: expected a number"),
        (_pack(_raw("stats", values={1: 1.0})), Limits(), "bad_type: values: map keys must be str"),
        (_pack(_raw("control", args={"n": [1]})), Limits(), "bad_type: args.n: expected int, float, str or bool"),
    ],
    "bad_array": [
        (_pack(_raw("rollout", rewards={"dtype": "float32", "shape": [3, 2]})), Limits(),
         "bad_array: rewards: an array is a map with exactly dtype, shape, data"),
        (_pack(_raw("rollout", rewards=_arr("float32", [3, -2], b""))), Limits(),
         "bad_array: rewards: shape must be a list of at most 8 non-negative ints"),
        (_pack(_raw("rollout", rewards=_arr("float32", [3, 2], "text"))), Limits(),
         "bad_array: rewards: data must be bin"),
        (_pack(_raw("rollout", rewards=_arr("float32", [3, 2], b"\x00" * 23))), Limits(),
         "bad_array: rewards: shape [3, 2] x 4 B != 23 data bytes"),
    ],
    "bad_dtype": [
        (_pack(_raw("rollout", rewards=_arr("float64", [3, 2]))), Limits(),
         "bad_dtype: rewards: dtype float64 not in float32"),
        (_pack(_raw("rollout", rewards=_arr("object", [3, 2], b""))), Limits(),
         "bad_dtype: rewards: dtype 'object' not allowed"),
        (_pack(_raw("rollout", obs={"x": _arr("int64", [3, 2])})), Limits(),
         "bad_dtype: obs.x: dtype int64 not in uint8, float32, float64, float16, int8, int16, int32, bool"),
    ],
    "too_many_elements": [
        (_pack(_raw("rollout")), Limits(max_array_elements=10),
         "too_many_elements: obs.state: 30 elements > 10"),
        (_pack(_raw("weights", params={"p": _arr("float32", [0, 2**40], b"")})), Limits(),
         f"too_many_elements: params.p: dimension {2**40} > {Limits().max_array_elements}"),
    ],
    "shape_mismatch": [
        (_pack(_raw("rollout", rewards=_arr("float32", [3, 3]))), Limits(),
         "shape_mismatch: rewards: E=3 but another field has E=2"),
        (_pack(_raw("rollout", rewards=_arr("float32", [6]))), Limits(),
         "shape_mismatch: rewards: shape [6] does not match ['T', 'E']"),
        (_pack(_raw("rollout", obs={"x": _arr("float32", [3])})), Limits(),
         "shape_mismatch: obs.x: shape [3] does not match ['T', 'E', '...']"),
    ],
    "non_finite": [
        (_pack(_raw("rollout", rewards=_NAN_REWARDS)), Limits(), "non_finite: rewards: contains NaN or inf"),
        (_pack(_raw("stats", time=math.inf)), Limits(), "non_finite: time: inf"),
        (_pack(_raw("control", args={"lr": math.nan})), Limits(), "non_finite: args.lr: nan"),
    ],
    "bad_value": [
        (_pack(_raw("control", command="explode")), Limits(),
         "bad_value: command: 'explode' not one of scale, set, pause, resume, checkpoint, stop"),
        (_pack(_raw("stats", role="x" * 20)), Limits(max_str_len=8), "bad_value: role: string of 20 chars > 8"),
        (_pack(_raw("stats", values={str(i): i for i in range(9)})), Limits(max_map_len=8),
         "bad_value: values: 9 entries > 8"),
        (_pack(_raw("rollout", obs={})), Limits(), "bad_value: rollout.obs: no observation fields"),
        (_pack(_raw("rollout", seq=-1)), Limits(), "bad_value: rollout: version and seq must be >= 0"),
        (_pack(_raw("weights", version=-1)), Limits(), "bad_value: weights.version: must be >= 0"),
        (_pack(_raw("teacher", mu_std=_arr("float32", [3, 2, 2]))), Limits(), "bad_value: teacher.mu_std: must be > 0"),
        (_pack(_raw("rollout", terminated=_arr("bool", [3, 2], b"\x02" * 6))), Limits(),
         "bad_value: terminated: bool bytes must be 0 or 1"),
    ],
}


def test_every_reason_has_a_rejection_test() -> None:
    assert list(REJECTS) == list(REASONS)


@pytest.mark.parametrize(
    ("reason", "buf", "limits", "message"),
    [(reason, *case) for reason, cases in REJECTS.items() for case in cases],
    ids=[f"{reason}-{i}" for reason, cases in REJECTS.items() for i in range(len(cases))],
)
def test_rejection_reason_and_message(reason: str, buf: bytes, limits: Limits, message: str) -> None:
    with pytest.raises(DecodeError) as info:
        decode(buf, limits)
    err = info.value
    assert err.reason == reason
    assert str(err) == message
    assert "\n" not in str(err) and len(str(err)) < 300


def test_shape_dims_are_shared_across_fields_and_obs() -> None:
    raw = _raw("rollout", obs={"a": _arr("uint8", [3, 2, 4]), "b": _arr("float32", [3, 5])})
    with pytest.raises(DecodeError, match="^shape_mismatch: obs.b: E=5 but another field has E=2$"):
        decode(_pack(raw))


def test_optional_dagger_labels_are_validated_when_present() -> None:
    body = BODIES["rollout"]()
    body["teacher_mean"] = np.zeros((3, 2, 2), np.float32)
    assert "teacher_mean" in decode(encode("rollout", **body)).body
    body["teacher_std"] = np.zeros((3, 2, 3), np.float32)
    with pytest.raises(DecodeError, match="^shape_mismatch: teacher_std: A=3 but another field has A=2$"):
        decode(encode("rollout", **body))
    del body["teacher_std"]
    body["label_weight"] = np.array([[1.0, 0.0]] * 3, np.float32)  # [T, E]: the labeller abstained on env 1
    assert decode(encode("rollout", **body)).body["label_weight"].tolist() == [[1.0, 0.0]] * 3
    body["label_weight"] = np.ones((3, 5), np.float32)
    with pytest.raises(DecodeError, match="^shape_mismatch: label_weight: E=5 but another field has E=2$"):
        decode(encode("rollout", **body))
    body["label_weight"] = np.full((3, 2), np.nan, np.float32)
    with pytest.raises(DecodeError, match="non_finite"):
        decode(encode("rollout", **body))


# --- fuzzing: nothing but DecodeError ---------------------------------------------------------------------------

_VALID = [encode(kind, **make()) for kind, make in sorted(BODIES.items())]
_plain = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text(max_size=8)
    | st.binary(max_size=16),
    lambda inner: st.lists(inner, max_size=3)
    | st.dictionaries(st.text(max_size=6) | st.integers(-(2**63), 2**63 - 1), inner, max_size=3),
    max_leaves=6,
)


def _decode_or_reject(buf: bytes) -> None:
    try:
        decode(buf)
    except DecodeError as err:
        assert err.reason in REASONS and "\n" not in str(err)


@settings(max_examples=300, deadline=None)
@given(buf=st.binary(max_size=256))
def test_random_bytes_only_raise_decode_error(buf: bytes) -> None:
    _decode_or_reject(buf)


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_byte_mutations_of_valid_messages_only_raise_decode_error(data: st.DataObject) -> None:
    buf = bytearray(data.draw(st.sampled_from(_VALID)))
    for _ in range(data.draw(st.integers(1, 4))):
        pos = data.draw(st.integers(0, len(buf) - 1))
        op = data.draw(st.sampled_from(["flip", "insert", "delete", "truncate"]))
        if op == "flip":
            buf[pos] = data.draw(st.integers(0, 255))
        elif op == "insert":
            buf[pos:pos] = data.draw(st.binary(min_size=1, max_size=4))
        elif op == "delete" and len(buf) > 1:
            del buf[pos]
        elif op == "truncate":
            del buf[max(pos, 1):]
    _decode_or_reject(bytes(buf))


def _paths(obj: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix] if prefix else []
    if isinstance(obj, dict):
        for key, value in obj.items():
            out += _paths(value, (*prefix, key))
    return out


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_structured_mutations_only_raise_decode_error(data: st.DataObject) -> None:
    raw = msgpack.unpackb(data.draw(st.sampled_from(_VALID)))
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from(_paths(raw)))
        parent = raw
        for key in path[:-1]:
            parent = parent[key]
        if data.draw(st.booleans()):
            parent[path[-1]] = data.draw(_plain)
        else:
            del parent[path[-1]]
        if not _paths(raw):
            break
    _decode_or_reject(msgpack.packb(raw, use_bin_type=True))


# --- the zero-copy reader (protocol.msgview) agrees with msgpack ------------------------------------------------


def _outcome(buf: bytes, views: bool) -> Any:
    """decode's result through msgview (views=True) or msgpack.unpackb, as comparable plain data."""
    old = codec.VIEWS_MIN_BYTES
    codec.VIEWS_MIN_BYTES = 0 if views else 1 << 62
    try:
        msg = decode(buf)
    except DecodeError as err:
        return ("rejected", err.reason)
    finally:
        codec.VIEWS_MIN_BYTES = old

    def plain(x: Any) -> Any:
        if isinstance(x, np.ndarray):
            return ("array", x.dtype.str, x.shape, x.tobytes())
        if isinstance(x, dict):
            return {k: plain(v) for k, v in x.items()}
        if isinstance(x, list):
            return [plain(v) for v in x]
        return repr(x) if isinstance(x, float) else x  # NaN == NaN

    return ("accepted", msg.kind, plain(msg.body))


def _repack(x: Any) -> bytes:
    return msgpack.packb(x, use_bin_type=True, default=lambda o: bytes(o) if isinstance(o, memoryview) else str(o))


def test_big_messages_decode_as_views_of_the_payload() -> None:
    body = BODIES["weights"](size=1 << 16)
    buf = encode("weights", **body)
    assert len(buf) >= codec.VIEWS_MIN_BYTES
    arr = decode(buf)["params"]["pi.weight"]
    assert arr.base is not None and not arr.flags.writeable
    assert np.shares_memory(arr, np.frombuffer(buf, np.uint8)), "expected a view into the payload bytes"
    np.testing.assert_array_equal(arr, body["params"]["pi.weight"])


def test_free_form_maps_hold_bytes_not_views() -> None:
    body = BODIES["weights"]()
    body["spec"] = {"blob": b"x" * 5000, "nested": [{"b": b"y" * 2000}]}
    buf = encode("weights", **body)
    for views in (True, False):
        assert _outcome(buf, views)[2]["spec"] == {"blob": b"x" * 5000, "nested": [{"b": b"y" * 2000}]}
    codec.VIEWS_MIN_BYTES, old = 0, codec.VIEWS_MIN_BYTES
    try:
        assert type(decode(buf)["spec"]["blob"]) is bytes
    finally:
        codec.VIEWS_MIN_BYTES = old


@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_msgview_and_msgpack_agree_on_valid_and_mutated_messages(data: st.DataObject) -> None:
    buf = bytearray(data.draw(st.sampled_from(_VALID)))
    for _ in range(data.draw(st.integers(0, 3))):
        pos = data.draw(st.integers(0, len(buf) - 1))
        buf[pos] = data.draw(st.integers(0, 255))
    assert _outcome(bytes(buf), True) == _outcome(bytes(buf), False)


@settings(max_examples=200, deadline=None)
@given(value=_plain)
def test_msgview_reads_any_msgpack_value_like_msgpack(value: Any) -> None:
    buf = msgpack.packb(value, use_bin_type=True)
    got, expected = msgview.unpackb_views(buf, max_str_len=1 << 16), msgpack.unpackb(buf, strict_map_key=False)
    assert _repack(got) == _repack(expected)  # compares NaN too


@settings(max_examples=300, deadline=None)
@given(buf=st.binary(max_size=64))
def test_msgview_rejects_what_msgpack_rejects(buf: bytes) -> None:
    try:
        expected = msgpack.unpackb(buf, strict_map_key=False, max_str_len=1 << 16)
    except Exception:
        with pytest.raises(msgview.MalformedError):
            msgview.unpackb_views(buf, max_str_len=1 << 16)
    else:
        assert _repack(msgview.unpackb_views(buf, max_str_len=1 << 16)) == _repack(expected)


def test_encoder_reuses_one_buffer_and_matches_encode() -> None:
    encoder = codec.MessageEncoder()
    small, big = BODIES["stats"](), BODIES["weights"](size=1 << 12)
    for body, kind in ((big, "weights"), (small, "stats"), (big, "weights")):
        out = encoder.encode(kind, **body)
        assert isinstance(out, bytearray) and bytes(out) == encode(kind, **body)
    assert encoder.encode("stats", **small) is out, "one buffer, reused"


def test_encode_is_byte_identical_to_msgpack_packb() -> None:
    for kind, make in BODIES.items():
        body = make()
        assert encode(kind, **body) == msgpack.packb({"v": 1, "kind": kind, **body}, default=codec._default,
                                                     use_bin_type=True)
