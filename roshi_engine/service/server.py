"""The engine process (`roshi engine`): capture, recording and live status behind a local socket.

Threads:
- the engine thread (the main thread) runs one `selectors` loop: it accepts clients, reads and
  validates their messages, executes every command, and broadcasts events;
- the capture thread (`CaptureWorker`) runs `CaptureLoop.step()` back to back and owns the
  loop's registry and recorder: the engine thread hands it work (attach/detach a recorder, send
  a tracker command) as tasks with futures, and it posts snapshots (~30 Hz), link changes and
  errors back through the engine's inbox;
- a virtual suit (`start_simulator`) streams from its own thread;
- a small pool runs slow read-only requests (`session_info`, `list_sessions`).

Clients never block anything: sockets are non-blocking, each has its own output buffer, lossy
events are skipped for a client that falls behind, and a client that goes away (closed, killed)
only loses its connection: the capture and the take go on.

Events: tracker_status ~10 Hz, live_samples ~30 Hz (from the capture thread's snapshots; from
an idle registry when no dongle is connected), recording_state 2 Hz (free disk via
`shutil.disk_usage`, time left at the current write rate), warnings edge-triggered during a take.

`run_engine` is the entry point; SIGTERM/SIGINT/SIGHUP close the take cleanly
(`CaptureLoop.close()`) before the engine exits. Heavy modules (the capture pipeline with
pyarrow, the simulator) are imported when first needed, and warmed in the background.
"""

from __future__ import annotations

import hmac
import json
import os
import queue
import selectors
import shutil
import signal
import socket
import sys
import threading
import time
import traceback
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from roshi_engine import __version__
from roshi_engine.errors import DeviceError, DiskFullError, InputFileError, RoshiError
from roshi_engine.link.registry import LOW_BATTERY_PCT, TrackerRegistry, TrackerStatus
from roshi_engine.service import messages as m
from roshi_engine.service import runtime as rt

PUBLISH_HZ = 30.0
"""Live-sample snapshots per second from the capture thread."""
STATUS_HZ = 10.0
"""tracker_status events per second."""
RECORDING_STATE_HZ = 2.0
"""recording_state events per second."""
HELLO_TIMEOUT_S = 5.0
"""A connection that has not authenticated within this long is closed."""
LOSSY_SKIP_BYTES = 1 << 20
"""A client with more than this queued for it gets no lossy events until it catches up."""
MAX_QUEUED_BYTES = 64 << 20
"""A client with more than this queued for it is disconnected."""
COMMAND_TIMEOUT_S = 2.0
"""How long a tracker command (identify/reset) waits for the dongle's reply."""
DISK_LOW_TIME_S = 600.0
"""A take warns once when less than this much recording time is left on its disk."""
DISK_LOW_BYTES = 512 << 20
"""... or when less than this many bytes are free."""
BATTERY_REARM_PCT = 5.0
"""A battery warning re-arms when the level is this far above LOW_BATTERY_PCT again."""



def _utc_now() -> str:
    t = time.time_ns()
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(t // 1_000_000_000)) + \
        f".{(t // 1_000_000) % 1000:03d}Z"


# ------------------------------------------------------------------------------------------------
# pure helpers: warnings during a take, write rate, live samples, session listing
# ------------------------------------------------------------------------------------------------


class TakeWarnings:
    """Edge-triggered operator warnings for one take, from successive tracker snapshots.

    A tracker that was connected during the take and stops → one "tracker_lost"; when it comes
    back → one "tracker_back". A battery under `low_pct` → one "battery_low", re-armed only
    once it is `rearm_pct` above again (so a level wobbling at the threshold does not repeat).
    Trackers never heard during the take produce nothing.
    """

    def __init__(self, low_pct: float = LOW_BATTERY_PCT,
                 rearm_pct: float = BATTERY_REARM_PCT) -> None:
        self.low_pct = float(low_pct)
        self.rearm_pct = float(rearm_pct)
        self._connected: dict[int, bool] = {}
        self._lost: set[int] = set()
        self._battery_warned: set[int] = set()

    def update(self, statuses: list[TrackerStatus] | tuple[TrackerStatus, ...]
               ) -> list[m.WarningEvent]:
        """The warnings `statuses` (a snapshot) trigger, in tracker order."""
        out: list[m.WarningEvent] = []
        for s in statuses:
            tid = s.tracker_id
            name = f"tracker {tid} ({s.segment})"
            was = self._connected.get(tid)
            if was and not s.connected:
                self._lost.add(tid)
                age = f" (no data for {s.age_s:.1f} s)" if s.age_s is not None else ""
                out.append(m.WarningEvent("tracker_lost", tid,
                                          f"{name} dropped out during the take{age}"))
            elif s.connected and tid in self._lost:
                self._lost.discard(tid)
                out.append(m.WarningEvent("tracker_back", tid, f"{name} is back"))
            if s.connected or was is not None:
                self._connected[tid] = s.connected
            b = s.battery_pct
            if b is not None:
                if b < self.low_pct and tid not in self._battery_warned:
                    self._battery_warned.add(tid)
                    out.append(m.WarningEvent("battery_low", tid,
                                              f"{name} battery low: {b:.0f}%"))
                elif b >= self.low_pct + self.rearm_pct:
                    self._battery_warned.discard(tid)
        return out


class WriteRate:
    """Bytes-per-second written over a sliding window of (time, total bytes) points."""

    def __init__(self, window_s: float = 5.0, min_span_s: float = 0.9) -> None:
        self.window_s = float(window_s)
        self.min_span_s = float(min_span_s)
        self._points: deque[tuple[float, int]] = deque()

    def add(self, t_s: float, total_bytes: int) -> float | None:
        """Record the folder size `total_bytes` at `t_s` (s, monotonic); the rate (B/s) over
        the window, or None until it spans `min_span_s`."""
        p = self._points
        p.append((float(t_s), int(total_bytes)))
        while len(p) > 2 and p[1][0] <= t_s - self.window_s:
            p.popleft()
        t0, b0 = p[0]
        span = t_s - t0
        if span < self.min_span_s:
            return None
        return max(0.0, (total_bytes - b0) / span)


def folder_bytes(path: Path) -> int:
    """Total size (bytes) of the regular files under `path` (0 if it is gone)."""
    total = 0
    stack = [path]
    while stack:
        d = stack.pop()
        try:
            with os.scandir(d) as it:
                for e in it:
                    try:
                        if e.is_dir(follow_symlinks=False):
                            stack.append(Path(e.path))
                        elif e.is_file(follow_symlinks=False):
                            total += e.stat(follow_symlinks=False).st_size
                    except OSError:
                        pass
        except OSError:
            pass
    return total


def live_samples_event(statuses: list[TrackerStatus], t_ns: int) -> m.LiveSamplesEvent:
    """The latest orientation of every tracker that has one; arrival = snapshot time - age."""
    quats: dict[int, tuple[float, float, float, float]] = {}
    arrival: dict[int, int] = {}
    for s in statuses:
        q = s.quat_wxyz
        if q is None or s.age_s is None or not all(x == x and abs(x) <= 2.0 for x in q):
            continue
        quats[s.tracker_id] = (float(q[0]), float(q[1]), float(q[2]), float(q[3]))
        arrival[s.tracker_id] = int(t_ns - round(s.age_s * 1e9))
    return m.LiveSamplesEvent(t_ns=int(t_ns), quats=quats, arrival_ns=arrival)


def _finite_status(s: TrackerStatus) -> TrackerStatus:
    """`s` with a non-finite orientation replaced by None (JSON has no NaN)."""
    q = s.quat_wxyz
    if q is not None and not all(x == x and abs(x) != float("inf") for x in q):
        from dataclasses import replace
        return replace(s, quat_wxyz=None)
    return s


def _pose_methods(session_dir: Path) -> list[str]:
    """Methods with a saved result (`<session>/pose/<method>/pose.npz`), sorted."""
    pose = session_dir / "pose"
    try:
        return sorted(p.name for p in pose.iterdir() if (p / "pose.npz").is_file())
    except OSError:
        return []


def _calibrations(manifest: dict[str, Any]) -> list[dict[str, Any]]:
    """The manifest's calibration versions {version, method, applies_from_utc_ns, status}."""
    extra = manifest.get("extra") or {}
    entries = extra.get("calibration") if isinstance(extra, dict) else None
    out = []
    for e in entries if isinstance(entries, list) else []:
        if isinstance(e, dict) and isinstance(e.get("version"), int):
            out.append({k: e.get(k) for k in ("version", "method", "applies_from_utc_ns",
                                               "status")})
    return sorted(out, key=lambda e: e["version"])


def list_sessions(root: str | Path, recording_dir: Path | None = None) -> dict[str, Any]:
    """Session folders directly under `root` (those holding a session.json), newest first.

    Each entry: path, id, state, live (a recorder still holds it), recording (this engine is
    recording it), created_utc, started_utc_ns, stopped_utc_ns, duration_s (None until
    stopped), subject, notes, protocol, n_trackers, error (a one-line reason the manifest could
    not be read, with the other keys None), pose_methods (the methods with a
    `pose/<method>/pose.npz`, sorted) and calibrations (the manifest's calibration versions:
    {version, method, applies_from_utc_ns, status}, in version order)."""
    from roshi_engine.session.manifest import MANIFEST_NAME, lock_is_live, read_manifest

    base = Path(root).expanduser()
    if not base.is_dir():
        raise InputFileError("is not a folder; give the folder that holds the sessions",
                             path=base)
    entries = []
    for child in sorted(base.iterdir()):
        if not (child / MANIFEST_NAME).is_file():
            continue
        entry: dict[str, Any] = {"path": str(child), "id": None, "state": None, "live": False,
                                 "recording": recording_dir is not None
                                 and child.resolve() == recording_dir.resolve(),
                                 "created_utc": None, "started_utc_ns": None,
                                 "stopped_utc_ns": None, "duration_s": None, "subject": None,
                                 "notes": None, "protocol": None, "n_trackers": None,
                                 "error": None, "pose_methods": [], "calibrations": []}
        try:
            man = read_manifest(child)
        except RoshiError as e:
            entry["error"] = str(e)
            entries.append(entry)
            continue
        t0, t1 = man["started_utc_ns"], man.get("stopped_utc_ns")
        entry.update(id=man["id"], state=man["state"], created_utc=man["created_utc"],
                     started_utc_ns=t0, stopped_utc_ns=t1,
                     duration_s=None if t1 is None else (t1 - t0) / 1e9,
                     subject=man["subject"], notes=man["notes"],
                     protocol=man["link"]["protocol"], n_trackers=len(man["trackers"]),
                     live=man["state"] == "recording" and lock_is_live(child),
                     pose_methods=_pose_methods(child), calibrations=_calibrations(man))
        entries.append(entry)
    entries.sort(key=lambda e: e["started_utc_ns"] or 0, reverse=True)
    return {"root": str(base), "sessions": entries}


# ------------------------------------------------------------------------------------------------
# the capture thread
# ------------------------------------------------------------------------------------------------


@dataclass
class _PendingCommand:
    future: Future
    what: str
    tracker_id: int
    t_sent: float
    deadline: float


class CaptureWorker:
    """Runs `loop.step()` in its own thread; the only thread touching the loop's registry,
    recorder attachment and tracker commands.

    notify(item): called from this thread with ("snapshot", statuses, summary | None, t_ns),
    ("disk_full", message) or ("capture_error", message); `summary` is set every
    1/STATUS_HZ s.
    """

    def __init__(self, loop: Any, notify: Callable[[tuple], None], *,
                 publish_hz: float = PUBLISH_HZ, status_hz: float = STATUS_HZ) -> None:
        self.loop = loop
        self._notify = notify
        self._publish_ns = int(1e9 / publish_hz)
        self._status_ns = int(1e9 / status_hz)
        self._tasks: queue.SimpleQueue = queue.SimpleQueue()
        self._stop = threading.Event()
        self._pending: dict[int, _PendingCommand] = {}
        self._thread = threading.Thread(target=self._run, name="roshi-capture", daemon=True)
        self._last_error_report = 0.0
        self.errors = 0
        """Exceptions raised by steps (bugs or I/O failures), counted."""

    def start(self) -> None:
        self._thread.start()

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def submit(self, fn: Callable[[], Any]) -> Future:
        """Run `fn()` on the capture thread between two steps; its result/exception → future."""
        fut: Future = Future()

        def task(f: Future) -> None:
            try:
                f.set_result(fn())
            except BaseException as e:  # noqa: BLE001 - handed to the waiting side
                f.set_exception(e)

        return self._queue(task, fut)

    def tracker_command(self, kind: str, tracker_id: int, duration_ms: int = 2000) -> Future:
        """Send IDENTIFY/RESET to `tracker_id`; the future resolves with {"tracker_id",
        "rtt_ms"} when the dongle acknowledges, or fails with a DeviceError."""

        def task(f: Future) -> None:
            from roshi_engine.link import binary_protocol as bp
            try:
                port = self.loop.transport.port or "serial port"
                what = f"{kind} tracker {tracker_id}"
                if self.loop.protocol == "ascii":
                    raise DeviceError(f"cannot {what}: the RoSHI reference (ASCII) dongle takes "
                                      "no commands", path=port)
                token = int.from_bytes(os.urandom(4), "little")
                frame = (bp.encode_identify(token, tracker_id, duration_ms) if kind == "identify"
                         else bp.encode_reset(token, tracker_id))
                self.loop.transport.write(frame)  # DeviceError if the link is down
                now = time.monotonic()
                self._pending[token] = _PendingCommand(f, what, tracker_id, now,
                                                       now + COMMAND_TIMEOUT_S)
            except BaseException as e:  # noqa: BLE001
                f.set_exception(e)

        return self._queue(task, Future())

    def _queue(self, task: Callable[[Future], None], fut: Future) -> Future:
        self._tasks.put((task, fut))
        if self._stop.is_set() or not self._thread.is_alive():
            self._fail_tasks()
        return fut

    def stop(self, timeout: float = 10.0) -> None:
        """Stop the thread (after its current step) and fail anything still waiting."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout)
        self._fail_tasks()
        for p in self._pending.values():
            if not p.future.done():
                p.future.set_exception(DeviceError(f"no reply to {p.what}: the link was closed"))
        self._pending.clear()

    def _fail_tasks(self) -> None:
        while True:
            try:
                _, fut = self._tasks.get_nowait()
            except queue.Empty:
                return
            if not fut.done():
                fut.set_exception(RoshiError("the capture has stopped (the dongle was "
                                             "disconnected)"))

    def _run(self) -> None:
        next_pub = 0
        next_status = 0
        while not self._stop.is_set():
            self._run_tasks()
            try:
                self.loop.step()
            except DiskFullError as e:
                self.loop.recorder = None  # the recorder already stopped the take cleanly
                self._notify(("disk_full", str(e)))
            except Exception as e:  # noqa: BLE001 - keep capturing; report (rate-limited)
                self.errors += 1
                now = time.monotonic()
                if now - self._last_error_report >= 5.0:
                    self._last_error_report = now
                    traceback.print_exc(file=sys.stderr)
                    self._notify(("capture_error", f"capture step failed: "
                                  f"{type(e).__name__}: {' '.join(str(e).split())}"))
                time.sleep(0.02)
            try:
                self._check_replies()
                t = time.time_ns()
                if t >= next_pub:
                    next_pub = t + self._publish_ns
                    statuses = self.loop.registry.snapshot(t)
                    summary = None
                    if t >= next_status:
                        next_status = t + self._status_ns
                        summary = self.loop.registry.summary_line(t)
                    self._notify(("snapshot", statuses, summary, t))
            except Exception:  # noqa: BLE001 - a bug here must not end the capture
                traceback.print_exc(file=sys.stderr)
                time.sleep(0.02)

    def _run_tasks(self) -> None:
        while True:
            try:
                task, fut = self._tasks.get_nowait()
            except queue.Empty:
                return
            task(fut)

    def _check_replies(self) -> None:
        replies = self.loop.replies
        while replies:
            r = replies.popleft()
            p = self._pending.pop(r.token, None)
            if p is None or p.future.done():
                continue
            if r.status != 0:
                from roshi_engine.link.binary_protocol import REPLY_TEXT
                p.future.set_exception(DeviceError(
                    f"dongle refused {p.what}: status {r.status} "
                    f"({REPLY_TEXT.get(r.status, 'unknown')})",
                    path=self.loop.transport.port or "serial port"))
            else:
                p.future.set_result({"tracker_id": p.tracker_id,
                                     "rtt_ms": (time.monotonic() - p.t_sent) * 1e3})
        if self._pending:
            now = time.monotonic()
            for token, p in list(self._pending.items()):
                if now > p.deadline:
                    del self._pending[token]
                    if not p.future.done():
                        p.future.set_exception(DeviceError(
                            f"no reply to {p.what} within {COMMAND_TIMEOUT_S:.0f} s",
                            path=self.loop.transport.port or "serial port",
                            hint="is this a roshi binary-protocol dongle?"))


# ------------------------------------------------------------------------------------------------
# the engine
# ------------------------------------------------------------------------------------------------


@dataclass
class _Link:
    transport: Any
    loop: Any
    worker: CaptureWorker
    port: str
    protocol: str
    simulator: Any = None
    sim_config: dict[str, Any] | None = None


@dataclass
class _Take:
    path: Path
    recorder: Any
    started_mono: float
    started_utc_ns: int
    markers: list[m.MarkerInfo] = field(default_factory=list)
    warnings: TakeWarnings = field(default_factory=TakeWarnings)
    rate: WriteRate = field(default_factory=WriteRate)
    last_rate: float | None = None
    """The latest write rate (B/s), kept for the state after the stop."""
    disk_low_warned: bool = False


@dataclass
class _Deferred:
    """A command whose reply waits for `future`; `then(result)` (engine thread) makes the reply
    result, `on_error(exc)` cleans up."""

    future: Future
    then: Callable[[Any], dict[str, Any] | None] | None = None
    on_error: Callable[[BaseException], None] | None = None


class _Conn:
    def __init__(self, sock: socket.socket, number: int) -> None:
        self.sock = sock
        self.number = number
        self.decoder = m.FrameDecoder()
        self.out = bytearray()
        self.authed = False
        self.name = f"client #{number}"
        self.deadline = time.monotonic() + HELLO_TIMEOUT_S
        self.close_after_flush = False
        self.closed = False
        self.skipped = 0


class Engine:
    """One engine serving `rt_dir` (see the module docstring). `serve()` runs it."""

    def __init__(self, rt_dir: Path, *, log_stream: Any = None) -> None:
        self.rt_dir = rt.runtime_dir(rt_dir)  # created 0700 if needed
        self.log_stream = log_stream if log_stream is not None else sys.stderr
        self.pid = os.getpid()
        self.started_utc = _utc_now()
        self.token = rt.new_token()
        self.socket_path: Path | None = None
        self._lock = rt.EngineLock(self.rt_dir)
        self._sel = selectors.DefaultSelector()
        self._listener: socket.socket | None = None
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._inbox: queue.SimpleQueue = queue.SimpleQueue()
        self._clients: dict[int, _Conn] = {}
        self._n_conn = 0
        self._stop_reason: str | None = None
        self._executor: ThreadPoolExecutor | None = None
        from roshi_engine.link.profile import reference_profile
        self._idle_registry = TrackerRegistry(reference_profile())
        self._link: _Link | None = None
        self._take: _Take | None = None
        self._busy: str | None = None
        self._last_state = m.RecordingStateEvent(recording=False)
        self._statuses: list[TrackerStatus] = []
        self._summary = ""
        self._status_t_ns = 0
        self._next_idle_status = 0.0
        self._next_recording_state = 0.0
        self._handlers: dict[str, Callable[[Any], Any]] = {
            "ping": self._cmd_ping, "connect_dongle": self._cmd_connect_dongle,
            "disconnect_dongle": self._cmd_disconnect_dongle,
            "start_simulator": self._cmd_start_simulator,
            "stop_simulator": self._cmd_stop_simulator,
            "start_recording": self._cmd_start_recording,
            "stop_recording": self._cmd_stop_recording, "add_marker": self._cmd_add_marker,
            "identify": self._cmd_identify, "reset_tracker": self._cmd_reset_tracker,
            "list_sessions": self._cmd_list_sessions, "session_info": self._cmd_session_info,
            "get_state": self._cmd_get_state, "shutdown": self._cmd_shutdown,
            "cancel_job": self._cmd_cancel_job, "list_jobs": self._cmd_list_jobs,
            "edit_marker": self._cmd_edit_marker,
        }
        for name, cls in m.COMMANDS.items():
            if issubclass(cls, m.JobCommand):
                self._handlers[name] = self._cmd_submit_job
        self._job_manager: Any = None
        missing = set(m.COMMANDS) - set(self._handlers) - {"hello"}
        assert not missing, missing

    # -- logging ------------------------------------------------------------------------------
    def log(self, level: str, message: str, *, broadcast: bool = True) -> None:
        """One line to the engine's log (stderr) and, for info and above, to every client."""
        line = " ".join(message.split())
        try:
            print(f"{_utc_now()} [{level}] {line}", file=self.log_stream, flush=True)
        except (OSError, ValueError):
            pass
        if broadcast and level != "debug":
            self._broadcast(m.LogEvent(level=level, message=line))  # type: ignore[arg-type]

    # -- start / stop -------------------------------------------------------------------------
    def start(self) -> None:
        """Take the runtime folder's lock, listen, write engine.json."""
        deadline = time.monotonic() + 1.0
        while not self._lock.acquire():
            if time.monotonic() >= deadline:
                info = rt.read_engine_info(self.rt_dir)
                who = f" (pid {info.pid})" if info is not None else ""
                raise RoshiError(f"an engine is already running here{who}",
                                 path=self.rt_dir, hint="stop it or use another --runtime-dir")
            time.sleep(0.05)
        rt.remove_engine_files(self.rt_dir, rt.read_engine_info(self.rt_dir))  # stale
        path = rt.socket_path(self.rt_dir)
        try:
            path.unlink()
        except FileNotFoundError:
            pass
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        old = os.umask(0o177)
        try:
            sock.bind(str(path))
        finally:
            os.umask(old)
        os.chmod(path, 0o600)
        sock.listen(16)
        sock.setblocking(False)
        self._listener, self.socket_path = sock, path
        self._sel.register(sock, selectors.EVENT_READ, self._on_accept)
        self._sel.register(self._wake_r, selectors.EVENT_READ, self._on_wake)
        rt.write_engine_info(self.rt_dir, rt.EngineInfo(
            pid=self.pid, socket=str(path), token=self.token, version=m.PROTOCOL_VERSION,
            started_utc=self.started_utc, engine_version=__version__))
        self.log("info", f"engine {__version__} (pid {self.pid}) listening on {path}",
                 broadcast=False)
        threading.Thread(target=_warm_imports, name="roshi-warm-imports", daemon=True).start()

    def request_stop(self, reason: str) -> None:
        """Ask the engine loop to finish (callable from signal handlers and other threads)."""
        if self._stop_reason is None:
            self._stop_reason = reason
        self._wake()

    def serve(self) -> int:
        """Start and run until shutdown or a stop request; returns the exit status (0)."""
        self.start()
        try:
            while self._stop_reason is None:
                try:
                    self._iterate()
                except Exception:  # noqa: BLE001 - a bug in one step must not end the take
                    traceback.print_exc(file=self.log_stream)
                    time.sleep(0.01)
        finally:
            self._shutdown()
        return 0

    def _iterate(self) -> None:
        now = time.monotonic()
        timeout = max(0.0, min(0.05, self._next_idle_status - now,
                               self._next_recording_state - now))
        for key, events in self._sel.select(timeout):
            key.data(key, events)
        self._drain_inbox()
        now = time.monotonic()
        if self._link is None and now >= self._next_idle_status:
            self._next_idle_status = now + 1.0 / STATUS_HZ
            t = time.time_ns()
            self._on_snapshot(self._idle_registry.snapshot(t),
                              self._idle_registry.summary_line(t), t, live=False)
        elif self._link is not None:
            self._next_idle_status = now + 1.0 / STATUS_HZ
        if now >= self._next_recording_state:
            self._next_recording_state = now + 1.0 / RECORDING_STATE_HZ
            self._broadcast(self._recording_state())
        for conn in list(self._clients.values()):
            if not conn.authed and now > conn.deadline:
                self.log("warning", f"{conn.name}: no hello within {HELLO_TIMEOUT_S:.0f} s; "
                         "closed", broadcast=False)
                self._close_conn(conn)

    def _shutdown(self) -> None:
        reason = self._stop_reason or "stopped"
        self.log("info", f"engine stopping: {reason}")
        try:
            self._close_link(final=True)  # closes the take cleanly first
        except Exception:  # noqa: BLE001
            traceback.print_exc(file=self.log_stream)
        deadline = time.monotonic() + 1.0
        for conn in list(self._clients.values()):
            try:
                conn.sock.setblocking(True)
                conn.sock.settimeout(max(0.05, deadline - time.monotonic()))
                if conn.out:
                    conn.sock.sendall(bytes(conn.out))
            except OSError:
                pass
            self._close_conn(conn)
        if self._job_manager is not None:
            self._job_manager.close()
        if self._executor is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)
        if self._listener is not None:
            try:
                self._sel.unregister(self._listener)
            except (KeyError, ValueError):
                pass
            self._listener.close()
        info = rt.read_engine_info(self.rt_dir)
        if info is not None and info.pid == self.pid:
            rt.remove_engine_files(self.rt_dir, info)
        elif self.socket_path is not None:
            try:
                self.socket_path.unlink()
            except FileNotFoundError:
                pass
        self._lock.release()
        self._wake_r.close()
        self._wake_w.close()
        self.log("info", "engine exited", broadcast=False)

    # -- inbox (other threads → engine thread) --------------------------------------------------
    def _post(self, item: tuple) -> None:
        self._inbox.put(item)
        self._wake()

    def _wake(self) -> None:
        try:
            self._wake_w.send(b"\0")
        except (BlockingIOError, OSError):
            pass

    def _on_wake(self, key: Any, events: int) -> None:
        try:
            while self._wake_r.recv(4096):
                pass
        except (BlockingIOError, OSError):
            pass

    def _drain_inbox(self) -> None:
        while True:
            try:
                item = self._inbox.get_nowait()
            except queue.Empty:
                return
            kind = item[0]
            if kind == "snapshot":
                if self._link is not None:
                    self._on_snapshot(item[1], item[2], item[3], live=True)
            elif kind == "done":
                self._finish_deferred(item[1], item[2], item[3])
            elif kind == "link":
                self._on_link_event(item[1], item[2])
            elif kind == "protocol":
                self.log("info", f"link protocol: {item[1]}")
                self._broadcast(self._link_state())
            elif kind == "disk_full":
                self._on_disk_full(item[1])
            elif kind == "job":
                self._broadcast(m.JobEvent(**item[1]))
            elif kind == "capture_error":
                self.log("error", item[1])
                self._broadcast(m.ErrorEvent(message=item[1]))

    def _on_snapshot(self, statuses: list[TrackerStatus], summary: str | None, t_ns: int, *,
                     live: bool) -> None:
        if live:
            self._broadcast(live_samples_event(statuses, t_ns))
        if summary is None:
            return
        statuses = [_finite_status(s) for s in statuses]
        self._statuses, self._summary, self._status_t_ns = statuses, summary, t_ns
        self._broadcast(self._tracker_status())
        if self._take is not None and live:
            for w in self._take.warnings.update(statuses):
                self.log("warning", w.message, broadcast=False)
                self._broadcast(w)

    def _on_link_event(self, kind: str, info: dict[str, Any]) -> None:
        self._broadcast(self._link_state())
        if kind == "disconnected":
            text = f"dongle disconnected ({info.get('reason', '')}); reconnecting"
            wkind = "link_lost"
        else:
            text = f"dongle reconnected after {float(info.get('down_s', 0.0)):.1f} s"
            wkind = "link_back"
        self.log("warning" if kind == "disconnected" else "info", text)
        if self._take is not None:
            self._broadcast(m.WarningEvent(wkind, None, text))  # type: ignore[arg-type]

    def _on_disk_full(self, message: str) -> None:
        take, self._take = self._take, None
        self.log("error", message)
        self._broadcast(m.WarningEvent("disk_full", None, message))
        self._broadcast(m.ErrorEvent(message=message))
        if take is not None:
            self._last_state = self._take_state(take, recording=False)
        self._broadcast(self._recording_state())

    # -- state as events -------------------------------------------------------------------------
    def _link_state(self) -> m.LinkStateEvent:
        link = self._link
        if link is None:
            return m.LinkStateEvent(connected=False)
        return m.LinkStateEvent(connected=bool(link.transport.connected),
                                port=link.transport.port or link.port,
                                protocol=link.loop.protocol or link.protocol,
                                simulator=link.simulator is not None)

    def _tracker_status(self) -> m.TrackerStatusEvent:
        if not self._statuses:
            t = time.time_ns()
            self._statuses = self._idle_registry.snapshot(t)
            self._summary = self._idle_registry.summary_line(t)
            self._status_t_ns = t
        return m.TrackerStatusEvent(statuses=tuple(self._statuses), summary=self._summary,
                                    t_ns=self._status_t_ns)

    def _take_state(self, take: _Take, *, recording: bool) -> m.RecordingStateEvent:
        elapsed = time.monotonic() - take.started_mono
        nbytes = folder_bytes(take.path)
        if recording:
            rate = take.rate.add(time.monotonic(), nbytes)
            take.last_rate = rate if rate is not None else take.last_rate
        else:
            rate = take.last_rate
        try:
            free: int | None = int(shutil.disk_usage(take.path).free)
        except OSError:
            free = None
        left = free / rate if (free is not None and rate) else None
        try:
            samples = int(take.recorder.stats.samples_written)
        except Exception:  # noqa: BLE001 - a recorder stopped by a failure
            samples = 0
        return m.RecordingStateEvent(
            recording=recording, session_dir=str(take.path), elapsed_s=float(elapsed),
            samples=samples, bytes=int(nbytes), data_rate_bps=float(rate or 0.0),
            free_disk_bytes=free, time_left_s=None if left is None else float(left),
            markers=tuple(take.markers))

    def _recording_state(self) -> m.RecordingStateEvent:
        take = self._take
        if take is None:
            return self._last_state
        ev = self._take_state(take, recording=True)
        if not take.disk_low_warned and ev.free_disk_bytes is not None and (
                ev.free_disk_bytes < DISK_LOW_BYTES
                or (ev.time_left_s is not None and ev.time_left_s < DISK_LOW_TIME_S)):
            take.disk_low_warned = True
            left = "" if ev.time_left_s is None else f", {ev.time_left_s / 60:.0f} min left"
            text = (f"disk almost full: {ev.free_disk_bytes / 1e6:.0f} MB free on "
                    f"{take.path}{left}")
            self.log("warning", text, broadcast=False)
            self._broadcast(m.WarningEvent("disk_low", None, text))
        return ev

    # -- sockets ----------------------------------------------------------------------------------
    def _on_accept(self, key: Any, events: int) -> None:
        assert self._listener is not None
        while True:
            try:
                sock, _ = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as e:
                self.log("error", f"accept failed: {e}", broadcast=False)
                return
            sock.setblocking(False)
            self._n_conn += 1
            conn = _Conn(sock, self._n_conn)
            self._clients[sock.fileno()] = conn
            self._sel.register(sock, selectors.EVENT_READ,
                               lambda k, ev, c=conn: self._on_conn(c, ev))

    def _on_conn(self, conn: _Conn, events: int) -> None:
        if events & selectors.EVENT_WRITE:
            self._flush(conn)
        if conn.closed or not events & selectors.EVENT_READ:
            return
        try:
            data = conn.sock.recv(1 << 16)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            if conn.authed:
                self.log("info", f"{conn.name} disconnected", broadcast=False)
            self._close_conn(conn)
            return
        try:
            payloads = conn.decoder.feed(data)
        except m.ProtocolError as e:
            self._reply_error(conn, None, str(e))
            conn.close_after_flush = True
            self._flush(conn)
            return
        for payload in payloads:
            if conn.closed or conn.close_after_flush:
                return
            self._on_payload(conn, payload)

    def _on_payload(self, conn: _Conn, payload: bytes) -> None:
        try:
            msg, mid = m.decode_payload(payload)
        except m.ProtocolError as e:
            self._reply_error(conn, _guess_id(payload), str(e))
            if not conn.authed:
                self._close_after(conn)
            return
        if not conn.authed:
            self._on_hello(conn, msg, mid)
            return
        if isinstance(msg, m.Hello):
            self._reply(conn, mid, self._hello_result())
            return
        if not isinstance(msg, m.Command):
            self._reply_error(conn, mid, f"a client sends commands, not '{msg.TYPE}'")
            return
        self._execute(conn, msg, mid)

    def _on_hello(self, conn: _Conn, msg: m.Message, mid: int | None) -> None:
        if not isinstance(msg, m.Hello):
            self._reply_error(conn, mid, "the first message must be hello with the token "
                              "from engine.json")
            self.log("warning", f"{conn.name}: '{msg.TYPE}' before hello; closed",
                     broadcast=False)
            self._close_after(conn)
            return
        if not hmac.compare_digest(msg.token.encode(), self.token.encode()):
            self._reply_error(conn, mid, "wrong token: read it from engine.json of this "
                              "engine's runtime folder")
            self.log("warning", f"{conn.name} ({msg.client or 'unnamed'}): wrong token; closed",
                     broadcast=False)
            self._close_after(conn)
            return
        if msg.version != m.PROTOCOL_VERSION:
            self._reply_error(conn, mid, f"client speaks protocol {msg.version}, this engine "
                              f"{m.PROTOCOL_VERSION}; restart the engine from the same roshi")
            self._close_after(conn)
            return
        conn.authed = True
        if msg.client:
            conn.name = f"{msg.client} (#{conn.number})"
        self.log("info", f"{conn.name} connected", broadcast=False)
        self._reply(conn, mid, self._hello_result())
        for ev in (self._link_state(), self._recording_state(), self._tracker_status()):
            self._send(conn, m.encode_frame(ev), lossy=False)

    def _hello_result(self) -> dict[str, Any]:
        return {"protocol_version": m.PROTOCOL_VERSION, "engine_version": __version__,
                "pid": self.pid, "runtime_dir": str(self.rt_dir),
                "started_utc": self.started_utc}

    def _close_after(self, conn: _Conn) -> None:
        conn.close_after_flush = True
        self._flush(conn)

    def _send(self, conn: _Conn, frame: bytes, *, lossy: bool) -> None:
        if conn.closed or conn.close_after_flush and lossy:
            return
        if lossy and len(conn.out) > LOSSY_SKIP_BYTES:
            conn.skipped += 1
            return
        if len(conn.out) + len(frame) > MAX_QUEUED_BYTES:
            self.log("warning", f"{conn.name} is not reading; disconnected", broadcast=False)
            self._close_conn(conn)
            return
        conn.out += frame
        self._flush(conn)

    def _flush(self, conn: _Conn) -> None:
        if conn.closed:
            return
        while conn.out:
            try:
                n = conn.sock.send(conn.out)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self._close_conn(conn)
                return
            del conn.out[:n]
        if not conn.out and conn.close_after_flush:
            self._close_conn(conn)
            return
        want = selectors.EVENT_READ | (selectors.EVENT_WRITE if conn.out else 0)
        try:
            key = self._sel.get_key(conn.sock)
            if key.events != want:
                self._sel.modify(conn.sock, want, key.data)
        except (KeyError, ValueError):
            pass

    def _close_conn(self, conn: _Conn) -> None:
        if conn.closed:
            return
        conn.closed = True
        try:
            self._sel.unregister(conn.sock)
        except (KeyError, ValueError):
            pass
        self._clients = {k: c for k, c in self._clients.items() if c is not conn}
        try:
            conn.sock.close()
        except OSError:
            pass

    def _broadcast(self, ev: m.Event) -> None:
        if not self._clients:
            return
        try:
            frame = m.encode_frame(ev)
        except (m.ProtocolError, ValueError, TypeError) as e:
            print(f"{_utc_now()} [error] cannot encode {ev.TYPE}: {e}", file=self.log_stream)
            return
        for conn in list(self._clients.values()):
            if conn.authed:
                self._send(conn, frame, lossy=ev.LOSSY)

    def _reply(self, conn: _Conn, mid: int | None, result: dict[str, Any] | None) -> None:
        try:
            frame = m.encode_frame(m.Reply(ok=True, result=result), mid)
        except (m.ProtocolError, ValueError, TypeError) as e:
            self._reply_error(conn, mid, f"internal error: the result is not JSON ({e})")
            return
        self._send(conn, frame, lossy=False)

    def _reply_error(self, conn: _Conn, mid: int | None, error: str) -> None:
        self._send(conn, m.encode_frame(m.Reply(ok=False, error=" ".join(error.split())), mid),
                   lossy=False)

    # -- commands -----------------------------------------------------------------------------
    def _execute(self, conn: _Conn, msg: m.Command, mid: int | None) -> None:
        try:
            res = self._handlers[msg.TYPE](msg)
        except RoshiError as e:
            self._reply_error(conn, mid, str(e))
            return
        except Exception as e:  # noqa: BLE001 - a bug: say so, keep serving
            traceback.print_exc(file=self.log_stream)
            self._reply_error(conn, mid, f"internal error in {msg.TYPE}: {type(e).__name__}: {e}")
            return
        if isinstance(res, _Deferred):
            res.future.add_done_callback(lambda f: self._post(("done", conn, mid, res)))
        else:
            self._reply(conn, mid, res)

    def _finish_deferred(self, conn: _Conn, mid: int | None, d: _Deferred) -> None:
        try:
            value = d.future.result()
            result = d.then(value) if d.then is not None else value
        except BaseException as e:  # noqa: BLE001
            if d.on_error is not None:
                try:
                    d.on_error(e)
                except Exception:  # noqa: BLE001
                    traceback.print_exc(file=self.log_stream)
            if conn.closed:
                return
            if isinstance(e, RoshiError):
                self._reply_error(conn, mid, str(e))
            else:
                if not isinstance(e, Exception):
                    raise
                traceback.print_exception(e, file=self.log_stream)
                self._reply_error(conn, mid, f"internal error: {type(e).__name__}: {e}")
            return
        if not conn.closed:
            self._reply(conn, mid, result)

    def _pool(self) -> ThreadPoolExecutor:
        if self._executor is None:
            self._executor = ThreadPoolExecutor(max_workers=2, thread_name_prefix="roshi-io")
        return self._executor

    def _need_link(self, what: str) -> _Link:
        if self._link is None:
            raise RoshiError(f"cannot {what}: no dongle is connected (connect one or start the "
                             "simulator)")
        return self._link

    def _refuse_during_take(self, what: str) -> None:
        if self._take is not None or self._busy is not None:
            raise RoshiError(f"cannot {what} while a take is being recorded; stop the "
                             "recording first")

    def _cmd_ping(self, msg: m.Ping) -> dict[str, Any]:
        return {"t_ns": time.time_ns()}

    def _open_link(self, port: str | None, protocol: str, profile_path: str | None, *,
                   simulator: Any = None, sim_config: dict[str, Any] | None = None) -> None:
        from roshi_engine.capture import CaptureLoop
        from roshi_engine.link.profile import load_profile
        from roshi_engine.link.transport import ReconnectingTransport

        profile = load_profile(profile_path)
        holder: dict[str, Any] = {}

        def on_event(kind: str, t_ns: int, info: dict[str, Any]) -> None:  # capture thread
            loop = holder.get("loop")
            if loop is not None:
                loop.on_link_event(kind, t_ns, info)
            self._post(("link", kind, dict(info)))

        transport = ReconnectingTransport(port, profile, on_event=on_event)
        transport.open()
        try:
            loop = CaptureLoop(transport, profile, protocol=protocol,  # type: ignore[arg-type]
                               on_protocol=lambda p: self._post(("protocol", p)))
            holder["loop"] = loop
            worker = CaptureWorker(loop, self._post)
            worker.start()
        except BaseException:
            transport.close()
            raise
        self._link = _Link(transport, loop, worker, str(transport.port), protocol, simulator,
                           sim_config)
        self._idle_registry = TrackerRegistry(profile)
        self._statuses = []
        self.log("info", f"connected to {transport.port} (protocol {protocol})"
                 + (" — virtual suit" if simulator is not None else ""))
        self._broadcast(self._link_state())

    def _close_link(self, *, final: bool = False) -> None:
        link, self._link = self._link, None
        if link is None:
            return
        link.worker.stop()
        take, self._take = self._take, None
        if link.loop.recorder is not None:
            link.loop.close()  # final flush, manifest "closed"
            link.loop.recorder = None
            if take is not None:
                self._last_state = self._take_state(take, recording=False)
                self.log("info", f"take closed: {take.path}")
        self._busy = None
        link.transport.close()
        if link.simulator is not None:
            link.simulator.stop()
            try:
                (self.rt_dir / "sim").rmdir()  # the pty symlink's folder, empty once stopped
            except OSError:
                pass
        self._statuses = []
        if not final:
            self.log("info", f"disconnected from {link.port}")
            self._broadcast(self._link_state())
            self._broadcast(self._recording_state())

    def _cmd_connect_dongle(self, msg: m.ConnectDongle) -> dict[str, Any]:
        self._refuse_during_take("connect another dongle")
        self._close_link()
        self._open_link(msg.port, msg.protocol, msg.profile)
        return self._link_state().body()

    def _cmd_disconnect_dongle(self, msg: m.DisconnectDongle) -> dict[str, Any]:
        self._refuse_during_take("disconnect the dongle")
        self._close_link()
        return self._link_state().body()

    def _cmd_start_simulator(self, msg: m.StartSimulator) -> dict[str, Any]:
        self._refuse_during_take("start the simulator")
        from roshi_engine.link.simulator import SimConfig, VirtualSuit

        kw: dict[str, Any] = dict(protocol=msg.protocol, motion=msg.motion,
                                  n_trackers=msg.n_trackers)
        if not msg.faults:
            kw.update(dropout_prob=0.0, burst_dropouts_per_min=0.0, corrupt_prob_per_byte=0.0)
        config = SimConfig(**kw)  # RoshiError naming the field
        self._close_link()
        suit = VirtualSuit(config, port_dir=str(self.rt_dir / "sim"))
        port = suit.start()
        try:
            self._open_link(port, msg.protocol, None, simulator=suit,
                            sim_config={"protocol": msg.protocol, "motion": msg.motion,
                                        "n_trackers": msg.n_trackers, "faults": msg.faults,
                                        "port": port})
        except BaseException:
            suit.stop()
            raise
        return self._link_state().body()

    def _cmd_stop_simulator(self, msg: m.StopSimulator) -> dict[str, Any]:
        if self._link is None or self._link.simulator is None:
            raise RoshiError("no simulator is running")
        self._refuse_during_take("stop the simulator")
        self._close_link()
        return self._link_state().body()

    def _cmd_start_recording(self, msg: m.StartRecording) -> _Deferred:
        link = self._need_link("start recording")
        if self._take is not None:
            raise RoshiError(f"already recording into {self._take.path}")
        if self._busy is not None:
            raise RoshiError(f"cannot start recording: the take is {self._busy}")
        path = Path(msg.session_dir).expanduser()
        if not path.is_absolute():
            raise RoshiError(f"is relative ('{msg.session_dir}'); give an absolute folder",
                             field="session_dir")
        subject = {"name": msg.subject, "id": msg.subject_id, "height_m": msg.height_m}
        from roshi_engine.session.manifest import normalize_subject
        normalize_subject(subject)  # RoshiError naming subject.height_m before any work

        def create() -> Any:  # capture thread
            from roshi_engine.session.recorder import SessionRecorder
            loop = link.loop
            ts = loop.timestamper.describe() if loop.timestamper is not None \
                else {"method": "pending"}
            rec = SessionRecorder.create(path, profile=loop.profile,
                                         protocol=loop.protocol or link.protocol,
                                         port=link.transport.port or link.port, timestamps=ts,
                                         subject=subject, notes=msg.notes)
            loop.recorder = rec
            return rec

        def then(rec: Any) -> dict[str, Any]:
            self._busy = None
            self._take = _Take(path=path, recorder=rec, started_mono=time.monotonic(),
                               started_utc_ns=int(rec.manifest["started_utc_ns"]))
            self.log("info", f"recording into {path}")
            self._broadcast(self._recording_state())
            return {"session_dir": str(path), "id": rec.manifest["id"],
                    "started_utc_ns": self._take.started_utc_ns}

        def on_error(e: BaseException) -> None:
            self._busy = None

        self._busy = "starting"
        return _Deferred(link.worker.submit(create), then, on_error)

    def _cmd_stop_recording(self, msg: m.StopRecording) -> _Deferred:
        take = self._take
        if take is None:
            raise RoshiError("not recording")
        if self._busy is not None:
            raise RoshiError(f"the take is {self._busy}")
        link = self._need_link("stop recording")

        def close() -> Any:  # capture thread
            loop = link.loop
            rec = loop.recorder
            loop.close()
            loop.recorder = None
            return rec.stats if rec is not None else None

        def then(stats: Any) -> dict[str, Any]:
            self._busy = None
            self._take = None
            self._last_state = self._take_state(take, recording=False)
            self.log("info", f"take closed: {take.path}")
            self._broadcast(self._last_state)
            return {"session_dir": str(take.path),
                    "samples": int(stats.samples_written) if stats is not None else 0,
                    "elapsed_s": self._last_state.elapsed_s, "markers": len(take.markers)}

        def on_error(e: BaseException) -> None:
            self._busy = None

        self._busy = "stopping"
        return _Deferred(link.worker.submit(close), then, on_error)

    def _cmd_add_marker(self, msg: m.AddMarker) -> dict[str, Any]:
        take = self._take
        if take is None or self._link is None:
            raise RoshiError("not recording: markers go into a take being recorded")
        label = " ".join(msg.label.split()) or f"marker {len(take.markers) + 1}"
        t = self._link.loop.marker(label)
        take.markers.append(m.MarkerInfo(label=label, t_utc_ns=int(t)))
        self._broadcast(self._recording_state())
        return {"label": label, "t_utc_ns": int(t)}

    @staticmethod
    def _check_tracker_id(tid: int) -> None:
        if not 1 <= tid <= 254:
            raise RoshiError(f"is {tid}; tracker ids are 1..254", field="tracker_id")

    def _cmd_identify(self, msg: m.Identify) -> _Deferred:
        link = self._need_link("identify a tracker")
        self._check_tracker_id(msg.tracker_id)
        if not 0 <= msg.duration_ms <= 0xFFFF:
            raise RoshiError(f"is {msg.duration_ms}; give 0..65535 ms", field="duration_ms")
        return _Deferred(link.worker.tracker_command("identify", msg.tracker_id,
                                                     msg.duration_ms))

    def _cmd_reset_tracker(self, msg: m.ResetTracker) -> _Deferred:
        link = self._need_link("reset a tracker")
        self._check_tracker_id(msg.tracker_id)
        return _Deferred(link.worker.tracker_command("reset", msg.tracker_id))

    def _cmd_list_sessions(self, msg: m.ListSessions) -> _Deferred:
        rec = self._take.path if self._take is not None else None
        return _Deferred(self._pool().submit(list_sessions, msg.root, rec))

    def _cmd_session_info(self, msg: m.SessionInfo) -> _Deferred:
        from roshi_engine.session.info import session_info
        return _Deferred(self._pool().submit(session_info, msg.path))

    def _cmd_get_state(self, msg: m.GetState) -> dict[str, Any]:
        link = self._link
        return {
            "engine": {**self._hello_result(),
                       "clients": sum(1 for c in self._clients.values() if c.authed)},
            "link": self._link_state().body(),
            "recording": self._recording_state().body(),
            "tracker_status": self._tracker_status().body(),
            "simulator": dict(link.sim_config) if link is not None and link.sim_config
            else None,
        }

    # -- jobs (service.jobs: worker processes, one at a time) -----------------------------------
    def _jobs(self) -> Any:
        if self._job_manager is None:
            from roshi_engine.service.jobs import JobManager
            self._job_manager = JobManager(lambda rec: self._post(("job", rec.event_body())))
        return self._job_manager

    def _cmd_submit_job(self, msg: m.JobCommand) -> dict[str, Any]:
        rec = self._jobs().submit(msg.TYPE, msg.body())
        self.log("info", f"job {rec.job_id} queued: {msg.TYPE}")
        return {"job_id": rec.job_id}

    def _cmd_cancel_job(self, msg: m.CancelJob) -> dict[str, Any]:
        rec = self._jobs().cancel(msg.job_id)
        if rec is None:
            raise RoshiError(f"is {msg.job_id}; no such job", field="job_id")
        return {"job_id": rec.job_id, "state": rec.state}

    def _cmd_list_jobs(self, msg: m.ListJobs) -> dict[str, Any]:
        return {"jobs": [r.event_body() for r in self._jobs().jobs()]}

    def _cmd_edit_marker(self, msg: m.EditMarker) -> _Deferred:
        from roshi_engine.session.edit import edit_marker
        return _Deferred(self._pool().submit(
            edit_marker, msg.session, target_t_utc_ns=msg.target_t_utc_ns, new_label=msg.new_label,
            new_at=msg.new_at, delete=msg.delete))

    def _cmd_shutdown(self, msg: m.Shutdown) -> dict[str, Any]:
        self.request_stop("shutdown requested by a client")
        return {"pid": self.pid}


def _guess_id(payload: bytes) -> int | None:
    """The request id of a message that failed validation, if one can be read."""
    try:
        obj = json.loads(payload)
    except (ValueError, UnicodeDecodeError):
        return None
    mid = obj.get("id") if isinstance(obj, dict) else None
    return mid if isinstance(mid, int) and not isinstance(mid, bool) else None


def _warm_imports() -> None:
    """Import the capture pipeline and the simulator in the background, so the first
    connect/start_simulator does not wait for pyarrow & co."""
    try:
        import roshi_engine.capture  # noqa: F401
        import roshi_engine.link.simulator  # noqa: F401
        import roshi_engine.session.info  # noqa: F401
    except Exception:  # noqa: BLE001 - the real import will report it
        pass


# ------------------------------------------------------------------------------------------------
# entry point
# ------------------------------------------------------------------------------------------------


def run_engine(runtime_dir: str | os.PathLike | None = None, *, foreground: bool = True) -> int:
    """`roshi engine`: run the engine for `runtime_dir` (default: see runtime.runtime_dir).

    foreground=True: serve in this process until a client sends shutdown or a signal arrives
    (SIGTERM, SIGINT, SIGHUP close the take cleanly first); returns 0. RoshiError if an engine
    already runs in that folder.
    foreground=False: start a detached engine (own session, log in <runtime_dir>/engine.log)
    unless one answers already, print its pid and socket, and return 0."""
    rt_dir = rt.runtime_dir(runtime_dir)
    if not foreground:
        from roshi_engine.service.client import ensure_engine
        client = ensure_engine(rt_dir)
        try:
            info = client.hello
            print(f"engine pid {info.get('pid')} running; runtime folder {rt_dir}")
        finally:
            client.close()
        return 0
    engine = Engine(rt_dir)
    previous = {}

    def handler(signum: int, frame: Any) -> None:  # noqa: ARG001
        engine.request_stop(f"signal {signal.Signals(signum).name}")

    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
            previous[sig] = signal.signal(sig, handler)
    try:
        return engine.serve()
    finally:
        for sig, h in previous.items():
            signal.signal(sig, h)
