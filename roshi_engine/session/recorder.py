"""Crash-safe recording of a take into a session folder (layout: docs/formats.md#sessions).

`SessionRecorder` keeps samples, status reports, heartbeats and raw link bytes in memory and,
on `tick()`, writes them out once `flush_interval_s` (100 ms) has passed since the last flush:
one Arrow record batch per stream and one write of the buffered raw records, straight to the
OS (no user-space buffering). Every `fsync_interval_s` (100 ms) all files are fsynced. Events go to
the log at once. So a killed process (kill -9) loses at most the last flush interval plus one
tick; a power loss at most the last fsync interval. `open_session` recovers such a take.

A full disk (ENOSPC/EDQUOT) stops the take cleanly: each stream is cut back to its last
complete batch, the stop is logged and marked in the manifest where space allows, the lock is
released and `DiskFullError` is raised — again on every later call.

Not thread-safe beyond a lock around each public call; the capture loop owns the recorder.
"""

from __future__ import annotations

import errno
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from threading import RLock
from types import TracebackType
from typing import Any

import numpy as np

from roshi_engine.errors import DiskFullError, InputFileError
from roshi_engine.link.profile import HardwareProfile
from roshi_engine.link.samples import Heartbeat, SampleBatch, StatusBatch
from roshi_engine.session.manifest import (fsync_dir, new_manifest, remove_lock, write_lock,
                                           write_manifest)
from roshi_engine.session.markers import EVENTS_NAME, encode_event
from roshi_engine.session.rawlog import RAW_HEADER, RAW_RELPATH, encode_raw_record
from roshi_engine.session.reader import (CLOCK_SCHEMA, EOS_MARKER, SAMPLES_SCHEMA, STATUS_SCHEMA,
                                         heartbeats_to_record_batch, samples_to_record_batch,
                                         status_to_record_batch)

_DISK_FULL = (errno.ENOSPC, errno.EDQUOT)
RESERVE_NAME = ".reserve"
"""A placeholder file held while recording and deleted when the disk fills, so the stop
(events line, end-of-stream markers, manifest) has room to be written."""
RESERVE_BYTES = 64 * 1024


def _make_reserve(path: Path) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        try:
            os.posix_fallocate(fd, 0, RESERVE_BYTES)
        except (AttributeError, OSError) as e:
            if isinstance(e, OSError) and e.errno in _DISK_FULL:
                raise
            os.write(fd, b"\0" * RESERVE_BYTES)  # filesystems without fallocate
        os.fsync(fd)
    finally:
        os.close(fd)


def _drop_reserve(session_dir: Path) -> None:
    try:
        os.unlink(session_dir / RESERVE_NAME)
    except OSError:
        pass


@dataclass(frozen=True)
class RecorderConfig:
    """How often a recorder writes and syncs (the crash-loss bounds)."""

    flush_interval_s: float = 0.1
    """Buffered data is written to the OS once this long has passed since the last flush
    (checked on `tick`): the most a killed process loses, plus one tick."""
    fsync_interval_s: float = 0.1
    """All files are fsynced once this long has passed since the last fsync: the most a power
    loss loses (the issue asks for at least every second; 4 fsyncs cost ~1 ms on an SSD)."""

    def __post_init__(self) -> None:
        if not self.flush_interval_s > 0 or not self.fsync_interval_s > 0:
            raise ValueError("flush_interval_s and fsync_interval_s must be > 0")


@dataclass(frozen=True)
class RecorderStats:
    """A snapshot of what a recorder has written."""

    samples_written: int
    """Samples in complete batches handed to the OS."""
    samples_buffered: int
    """Samples waiting for the next flush."""
    status_written: int
    heartbeats_written: int
    raw_bytes: int
    """Payload bytes of link data written to raw/link.bin."""
    raw_records: int
    batches_written: int
    """Sample record batches written."""
    flushes: int
    fsyncs: int
    events_written: int
    last_flush_ns: int | None
    """Recorder clock (monotonic ns unless injected) at the last flush; None before any."""
    last_fsync_ns: int | None
    """Recorder clock at the last fsync of all files."""


class _AppendFile:
    """An O_APPEND file written with `os.write` (no user-space buffer) that remembers the
    length of its complete part (`good`), so a take stopped mid-write can be cut back."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        self.good = os.fstat(self.fd).st_size

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = os.write(self.fd, view)
            if n <= 0:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self.path))
            view = view[n:]
        self.good += len(data)

    def fsync(self) -> None:
        os.fsync(self.fd)

    def cut_back(self) -> None:
        """Drop bytes after the last complete write (a half-written batch)."""
        os.ftruncate(self.fd, self.good)

    def close(self) -> None:
        if self.fd >= 0:
            fd, self.fd = self.fd, -1
            os.close(fd)


class SessionRecorder:
    """Writes one take into a session folder. Build with `SessionRecorder.create`."""

    def __init__(self, path: Path, manifest: dict[str, Any], profile: HardwareProfile,
                 config: RecorderConfig, clock: Callable[[], int],
                 utc_clock: Callable[[], int]) -> None:
        self.path = path
        """The session folder."""
        self.config = config
        self._manifest = manifest
        self._profile = profile
        self._clock = clock
        self._utc = utc_clock
        self._lock = RLock()
        self._segments: dict[int, str] = {int(k): v for k, v in manifest["trackers"].items()}
        self._files: dict[str, _AppendFile] = {}
        self._pending_samples: list[SampleBatch] = []
        self._pending_status: list[StatusBatch] = []
        self._pending_heartbeats: list[Heartbeat] = []
        self._pending_raw = bytearray()
        self._pending_raw_records = 0
        self._pending_raw_bytes = 0
        self._failure: DiskFullError | None = None
        self._closed = False
        self._n = dict(samples=0, status=0, heartbeats=0, raw_bytes=0, raw_records=0,
                       batches=0, flushes=0, fsyncs=0, events=0)
        self._buffered = 0
        now = clock()
        self._last_flush: int = now
        self._last_fsync: int = now
        self._stat_last_flush: int | None = None
        self._stat_last_fsync: int | None = None

    # -- creation --------------------------------------------------------------------------

    @classmethod
    def create(cls, session_dir: str | Path, *, profile: HardwareProfile, protocol: str,
               port: str, timestamps: dict[str, Any], subject: dict[str, Any] | None = None,
               notes: str = "", config: RecorderConfig | None = None,
               clock: Callable[[], int] | None = None,
               utc_clock: Callable[[], int] | None = None) -> "SessionRecorder":
        """Start a take in `session_dir` (created; it must be new or empty).

        Writes the manifest (state "recording"), the lock file, the file headers and a
        "start" event. `timestamps` says how sample times are made (kept in the manifest;
        see `update_timestamps`). `clock` (ns, monotonic) drives the flush cadence and
        `utc_clock` (UTC ns) stamps events; both default to the system clocks."""
        path = Path(session_dir)
        utc_clock = utc_clock or time.time_ns
        manifest = new_manifest(profile=profile, protocol=protocol, port=port,
                                timestamps=timestamps, subject=subject, notes=notes,
                                started_utc_ns=utc_clock())  # validates before touching disk
        if path.exists():
            if not path.is_dir():
                raise InputFileError("exists and is not a folder; give a new session folder",
                                     path=path)
            if any(path.iterdir()):
                raise InputFileError("is not empty; a take needs a new or empty folder",
                                     path=path)
        else:
            try:
                path.mkdir(parents=True)
            except OSError as e:
                if e.errno in _DISK_FULL:
                    raise DiskFullError("disk full: cannot create the session folder",
                                        path=path) from None
                raise InputFileError(f"cannot be created ({e.strerror})", path=path) from None
        rec = cls(path, manifest, profile, config or RecorderConfig(),
                  clock or time.monotonic_ns, utc_clock)
        with rec._io(path):
            try:
                write_lock(path, manifest["started_utc_ns"])
            except FileExistsError:
                raise InputFileError("is being recorded by another process", path=path) from None
            _make_reserve(path / RESERVE_NAME)
            (path / RAW_RELPATH.parent).mkdir()
            for name, header in ((str(RAW_RELPATH), RAW_HEADER),
                                 ("samples.arrow", SAMPLES_SCHEMA.serialize().to_pybytes()),
                                 ("status.arrow", STATUS_SCHEMA.serialize().to_pybytes()),
                                 ("clock.arrow", CLOCK_SCHEMA.serialize().to_pybytes()),
                                 (EVENTS_NAME, b"")):
                f = _AppendFile(path / name)
                rec._files[name] = f
                if header:
                    with rec._io(f.path):
                        f.write(header)
            for f in rec._files.values():
                with rec._io(f.path):
                    f.fsync()
            write_manifest(path, manifest)
            fsync_dir(path / RAW_RELPATH.parent)
            fsync_dir(path)
            rec._write_event("start", manifest["started_utc_ns"],
                             {"protocol": protocol, "port": str(port)}, sync=True)
        return rec

    # -- writing ---------------------------------------------------------------------------

    def write_raw(self, data: bytes, t_arrival_ns: int) -> None:
        """Buffer one transport read (`data` as read, host arrival UTC ns) for raw/link.bin."""
        with self._lock:
            self._check_open()
            if data:
                self._pending_raw += encode_raw_record(data, t_arrival_ns)
                self._pending_raw_records += 1
                self._pending_raw_bytes += len(data)

    def write_samples(self, batch: SampleBatch) -> None:
        """Buffer decoded samples (t_utc_ns as set by the timestamper) for the next flush."""
        with self._lock:
            self._check_open()
            if len(batch):
                self._pending_samples.append(batch)
                self._buffered += len(batch)

    def write_status(self, batch: StatusBatch) -> None:
        """Buffer status reports for status.arrow."""
        with self._lock:
            self._check_open()
            if len(batch):
                self._pending_status.append(batch)

    def write_heartbeats(self, heartbeats: list[Heartbeat]) -> None:
        """Buffer dongle heartbeats for clock.arrow."""
        with self._lock:
            self._check_open()
            self._pending_heartbeats.extend(heartbeats)

    def event(self, kind: str, t_utc_ns: int | None = None, **fields: Any) -> dict[str, Any]:
        """Append an event (kinds: markers.EVENT_KINDS) to events.jsonl now; return it.

        `t_utc_ns` defaults to now; `fields` must be JSON-serialisable. A "protocol" event
        (`protocol="ascii"|"binary"`, from the capture loop's detection) also sets the
        manifest's link.protocol (and saves the manifest, with the timestamps so far)."""
        with self._lock:
            self._check_open()
            ev = self._write_event(kind, t_utc_ns, fields, sync=kind in ("start", "stop"))
            if kind == "protocol" and fields.get("protocol") in ("ascii", "binary"):
                self._manifest["link"]["protocol"] = fields["protocol"]
                with self._io(self.path / "session.json"):  # so a crashed take knows it too
                    write_manifest(self.path, self._manifest)
            return ev

    def marker(self, label: str, t_utc_ns: int | None = None) -> dict[str, Any]:
        """An operator marker during the take (event kind "marker", source "live")."""
        return self.event("marker", t_utc_ns, label=str(label), source="live")

    def update_timestamps(self, d: dict[str, Any]) -> None:
        """Merge `d` into the manifest's "timestamps" (written at close), e.g. final clock fits."""
        with self._lock:
            self._manifest["timestamps"].update(d)

    def tick(self, now_ns: int | None = None) -> bool:
        """Flush if `flush_interval_s` passed since the last flush, fsync if `fsync_interval_s`
        passed since the last fsync. Call it often (every ~20 ms). `now_ns`: the recorder
        clock's time (default: read it). Returns True if it flushed."""
        with self._lock:
            self._check_open()
            now = self._clock() if now_ns is None else int(now_ns)
            flushed = False
            if now - self._last_flush >= self.config.flush_interval_s * 1e9:
                self._flush(now)
                flushed = True
            if now - self._last_fsync >= self.config.fsync_interval_s * 1e9:
                self._fsync(now)
            return flushed

    def flush(self, fsync: bool = False) -> None:
        """Write everything buffered now (and fsync if asked), whatever the cadence."""
        with self._lock:
            self._check_open()
            now = self._clock()
            self._flush(now)
            if fsync:
                self._fsync(now)

    def close(self) -> None:
        """End the take: final flush, end-of-stream markers, fsync, "stop" event, manifest
        state "closed", lock removed. A second call, or one after a disk-full stop, does
        nothing (the take is already stopped)."""
        with self._lock:
            if self._closed or self._failure is not None:
                return
            now = self._clock()
            self._flush(now)
            for name in ("samples.arrow", "status.arrow", "clock.arrow"):
                f = self._files[name]
                with self._io(f.path):
                    f.write(EOS_MARKER)
            self._fsync(now)
            stop_ns = self._utc()
            self._write_event("stop", stop_ns, {"samples": self._n["samples"],
                                                "raw_bytes": self._n["raw_bytes"]}, sync=True)
            self._finish_manifest(stop_ns, "stop")
            self._closed = True
            self._close_files()
            _drop_reserve(self.path)
            remove_lock(self.path)
            fsync_dir(self.path)

    @property
    def stats(self) -> RecorderStats:
        """What has been written so far."""
        n = self._n
        return RecorderStats(
            samples_written=n["samples"], samples_buffered=self._buffered,
            status_written=n["status"], heartbeats_written=n["heartbeats"],
            raw_bytes=n["raw_bytes"], raw_records=n["raw_records"], batches_written=n["batches"],
            flushes=n["flushes"], fsyncs=n["fsyncs"], events_written=n["events"],
            last_flush_ns=self._stat_last_flush, last_fsync_ns=self._stat_last_fsync)

    @property
    def manifest(self) -> dict[str, Any]:
        """A copy of the manifest as it will be written at close."""
        return dict(self._manifest)

    @property
    def closed(self) -> bool:
        """The take has ended (closed, or stopped by a full disk)."""
        return self._closed or self._failure is not None

    def __enter__(self) -> "SessionRecorder":
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc is not None and not isinstance(exc, DiskFullError) and not self.closed:
            try:
                self._write_event("error", None, {"message": f"{type(exc).__name__}: {exc}"},
                                  sync=False)
            except Exception:  # noqa: BLE001 - best effort while an error propagates
                pass
        self.close()

    # -- internals -------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._failure is not None:
            raise self._failure
        if self._closed:
            raise RuntimeError(f"recorder of {self.path} is closed")

    @contextmanager
    def _io(self, path: Path) -> Iterator[None]:
        """Turn a full disk during the body into a clean stop + DiskFullError."""
        try:
            yield
        except OSError as e:
            if e.errno not in _DISK_FULL or self._failure is not None:
                raise
            self._stop_disk_full(path)
            raise self._failure from None  # type: ignore[misc]

    def _segment(self, tracker_id: int) -> str:
        seg = self._segments.get(tracker_id)
        if seg is None:
            seg = self._profile.segment(tracker_id)
            self._segments[tracker_id] = seg
        return seg

    def _write_event(self, kind: str, t_utc_ns: int | None, fields: dict[str, Any],
                     sync: bool) -> dict[str, Any]:
        t = self._utc() if t_utc_ns is None else int(t_utc_ns)
        line = encode_event(kind, t, fields)
        f = self._files[EVENTS_NAME]
        with self._io(f.path):
            f.write(line)
            if sync:
                f.fsync()
        self._n["events"] += 1
        return {"t_utc_ns": t, "kind": kind, **fields}

    def _flush(self, now: int) -> None:
        if self._pending_raw:
            f = self._files[str(RAW_RELPATH)]
            with self._io(f.path):
                f.write(bytes(self._pending_raw))
            self._n["raw_bytes"] += self._pending_raw_bytes
            self._n["raw_records"] += self._pending_raw_records
            self._pending_raw.clear()
            self._pending_raw_bytes = self._pending_raw_records = 0
        if self._pending_samples:
            batch = SampleBatch.concat(self._pending_samples)
            uniq, inv = np.unique(batch.tracker_id, return_inverse=True)
            segs = np.array([self._segment(int(u)) for u in uniq], dtype=object)[inv]
            data = samples_to_record_batch(batch, segs).serialize().to_pybytes()
            f = self._files["samples.arrow"]
            with self._io(f.path):
                f.write(data)
            self._pending_samples.clear()
            self._n["samples"] += len(batch)
            self._n["batches"] += 1
            self._buffered = 0
        if self._pending_status:
            sb = StatusBatch.concat(self._pending_status)
            f = self._files["status.arrow"]
            with self._io(f.path):
                f.write(status_to_record_batch(sb).serialize().to_pybytes())
            self._pending_status.clear()
            self._n["status"] += len(sb)
        if self._pending_heartbeats:
            f = self._files["clock.arrow"]
            with self._io(f.path):
                f.write(heartbeats_to_record_batch(self._pending_heartbeats)
                        .serialize().to_pybytes())
            self._n["heartbeats"] += len(self._pending_heartbeats)
            self._pending_heartbeats.clear()
        self._last_flush = now
        self._stat_last_flush = now
        self._n["flushes"] += 1

    def _fsync(self, now: int) -> None:
        for f in self._files.values():
            with self._io(f.path):
                f.fsync()
        self._last_fsync = now
        self._stat_last_fsync = now
        self._n["fsyncs"] += 1

    def _merge_disk_extra(self) -> None:
        """Keep what others added to the manifest's `extra` during the take (a calibration
        job run on the live take appends `extra.calibration`), before the final write."""
        import json
        try:
            disk = json.loads((self.path / "session.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return
        extra = disk.get("extra") if isinstance(disk, dict) else None
        if isinstance(extra, dict):
            mine = self._manifest.setdefault("extra", {})
            for k, v in extra.items():
                if k == "calibration" or k not in mine:
                    mine[k] = v

    def _finish_manifest(self, stop_ns: int, reason: str) -> None:
        self._merge_disk_extra()
        m = self._manifest
        m["trackers"] = {str(k): v for k, v in sorted(self._segments.items())}
        m["state"] = "closed"
        m["stopped_utc_ns"] = int(stop_ns)
        m["stop_reason"] = reason
        with self._io(self.path / "session.json"):
            write_manifest(self.path, m)

    def _close_files(self) -> None:
        for f in self._files.values():
            try:
                f.close()
            except OSError:
                pass

    def _stop_disk_full(self, where: Path) -> None:
        """Stop the take after ENOSPC/EDQUOT: keep every complete batch, say so, unlock."""
        kept = self._n["samples"]
        self._failure = DiskFullError(
            f"disk full while recording {self.path}: take stopped; {kept} samples kept",
            path=where)
        self._pending_samples.clear()
        self._pending_status.clear()
        self._pending_heartbeats.clear()
        self._pending_raw.clear()
        self._buffered = 0
        _drop_reserve(self.path)  # room for what follows
        for f in self._files.values():  # cutting back frees space and needs none
            try:
                f.cut_back()
            except OSError:
                pass
        stop_ns = self._utc()
        try:
            line = encode_event("disk_full", stop_ns, {"file": str(where), "samples_kept": kept})
            f = self._files.get(EVENTS_NAME)
            if f is not None:
                f.write(line)
                f.fsync()
                self._n["events"] += 1
        except OSError:
            pass
        for name in ("samples.arrow", "status.arrow", "clock.arrow"):
            f = self._files.get(name)
            if f is not None and f.good > 0:
                try:
                    f.write(EOS_MARKER)
                except OSError:
                    pass
        synced = True
        for f in self._files.values():
            try:
                f.cut_back()
                f.fsync()
            except OSError:
                synced = False
        if synced and self._files:
            try:
                self._merge_disk_extra()
                m = self._manifest
                m["trackers"] = {str(k): v for k, v in sorted(self._segments.items())}
                m["state"] = "closed"
                m["stopped_utc_ns"] = int(stop_ns)
                m["stop_reason"] = "disk_full"
                write_manifest(self.path, m)
            except OSError:
                pass  # stays "recording": open_session recovers it
        self._close_files()
        try:
            remove_lock(self.path)
        except OSError:
            pass

