"""Reading sessions, and the columnar file formats they are written in.

`samples.arrow`, `status.arrow` and `clock.arrow` are Arrow IPC *streams*
(https://arrow.apache.org/docs/format/Columnar.html#ipc-streaming-format): a schema message,
then one record batch per recorder flush, then (after a clean close) the end-of-stream marker.
Any Arrow reader opens them (`pyarrow.ipc.open_stream(path).read_all()`, polars
`read_ipc_stream`, ...). Missing values are -1 (integers) or NaN (floats), never Arrow null.
Columns and units: docs/formats.md#samples-arrow.

Readers here tolerate a torn tail (a batch cut short by a crash, or one being written by a
live recorder right now): they return every complete batch before it.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from roshi_engine.errors import DiskFullError, InputFileError
from roshi_engine.link.profile import HardwareProfile
from roshi_engine.link.samples import Heartbeat, SampleBatch, StatusBatch
from roshi_engine.session.manifest import (lock_is_live, manifest_profile, manifest_trackers,
                                           read_manifest)
from roshi_engine.session.markers import read_events
from roshi_engine.session.rawlog import RAW_RELPATH, iter_raw_records

STREAM_FORMAT_VERSION = 1
"""Version of the three Arrow stream layouts (schema metadata "format_version")."""
EOS_MARKER = b"\xff\xff\xff\xff\x00\x00\x00\x00"
"""Arrow IPC end-of-stream marker, written on a clean close."""
MISSING_NOTE = "missing values: -1 in integer columns, NaN in float columns (no Arrow nulls)"


def _field(name: str, typ: pa.DataType, unit: str, description: str) -> pa.Field:
    return pa.field(name, typ, nullable=False,
                    metadata={"unit": unit, "description": description})


def _schema(fmt: str, fields: list[pa.Field], **extra: str) -> pa.Schema:
    return pa.schema(fields, metadata={"format": fmt, "format_version": str(STREAM_FORMAT_VERSION),
                                       "missing": MISSING_NOTE, **extra})


SAMPLES_SCHEMA = _schema("roshi-samples", [
    _field("tracker_id", pa.int32(), "", "tracker id on the link"),
    _field("segment", pa.utf8(), "", "body segment worn on (the manifest's tracker map)"),
    _field("seq", pa.int64(), "", "per-tracker sequence number, unwrapped; -1 if the protocol "
           "has none (RoSHI ASCII)"),
    _field("t_tracker_us", pa.int64(), "us", "tracker clock, unwrapped; -1 if absent"),
    _field("t_dongle_us", pa.int64(), "us", "dongle receive time (dongle clock); -1 if absent"),
    _field("t_arrival_ns", pa.int64(), "ns", "host UTC when the bytes holding it were read"),
    _field("t_utc_ns", pa.int64(), "ns", "best estimate of the sample's UTC time; -1 if unset"),
    _field("qw", pa.float64(), "1", "R_Wi_S quaternion (sensor -> tracker world), w"),
    _field("qx", pa.float64(), "1", "R_Wi_S quaternion, x"),
    _field("qy", pa.float64(), "1", "R_Wi_S quaternion, y"),
    _field("qz", pa.float64(), "1", "R_Wi_S quaternion, z"),
    _field("accuracy_rad", pa.float32(), "rad", "IMU heading-accuracy estimate; NaN if absent"),
    _field("gx", pa.float32(), "rad/s", "angular velocity, sensor frame, x; NaN if absent"),
    _field("gy", pa.float32(), "rad/s", "angular velocity, sensor frame, y"),
    _field("gz", pa.float32(), "rad/s", "angular velocity, sensor frame, z"),
    _field("ax", pa.float32(), "m/s^2", "acceleration, sensor frame, x; NaN if absent"),
    _field("ay", pa.float32(), "m/s^2", "acceleration, sensor frame, y"),
    _field("az", pa.float32(), "m/s^2", "acceleration, sensor frame, z"),
    _field("battery_pct", pa.float32(), "%", "battery carried in the sample; NaN if absent"),
], quaternion="wxyz, R_Wi_S (sensor frame to the tracker's own world frame)")
"""Schema of `samples.arrow`."""

STATUS_SCHEMA = _schema("roshi-status", [
    _field("tracker_id", pa.int32(), "", "tracker id; 0 for the dongle itself"),
    _field("t_arrival_ns", pa.int64(), "ns", "host UTC when read"),
    _field("t_dongle_us", pa.int64(), "us", "dongle clock; -1 if absent"),
    _field("battery_v", pa.float32(), "V", "battery voltage; NaN if absent"),
    _field("battery_pct", pa.float32(), "%", "battery percent; NaN if absent"),
    _field("charging", pa.int8(), "", "1 charging, 0 not, -1 unknown"),
    _field("rssi_dbm", pa.float32(), "dBm", "received signal strength; NaN if absent"),
    _field("firmware", pa.utf8(), "", "firmware version, \"\" if absent"),
])
"""Schema of `status.arrow`."""

CLOCK_SCHEMA = _schema("roshi-clock", [
    _field("t_dongle_us", pa.int64(), "us", "dongle clock when it sent the heartbeat"),
    _field("t_arrival_ns", pa.int64(), "ns", "host UTC when the heartbeat was read"),
    _field("firmware", pa.utf8(), "", "dongle firmware version, \"\" if absent"),
    _field("n_trackers", pa.int32(), "", "trackers the dongle reports; -1 if absent"),
])
"""Schema of `clock.arrow` (dongle heartbeats, for offline clock refits)."""

STREAMS: dict[str, pa.Schema] = {"samples.arrow": SAMPLES_SCHEMA, "status.arrow": STATUS_SCHEMA,
                                 "clock.arrow": CLOCK_SCHEMA}
"""File name → schema of the session's Arrow streams."""


# ---------------------------------------------------------------------------------------------
# numpy batches <-> Arrow record batches


def samples_to_record_batch(batch: SampleBatch, segments: np.ndarray) -> pa.RecordBatch:
    """A `samples.arrow` record batch; `segments` (N,) object str, the segment per sample."""
    q = np.ascontiguousarray(batch.quat_wxyz, dtype=np.float64)
    g = np.asarray(batch.gyro_rps, dtype=np.float32)
    a = np.asarray(batch.accel_mps2, dtype=np.float32)
    cols = [
        np.asarray(batch.tracker_id, np.int32), pa.array(segments, pa.utf8()),
        np.asarray(batch.seq, np.int64), np.asarray(batch.t_tracker_us, np.int64),
        np.asarray(batch.t_dongle_us, np.int64), np.asarray(batch.t_arrival_ns, np.int64),
        np.asarray(batch.t_utc_ns, np.int64),
        q[:, 0], q[:, 1], q[:, 2], q[:, 3],
        np.asarray(batch.accuracy_rad, np.float32),
        g[:, 0], g[:, 1], g[:, 2], a[:, 0], a[:, 1], a[:, 2],
        np.asarray(batch.battery_pct, np.float32),
    ]
    arrays = [c if isinstance(c, pa.Array) else pa.array(np.ascontiguousarray(c), f.type)
              for c, f in zip(cols, SAMPLES_SCHEMA)]
    return pa.RecordBatch.from_arrays(arrays, schema=SAMPLES_SCHEMA)


def status_to_record_batch(batch: StatusBatch) -> pa.RecordBatch:
    """A `status.arrow` record batch."""
    arrays = []
    for f in STATUS_SCHEMA:
        col = getattr(batch, f.name)
        if f.name == "firmware":
            arrays.append(pa.array([str(x) for x in col], pa.utf8()))
        else:
            arrays.append(pa.array(np.ascontiguousarray(col, f.type.to_pandas_dtype()), f.type))
    return pa.RecordBatch.from_arrays(arrays, schema=STATUS_SCHEMA)


def heartbeats_to_record_batch(heartbeats: list[Heartbeat]) -> pa.RecordBatch:
    """A `clock.arrow` record batch."""
    return pa.RecordBatch.from_arrays([
        pa.array([h.t_dongle_us for h in heartbeats], pa.int64()),
        pa.array([h.t_arrival_ns for h in heartbeats], pa.int64()),
        pa.array([h.firmware for h in heartbeats], pa.utf8()),
        pa.array([h.n_trackers for h in heartbeats], pa.int32()),
    ], schema=CLOCK_SCHEMA)


def _col(table: pa.Table, name: str, dtype: Any) -> np.ndarray:
    col = table.column(name)
    if pa.types.is_floating(col.type):
        col = col.fill_null(float("nan"))
    elif pa.types.is_integer(col.type):
        col = col.fill_null(-1)
    else:
        col = col.fill_null("")
    return np.asarray(col.to_numpy(), dtype=dtype)


def table_to_samples(table: pa.Table) -> SampleBatch:
    """The `SampleBatch` of a samples table (the `segment` column is dropped)."""
    return SampleBatch(
        tracker_id=_col(table, "tracker_id", np.int32),
        seq=_col(table, "seq", np.int64),
        t_tracker_us=_col(table, "t_tracker_us", np.int64),
        t_dongle_us=_col(table, "t_dongle_us", np.int64),
        t_arrival_ns=_col(table, "t_arrival_ns", np.int64),
        t_utc_ns=_col(table, "t_utc_ns", np.int64),
        quat_wxyz=np.stack([_col(table, c, np.float64) for c in ("qw", "qx", "qy", "qz")],
                           axis=1).reshape(-1, 4),
        accuracy_rad=_col(table, "accuracy_rad", np.float32),
        gyro_rps=np.stack([_col(table, c, np.float32) for c in ("gx", "gy", "gz")],
                          axis=1).reshape(-1, 3),
        accel_mps2=np.stack([_col(table, c, np.float32) for c in ("ax", "ay", "az")],
                            axis=1).reshape(-1, 3),
        battery_pct=_col(table, "battery_pct", np.float32),
    )


def table_to_status(table: pa.Table) -> StatusBatch:
    """The `StatusBatch` of a status table."""
    return StatusBatch(
        tracker_id=_col(table, "tracker_id", np.int32),
        t_arrival_ns=_col(table, "t_arrival_ns", np.int64),
        t_dongle_us=_col(table, "t_dongle_us", np.int64),
        battery_v=_col(table, "battery_v", np.float32),
        battery_pct=_col(table, "battery_pct", np.float32),
        charging=_col(table, "charging", np.int8),
        rssi_dbm=_col(table, "rssi_dbm", np.float32),
        firmware=np.asarray(_col(table, "firmware", object), dtype=object),
    )


def table_to_heartbeats(table: pa.Table) -> list[Heartbeat]:
    """The heartbeats of a clock table."""
    d, a = _col(table, "t_dongle_us", np.int64), _col(table, "t_arrival_ns", np.int64)
    fw, n = _col(table, "firmware", object), _col(table, "n_trackers", np.int32)
    return [Heartbeat(int(d[i]), int(a[i]), str(fw[i]), int(n[i])) for i in range(len(d))]


# ---------------------------------------------------------------------------------------------
# tolerant stream reading


@dataclass
class StreamScan:
    """What a tolerant read of an Arrow IPC stream found."""

    schema: pa.Schema | None
    """The stream's schema; None if the file is empty or its schema message is torn."""
    batches: list[pa.RecordBatch]
    """Every complete record batch, in order."""
    good_bytes: int
    """Byte length of the complete part (through the last complete message / the EOS)."""
    size: int
    """File size when read."""
    ended: bool
    """The end-of-stream marker was seen (the writer closed the stream cleanly)."""

    @property
    def torn(self) -> bool:
        """Bytes after the complete part (a torn batch, a torn EOS, trailing junk)."""
        return self.good_bytes < self.size

    def table(self, expected: pa.Schema) -> pa.Table:
        """The batches as one table (an empty table of `expected` if there are none)."""
        if not self.batches:
            return expected.empty_table() if self.schema is None else self.schema.empty_table()
        return pa.Table.from_batches(self.batches)


def _check_schema(schema: pa.Schema, expected: pa.Schema, path: Path) -> None:
    meta = schema.metadata or {}
    want = expected.metadata[b"format"]
    fmt = meta.get(b"format")
    if fmt is not None and fmt != want:
        raise InputFileError(f"holds a {fmt.decode(errors='replace')!r} stream, expected "
                             f"{want.decode()!r}", path=path, field="format",
                             hint="see docs/formats.md")
    ver = meta.get(b"format_version")
    if ver is not None:
        try:
            v = int(ver)
        except ValueError:
            v = -1
        if not 1 <= v <= STREAM_FORMAT_VERSION:
            raise InputFileError(f"has format version {ver.decode(errors='replace')}; this roshi "
                                 f"reads {STREAM_FORMAT_VERSION}", path=path,
                                 field="format_version")
    for f in expected:
        idx = schema.get_field_index(f.name)
        if idx < 0:
            raise InputFileError("column missing", path=path, field=f.name,
                                 hint="see docs/formats.md")
        got = schema.field(idx).type
        if got != f.type:
            raise InputFileError(f"has type {got}, expected {f.type}", path=path, field=f.name)


def scan_stream(path: str | Path, expected: pa.Schema) -> StreamScan:
    """Read every complete batch of the Arrow IPC stream at `path`, stopping at a torn tail.

    A missing or empty file, or one holding only a torn prefix of `expected`'s schema message,
    scans as empty (schema None). A file that is not an Arrow stream of the expected layout
    raises InputFileError naming it."""
    path = Path(path)
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        return StreamScan(None, [], 0, 0, False)
    if size == 0:
        return StreamScan(None, [], 0, 0, False)
    try:
        src = pa.OSFile(str(path), "r")  # reads copy into memory: the file may be replaced
    except OSError as e:
        raise InputFileError(f"cannot be read ({e})", path=path) from None
    with src:
        reader = pa.ipc.MessageReader.open_stream(src)
        try:
            msg = reader.read_next_message()
        except StopIteration:
            return StreamScan(None, [], int(src.tell()), size, True)
        except (pa.ArrowInvalid, OSError):
            head = bytes(src.read_at(min(size, 64 * 1024), 0))
            if expected.serialize().to_pybytes().startswith(head):
                return StreamScan(None, [], 0, size, False)  # torn schema: nothing written yet
            raise InputFileError("is not an Arrow IPC stream (corrupted or foreign file)",
                                 path=path, hint="see docs/formats.md") from None
        if msg.type != "schema":
            raise InputFileError(f"is not an Arrow IPC stream (first message is {msg.type})",
                                 path=path)
        schema = pa.ipc.read_schema(msg)
        _check_schema(schema, expected, path)
        good = int(src.tell())
        batches: list[pa.RecordBatch] = []
        ended = False
        while True:
            try:
                msg = reader.read_next_message()
            except StopIteration:
                pos = int(src.tell())
                ended = pos < size or (pos >= 8 and bytes(src.read_at(8, pos - 8))
                                       == EOS_MARKER)
                good = pos
                break
            except (pa.ArrowInvalid, OSError):
                break  # torn tail
            if msg.type != "record batch":
                break  # dictionary or foreign message: not written by roshi; stop here
            try:
                rb = pa.ipc.read_record_batch(msg, schema)
                rb.validate(full=False)
            except (pa.ArrowInvalid, OSError):
                break
            batches.append(rb)
            good = int(src.tell())
    return StreamScan(schema, batches, good, max(size, good), ended)


def read_stream_table(path: str | Path, expected: pa.Schema) -> pa.Table:
    """All complete batches of a stream as one table with (at least) `expected`'s columns."""
    return scan_stream(path, expected).table(expected)


# ---------------------------------------------------------------------------------------------
# sessions


class Session:
    """A recorded (or live) session folder, opened by `open_session`."""

    def __init__(self, path: Path, manifest: dict[str, Any]) -> None:
        self.path = path
        """The session folder."""
        self.manifest = manifest
        """The validated `session.json` (docs/formats.md#session-manifest)."""
        self.recovery_error: str | None = None
        """Why a crashed take could not be recovered on opening (a full disk), else None."""

    @property
    def recovered(self) -> bool:
        """The take ended in a crash and was recovered (manifest state "recovered")."""
        return self.manifest["state"] == "recovered"

    @property
    def state(self) -> str:
        return self.manifest["state"]

    @property
    def profile(self) -> HardwareProfile:
        """The hardware profile recorded with the take."""
        return manifest_profile(self.manifest)

    @property
    def trackers(self) -> dict[int, str]:
        """Tracker id → segment name (the manifest's map)."""
        return manifest_trackers(self.manifest)

    def samples_table(self) -> pa.Table:
        """All complete samples as an Arrow table with the `samples.arrow` columns."""
        return read_stream_table(self.path / "samples.arrow", SAMPLES_SCHEMA)

    def samples(self) -> SampleBatch:
        """All complete samples, in recording order."""
        return table_to_samples(self.samples_table())

    def status(self) -> StatusBatch:
        """All status reports (battery, rssi, firmware)."""
        return table_to_status(read_stream_table(self.path / "status.arrow", STATUS_SCHEMA))

    def heartbeats(self) -> list[Heartbeat]:
        """All dongle heartbeats (clock.arrow)."""
        return table_to_heartbeats(read_stream_table(self.path / "clock.arrow", CLOCK_SCHEMA))

    def events(self) -> list[dict[str, Any]]:
        """All events of events.jsonl, in log order."""
        return read_events(self.path)

    def markers(self) -> list[dict[str, Any]]:
        """The markers (live and added after) with `marker_edit` events applied, sorted by time:
        (`session.edit.effective_markers`)."""
        from roshi_engine.session.edit import effective_markers
        return effective_markers(self.events())

    def raw_chunks(self) -> Iterator[tuple[int, bytes]]:
        """`(t_arrival_ns, data)` of every transport read, for decoding the take again."""
        return iter_raw_records(self.path / RAW_RELPATH)

    def __repr__(self) -> str:
        return f"Session({str(self.path)!r}, state={self.state!r})"


def open_session(session_dir: str | Path, *, recover: bool = True) -> Session:
    """Open a session folder. A take left in state "recording" by a process that no longer
    runs (kill -9, power loss) is recovered first when `recover` (see `recover_session`), so
    it opens again marked as recovered. A take still being recorded opens read-only."""
    path = Path(session_dir)
    manifest = read_manifest(path)
    if recover and manifest["state"] == "recording" and not lock_is_live(path):
        from roshi_engine.session.recovery import recover_session  # recovery imports reader
        try:
            recover_session(path)
        except DiskFullError as e:  # still readable: open it as it is
            session = Session(path, read_manifest(path))
            session.recovery_error = str(e)
            return session
        manifest = read_manifest(path)
    return Session(path, manifest)
