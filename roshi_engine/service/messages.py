"""The engine ↔ client protocol, defined once: typed, versioned messages (docs/engine.md).

Framing on the socket: a 4-byte big-endian length, then that many bytes of UTF-8 JSON holding
one object, the envelope::

    {"v": 1, "type": "<name>", "id": <int request id or null>, "body": {...}}

Commands go client → engine (each with a request id); the engine answers every command with a
`Reply` carrying the same id. Events go engine → every authenticated client with id null.

Every message is a frozen dataclass with a `TYPE` and typed fields. `to_json(id)` builds the
envelope, `from_json(obj)` / `parse_message(obj)` validate one: an unknown type, a missing,
unknown or mistyped field, or a different `v` raises `ProtocolError` (a one-line `RoshiError`
naming the field). Validation follows the field annotations, so adding a field here is all it
takes to add it to the protocol (and any change to a message bumps `PROTOCOL_VERSION`).

JSON mapping: str/int/float/bool as themselves (an int is accepted for a float, a bool is never
an int), None as null, tuples as arrays, dicts with int keys as objects with decimal-string
keys, nested dataclasses (`TrackerStatus`, `MarkerInfo`) as objects of their fields. Floats are
finite: an unknown value is null, never NaN.
"""

from __future__ import annotations

import json
import math
import struct
import sys
import types
import typing
from dataclasses import MISSING, dataclass, fields, is_dataclass
from typing import Any, ClassVar, Literal, Union

from roshi_engine.errors import RoshiError
from roshi_engine.link.registry import TrackerStatus

PROTOCOL_VERSION = 2
"""Version of this protocol ("v" of every envelope). Any change to a message bumps it; the
engine refuses a hello with another version."""
MAX_FRAME_BYTES = 16 * 1024 * 1024
"""Largest JSON payload accepted in one frame (bytes); a longer frame closes the connection."""
HEADER = struct.Struct(">I")
"""The frame header: payload length, 4 bytes big-endian."""

LinkProtocol = Literal["auto", "ascii", "binary"]
SimProtocol = Literal["ascii", "binary"]
Motion = Literal["walk", "squat", "wave", "mixed"]
LogLevel = Literal["debug", "info", "warning", "error"]
JobState = Literal["queued", "running", "done", "failed", "cancelled"]
CalibrationMethodName = Literal["auto", "vision", "pose", "motion"]
Device = Literal["cpu", "cuda"]
WarningKind = Literal["tracker_lost", "tracker_back", "battery_low", "link_lost", "link_back",
                      "disk_low", "disk_full"]


class ProtocolError(RoshiError):
    """A message that breaks the protocol: bad framing, unknown type, missing/bad field."""


# ------------------------------------------------------------------------------------------------
# validation and conversion by annotation
# ------------------------------------------------------------------------------------------------

_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    h = _HINTS.get(cls)
    if h is None:
        module = sys.modules[cls.__module__]
        h = typing.get_type_hints(cls, globalns=vars(module))
        h = {f.name: h[f.name] for f in fields(cls)}
        _HINTS[cls] = h
    return h


def _describe(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + "..."


def _is_union(tp: Any) -> bool:
    return typing.get_origin(tp) in (Union, types.UnionType)


def _from(value: Any, tp: Any, where: str) -> Any:
    """`value` (decoded JSON) checked against annotation `tp` and converted to its Python form."""
    if tp is Any:
        return value
    if _is_union(tp):
        args = typing.get_args(tp)
        if value is None:
            if type(None) in args:
                return None
            raise ProtocolError("must not be null", field=where)
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _from(value, a, where)
            except ProtocolError as e:
                errors.append(e)
        raise errors[0]
    origin = typing.get_origin(tp)
    if origin is Literal:
        options = typing.get_args(tp)
        if isinstance(value, str) and value in options:
            return value
        raise ProtocolError(f"is {_describe(value)}; expected one of "
                            + ", ".join(repr(o) for o in options), field=where)
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ProtocolError(f"is {_describe(value)}; expected true or false", field=where)
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ProtocolError(f"is {_describe(value)}; expected an integer", field=where)
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            f = float(value)
            if math.isfinite(f):
                return f
        raise ProtocolError(f"is {_describe(value)}; expected a finite number", field=where)
    if tp is str:
        if isinstance(value, str):
            return value
        raise ProtocolError(f"is {_describe(value)}; expected a string", field=where)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ProtocolError(f"is {_describe(value)}; expected an array", field=where)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_from(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ProtocolError(f"has {len(value)} elements; expected {len(args)}", field=where)
        return tuple(_from(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if origin is dict or tp is dict:
        args = typing.get_args(tp) or (str, Any)
        if not isinstance(value, dict):
            raise ProtocolError(f"is {_describe(value)}; expected an object", field=where)
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise ProtocolError(f"has key {_describe(k)}; keys are strings", field=where)
            if args[0] is int:
                try:
                    key: Any = int(k)
                except ValueError:
                    raise ProtocolError(f"has key {k!r}; expected integer keys",
                                        field=where) from None
            else:
                key = k
            out[key] = _from(v, args[1], f"{where}.{k}")
        return out
    if isinstance(tp, type) and is_dataclass(tp):
        return _dataclass_from(tp, value, where)
    raise TypeError(f"unsupported annotation {tp!r} at {where}")  # a bug in this module


def _dataclass_from(cls: type, value: Any, where: str) -> Any:
    if not isinstance(value, dict):
        raise ProtocolError(f"is {_describe(value)}; expected an object", field=where)
    hints = _hints(cls)
    unknown = set(value) - set(hints)
    if unknown:
        name = sorted(map(str, unknown))[0]
        raise ProtocolError("is not a field of this message",
                            field=f"{where}.{name}" if where else name)
    kwargs = {}
    for f in fields(cls):
        sub = f"{where}.{f.name}" if where else f.name
        if f.name in value:
            kwargs[f.name] = _from(value[f.name], hints[f.name], sub)
        elif f.default is MISSING and f.default_factory is MISSING:  # type: ignore[misc]
            raise ProtocolError("is missing", field=sub)
    return cls(**kwargs)


def _to(value: Any, tp: Any, where: str) -> Any:
    """`value` (Python) checked against `tp` and converted to JSON-ready form."""
    if tp is Any:
        return value
    if _is_union(tp):
        if value is None:
            if type(None) in typing.get_args(tp):
                return None
            raise ProtocolError("must not be None", field=where)
        errors = []
        for a in typing.get_args(tp):
            if a is type(None):
                continue
            try:
                return _to(value, a, where)
            except ProtocolError as e:
                errors.append(e)
        raise errors[0]
    origin = typing.get_origin(tp)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ProtocolError(f"is {_describe(value)}; expected a sequence", field=where)
        if len(args) == 2 and args[1] is Ellipsis:
            return [_to(v, args[0], f"{where}[{i}]") for i, v in enumerate(value)]
        if len(value) != len(args):
            raise ProtocolError(f"has {len(value)} elements; expected {len(args)}", field=where)
        return [_to(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args))]
    if origin is dict or tp is dict:
        args = typing.get_args(tp) or (str, Any)
        if not isinstance(value, dict):
            raise ProtocolError(f"is {_describe(value)}; expected a dict", field=where)
        return {str(k): _to(v, args[1], f"{where}.{k}") for k, v in value.items()}
    if isinstance(tp, type) and is_dataclass(tp):
        if not isinstance(value, tp):
            raise ProtocolError(f"is {_describe(value)}; expected {tp.__name__}", field=where)
        hints = _hints(tp)
        return {f.name: _to(getattr(value, f.name), hints[f.name],
                            f"{where}.{f.name}" if where else f.name) for f in fields(tp)}
    if tp is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        value = float(value)
    elif tp is int and hasattr(value, "__index__") and not isinstance(value, bool):
        value = int(value)  # numpy integers
    return _from(value, tp, where)  # scalars and Literals: same checks both ways


# ------------------------------------------------------------------------------------------------
# the message base
# ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Message:
    """Base of every message. Subclasses set `TYPE` and `KIND` and declare typed fields."""

    TYPE: ClassVar[str] = ""
    """The envelope's "type"."""
    KIND: ClassVar[str] = ""
    """"command", "reply" or "event"."""

    def body(self) -> dict[str, Any]:
        """The JSON body (fields validated)."""
        return _to(self, type(self), "")

    def to_json(self, id: int | None = None) -> dict[str, Any]:  # noqa: A002 - protocol name
        """The envelope {"v", "type", "id", "body"} as a JSON-ready dict."""
        if id is not None and (not isinstance(id, int) or isinstance(id, bool)):
            raise ProtocolError(f"is {_describe(id)}; expected an integer or null", field="id")
        return {"v": PROTOCOL_VERSION, "type": self.TYPE, "id": id, "body": self.body()}

    @classmethod
    def from_body(cls, body: Any) -> "Message":
        """An instance from a JSON body (validated)."""
        return _dataclass_from(cls, body, "")

    @classmethod
    def from_json(cls, obj: Any) -> "Message":
        """An instance from an envelope (validated; its type must be this class's)."""
        msg, _ = parse_message(obj)
        if not isinstance(msg, cls):
            raise ProtocolError(f"is '{msg.TYPE}'; expected '{cls.TYPE}'", field="type")
        return msg


@dataclass(frozen=True)
class Command(Message):
    """A request from a client; the engine answers with a `Reply` of the same id."""

    KIND: ClassVar[str] = "command"


@dataclass(frozen=True)
class Event(Message):
    """A notification from the engine to every client (id null)."""

    KIND: ClassVar[str] = "event"
    LOSSY: ClassVar[bool] = False
    """May be skipped for a client that does not keep up (superseded by the next one)."""


# ------------------------------------------------------------------------------------------------
# commands
# ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Hello(Command):
    """First message on every connection: proves the client read engine.json."""

    TYPE: ClassVar[str] = "hello"
    token: str
    """The token from engine.json."""
    client: str = ""
    """Who connects, for the engine's log (e.g. "roshi-studio 0.1.0")."""
    version: int = PROTOCOL_VERSION
    """The protocol version the client speaks; must equal the engine's."""


@dataclass(frozen=True)
class Ping(Command):
    """Round trip; result {"t_ns": engine UTC ns}."""

    TYPE: ClassVar[str] = "ping"


@dataclass(frozen=True)
class ConnectDongle(Command):
    """Open the dongle and start capturing (live status, no recording)."""

    TYPE: ClassVar[str] = "connect_dongle"
    port: str | None = None
    """Serial port, pty path or pyserial URL; None: auto-detect by the profile's USB ids."""
    protocol: LinkProtocol = "auto"
    """Link protocol; "auto" detects it from the first bytes."""
    profile: str | None = None
    """Hardware profile TOML path; None: the built-in RoSHI reference suit."""


@dataclass(frozen=True)
class DisconnectDongle(Command):
    """Stop capturing and close the port (refused while recording)."""

    TYPE: ClassVar[str] = "disconnect_dongle"


@dataclass(frozen=True)
class StartSimulator(Command):
    """Start a virtual suit inside the engine and connect to it (no hardware needed)."""

    TYPE: ClassVar[str] = "start_simulator"
    protocol: SimProtocol = "binary"
    """What the virtual dongle speaks."""
    motion: Motion = "mixed"
    """Procedural motion of the virtual wearer."""
    n_trackers: int = 9
    """Trackers, ids 1..n (1..64)."""
    faults: bool = True
    """Simulate radio dropouts and corrupted bytes; False: a clean link."""


@dataclass(frozen=True)
class StopSimulator(Command):
    """Disconnect from and stop the virtual suit (refused while recording)."""

    TYPE: ClassVar[str] = "stop_simulator"


@dataclass(frozen=True)
class StartRecording(Command):
    """Start a take into a new session folder (the link must be connected)."""

    TYPE: ClassVar[str] = "start_recording"
    session_dir: str
    """Absolute path of the new (or empty) session folder."""
    subject: str = ""
    """Subject name."""
    subject_id: str = ""
    """Subject id."""
    height_m: float | None = None
    """Subject height (m, 0.3-3.0); None if unknown."""
    notes: str = ""
    """Free text kept in the manifest."""


@dataclass(frozen=True)
class StopRecording(Command):
    """Close the take (final flush, manifest state "closed")."""

    TYPE: ClassVar[str] = "stop_recording"


@dataclass(frozen=True)
class AddMarker(Command):
    """An operator marker in the take being recorded, at the engine's receive time."""

    TYPE: ClassVar[str] = "add_marker"
    label: str = ""
    """Marker text; "" → "marker N"."""


@dataclass(frozen=True)
class Identify(Command):
    """Blink a tracker's LED (binary-protocol dongles only)."""

    TYPE: ClassVar[str] = "identify"
    tracker_id: int
    """Tracker id on the link."""
    duration_ms: int = 2000
    """How long it blinks (ms)."""


@dataclass(frozen=True)
class ResetTracker(Command):
    """Restart a tracker's IMU fusion (binary-protocol dongles only)."""

    TYPE: ClassVar[str] = "reset_tracker"
    tracker_id: int
    """Tracker id on the link."""


@dataclass(frozen=True)
class ListSessions(Command):
    """Session folders directly under `root`; result {"root", "sessions": [...]}."""

    TYPE: ClassVar[str] = "list_sessions"
    root: str
    """Folder holding session folders."""


@dataclass(frozen=True)
class SessionInfo(Command):
    """`roshi info` of one session; result: session_info's dict (docs/formats.md)."""

    TYPE: ClassVar[str] = "session_info"
    path: str
    """The session folder."""


@dataclass(frozen=True)
class GetState(Command):
    """Everything a client needs to draw the current state; result documented in engine.md."""

    TYPE: ClassVar[str] = "get_state"


@dataclass(frozen=True)
class Shutdown(Command):
    """Close any take cleanly, release the dongle and exit the engine."""

    TYPE: ClassVar[str] = "shutdown"


# ------------------------------------------------------------------------------------------------
# jobs: long tasks the engine runs in a worker process (service.jobs), one at a time, in order
# ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class JobCommand(Command):
    """Base of the commands that queue a job; the reply is {"job_id": int} at once and the job
    reports through `JobEvent`s."""


@dataclass(frozen=True)
class Calibrate(JobCommand):
    """`roshi calibrate`: a new calibration version of a session."""

    TYPE: ClassVar[str] = "calibrate"
    session: str
    """The session folder."""
    method: CalibrationMethodName = "auto"
    """Calibration method; "auto" picks the best the session's data allows."""
    from_t: str | None = None
    """Apply from this time (seconds from the take start or ISO UTC); None: the take start."""


@dataclass(frozen=True)
class CheckCalibration(JobCommand):
    """`roshi check-calibration`: the drift/slip monitor over a session."""

    TYPE: ClassVar[str] = "check_calibration"
    session: str
    """The session folder."""


@dataclass(frozen=True)
class Process(JobCommand):
    """`roshi process`: body motion for sessions (a queue; takes done with the same inputs skipped)."""

    TYPE: ClassVar[str] = "process"
    sessions: tuple[str, ...]
    """Session folders (or folders of sessions)."""
    method: str = "roshi"
    """Pose method (pose.methods.METHOD_NAMES)."""
    prior: str | None = None
    """Motion prior path; None: the shipped prior."""
    device: Device = "cpu"
    """Torch device."""
    force: bool = False
    """Process again even when up to date."""


@dataclass(frozen=True)
class Export(JobCommand):
    """`roshi export`: write a session's body motion in a format."""

    TYPE: ClassVar[str] = "export"
    session: str
    """The session folder."""
    format: str
    """Export format (docs/export.md)."""
    out: str
    """Output file or folder."""
    fps: float = 30.0
    """Output frame rate."""
    method: str | None = None
    """Which processing result; None: the latest."""


@dataclass(frozen=True)
class Retarget(JobCommand):
    """`roshi retarget`: the session's motion on a robot."""

    TYPE: ClassVar[str] = "retarget"
    session: str
    """The session folder."""
    out: str
    """Output CSV path."""
    robot: str = "unitree_g1"
    """Robot name."""
    robot_model: str | None = None
    """Robot model folder/MJCF; None: MENAGERIE_ROOT or the menagerie cache."""
    fps: float = 30.0
    """Output frame rate."""


@dataclass(frozen=True)
class TrimSession(JobCommand):
    """`roshi trim`: a new session holding [from_t, to_t] of a take."""

    TYPE: ClassVar[str] = "trim_session"
    session: str
    """The source session folder."""
    out: str
    """The new session folder."""
    from_t: str = "0"
    """Start (seconds from the take start or ISO UTC)."""
    to_t: str | None = None
    """End; None: the end of the take."""


@dataclass(frozen=True)
class SplitSession(JobCommand):
    """`roshi split`: new sessions between the markers (or given times)."""

    TYPE: ClassVar[str] = "split_session"
    session: str
    """The source session folder."""
    out_root: str
    """Folder for the parts."""
    at: tuple[str, ...] = ()
    """Split times; empty: the markers."""


@dataclass(frozen=True)
class WriteRerun(JobCommand):
    """`roshi view`: write the session's .rrd and (spawn=True) open the rerun viewer on it."""

    TYPE: ClassVar[str] = "write_rerun"
    session: str
    """The session folder."""
    out: str | None = None
    """The .rrd path; None: <session>/viz/session.rrd."""
    spawn: bool = True
    """Start the rerun viewer process on the file."""


@dataclass(frozen=True)
class CancelJob(Command):
    """Cancel a queued or running job; result {"job_id", "state"}."""

    TYPE: ClassVar[str] = "cancel_job"
    job_id: int
    """The job."""


@dataclass(frozen=True)
class ListJobs(Command):
    """Jobs of this engine run; result {"jobs": [JobEvent bodies]}."""

    TYPE: ClassVar[str] = "list_jobs"


@dataclass(frozen=True)
class EditMarker(Command):
    """Rename, move or delete a marker of a recorded session (append-only, session.edit)."""

    TYPE: ClassVar[str] = "edit_marker"
    session: str
    """The session folder."""
    target_t_utc_ns: int
    """Time of the marker to change."""
    new_label: str | None = None
    """New text."""
    new_at: str | None = None
    """New time (seconds from the take start or ISO UTC)."""
    delete: bool = False
    """Delete the marker."""


# ------------------------------------------------------------------------------------------------
# reply
# ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Reply(Message):
    """The engine's answer to one command (same id)."""

    TYPE: ClassVar[str] = "reply"
    KIND: ClassVar[str] = "reply"
    ok: bool
    """The command succeeded."""
    result: dict[str, Any] | None = None
    """What the command returns (per command, docs/engine.md); None on failure."""
    error: str | None = None
    """One-line error (a RoshiError's text) when not ok."""


# ------------------------------------------------------------------------------------------------
# events
# ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MarkerInfo:
    """One marker of the take being recorded."""

    label: str
    """Marker text."""
    t_utc_ns: int
    """When it was set (UTC ns)."""


@dataclass(frozen=True)
class TrackerStatusEvent(Event):
    """Live status of every tracker (~10 Hz)."""

    TYPE: ClassVar[str] = "tracker_status"
    LOSSY: ClassVar[bool] = True
    statuses: tuple[TrackerStatus, ...]
    """One per tracker of the profile and per other tracker heard, sorted by id."""
    summary: str
    """E.g. "9/9 trackers, 100 Hz, 0.0% loss"."""
    t_ns: int
    """When the snapshot was taken (engine UTC ns)."""


@dataclass(frozen=True)
class LiveSamplesEvent(Event):
    """Latest orientation of each tracker for the live view (~30 Hz)."""

    TYPE: ClassVar[str] = "live_samples"
    LOSSY: ClassVar[bool] = True
    t_ns: int
    """When the snapshot was taken (engine UTC ns)."""
    quats: dict[int, tuple[float, float, float, float]]
    """tracker id → latest R_Wi_S as wxyz."""
    arrival_ns: dict[int, int]
    """tracker id → host arrival time of that sample (UTC ns)."""


@dataclass(frozen=True)
class RecordingStateEvent(Event):
    """The take in progress (2 Hz, and at once on start/stop)."""

    TYPE: ClassVar[str] = "recording_state"
    LOSSY: ClassVar[bool] = True
    recording: bool
    """A take is being recorded."""
    session_dir: str | None = None
    """Its folder (the last take's after a stop; None before any)."""
    elapsed_s: float = 0.0
    """Seconds since the take started."""
    samples: int = 0
    """Samples written to disk so far."""
    bytes: int = 0
    """Bytes in the session folder."""
    data_rate_bps: float = 0.0
    """Bytes per second written, over the last few seconds."""
    free_disk_bytes: int | None = None
    """Free space on the session's disk (None if unknown)."""
    time_left_s: float | None = None
    """free_disk_bytes / data_rate_bps; None while the rate is unknown."""
    markers: tuple[MarkerInfo, ...] = ()
    """Markers set during the take."""


@dataclass(frozen=True)
class LinkStateEvent(Event):
    """The dongle link (on every change)."""

    TYPE: ClassVar[str] = "link_state"
    connected: bool
    """The port is open and being read."""
    port: str | None = None
    """The port (None when no link)."""
    protocol: str | None = None
    """"ascii" or "binary" once detected, "auto" before; None when no link."""
    simulator: bool = False
    """The link goes to the engine's virtual suit."""


@dataclass(frozen=True)
class WarningEvent(Event):
    """Something the operator should see during a take (edge-triggered, once per change)."""

    TYPE: ClassVar[str] = "warning"
    kind: WarningKind
    """What happened (docs/engine.md lists the kinds)."""
    tracker_id: int | None
    """The tracker concerned; None for link/disk warnings."""
    message: str
    """One line for the operator."""


@dataclass(frozen=True)
class ProgressEvent(Event):
    """Progress of a long task."""

    TYPE: ClassVar[str] = "progress"
    task: str
    """Which task."""
    fraction: float | None
    """0..1, None if unknown."""
    message: str = ""
    """What it is doing."""


@dataclass(frozen=True)
class ErrorEvent(Event):
    """An error not tied to a request (e.g. the disk filled and the take stopped)."""

    TYPE: ClassVar[str] = "error"
    message: str
    """One line."""


@dataclass(frozen=True)
class LogEvent(Event):
    """A line of the engine's log."""

    TYPE: ClassVar[str] = "log"
    level: LogLevel
    """Severity."""
    message: str
    """One line."""


@dataclass(frozen=True)
class JobEvent(Event):
    """State of a job: sent when it is queued, starts, progresses (at most ~5 Hz), and ends."""

    TYPE: ClassVar[str] = "job"
    job_id: int
    """The job (reply of the command that queued it)."""
    kind: str
    """The command type that queued it ("process", "export", ...)."""
    state: JobState
    """queued, running, done, failed or cancelled."""
    fraction: float | None = None
    """Progress 0..1; None if unknown."""
    message: str = ""
    """What it is doing (one line)."""
    result: dict[str, Any] | None = None
    """What the job returns, when done."""
    error: str | None = None
    """One-line error, when failed."""
    args: dict[str, Any] | None = None
    """The command's body."""


COMMANDS: dict[str, type[Command]] = {c.TYPE: c for c in (
    Hello, Ping, ConnectDongle, DisconnectDongle, StartSimulator, StopSimulator, StartRecording,
    StopRecording, AddMarker, Identify, ResetTracker, ListSessions, SessionInfo, GetState,
    Shutdown, Calibrate, CheckCalibration, Process, Export, Retarget, TrimSession, SplitSession,
    WriteRerun, CancelJob, ListJobs, EditMarker)}
"""Command classes by type name."""
EVENTS: dict[str, type[Event]] = {e.TYPE: e for e in (
    TrackerStatusEvent, LiveSamplesEvent, RecordingStateEvent, LinkStateEvent, WarningEvent,
    ProgressEvent, ErrorEvent, LogEvent, JobEvent)}
"""Event classes by type name."""
MESSAGE_TYPES: dict[str, type[Message]] = {**COMMANDS, Reply.TYPE: Reply, **EVENTS}
"""Every message class by type name."""


# ------------------------------------------------------------------------------------------------
# envelopes and frames
# ------------------------------------------------------------------------------------------------


def parse_message(obj: Any) -> tuple[Message, int | None]:
    """(message, id) from a decoded envelope; ProtocolError if anything is wrong."""
    if not isinstance(obj, dict):
        raise ProtocolError(f"is {_describe(obj)}; a message is a JSON object", field="message")
    unknown = set(obj) - {"v", "type", "id", "body"}
    if unknown:
        raise ProtocolError("is not an envelope key (v, type, id, body)",
                            field=sorted(map(str, unknown))[0])
    v = obj.get("v")
    if v != PROTOCOL_VERSION or isinstance(v, bool):
        raise ProtocolError(f"is {_describe(v)}; this engine speaks protocol "
                            f"{PROTOCOL_VERSION}", field="v")
    name = obj.get("type")
    cls = MESSAGE_TYPES.get(name) if isinstance(name, str) else None
    if cls is None:
        raise ProtocolError(f"unknown message type {_describe(name)}", field="type")
    mid = obj.get("id")
    if mid is not None and (not isinstance(mid, int) or isinstance(mid, bool)):
        raise ProtocolError(f"is {_describe(mid)}; expected an integer or null", field="id")
    if "body" not in obj:
        raise ProtocolError("is missing", field="body")
    body = obj["body"]
    if not isinstance(body, dict):
        raise ProtocolError(f"is {_describe(body)}; expected an object", field="body")
    try:
        msg = _dataclass_from(cls, body, "")
    except ProtocolError as e:
        raise ProtocolError(e.detail, field=f"{name}.{e.field}" if e.field else name) from None
    return msg, mid


def encode_payload(msg: Message, id: int | None = None) -> bytes:  # noqa: A002
    """The UTF-8 JSON of `msg`'s envelope (no header)."""
    return json.dumps(msg.to_json(id), separators=(",", ":"), allow_nan=False,
                      ensure_ascii=False).encode("utf-8")


def encode_frame(msg: Message, id: int | None = None) -> bytes:  # noqa: A002
    """One frame: 4-byte big-endian length + the envelope's UTF-8 JSON."""
    payload = encode_payload(msg, id)
    if len(payload) > MAX_FRAME_BYTES:
        raise ProtocolError(f"is {len(payload)} bytes; at most {MAX_FRAME_BYTES}",
                            field="frame")
    return HEADER.pack(len(payload)) + payload


def _reject_constant(name: str) -> Any:
    raise ProtocolError(f"{name} is not JSON; unknown values are null", field="message")


def decode_payload(payload: bytes) -> tuple[Message, int | None]:
    """(message, id) from one frame's payload; ProtocolError if it is not a valid message."""
    try:
        obj = json.loads(payload.decode("utf-8"), parse_constant=_reject_constant)
    except UnicodeDecodeError:
        raise ProtocolError("is not UTF-8", field="message") from None
    except json.JSONDecodeError as e:
        raise ProtocolError(f"is not JSON ({e.msg} at {e.pos})", field="message") from None
    return parse_message(obj)


class FrameDecoder:
    """Splits a byte stream into frame payloads (incremental; feed whatever arrived)."""

    def __init__(self, max_bytes: int = MAX_FRAME_BYTES) -> None:
        self.max_bytes = int(max_bytes)
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[bytes]:
        """The payloads completed by `data`; ProtocolError on a frame longer than max_bytes."""
        self._buf += data
        out = []
        while len(self._buf) >= HEADER.size:
            (n,) = HEADER.unpack_from(self._buf)
            if n > self.max_bytes:
                raise ProtocolError(f"announces {n} bytes; at most {self.max_bytes}",
                                    field="frame")
            if len(self._buf) < HEADER.size + n:
                break
            out.append(bytes(self._buf[HEADER.size:HEADER.size + n]))
            del self._buf[:HEADER.size + n]
        return out

    @property
    def pending(self) -> int:
        """Bytes of an incomplete frame held back."""
        return len(self._buf)
