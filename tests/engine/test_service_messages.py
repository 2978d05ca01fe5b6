"""The engine protocol (roshi_engine.service.messages): round trips, validation, framing."""

from __future__ import annotations

import json
import math
import types
import typing
from dataclasses import fields, is_dataclass
from typing import Any, Literal, Union

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from roshi_engine.errors import RoshiError
from roshi_engine.link.registry import TrackerStatus
from roshi_engine.service import messages as m

ALL = sorted(m.MESSAGE_TYPES.values(), key=lambda c: c.TYPE)

_json_scalar = (st.none() | st.booleans() | st.integers(-2**53, 2**53)
                | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=8))
_json = st.recursive(_json_scalar, lambda ch: st.lists(ch, max_size=3)
                     | st.dictionaries(st.text(max_size=6), ch, max_size=3), max_leaves=8)


def _is_union(tp: Any) -> bool:
    return typing.get_origin(tp) in (Union, types.UnionType)


def strategy_for(tp: Any) -> st.SearchStrategy:
    """Values of annotation `tp` as the messages module accepts them."""
    if tp is Any:
        return _json
    if _is_union(tp):
        return st.one_of([strategy_for(a) if a is not type(None) else st.none()
                          for a in typing.get_args(tp)])
    origin = typing.get_origin(tp)
    if origin is Literal:
        return st.sampled_from(typing.get_args(tp))
    if tp is bool:
        return st.booleans()
    if tp is int:
        return st.integers(-2**63, 2**63)
    if tp is float:
        return st.floats(allow_nan=False, allow_infinity=False)
    if tp is str:
        return st.text(max_size=12)
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return st.lists(strategy_for(args[0]), max_size=3).map(tuple)
        return st.tuples(*(strategy_for(a) for a in args))
    if origin is dict or tp is dict:
        k, v = typing.get_args(tp) or (str, Any)
        keys = st.integers(0, 300) if k is int else st.text(max_size=6)
        return st.dictionaries(keys, strategy_for(v), max_size=3)
    if is_dataclass(tp):
        hints = m._hints(tp)
        return st.builds(tp, **{f.name: strategy_for(hints[f.name]) for f in fields(tp)})
    raise TypeError(tp)


def sample_value(tp: Any) -> Any:
    """One valid value of annotation `tp` (deterministic)."""
    if tp is Any:
        return None
    if _is_union(tp):
        return sample_value([a for a in typing.get_args(tp) if a is not type(None)][0])
    origin = typing.get_origin(tp)
    if origin is Literal:
        return typing.get_args(tp)[0]
    simple = {bool: False, int: 1, float: 1.5, str: "s"}
    if tp in simple:
        return simple[tp]
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return (sample_value(args[0]),)
        return tuple(sample_value(a) for a in args)
    if origin is dict or tp is dict:
        k, v = typing.get_args(tp) or (str, Any)
        return {1 if k is int else "k": sample_value(v)}
    if is_dataclass(tp):
        hints = m._hints(tp)
        return tp(**{f.name: sample_value(hints[f.name]) for f in fields(tp)})
    raise TypeError(tp)


def wrong_value(tp: Any) -> Any:
    """A JSON value that `tp` must reject (None if every value is fine)."""
    if tp is Any:
        return None
    if _is_union(tp):
        inner = [a for a in typing.get_args(tp) if a is not type(None)]
        return wrong_value(inner[0]) if len(inner) == 1 else None
    origin = typing.get_origin(tp)
    if origin is Literal:
        return "no-such-option"
    if tp is bool:
        return 1
    if tp is int:
        return True  # a bool is never an int
    if tp is float:
        return "1.5"
    if tp is str:
        return 5
    if origin is tuple or origin is dict or is_dataclass(tp):
        return "not a container"
    raise TypeError(tp)


# ------------------------------------------------------------------------------------------------
# the contract the studio codes against
# ------------------------------------------------------------------------------------------------

CONTRACT = {
    "hello": {"token", "client", "version"},
    "ping": set(),
    "connect_dongle": {"port", "protocol", "profile"},
    "disconnect_dongle": set(),
    "start_simulator": {"protocol", "motion", "n_trackers", "faults"},
    "stop_simulator": set(),
    "start_recording": {"session_dir", "subject", "subject_id", "height_m", "notes"},
    "stop_recording": set(),
    "add_marker": {"label"},
    "identify": {"tracker_id", "duration_ms"},
    "reset_tracker": {"tracker_id"},
    "list_sessions": {"root"},
    "session_info": {"path"},
    "get_state": set(),
    "shutdown": set(),
    "reply": {"ok", "result", "error"},
    "tracker_status": {"statuses", "summary", "t_ns"},
    "live_samples": {"t_ns", "quats", "arrival_ns"},
    "recording_state": {"recording", "session_dir", "elapsed_s", "samples", "bytes",
                        "data_rate_bps", "free_disk_bytes", "time_left_s", "markers"},
    "link_state": {"connected", "port", "protocol", "simulator"},
    "warning": {"kind", "tracker_id", "message"},
    "progress": {"task", "fraction", "message"},
    "error": {"message"},
    "log": {"level", "message"},
    "calibrate": {"session", "method", "from_t"},
    "check_calibration": {"session"},
    "process": {"sessions", "method", "prior", "device", "force"},
    "export": {"session", "format", "out", "fps", "method"},
    "retarget": {"session", "out", "robot", "robot_model", "fps"},
    "trim_session": {"session", "out", "from_t", "to_t"},
    "split_session": {"session", "out_root", "at"},
    "write_rerun": {"session", "out", "spawn"},
    "cancel_job": {"job_id"},
    "list_jobs": set(),
    "edit_marker": {"session", "target_t_utc_ns", "new_label", "new_at", "delete"},
    "job": {"job_id", "kind", "state", "fraction", "message", "result", "error", "args"},
}


def test_message_types_and_fields_match_the_contract():
    assert m.PROTOCOL_VERSION == 2
    assert {t: {f.name for f in fields(c)} for t, c in m.MESSAGE_TYPES.items()} == CONTRACT
    assert all(c.KIND == "command" for c in m.COMMANDS.values())
    assert all(c.KIND == "event" for c in m.EVENTS.values())
    assert m.Reply.KIND == "reply"
    lossy = {t for t, c in m.EVENTS.items() if c.LOSSY}
    assert lossy == {"tracker_status", "live_samples", "recording_state"}


# ------------------------------------------------------------------------------------------------
# round trips
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.TYPE)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), mid=st.none() | st.integers(0, 2**53))
def test_every_message_round_trips_through_a_frame(cls, data, mid):
    msg = data.draw(strategy_for(cls))
    frame = m.encode_frame(msg, mid)
    (payload,) = m.FrameDecoder().feed(frame)
    back, back_id = m.decode_payload(payload)
    assert back == msg and type(back) is cls and back_id == mid
    env = json.loads(payload)
    assert env["v"] == m.PROTOCOL_VERSION and env["type"] == cls.TYPE and env["id"] == mid
    assert cls.from_json(env) == msg
    assert cls.from_body(env["body"]) == msg


def test_defaults_fill_missing_optional_fields():
    msg, mid = m.parse_message({"v": 2, "type": "connect_dongle", "id": 3, "body": {}})
    assert msg == m.ConnectDongle(port=None, protocol="auto", profile=None) and mid == 3
    msg, _ = m.parse_message({"v": 2, "type": "start_recording", "id": 1,
                              "body": {"session_dir": "/data/take", "height_m": 2}})
    assert msg.height_m == 2.0 and isinstance(msg.height_m, float) and msg.subject == ""


def test_tracker_status_event_carries_typed_statuses():
    ts = TrackerStatus(3, "right_upper_arm", True, 99.5, 0.5, 0.012, 1000, 5, 14.0, 3.61,
                       False, -70.0, "1.0.0", (1.0, 0.0, 0.0, 0.0), "uncalibrated",
                       ("battery low 14%",))
    ev = m.TrackerStatusEvent(statuses=(ts,), summary="1/9 trackers", t_ns=123)
    body = ev.to_json()["body"]
    assert body["statuses"][0]["quat_wxyz"] == [1.0, 0.0, 0.0, 0.0]
    assert "state" not in body["statuses"][0]  # derived: TrackerStatus.state
    back, _ = m.parse_message(json.loads(json.dumps(ev.to_json())))
    assert back.statuses[0] == ts and back.statuses[0].state == "WARN"


def test_int_keyed_maps_travel_as_string_keys():
    ev = m.LiveSamplesEvent(t_ns=5, quats={7: (1.0, 0.0, 0.0, 0.0)}, arrival_ns={7: 4})
    body = ev.to_json()["body"]
    assert body["quats"] == {"7": [1.0, 0.0, 0.0, 0.0]} and body["arrival_ns"] == {"7": 4}
    body["quats"] = {"seven": [1, 0, 0, 0]}
    with pytest.raises(m.ProtocolError, match="live_samples.quats"):
        m.parse_message({"v": 2, "type": "live_samples", "id": None, "body": body})


# ------------------------------------------------------------------------------------------------
# validation
# ------------------------------------------------------------------------------------------------


def _cases():
    for cls in ALL:
        hints = m._hints(cls)
        for f in fields(cls):
            bad = wrong_value(hints[f.name])
            if bad is not None:
                yield pytest.param(cls, f.name, bad, id=f"{cls.TYPE}.{f.name}")


@pytest.mark.parametrize("cls,name,bad", list(_cases()))
def test_a_mistyped_field_is_a_protocol_error_naming_it(cls, name, bad):
    env = sample_value(cls).to_json(1)
    env["body"][name] = bad
    with pytest.raises(m.ProtocolError) as err:
        m.parse_message(env)
    assert isinstance(err.value, RoshiError)
    text = str(err.value)
    assert f"{cls.TYPE}.{name}" in text and "\n" not in text


@pytest.mark.parametrize("cls", [c for c in ALL if any(
    f.default is f.default_factory for f in fields(c))], ids=lambda c: c.TYPE)
def test_a_missing_required_field_is_an_error(cls):
    required = [f.name for f in fields(cls) if f.default is f.default_factory]
    env = sample_value(cls).to_json(None)
    del env["body"][required[0]]
    with pytest.raises(m.ProtocolError, match=f"{cls.TYPE}.{required[0]}.*missing"):
        m.parse_message(env)


def test_unknown_things_are_rejected():
    ok = m.Ping().to_json(1)
    m.parse_message(ok)
    for env, where in [
        ({**ok, "type": "format_disk"}, "unknown message type"),
        ({**ok, "v": 1}, "field 'v'"),
        ({**ok, "v": True}, "field 'v'"),
        ({k: v for k, v in ok.items() if k != "v"}, "field 'v'"),
        ({**ok, "id": "1"}, "field 'id'"),
        ({**ok, "id": False}, "field 'id'"),
        ({**ok, "body": []}, "field 'body'"),
        ({k: v for k, v in ok.items() if k != "body"}, "field 'body'"),
        ({**ok, "extra": 1}, "field 'extra'"),
        ({**ok, "body": {"surprise": 1}}, "ping.surprise"),
        ([ok], "JSON object"),
    ]:
        with pytest.raises(m.ProtocolError, match=where):
            m.parse_message(env)
    with pytest.raises(m.ProtocolError, match="expected 'ping'"):
        m.Ping.from_json(m.Shutdown().to_json())
    nested = m.TrackerStatusEvent(statuses=(), summary="", t_ns=0).to_json()
    nested["body"]["statuses"] = [{"tracker_id": 1}]
    with pytest.raises(m.ProtocolError, match=r"statuses\[0\]\.segment.*missing"):
        m.parse_message(nested)


def test_non_finite_floats_never_travel():
    with pytest.raises(m.ProtocolError, match="elapsed_s"):
        m.encode_frame(m.RecordingStateEvent(recording=True, elapsed_s=math.nan))
    with pytest.raises(m.ProtocolError, match="finite"):
        m.parse_message({"v": 2, "type": "progress", "id": None,
                         "body": {"task": "x", "fraction": math.inf}})
    payload = b'{"v":1,"type":"progress","id":null,"body":{"task":"x","fraction":NaN}}'
    with pytest.raises(m.ProtocolError, match="not JSON"):
        m.decode_payload(payload)


def test_encoding_validates_what_the_engine_sends():
    with pytest.raises(m.ProtocolError, match="kind"):
        m.encode_frame(m.WarningEvent(kind="meltdown", tracker_id=None, message=""))  # type: ignore[arg-type]
    with pytest.raises(m.ProtocolError, match="id"):
        m.Ping().to_json("7")  # type: ignore[arg-type]


@pytest.mark.parametrize("payload,match", [
    (b"\xff\xfe", "UTF-8"), (b"{", "not JSON"), (b"[]", "JSON object"), (b"", "not JSON")])
def test_bad_payloads(payload, match):
    with pytest.raises(m.ProtocolError, match=match):
        m.decode_payload(payload)


# ------------------------------------------------------------------------------------------------
# framing
# ------------------------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(labels=st.lists(st.text(max_size=30), min_size=1, max_size=8),
       cuts=st.lists(st.integers(0, 2000), max_size=10))
def test_frames_reassemble_from_any_split(labels, cuts):
    msgs = [m.AddMarker(label=s) for s in labels]
    stream = b"".join(m.encode_frame(x, i) for i, x in enumerate(msgs))
    points = sorted({c % (len(stream) + 1) for c in cuts})
    dec = m.FrameDecoder()
    out = []
    prev = 0
    for p in points + [len(stream)]:
        out += dec.feed(stream[prev:p])
        prev = p
    assert [m.decode_payload(p) for p in out] == [(x, i) for i, x in enumerate(msgs)]
    assert dec.pending == 0


def test_oversized_frames_are_refused():
    dec = m.FrameDecoder(max_bytes=100)
    with pytest.raises(m.ProtocolError, match="frame"):
        dec.feed(m.HEADER.pack(101))
    assert m.FrameDecoder(max_bytes=100).feed(m.HEADER.pack(2) + b"{}") == [b"{}"]
    big = m.Reply(ok=True, result={"x": "y" * (m.MAX_FRAME_BYTES + 1)})
    with pytest.raises(m.ProtocolError, match="frame"):
        m.encode_frame(big)


def test_header_is_four_bytes_big_endian():
    frame = m.encode_frame(m.Ping(), 1)
    n = int.from_bytes(frame[:4], "big")
    assert n == len(frame) - 4
    assert json.loads(frame[4:]) == {"v": 2, "type": "ping", "id": 1, "body": {}}
