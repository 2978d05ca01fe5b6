"""The events log (`events.jsonl`) and markers added after a take (`roshi marker`).

One JSON object per line, `{"t_utc_ns": int, "kind": str, ...}`, kinds in `EVENT_KINDS`. Every
line is appended with a single `os.write` on an `O_APPEND` descriptor, so a recorder and
`roshi marker` can append to the same log at once without interleaving inside a line. A last
line without its newline is torn (a crash while writing it): readers ignore it and recovery
cuts it off.
"""

from __future__ import annotations

import calendar
import json
import os
import re
import time
from decimal import Decimal, InvalidOperation
from pathlib import Path
from typing import Any

from roshi_engine.errors import InputFileError, RoshiError
from roshi_engine.session.manifest import lock_is_live, read_manifest

EVENTS_NAME = "events.jsonl"
EVENT_KINDS = ("start", "stop", "marker", "protocol", "disconnected", "reconnected", "gap",
               "disk_full", "error", "recovered", "note", "marker_edit")
"""The documented kinds of events (docs/formats.md#events-log). Other kinds are accepted if
they are lower-case identifiers (readers must skip kinds they do not know)."""
_KIND = re.compile(r"^[a-z][a-z0-9_]{0,63}$")


def encode_event(kind: str, t_utc_ns: int, fields: dict[str, Any]) -> bytes:
    """One log line (with its newline) for an event; a bad kind/field raises ValueError."""
    if not isinstance(kind, str) or not _KIND.match(kind):
        raise ValueError(f"bad event kind {kind!r}: use a lower-case identifier such as "
                         f"{', '.join(EVENT_KINDS)}")
    for reserved in ("t_utc_ns", "kind"):
        if reserved in fields:
            raise ValueError(f"{reserved!r} is set by the events log itself")
    obj = {"t_utc_ns": int(t_utc_ns), "kind": kind, **fields}
    line = json.dumps(obj, separators=(",", ":"), allow_nan=False, ensure_ascii=False)
    if "\n" in line:  # json.dumps escapes newlines in strings; belt and braces
        raise ValueError("event fields must not contain raw newlines")
    return (line + "\n").encode("utf-8")


def append_event_line(path: str | Path, line: bytes, *, fsync: bool = True) -> None:
    """Append one whole line to the log with a single write on an O_APPEND descriptor."""
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        n = os.write(fd, line)
        if n != len(line):  # a short write only happens when the disk is full
            raise OSError(28, "No space left on device (short write)", str(path))
        if fsync:
            os.fsync(fd)
    finally:
        os.close(fd)


def _parse_lines(data: bytes, path: Path) -> tuple[list[dict[str, Any]], int]:
    """(events of the complete lines, byte length of the complete lines)."""
    good = data.rfind(b"\n") + 1
    events: list[dict[str, Any]] = []
    for i, raw in enumerate(data[:good].split(b"\n")[:-1], start=1):
        if not raw.strip():
            continue
        try:
            obj = json.loads(raw)
        except (ValueError, UnicodeDecodeError) as e:
            raise InputFileError(f"is not valid JSON ({e})", path=path, field=f"line {i}",
                                 hint="see docs/formats.md#events-log") from None
        if not isinstance(obj, dict):
            raise InputFileError("must be a JSON object", path=path, field=f"line {i}")
        t = obj.get("t_utc_ns")
        if not isinstance(t, int) or isinstance(t, bool):
            raise InputFileError("needs an integer 't_utc_ns'", path=path, field=f"line {i}")
        if not isinstance(obj.get("kind"), str):
            raise InputFileError("needs a string 'kind'", path=path, field=f"line {i}")
        events.append(obj)
    return events, good


def read_events(session_dir: str | Path) -> list[dict[str, Any]]:
    """All complete events of a session, in log order (a torn last line is ignored)."""
    path = Path(session_dir) / EVENTS_NAME
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return []
    return _parse_lines(data, path)[0]


def repair_events(session_dir: str | Path) -> int:
    """Cut a torn last line off the events log (fsynced); return the bytes dropped."""
    path = Path(session_dir) / EVENTS_NAME
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        path.touch()
        return 0
    _, good = _parse_lines(data, path)
    if good == len(data):
        return 0
    fd = os.open(path, os.O_WRONLY)
    try:
        os.ftruncate(fd, good)
        os.fsync(fd)
    finally:
        os.close(fd)
    return len(data) - good


# ---------------------------------------------------------------------------------------------
# markers after the take

_ISO = re.compile(r"^(\d{4})-(\d{2})-(\d{2})[T ](\d{2}):(\d{2}):(\d{2})(?:[.,](\d{1,9}))?"
                  r"(Z|z|[+-]\d{2}:?\d{2})$")


def parse_utc_iso_ns(text: str) -> int:
    """UTC ns of an ISO-8601 time with a zone ("…Z" or "…+01:00"), to the nanosecond.

    Raises ValueError for anything else (a time without a zone is ambiguous)."""
    m = _ISO.match(text.strip())
    if not m:
        raise ValueError(text)
    y, mo, d, h, mi, s = (int(g) for g in m.groups()[:6])
    frac, zone = m.group(7) or "", m.group(8)
    if not (1 <= mo <= 12 and 1 <= d <= 31 and h < 24 and mi < 60 and s < 61):
        raise ValueError(text)
    secs = calendar.timegm((y, mo, d, h, mi, s, 0, 0, 0))
    if zone not in ("Z", "z"):
        sign = 1 if zone[0] == "+" else -1
        zh, zm = int(zone[1:3]), int(zone[-2:])
        secs -= sign * (zh * 3600 + zm * 60)
    return secs * 1_000_000_000 + int(frac.ljust(9, "0") or 0)


def resolve_at(at: str, started_utc_ns: int) -> int:
    """UTC ns of `--at`: seconds from the take start ("12.5") or an ISO-8601 UTC time."""
    text = str(at).strip()
    try:
        return parse_utc_iso_ns(text)
    except ValueError:
        pass
    try:
        secs = Decimal(text)
    except InvalidOperation:
        secs = None
    if secs is None or not secs.is_finite():
        raise RoshiError(f"is {at!r}; give seconds from the take start (e.g. 12.5) or an "
                         "ISO-8601 UTC time (e.g. 2026-12-13T17:05:03.250Z)", field="--at")
    return started_utc_ns + int(secs * 1_000_000_000)


def add_marker(session_dir: str | Path, at: str, label: str) -> dict[str, Any]:
    """Append a marker event to a session after (or during) the take; return the event.

    `at`: seconds from the take start ("12.5") or an ISO-8601 UTC time
    ("2026-12-13T17:05:03.250Z"); it must lie inside the take (start to stop, or to now while
    recording). A crashed session is recovered first. The line is fsynced."""
    from roshi_engine.session.recovery import recover_session  # (recovery imports this module)

    label = str(label)
    if not label.strip() or "\n" in label or "\r" in label:
        raise RoshiError("must be a non-empty single line", field="--label")
    manifest = read_manifest(session_dir)
    if manifest["state"] == "recording" and not lock_is_live(session_dir):
        recover_session(session_dir)
        manifest = read_manifest(session_dir)
    start = manifest["started_utc_ns"]
    stop = manifest["stopped_utc_ns"]
    if stop is None:
        stop = time.time_ns()
    t = resolve_at(at, start)
    if not start <= t <= stop:
        raise RoshiError(f"is {at!r}, outside the take ({(t - start) / 1e9:.3f} s from its "
                         f"start; the take lasts {(stop - start) / 1e9:.3f} s)", field="--at")
    line = encode_event("marker", t, {"label": label, "source": "after"})
    append_event_line(Path(session_dir) / EVENTS_NAME, line, fsync=True)
    return json.loads(line)
